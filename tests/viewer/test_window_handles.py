"""The window box's drag handles in headless Chromium: a drag by a known screen distance against a camera model.

The expected motion of a face is computed here from the camera the page reports (position, target, up, field of
view) with an independent pinhole model, not from the page's own drag code: the face moves by the distance
between the points of its axis line nearest to the rays through the pixel where the drag started and the pixel
where it ended.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np
import pytest

from rescuemap.viewer import MapLayer, ViewerServer, ViewState, visible_mask
from rescuemap.viewer.view_state import window_detail

from .conftest import HEIGHT, WIDTH
from .test_page import number, open_page, screenshot, settle, wait_idle

pytestmark = pytest.mark.slow

FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
BOX = (0.5, 2.0, 0.2, 1.6, 0.0, 0.5)
BUDGET = 300  # of the test map's 868 voxels: the window cut refetches the voxels inside from the server


class Pinhole:
    """The page's perspective camera, looking from ``position`` at ``target``, over the whole canvas."""

    def __init__(self, cam: dict[str, Any], width: int, height: int) -> None:
        self.c = np.array(cam["position"])
        f = np.array(cam["target"]) - self.c
        self.f = f / np.linalg.norm(f)
        r = np.cross(self.f, np.array(cam["up"]))
        self.r = r / np.linalg.norm(r)
        self.u = np.cross(self.r, self.f)
        self.w, self.h = width, height
        self.focal = (height / 2) / np.tan(np.radians(cam["fov"]) / 2)  # pixels

    def project(self, x: np.ndarray) -> np.ndarray:
        d = np.asarray(x, dtype=float) - self.c
        z = d @ self.f
        return np.array([self.w / 2 + self.focal * (d @ self.r) / z, self.h / 2 - self.focal * (d @ self.u) / z])

    def ray(self, px: np.ndarray) -> np.ndarray:
        d = self.f * self.focal + self.r * (px[0] - self.w / 2) - self.u * (px[1] - self.h / 2)
        return np.asarray(d / np.linalg.norm(d))

    def along_axis(self, px: np.ndarray, point: np.ndarray, axis: int) -> float:
        """Coordinate on the line through ``point`` along ``axis`` nearest to the ray through pixel ``px``."""
        a = np.eye(3)[axis]
        d = self.ray(px)
        w = point - self.c
        # closest points of the lines point + t a and c + s d
        b = a @ d
        t = (b * (w @ d) - (w @ a)) / (1 - b * b)
        return float(point[axis] + t)


def face_centre(box: tuple[float, ...], k: int) -> np.ndarray:
    b = np.asarray(box, dtype=float)
    c = np.array([(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, (b[4] + b[5]) / 2])
    c[k // 2] = b[k]
    return c


def handles(page: Any) -> dict[str, Any]:
    got: dict[str, Any] = page.evaluate("() => window.rescuemap.windowHandles()")
    return got


def camera(page: Any) -> dict[str, Any]:
    got: dict[str, Any] = page.evaluate("() => window.rescuemap.camera()")
    return got


def box_fields(page: Any) -> tuple[float, ...]:
    return tuple(float(page.input_value(f"#box-{k}")) for k in FACES)


@pytest.fixture
def decimated(ref: MapLayer) -> Iterator[ViewerServer]:
    with ViewerServer([ref], budget=BUDGET) as s:
        yield s


def test_handles_sit_on_the_face_centres_of_the_camera_model(browser_page: Any, decimated: ViewerServer) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    cam = Pinhole(camera(browser_page), WIDTH, HEIGHT)
    hs = handles(browser_page)["handles"]
    assert [h["face"] for h in hs] == list(FACES)
    for k, h in enumerate(hs):
        assert h["xy"] is not None, h["face"]  # the isometric view sees every axis at a wide angle
        np.testing.assert_allclose(h["xy"], cam.project(face_centre(BOX, k)), atol=0.01)
    browser_page.keyboard.press("w")  # the window off: no box, no handles
    settle(browser_page)
    assert all(h["xy"] is None for h in handles(browser_page)["handles"])


def test_dragging_the_x_max_handle_moves_the_face_by_the_camera_geometry(
    browser_page: Any, decimated: ViewerServer, ref: MapLayer
) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    requests: list[str] = []

    def log(req: Any) -> None:
        if "/window.bin" in req.url:
            requests.append(req.url)

    cam0 = camera(browser_page)
    cam = Pinhole(cam0, WIDTH, HEIGHT)
    k = FACES.index("xmax")
    p = face_centre(BOX, k)
    start = np.round(cam.project(p))
    # 80 px along the screen image of +x at the handle, so the pointer stays on the axis's image
    step = cam.project(p + np.array([0.01, 0, 0])) - cam.project(p)
    end = np.round(start + 80 * step / np.linalg.norm(step))
    expected = BOX[1] + cam.along_axis(end, p, 0) - cam.along_axis(start, p, 0)
    # the page rounds to 1 mm; the end pixel, rounded, lies up to half a pixel off the axis's image, which
    # moves the result by less than one pixel's worth along the axis (metres per pixel there, at the end)
    q = p + np.array([expected - BOX[1], 0, 0])
    m_per_px = 0.01 / float(np.linalg.norm(cam.project(q + np.array([0.01, 0, 0])) - cam.project(q)))
    tol = 0.0005 + m_per_px
    assert 0.2 < expected - BOX[1] < 0.9  # a real move that stays inside the map (x max 3.0 m)

    browser_page.mouse.move(*start)
    settle(browser_page)
    assert handles(browser_page)["hovered"] == "xmax"
    browser_page.on("request", log)
    try:
        browser_page.mouse.down()
        assert handles(browser_page)["dragging"] == "xmax"
        browser_page.mouse.move(*end, steps=16)  # no pause as long as the refetch's 250 ms debounce
        box = tuple(browser_page.evaluate("() => window.rescuemap.state().box"))
        assert box_fields(browser_page) == box  # the fields follow the drag
        wait_idle(browser_page)  # the button still down: the drag pauses
        assert handles(browser_page)["dragging"] == "xmax"
        # the voxels inside were fetched once the drag paused, not once per mouse move; a second fetch would
        # need a stall of 250 ms between two of the moves
        fetched = len(requests)
        assert 1 <= fetched <= 2
        asked = parse_qs(urlparse(requests[-1]).query)
        assert tuple(float(v) for v in asked["box"][0].split(",")) == box
        pos, prob, selected = window_detail(ref, box, "inside", BUDGET)
        assert selected > BUDGET  # still decimated: the page shows the server's subset of the voxels inside
        assert number(browser_page, "#sent-0") == len(pos) == BUDGET
        assert number(browser_page, "#shown-0") == int(visible_mask(pos, prob, ViewState(box=box)).sum())
        browser_page.mouse.up()
        wait_idle(browser_page)
        assert len(requests) == fetched  # letting go where the drag paused fetches nothing more
    finally:
        browser_page.remove_listener("request", log)

    assert box[1] == pytest.approx(expected, abs=tol)
    assert box[:1] + box[2:] == BOX[:1] + BOX[2:]  # only the dragged face moved
    assert box_fields(browser_page) == box
    assert browser_page.evaluate("() => window.rescuemap.state().box") == list(box)
    assert camera(browser_page) == cam0  # orbit controls did not see the drag
    assert handles(browser_page)["dragging"] is None


def drag(page: Any, start: np.ndarray, end: np.ndarray, steps: int = 8) -> None:
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=steps)
    page.mouse.up()


def along_image(cam: Pinhole, p: np.ndarray, axis: int, pixels: float) -> tuple[np.ndarray, np.ndarray]:
    """The handle's pixel and the pixel ``pixels`` further along the image of +axis, both rounded."""
    e = np.eye(3)[axis] * 0.01
    step = cam.project(p + e) - cam.project(p)
    start = np.round(cam.project(p))
    return start, np.round(start + pixels * step / np.linalg.norm(step))


def test_a_drag_stops_at_the_map_and_short_of_the_opposite_face(
    browser_page: Any, decimated: ViewerServer, ref: MapLayer
) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    cam = Pinhole(camera(browser_page), WIDTH, HEIGHT)
    # the map's box: voxel centres and scan positions, half a voxel out
    x_hi = max(ref.centers[:, 0].max(), max(p.x for p in ref.positions)) + ref.resolution_m / 2
    p = face_centre(BOX, 1)
    start, end = along_image(cam, p, 0, 300)
    assert BOX[1] + cam.along_axis(end, p, 0) - cam.along_axis(start, p, 0) > x_hi + 0.5  # well past the map
    drag(browser_page, start, end)
    settle(browser_page)
    box = browser_page.evaluate("() => window.rescuemap.state().box")
    assert box[1] == pytest.approx(x_hi, abs=1e-9)
    assert float(browser_page.input_value("#box-xmax")) == box[1]

    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    p = face_centre(BOX, 0)
    start, end = along_image(cam, p, 0, 250)
    assert 270 < start[0] < WIDTH - 340  # between the panels, where the canvas gets the press
    assert BOX[0] + cam.along_axis(end, p, 0) - cam.along_axis(start, p, 0) > BOX[1] + 0.3  # past x max
    drag(browser_page, start, end)
    settle(browser_page)
    box = browser_page.evaluate("() => window.rescuemap.state().box")
    assert box[:2] == [pytest.approx(BOX[1] - ref.resolution_m, abs=1e-9), BOX[1]]  # one voxel thick
    assert number(browser_page, "#shown-0") > 0


def test_hover_highlights_the_handle_and_sets_a_resize_cursor(browser_page: Any, decimated: ViewerServer) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    x, y = handles(browser_page)["handles"][FACES.index("zmax")]["xy"]
    px = (round(y - 0.5), round(x - 0.5))
    np.testing.assert_allclose(screenshot(browser_page)[px], [255, 255, 255], atol=3)
    cursor = "() => getComputedStyle(document.getElementById('canvas')).cursor"
    assert browser_page.evaluate(cursor) == "auto"
    browser_page.mouse.move(x + 3, y + 2)  # within the handle's radius of 8 px
    settle(browser_page)
    assert handles(browser_page)["hovered"] == "zmax"
    np.testing.assert_allclose(screenshot(browser_page)[px], [0, 229, 255], atol=3)  # cyan
    assert browser_page.evaluate(cursor) == "ns-resize"  # z is up on the screen in the isometric view
    browser_page.mouse.move(x + 40, y)
    settle(browser_page)
    assert handles(browser_page)["hovered"] is None
    np.testing.assert_allclose(screenshot(browser_page)[px], [255, 255, 255], atol=3)
    assert browser_page.evaluate(cursor) == "auto"


def test_camera_controls_work_beside_the_handles(browser_page: Any, decimated: ViewerServer) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    cam0 = camera(browser_page)
    hs = [h["xy"] for h in handles(browser_page)["handles"]]
    start = np.array([WIDTH / 2 + 40, HEIGHT - 150])
    assert min(np.hypot(*(np.array(h) - start)) for h in hs) > 40  # nowhere near a handle
    drag(browser_page, start, start + np.array([120, 30]))  # orbit
    settle(browser_page)
    assert camera(browser_page)["position"] != cam0["position"]
    assert browser_page.evaluate("() => window.rescuemap.state().box") == list(BOX)
    browser_page.keyboard.press("r")
    settle(browser_page)
    assert camera(browser_page) == cam0
    browser_page.mouse.move(*start)
    browser_page.mouse.wheel(0, -400)  # zoom: the handles keep their size on screen, the box grows
    settle(browser_page)
    assert camera(browser_page)["position"] != cam0["position"]
    moved = handles(browser_page)["handles"]
    spread = np.ptp([h["xy"][0] for h in moved])
    assert spread > np.ptp([h[0] for h in hs]) * 1.1


def test_keyboard_moves_the_same_face_as_the_handle(browser_page: Any, decimated: ViewerServer) -> None:
    open_page(browser_page, decimated, ViewState(box=BOX).to_query())
    before = handles(browser_page)["handles"][1]["xy"]
    browser_page.focus("#box-xmax")
    for _ in range(3):
        browser_page.keyboard.press("ArrowUp")  # steps of 0.1 m
    browser_page.keyboard.press("Enter")
    settle(browser_page)
    box = browser_page.evaluate("() => window.rescuemap.state().box")
    assert box[1] == pytest.approx(BOX[1] + 0.3, abs=1e-9)
    cam = Pinhole(camera(browser_page), WIDTH, HEIGHT)
    after = handles(browser_page)["handles"][1]["xy"]
    assert after != before
    np.testing.assert_allclose(after, cam.project(face_centre(tuple(box), 1)), atol=0.01)
    browser_page.keyboard.press("h")
    text = browser_page.text_content("#help")
    for words in ("drag a round handle", "keyboard instead of dragging", "0.1 m"):
        assert words in text


def test_a_touch_drag_moves_the_face(browser_page: Any, decimated: ViewerServer) -> None:
    """Touch goes through the same pointer events; Chromium makes them from the DevTools protocol's touches."""
    context = browser_page.context.browser.new_context(
        viewport={"width": WIDTH, "height": HEIGHT}, device_scale_factor=1, has_touch=True
    )
    try:
        page = context.new_page()
        open_page(page, decimated, ViewState(box=BOX).to_query())
        cam0 = camera(page)
        cam = Pinhole(cam0, WIDTH, HEIGHT)
        p = face_centre(BOX, 1)
        # a press 14 px from the centre, on the axis's image: beyond a mouse's reach, within a finger's
        start, end = along_image(cam, p, 0, 14)[1], along_image(cam, p, 0, 74)[1]
        page.mouse.move(*start)
        settle(page)
        assert handles(page)["hovered"] is None
        cdp = context.new_cdp_session(page)
        cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": start[0], "y": start[1]}]})
        for f in np.linspace(0, 1, 7)[1:]:
            x, y = np.round(start + f * (end - start))
            cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": [{"x": x, "y": y}]})
        cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
        settle(page)
        box = page.evaluate("() => window.rescuemap.state().box")
        expected = BOX[1] + cam.along_axis(end, p, 0) - cam.along_axis(start, p, 0)
        q = p + np.array([expected - BOX[1], 0, 0])
        m_per_px = 0.01 / float(np.linalg.norm(cam.project(q + np.array([0.01, 0, 0])) - cam.project(q)))
        assert box[1] > BOX[1] + 0.3
        assert box[1] == pytest.approx(expected, abs=0.0005 + m_per_px)
        assert camera(page) == cam0
        assert handles(page)["hovered"] is None  # no hover left behind by a finger
    finally:
        context.close()


def test_beside_layout_drags_in_the_right_half(browser_page: Any, server2: ViewerServer) -> None:
    """Two maps side by side share the camera and the box: the right half's handles work the same way."""
    # the panels cover both maps' boxes at this size
    open_page(browser_page, server2, ViewState(box=BOX, layout="beside", panels=False).to_query())
    half = WIDTH // 2
    cam0 = camera(browser_page)
    cam = Pinhole(cam0, half, HEIGHT)  # one viewport: half the width, the whole height
    p = face_centre(BOX, 1)
    np.testing.assert_allclose(handles(browser_page)["handles"][1]["xy"], cam.project(p), atol=0.01)
    start, end = along_image(cam, p, 0, 60)
    expected = BOX[1] + cam.along_axis(end, p, 0) - cam.along_axis(start, p, 0)
    drag(browser_page, start + np.array([half, 0]), end + np.array([half, 0]))
    settle(browser_page)
    box = browser_page.evaluate("() => window.rescuemap.state().box")
    q = p + np.array([expected - BOX[1], 0, 0])
    m_per_px = 0.01 / float(np.linalg.norm(cam.project(q + np.array([0.01, 0, 0])) - cam.project(q)))
    assert box[1] > BOX[1] + 0.2
    assert box[1] == pytest.approx(expected, abs=0.0005 + m_per_px)
    assert camera(browser_page) == cam0
