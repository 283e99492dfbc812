"""The page updates in place when the server's layer is replaced (the live run's --view), in headless Chromium."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rescuemap.viewer import MapLayer, ViewerServer
from rescuemap.viewer.browser import wait_until_ready

from .test_page import number, wait_idle
from .test_server_limits import room

pytestmark = pytest.mark.slow


def test_a_replaced_layer_is_drawn_without_a_reload_keeping_the_camera(browser_page: Any, ref: MapLayer) -> None:
    page = browser_page
    empty = MapLayer(np.zeros((0, 3)), np.zeros(0), ref.resolution_m, "logodds", "live")
    with ViewerServer([empty]) as s:
        page.goto(s.url)
        wait_until_ready(page, 60)
        page.wait_for_function("() => window.rescuemap.live", timeout=10_000)
        assert number(page, "#total-0") == 0
        page.evaluate("() => { window.sameDocument = true; }")  # gone if the page reloads
        page.mouse.move(500, 350)
        page.mouse.wheel(0, -300)  # the user zooms in: the update must not undo it
        wait_idle(page)
        camera = page.evaluate("() => window.rescuemap.camera()")
        for k, layer in enumerate((ref, room(20_000))):
            s.replace_layer(0, layer)
            page.wait_for_function(f"() => window.rescuemap.liveUpdates >= {k + 1}", timeout=30_000)
            wait_idle(page)
            assert number(page, "#total-0") == len(layer)
            assert number(page, "#sent-0") == len(layer)
            assert page.evaluate("() => window.rescuemap.shown(0)") == len(layer)
        assert page.evaluate("() => window.sameDocument") is True
        assert page.evaluate("() => window.rescuemap.camera()") == camera
        assert page.text_content("#loading") == "" and page.evaluate("() => window.rescuemap.error") is None
