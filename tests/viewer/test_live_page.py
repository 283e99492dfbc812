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


def test_a_live_session_grows_the_page_to_the_final_map(browser_page: Any) -> None:
    """``rescuemap live --view``'s sink: readings fused one stop at a time, the page's voxel count follows the map
    without a reload and ends at the final map's."""
    from rescuemap.live.session import LiveConfig, LiveSession
    from rescuemap.live.viewer_sink import ViewerSink
    from rescuemap.mapping.sensors import IR
    from rescuemap.mapping.voxelmap import VoxelMap

    page = browser_page
    vmap = VoxelMap(0.05, "logodds")
    sink = ViewerSink(vmap, min_interval_s=0.0)
    try:
        page.goto(sink.url)
        wait_until_ready(page, 60)
        page.wait_for_function("() => window.rescuemap.live", timeout=10_000)
        page.evaluate("() => { window.sameDocument = true; }")
        session = LiveSession(vmap, (IR,), [sink], LiveConfig(rate_hz=1000.0))
        counts = []
        for k, yaw in enumerate(np.linspace(-0.6, 0.6, 4)):
            T = np.eye(4)
            T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
            T[2, 3] = 0.3
            session.fuse([0], T[None], [2.0 + 0.5 * k], stamp_s=float(k))
            session.publish()
            # What the sink served (a snapshot held back by its rate limit goes out with a later frame): the page
            # must come to show exactly that, however long the machine takes.
            served = len(sink.server.layers[0])
            page.wait_for_function(
                f"() => document.querySelector('#total-0').textContent.replace(/,/g, '') === '{served}'",
                timeout=30_000,
            )
            wait_idle(page)
            counts.append(number(page, "#total-0"))
        session.publish(final=True)  # a final frame always goes out
        page.wait_for_function(f"() => window.rescuemap.liveUpdates >= {sink.updates}", timeout=30_000)
        wait_idle(page)
        assert number(page, "#total-0") == len(vmap) == len(sink.server.layers[0])
        assert counts == sorted(counts) and counts[0] > 0
        assert page.evaluate("() => window.sameDocument") is True
        session.close()
    finally:
        sink.close()
