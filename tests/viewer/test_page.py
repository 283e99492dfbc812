"""The page in headless Chromium, driven as a person would (keys, clicks, sliders), checked against Python."""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from rescuemap.viewer import MapLayer, ViewerServer, ViewState, colour_of, visible_mask
from rescuemap.viewer.browser import wait_until_ready
from rescuemap.viewer.colours import BACKGROUND
from rescuemap.viewer.layers import decimate, layer_stats
from rescuemap.viewer.view_state import window_detail

from .conftest import HEIGHT, WIDTH
from .maps import PROBES, probe_indices

pytestmark = pytest.mark.slow

N = 868


def open_page(page: Any, server: ViewerServer, query: str = "") -> None:
    page.goto(f"{server.url}?{query}")
    wait_until_ready(page, 60)


def settle(page: Any) -> None:
    """Let queued filter runs and frames happen (two animation frames)."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def wait_idle(page: Any) -> None:
    """Wait until no window detail is being fetched and no filter run or frame is queued."""
    page.wait_for_timeout(50)
    page.wait_for_function("() => !window.rescuemap.busy()", timeout=30_000)
    settle(page)


def number(page: Any, selector: str) -> float:
    return float(page.text_content(selector).replace(",", ""))


def screenshot(page: Any) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot(type="png"))).convert("RGB")).astype(int)


def probe_pixels(page: Any, ref: MapLayer) -> np.ndarray:
    """The colour (4, 3) drawn at the centre of each probe voxel."""
    img = screenshot(page)
    out = []
    for j in probe_indices(ref):
        x, y = page.evaluate(f"() => window.rescuemap.project(0, {j})")
        out.append(img[round(y - 0.5), round(x - 0.5)])
    return np.array(out)


def python_count(layer: MapLayer, state: ViewState, budget: int = 1_000_000) -> int:
    pos, prob = decimate(layer, budget)
    return int(visible_mask(pos, prob, state).sum())


def test_loads_and_draws_something(browser_page: Any, server: ViewerServer) -> None:
    open_page(browser_page, server)
    img = screenshot(browser_page)
    assert img.shape == (HEIGHT, WIDTH, 3)
    drawn = np.any(np.abs(img - np.array(BACKGROUND)) > 30, axis=2)
    assert drawn.mean() > 0.10  # map, grid and panels cover more than a tenth of the canvas
    red = np.all(np.abs(img - np.array([230, 0, 0])) <= 3, axis=2)
    assert red.sum() > 500  # the red band (P >= 0.75) is there in its colour


def test_state_panel_shows_the_numbers_of_the_map(browser_page: Any, server: ViewerServer, ref: MapLayer) -> None:
    open_page(browser_page, server)
    s = layer_stats(ref)
    assert number(browser_page, "#shown-0") == N
    assert number(browser_page, "#total-0") == N
    assert number(browser_page, "#sent-0") == N
    assert number(browser_page, "#res-0") == 10.0  # cm
    assert browser_page.text_content("#method-0") == "bayes"
    assert number(browser_page, "#pmin-0") == round(s["p"]["min"], 4)
    assert number(browser_page, "#pmax-0") == round(s["p"]["max"], 4)
    assert number(browser_page, "#pmean-0") == pytest.approx(s["p"]["mean"], abs=5e-5)
    assert number(browser_page, "#pstd-0") == pytest.approx(s["p"]["std"], abs=5e-5)
    assert number(browser_page, "#occ-0") == s["occupied"]
    # Counted at the map's preset's threshold (a Bayes map of Murphy's model: the thesis's 0.5).
    assert f"P > {s['occupied_threshold']} (occupied)" in (browser_page.text_content("#layer-0-state") or "")


def test_probability_filter_by_keyboard_matches_python(browser_page: Any, server: ViewerServer, ref: MapLayer) -> None:
    open_page(browser_page, server)
    browser_page.focus("#pmin")
    for _ in range(35):
        browser_page.keyboard.press("ArrowRight")  # 35 steps of 0.01
    browser_page.focus("#pmax")
    for _ in range(20):
        browser_page.keyboard.press("ArrowLeft")
    settle(browser_page)
    assert browser_page.text_content("#pmin-out") == "0.35"
    assert browser_page.text_content("#pmax-out") == "0.80"
    expected = python_count(ref, ViewState(p_min=0.35, p_max=0.8))
    assert 0 < expected < N
    assert number(browser_page, "#shown-0") == expected
    pos, prob = decimate(ref, 1_000_000)
    shown_p = prob[visible_mask(pos, prob, ViewState(p_min=0.35, p_max=0.8))].astype(np.float64)
    assert number(browser_page, "#spmean-0") == pytest.approx(shown_p.mean(), abs=5e-5)


def test_window_cut_inside_and_outside_match_python(browser_page: Any, server: ViewerServer, ref: MapLayer) -> None:
    open_page(browser_page, server)
    browser_page.check("#box-on")
    box = {"xmin": 0.5, "xmax": 2.0, "ymin": 0.2, "ymax": 1.6, "zmin": 0.0, "zmax": 0.5}
    for k, v in box.items():
        browser_page.fill(f"#box-{k}", str(v))
    settle(browser_page)
    b = (0.5, 2.0, 0.2, 1.6, 0.0, 0.5)
    inside = python_count(ref, ViewState(box=b))
    assert number(browser_page, "#shown-0") == inside
    browser_page.select_option("#box-mode", "outside")
    settle(browser_page)
    assert number(browser_page, "#shown-0") == python_count(ref, ViewState(box=b, box_mode="outside"))
    assert number(browser_page, "#shown-0") == N - inside
    # with the probability filter too, set through the URL as a snapshot does
    state = ViewState(p_min=0.5, p_max=0.9, box=b, box_mode="inside")
    open_page(browser_page, server, state.to_query())
    assert number(browser_page, "#shown-0") == python_count(ref, state)
    browser_page.keyboard.press("w")  # the window off: only the probability filter is left
    settle(browser_page)
    assert number(browser_page, "#shown-0") == python_count(ref, ViewState(p_min=0.5, p_max=0.9))


def test_colour_of_known_voxels_under_each_scheme(browser_page: Any, server: ViewerServer, ref: MapLayer) -> None:
    p = [q for _, q in PROBES]
    open_page(browser_page, server, ViewState(view="top", panels=False).to_query())
    np.testing.assert_allclose(probe_pixels(browser_page, ref), colour_of(p, "four"), atol=2)
    browser_page.keyboard.press("c")  # grey scale
    settle(browser_page)
    np.testing.assert_allclose(probe_pixels(browser_page, ref), colour_of(p, "grey"), atol=2)
    browser_page.keyboard.press("c")
    browser_page.keyboard.press("a")  # accessibility: colour-blind-safe palette
    settle(browser_page)
    np.testing.assert_allclose(probe_pixels(browser_page, ref), colour_of(p, "four", accessible=True), atol=2)


def test_accessibility_enlarges_points_and_rounds_the_free_ones(
    browser_page: Any, server: ViewerServer, ref: MapLayer
) -> None:
    def probe_area(j: int, colour: np.ndarray) -> int:
        img = screenshot(browser_page)
        x, y = browser_page.evaluate(f"() => window.rescuemap.project(0, {j})")
        win = img[int(y) - 30 : int(y) + 30, int(x) - 30 : int(x) + 30]
        return int(np.all(np.abs(win - colour) <= 2, axis=2).sum())

    open_page(browser_page, server, ViewState(view="top", panels=False).to_query())
    square_std = probe_area(probe_indices(ref)[3], colour_of([0.9])[0])
    browser_page.keyboard.press("a")
    settle(browser_page)
    square_acc = probe_area(probe_indices(ref)[3], colour_of([0.9], accessible=True)[0])
    round_acc = probe_area(probe_indices(ref)[0], colour_of([0.1], accessible=True)[0])
    assert square_acc == pytest.approx(1.5**2 * square_std, rel=0.25)  # 1.5 times the edge
    assert round_acc == pytest.approx(np.pi / 4 * square_acc, rel=0.2)  # a disc inside the same square


def test_help_opens_and_closes(browser_page: Any, server: ViewerServer) -> None:
    open_page(browser_page, server)
    assert not browser_page.is_visible("#help")
    browser_page.keyboard.press("h")
    assert browser_page.is_visible("#help")
    text = browser_page.text_content("#help")
    for words in ("orbit", "zoom", "pan", "colour scheme", "accessibility", "window function", "screenshot"):
        assert words in text
    browser_page.keyboard.press("Escape")
    assert not browser_page.is_visible("#help")
    browser_page.click("#help-btn")
    assert browser_page.is_visible("#help")
    browser_page.click("#help-close")
    assert not browser_page.is_visible("#help")


def test_clicking_a_voxel_shows_its_position_and_probability(
    browser_page: Any, server: ViewerServer, ref: MapLayer
) -> None:
    open_page(browser_page, server, ViewState(view="top").to_query())
    browser_page.keyboard.press("s")  # the state panel covers the probes in this view: hide it
    assert not browser_page.is_visible("#state")
    x, y = browser_page.evaluate(f"() => window.rescuemap.project(0, {probe_indices(ref)[2]})")
    browser_page.mouse.click(x, y)
    settle(browser_page)
    browser_page.keyboard.press("s")
    assert browser_page.is_visible("#state")
    assert browser_page.text_content("#picked-xyz") == "1.550, -0.450, 1.550"
    assert browser_page.text_content("#picked-p") == "0.6000"
    browser_page.keyboard.press("s")
    browser_page.mouse.click(WIDTH - 20, 20)  # empty background: the pick is cleared
    browser_page.keyboard.press("s")
    assert browser_page.text_content("#picked") == "none (click a point)"


def test_scene_toggles_change_the_picture(browser_page: Any, server: ViewerServer) -> None:
    open_page(browser_page, server, ViewState(panels=False).to_query())
    base = screenshot(browser_page)
    for key in ("b", "g"):
        browser_page.keyboard.press(key)
        settle(browser_page)
        changed = np.any(screenshot(browser_page) != base, axis=2).mean()
        assert changed > 0.0005, key
        browser_page.keyboard.press(key)
        settle(browser_page)
    np.testing.assert_array_equal(screenshot(browser_page), base)  # back where it started
    browser_page.keyboard.press("2")  # top view
    settle(browser_page)
    assert np.any(screenshot(browser_page) != base, axis=2).mean() > 0.05
    browser_page.keyboard.press("1")
    settle(browser_page)
    np.testing.assert_array_equal(screenshot(browser_page), base)  # the views are fixed camera poses


def test_two_maps_over_and_beside(browser_page: Any, server2: ViewerServer, ref: MapLayer, noisy: MapLayer) -> None:
    open_page(browser_page, server2)
    assert number(browser_page, "#shown-0") == N
    assert number(browser_page, "#shown-1") == N
    assert browser_page.text_content("#method-1") == "dumb"
    browser_page.keyboard.press("l")
    settle(browser_page)
    assert browser_page.is_visible("#divider")
    assert browser_page.text_content("#titles") == "test (bayes)noisy (dumb)"
    browser_page.fill("#box-xmax", "1.0")
    browser_page.check("#box-on")
    settle(browser_page)
    b = tuple(browser_page.evaluate("() => window.rescuemap.state().box"))
    for i, layer in enumerate((ref, noisy)):
        pos, prob = decimate(layer, 1_000_000)
        assert number(browser_page, f"#shown-{i}") == int(visible_mask(pos, prob, ViewState(box=b)).sum())
    # in side-by-side view the second map's probe is drawn in the right half
    x, _ = browser_page.evaluate(f"() => window.rescuemap.project(1, {probe_indices(ref)[0]})")
    assert x > WIDTH / 2


def test_decimated_map_counts_match_python(browser_page: Any, ref: MapLayer) -> None:
    with ViewerServer([ref], budget=400) as s:
        open_page(browser_page, s, ViewState(p_min=0.2, p_max=0.7).to_query())
        assert number(browser_page, "#sent-0") == 400
        assert number(browser_page, "#total-0") == N
        assert number(browser_page, "#shown-0") == python_count(ref, ViewState(p_min=0.2, p_max=0.7), budget=400)


def test_window_cut_of_a_decimated_map_fetches_the_voxels_inside(browser_page: Any, ref: MapLayer) -> None:
    """Budget 300 of 868 voxels: cut to the floor's first metre, the page gets all its 200 voxels."""
    with ViewerServer([ref], budget=300) as s:
        open_page(browser_page, s)
        assert number(browser_page, "#sent-0") == 300
        browser_page.check("#box-on")
        browser_page.fill("#box-xmax", "1.0")
        browser_page.fill("#box-ymin", "0.0")
        wait_idle(browser_page)
        box = tuple(browser_page.evaluate("() => window.rescuemap.state().box"))
        pos, prob, selected = window_detail(ref, box, "inside", 300)
        assert selected == 200
        assert number(browser_page, "#sent-0") == 200
        assert "(window, all)" in browser_page.text_content("#layer-0-state")
        assert number(browser_page, "#shown-0") == int(visible_mask(pos, prob, ViewState(box=box)).sum()) == 200
        browser_page.select_option("#box-mode", "outside")  # the rest of the map: 668 voxels, over budget
        wait_idle(browser_page)
        pos, prob, selected = window_detail(ref, box, "outside", 300)
        assert selected == 668
        assert number(browser_page, "#sent-0") == 300
        expected = int(visible_mask(pos, prob, ViewState(box=box, box_mode="outside")).sum())
        assert number(browser_page, "#shown-0") == expected == 300
        browser_page.keyboard.press("Enter")  # done typing in the box fields: keys are shortcuts again
        browser_page.keyboard.press("w")  # window off: back to the first decimation
        wait_idle(browser_page)
        assert number(browser_page, "#sent-0") == 300
        assert number(browser_page, "#shown-0") == 300
        assert "(decimated)" in browser_page.text_content("#layer-0-state")


def test_screenshot_button_downloads_the_picture(browser_page: Any, server: ViewerServer, tmp_path: Path) -> None:
    open_page(browser_page, server)
    with browser_page.expect_download() as dl:
        browser_page.click("#screenshot")
    path = tmp_path / "shot.png"
    dl.value.save_as(path)
    assert dl.value.suggested_filename == "rescuemap-test.png"
    img = Image.open(path)
    assert img.size == (WIDTH, HEIGHT)


def test_page_reports_a_broken_layer(browser_page: Any, server: ViewerServer) -> None:
    """A failed load is shown to the person (not a blank page) and reported to automation."""
    browser_page.route("**/api/layer/0.bin", lambda route: route.fulfill(status=500, body="boom"))
    try:
        browser_page.goto(server.url)
        with pytest.raises(Exception, match="HTTP 500"):
            wait_until_ready(browser_page, 30)
        assert "Could not open the map" in browser_page.text_content("#loading")
    finally:
        browser_page.unroute("**/api/layer/0.bin")


def test_five_million_voxels_open_in_under_ten_seconds(browser_page: Any) -> None:
    """The issue's bound, timed from the server's preparation (decimation, wire form) to the first frame."""
    rng = np.random.default_rng(3)
    n = 5_000_000
    centers = (np.floor(rng.uniform(0, 10, (n, 3)) / 0.02) + 0.5) * 0.02
    big = MapLayer(centers, rng.uniform(0, 1, n), 0.02, "logodds", "big")
    del centers
    t0 = time.perf_counter()
    with ViewerServer([big]) as s:
        open_page(browser_page, s)
        elapsed = time.perf_counter() - t0
        assert number(browser_page, "#total-0") == n
        assert number(browser_page, "#sent-0") == 1_000_000
        assert number(browser_page, "#shown-0") == 1_000_000
        browser_page.goto("about:blank")
    assert elapsed < 10.0


def test_orbit_zoom_pan_and_reset_view(browser_page: Any, server: ViewerServer) -> None:
    open_page(browser_page, server, ViewState(panels=False).to_query())
    base = screenshot(browser_page)
    cx, cy = WIDTH / 2, HEIGHT / 2

    def changed() -> float:
        settle(browser_page)
        return float(np.any(screenshot(browser_page) != base, axis=2).mean())

    browser_page.mouse.move(cx, cy)
    browser_page.mouse.down()
    browser_page.mouse.move(cx + 120, cy + 30, steps=5)  # orbit
    browser_page.mouse.up()
    assert changed() > 0.05
    browser_page.keyboard.press("r")
    assert changed() == 0.0
    browser_page.mouse.move(cx, cy)
    browser_page.mouse.wheel(0, -400)  # zoom in
    assert changed() > 0.05
    browser_page.keyboard.press("r")
    assert changed() == 0.0
    browser_page.mouse.move(cx, cy)
    browser_page.mouse.down(button="right")
    browser_page.mouse.move(cx - 100, cy, steps=5)  # pan
    browser_page.mouse.up(button="right")
    assert changed() > 0.05
    browser_page.mouse.click(WIDTH - 5, 5)  # the map takes the focus; arrow keys pan
    browser_page.keyboard.press("r")
    assert changed() == 0.0
    browser_page.keyboard.press("ArrowUp")
    assert changed() > 0.05


def test_selects_and_layer_checkboxes_change_the_picture(browser_page: Any, server2: ViewerServer) -> None:
    open_page(browser_page, server2)

    def middle() -> np.ndarray:
        return screenshot(browser_page)[:-40, 270:660]  # between the panels (focus rings), above the legend

    base = middle()

    def changed() -> float:
        settle(browser_page)
        return float(np.any(middle() != base, axis=2).mean())

    browser_page.select_option("#scheme", "grey")
    assert changed() > 0.02
    browser_page.keyboard.press("c")  # the select gave the keyboard back: the shortcut works
    assert changed() == 0.0
    assert browser_page.input_value("#scheme") == "four"
    browser_page.select_option("#view", "side")
    assert changed() > 0.05
    browser_page.select_option("#view", "iso")
    assert changed() == 0.0
    browser_page.uncheck("#layer-1-on")  # the noisy map drawn over the first one is hidden
    assert changed() > 0.01
    browser_page.uncheck("#layer-0-on")
    assert not np.any(np.all(np.abs(middle() - np.array([230, 0, 0])) <= 2, axis=2))  # no map colour left
    browser_page.check("#layer-0-on")
    browser_page.check("#layer-1-on")
    assert changed() == 0.0
    browser_page.select_option("#layout", "beside")
    assert changed() > 0.05
    beside = middle()
    browser_page.check("#accessible")
    settle(browser_page)
    assert np.any(middle() != beside, axis=2).mean() > 0.02


def test_an_empty_map_opens(browser_page: Any) -> None:
    empty = MapLayer(np.zeros((0, 3)), np.zeros(0), 0.02, "logodds", "empty")
    with ViewerServer([empty]) as s:
        open_page(browser_page, s)
        assert number(browser_page, "#shown-0") == 0
        assert number(browser_page, "#total-0") == 0
        assert browser_page.text_content("#pmean-0") == "-"
        browser_page.keyboard.press("2")
        browser_page.mouse.click(WIDTH / 2, HEIGHT / 2)  # picking nothing is fine
        assert browser_page.evaluate("() => window.rescuemap.error") is None
