"""The analysis over the maps (``rescuemap view MAP --analysis DIR``): what the server sends, and the page in
headless Chromium switching the 2D map, traversability and voids on by key and drawing them in Python's colours."""

from __future__ import annotations

import io
import json
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from voxel_scenes import Scene, box_room

from rescuemap.analysis.analyze import analyze_map
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.io.analysis_folder import write_analysis_folder
from rescuemap.viewer import ViewerServer, ViewState, layer_from_map
from rescuemap.viewer.browser import wait_until_ready
from rescuemap.viewer.layers import HEADER_SIZE
from rescuemap.viewer.overlays import (
    COST_EASY,
    COST_INSCRIBED,
    COST_LETHAL,
    LOOK_FROM_COLOUR,
    MAP2D_FREE,
    MAP2D_OCCUPIED,
    VOID_COLOUR,
    AnalysisOverlay,
    load_overlay,
    overlay_colour,
    palette,
)

R = 0.05


def scene() -> Scene:
    return box_room(R)


@pytest.fixture(scope="module")
def analysis_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("analysis")
    m = scene().map()
    path = m.save(folder / "box.npz")
    write_analysis_folder(folder / "out", analyze_map(m, robot_xyz_m=(0.5, 1.0, 0.0)), source="box.npz")
    return path, folder / "out"


@pytest.fixture(scope="module")
def overlay(analysis_dir: tuple[Path, Path]) -> AnalysisOverlay:
    return load_overlay(analysis_dir[1])


@pytest.fixture(scope="module")
def served(analysis_dir: tuple[Path, Path], overlay: AnalysisOverlay) -> Iterator[ViewerServer]:
    from rescuemap.mapping.voxelmap import VoxelMap

    layer = layer_from_map(VoxelMap.load(analysis_dir[0]), "box")
    with ViewerServer([layer], analysis=overlay) as s:
        yield s


def get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=10) as r:
        data: bytes = r.read()
        return data


def test_palettes() -> None:
    assert palette("map2d")[0].tolist() == list(MAP2D_FREE) and palette("map2d")[100].tolist() == list(MAP2D_OCCUPIED)
    t = palette("traversability")
    assert t.shape == (101, 3) and t[99].tolist() == list(COST_INSCRIBED) and t[100].tolist() == list(COST_LETHAL)
    got = overlay_colour("traversability", [0, 99, 100, 120]).tolist()
    assert got == [list(COST_EASY), list(COST_INSCRIBED), list(COST_LETHAL), list(COST_LETHAL)]  # 120 clipped
    with pytest.raises(ConfigError, match="overlay kind must be one of map2d, traversability"):
        palette("voids")


def test_the_overlay_holds_the_folder(overlay: AnalysisOverlay, analysis_dir: tuple[Path, Path]) -> None:
    from rescuemap.io.analysis_folder import read_analysis_folder

    got = read_analysis_folder(analysis_dir[1])
    assert overlay.count("map2d") == int((got.grid.data >= 0).sum())
    assert overlay.count("traversability") == int((got.traversability.cost >= 0).sum())
    assert len(overlay.voids) == 1 and overlay.voids == got.voids
    pos, val = overlay.cells["map2d"]
    assert pos.dtype == np.float32 and np.all(pos[:, 2] == 0.0)  # on the floor's top
    assert set(np.unique(np.rint(val * 100)).tolist()) == {0, 100}
    with pytest.raises(MapFormatError, match="no such analysis folder"):
        load_overlay(analysis_dir[1] / "none")


def test_the_server_sends_the_analysis(served: ViewerServer, overlay: AnalysisOverlay) -> None:
    meta = json.loads(get(served.url + "api/meta.json"))
    assert meta["analysis"] is True
    doc = json.loads(get(served.url + "api/analysis.json"))
    assert doc["layers"]["map2d"]["count"] == overlay.count("map2d") and len(doc["voids"]) == 1
    assert doc["palettes"]["void"] == list(VOID_COLOUR)
    body = get(served.url + "api/analysis/traversability.bin")
    assert body[:4] == b"RMV1" and len(body) == HEADER_SIZE + 16 * overlay.count("traversability")


def test_without_an_analysis_there_is_none(served: ViewerServer) -> None:
    from rescuemap.mapping.voxelmap import VoxelMap

    with ViewerServer([layer_from_map(VoxelMap(R), "empty")]) as s:
        assert json.loads(get(s.url + "api/meta.json"))["analysis"] is False
        with pytest.raises(urllib.error.HTTPError, match="404"):
            get(s.url + "api/analysis.json")


# ---------------------------------------------------------------------------------------------- the page


def open_page(page: Any, server: ViewerServer, query: str) -> None:
    page.goto(f"{server.url}?{query}")
    wait_until_ready(page, 60)


def settle(page: Any) -> None:
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def pixels(page: Any, points: list[list[float]]) -> np.ndarray:
    img = np.asarray(Image.open(io.BytesIO(page.screenshot(type="png"))).convert("RGB")).astype(int)
    return np.array([img[round(y - 0.5), round(x - 0.5)] for x, y in points])


def cell(overlay: AnalysisOverlay, kind: str, value: int, xy: tuple[float, float] | None = None) -> int:
    """Index of a cell of ``kind`` with ``value`` (the one nearest ``xy``, if given)."""
    pos, val = overlay.cells[kind]
    idx = np.flatnonzero(np.rint(val * 100) == value)
    assert idx.size, (kind, value)
    if xy is None:
        return int(idx[0])
    return int(idx[np.argmin(np.hypot(pos[idx, 0] - xy[0], pos[idx, 1] - xy[1]))])


#: The map's own voxels hidden (P 0.1 and 0.9 are all outside [0.95, 1]): only the analysis is drawn over the grid.
HIDE_MAP = ViewState(view="top", panels=False, p_min=0.95).to_query()


@pytest.mark.slow
def test_layers_start_off_and_switch_on_by_key(
    browser_page: Any, served: ViewerServer, overlay: AnalysisOverlay
) -> None:
    open_page(browser_page, served, ViewState(view="top").to_query())
    state = browser_page.evaluate("() => window.rescuemap.overlays()")
    assert state == {
        "map2d": {"count": overlay.count("map2d"), "visible": False},
        "traversability": {"count": overlay.count("traversability"), "visible": False},
        "voids": {"count": 1, "visible": False},
    }
    assert browser_page.is_visible("#analysis-set")
    assert browser_page.text_content("#ov-voids-n") == "(1)"
    assert "0.056 m³ at (0.75, 0.75, 0.23)" in browser_page.text_content("#void-list")
    for key, kind in (("m", "map2d"), ("t", "traversability"), ("v", "voids")):
        browser_page.keyboard.press(key)
        settle(browser_page)
        assert browser_page.evaluate("() => window.rescuemap.overlays()")[kind]["visible"] is True
        assert browser_page.is_checked(f"#ov-{kind}")
    browser_page.click("#ov-voids")  # the checkbox does the same
    assert browser_page.evaluate("() => window.rescuemap.overlays()")["voids"]["visible"] is False
    text = browser_page.text_content("#help")
    assert "where the robot can drive" in text and "the voids" in text


@pytest.mark.slow
def test_cells_are_drawn_in_pythons_colours(browser_page: Any, served: ViewerServer, overlay: AnalysisOverlay) -> None:
    open_page(browser_page, served, HIDE_MAP + "&overlays=map2d")
    probes = [cell(overlay, "map2d", 0, (1.6, 0.3)), cell(overlay, "map2d", 100, (0.5, 0.75))]
    xy = [browser_page.evaluate(f"() => window.rescuemap.projectOverlay('map2d', {j})") for j in probes]
    values = [round(100 * browser_page.evaluate(f"() => window.rescuemap.overlayValue('map2d', {j})")) for j in probes]
    assert values == [0, 100]
    np.testing.assert_allclose(pixels(browser_page, xy), overlay_colour("map2d", values), atol=3)
    browser_page.keyboard.press("m")
    browser_page.keyboard.press("t")
    settle(browser_page)
    probes = [cell(overlay, "traversability", v, (1.6, 1.2)) for v in (0, 99, 100)]
    xy = [browser_page.evaluate(f"() => window.rescuemap.projectOverlay('traversability', {j})") for j in probes]
    np.testing.assert_allclose(pixels(browser_page, xy), overlay_colour("traversability", [0, 99, 100]), atol=3)
    browser_page.keyboard.press("t")  # off again: the grid's background where the cells were
    settle(browser_page)
    assert np.all(np.abs(pixels(browser_page, xy) - overlay_colour("traversability", [0, 99, 100])).max(axis=1) > 30)


@pytest.mark.slow
def test_the_void_is_drawn_at_its_centroid(browser_page: Any, served: ViewerServer, overlay: AnalysisOverlay) -> None:
    open_page(browser_page, served, HIDE_MAP + "&overlays=voids")
    assert browser_page.evaluate("() => window.rescuemap.overlays()")["voids"]["visible"] is True
    centre = browser_page.evaluate("() => window.rescuemap.projectVoid(0)")
    np.testing.assert_allclose(pixels(browser_page, [centre]), [VOID_COLOUR], atol=3)
    v = overlay.voids[0]
    assert v.look_from_m is not None
    browser_page.keyboard.press("v")
    settle(browser_page)
    assert np.abs(pixels(browser_page, [centre])[0] - np.array(VOID_COLOUR)).max() > 30
    assert LOOK_FROM_COLOUR != VOID_COLOUR
