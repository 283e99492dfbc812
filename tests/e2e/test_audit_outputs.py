"""Issue 17 audited with maps nobody on the team used (``audit_maps``: rooms with ramps at 5, 12 and 20 degrees,
steps of 0.03 to 0.12 m, slabs at other clearances, floors at z != 0, cavities of other sizes and shapes, tiny
and huge maps), through exactly the commands the issue names, each output read back by an independent reader
(``numpy.load`` for ``terrain.npz``, PyYAML and Pillow with nav2's rules for the 2D map, rosbags for ``/map``,
``json`` for ``voids.json``) and compared with the geometry the map was made from, to the issue's tolerances:
a ground height within one voxel, a slope within 2 degrees, a clearance within one voxel, every void above
0.02 m^3 found with its centroid within 0.2 m, a void seen into not reported.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from audit_maps import block, column_truth, floor_slab, hollow, ideal_map, room
from nav2_reader import map_server_reads
from PIL import Image
from voxel_scenes import Scene

from rescuemap.arenas import Shape, Sphere
from rescuemap.cli import main
from rescuemap.mapping.voxelmap import VoxelMap


def _analyze(tmp_path: Path, m: VoxelMap, *extra: str) -> Path:
    path = m.save(tmp_path / "m.npz")
    out = tmp_path / "an"
    assert main(["analyze", str(path), "--out", str(out), *extra]) == 0
    return out


def _terrain(out: Path) -> dict[str, np.ndarray]:
    with np.load(out / "terrain.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["header_doc"] = json.loads(bytes(arrays["header"]).decode())
    return arrays


def _columns(t: dict[str, np.ndarray], x0: float, x1: float, y0: float, y1: float) -> tuple[np.ndarray, ...]:
    """Centres (n, 2) of the terrain's columns whose centres lie in the rectangle, and their rows and cols."""
    doc: dict[str, Any] = t["header_doc"]  # type: ignore[assignment]
    r, (ox, oy) = doc["resolution_m"], doc["origin_xy_m"]
    grid = np.indices(t["ground_m"].shape)
    rows, cols = grid[0], grid[1]
    cx, cy = ox + (cols + 0.5) * r, oy + (rows + 0.5) * r
    sel = (cx > x0) & (cx < x1) & (cy > y0) & (cy < y1)
    return np.column_stack([cx[sel], cy[sel]]), rows[sel], cols[sel]


def _within_one_voxel(value: np.ndarray, truth: np.ndarray, r: float) -> np.ndarray:
    return np.asarray((value >= truth[:, 0] - r - 1e-9) & (value <= truth[:, 1] + r + 1e-9))


ROOMS = [
    # (resolution, ramp slope, step, slab clearance, floor height)
    (0.05, 12.0, 0.07, 0.40, 0.0),
    (0.05, 20.0, 0.12, 0.60, 0.0),
    (0.05, 12.0, 0.10, 0.25, 0.70),
    (0.05, 12.0, 0.03, 0.35, -0.30),
    (0.05, 20.0, 0.05, 0.30, 0.013),
]


@pytest.mark.parametrize(("r", "slope_deg", "step_m", "slab_m", "floor_m"), ROOMS)
def test_terrain_of_rooms_nobody_used_meets_the_tolerances(
    tmp_path: Path, r: float, slope_deg: float, step_m: float, slab_m: float, floor_m: float
) -> None:
    solids = room(slope_deg, step_m, slab_m, floor_m)
    m = ideal_map(solids, (0.0, 0.0, floor_m - 0.1), (3.2, 2.4, floor_m + 1.0), r)
    t = _terrain(_analyze(tmp_path, m))
    z0, z1 = floor_m - 0.1, floor_m + 0.75
    a = math.radians(slope_deg)
    # Heights: the ramp and the step field, every column (edges included: the truth is over its square).
    for box in ((0.4, 0.4 + math.cos(a), 0.2, 0.9), (0.4, 1.9, 1.3, 2.1)):
        xy, rows, cols = _columns(t, *box)
        ground, _ = column_truth(solids, xy, r, z0, z1)
        ok = _within_one_voxel(t["ground_m"][rows, cols], ground, r)
        assert ok.all(), f"{(~ok).sum()} of {ok.size} columns off, first at {xy[~ok][0]}"
    # Steps between neighbours on the step field, against the true difference of the columns' centres.
    xy, rows, cols = _columns(t, 0.4, 1.9, 1.3 + r, 2.1 - r)
    east = cols + 1 < t["ground_m"].shape[1]
    ground, _ = column_truth(solids, xy, r, z0, z1)
    g_east, _ = column_truth(solids, xy + np.array([r, 0.0]), r, z0, z1)
    step = t["step_m"][0][rows, cols]
    lo, hi = g_east[:, 0] - ground[:, 1], g_east[:, 1] - ground[:, 0]
    ok = (step >= lo - r - 1e-6) & (step <= hi + r + 1e-6) | ~east
    assert ok.all(), f"{(~ok).sum()} steps off"
    # The ramp's slope, its middle away from its edges (the plane fit is 0.25 m wide).
    xy, rows, cols = _columns(t, 0.65, 0.4 + math.cos(a) - 0.25, 0.45, 0.65)
    assert abs(math.degrees(float(np.nanmedian(t["slope_rad"][rows, cols]))) - slope_deg) <= 2.0
    # The clearance under the slab, every column clear of its leg and edges.
    xy, rows, cols = _columns(t, 2.28 + r, 3.0 - r, 0.3 + r, 1.2 - r)
    _, clear = column_truth(solids, xy, r, z0, z1)
    ok = _within_one_voxel(t["clearance_m"][rows, cols], clear, r)
    assert ok.all() and xy.shape[0] > 100, f"{(~ok).sum()} of {ok.size} clearances off"
    assert t["header_doc"]["floor_m"] == pytest.approx(floor_m, abs=r)


@pytest.mark.parametrize("r", [pytest.param(0.05, marks=pytest.mark.xfail(strict=True, reason=(
    "audit finding, left: at 0.05 m a 5 degree ramp's ground is a staircase of 0.57 m treads, wider than the "
    "0.25 m plane fit: its columns read 0 to 9.4 degrees, 40 % within 2 (the median, 2.1 to 5.1 degrees, "
    "depends on the window)"))), 0.02])  # fmt: skip
def test_a_gentle_ramp_keeps_its_slope_in_every_column(tmp_path: Path, r: float) -> None:
    solids = room(5.0, 0.07, 0.40)
    t = _terrain(_analyze(tmp_path, ideal_map(solids, (0.0, 0.0, -0.1), (3.2, 2.4, 0.8), r)))
    xy, rows, cols = _columns(t, 0.65, 0.4 + math.cos(math.radians(5.0)) - 0.25, 0.45, 0.65)
    slopes = np.degrees(t["slope_rad"][rows, cols])
    assert xy.shape[0] >= 12 and np.all(np.abs(slopes - 5.0) <= 2.0), slopes


def _expected_grid(m: VoxelMap, z0: float, z1: float, mode: str) -> tuple[np.ndarray, tuple[float, float]]:
    """The 2D map the issue describes, from the voxels alone: cells over the voxels' x-y extent, a cell occupied
    when a voxel whose centre is in [z0, z1) is above 0.5, free when it holds one, unknown else (scale: the
    highest P in percent)."""
    ijk, p, r = m.indices(), m.probabilities(), m.resolution_m
    lo, hi = ijk.min(axis=0), ijk.max(axis=0)
    pmax = np.full((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), -1.0)
    band = ((ijk[:, 2] + 0.5) * r >= z0) & ((ijk[:, 2] + 0.5) * r < z1)
    np.maximum.at(pmax, (ijk[band, 1] - lo[1], ijk[band, 0] - lo[0]), p[band])
    out = np.full(pmax.shape, -1, dtype=np.int64)
    known = pmax >= 0
    out[known] = np.where(pmax[known] > 0.5, 100, 0) if mode == "trinary" else np.rint(100 * pmax[known])
    return out, (float(lo[0] * r), float(lo[1] * r))


def _bag_grid(bag: Path) -> tuple[np.ndarray, Any]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/map"]
        assert conn.msgtype == "nav_msgs/msg/OccupancyGrid"
        ((c, _, raw),) = list(reader.messages(connections=[conn]))
        msg: Any = reader.deserialize(raw, c.msgtype)
    return np.asarray(msg.data, dtype=np.int64).reshape(msg.info.height, msg.info.width), msg.info


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_nav2_and_the_bag_map_of_an_offset_map_with_its_floor_at_1_37_m(tmp_path: Path, mode: str) -> None:
    r = 0.05
    solids = [
        floor_slab((-7.3, -5.1), (12.2, 13.9), 1.37),
        block("post", (-6.5, 12.5, 1.37), (-6.3, 12.7, 1.8)),
        block("beam", (-6.0, 13.0, 1.55), (-5.4, 13.2, 1.62)),
        block("curb", (-7.0, 13.5, 1.37), (-5.5, 13.6, 1.44)),
    ]
    m = ideal_map(solids, (-7.3, 12.2, 1.27), (-5.1, 13.9, 2.2), r)
    path = m.save(tmp_path / "m.npz")
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav"), "--mode", mode]) == 0
    data, doc = map_server_reads(tmp_path / "nav" / "map.yaml")
    # The floor's top voxel is the one whose centre lies in it (1.30 to 1.35 m): the band starts at 1.35 m and
    # reaches the Mapper's 0.28 m above it.
    want, origin = _expected_grid(m, 1.35, 1.35 + 0.28, mode)
    np.testing.assert_array_equal(data, want)
    assert doc["origin"] == pytest.approx([origin[0], origin[1], 0.0]) and doc["resolution"] == r
    assert 100 < (want >= 95).sum() <= 4 * 4 + 12 * 4 + 30 * 2  # the post, the beam and the curb (cells at most)
    # A band of the user's own: only the beam is in it.
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "band"), "--mode", mode,
                 "--z-min", "1.52", "--z-max", "1.62"]) == 0  # fmt: skip
    band, _ = map_server_reads(tmp_path / "band" / "map.yaml")
    np.testing.assert_array_equal(band, _expected_grid(m, 1.52, 1.62, mode)[0])
    assert main(["export", str(path), "--format", "pointcloud2-bag", "--out", str(tmp_path / "bag"),
                 "--mode", mode]) == 0  # fmt: skip
    grid, info = _bag_grid(tmp_path / "bag")
    np.testing.assert_array_equal(grid, want)
    assert (info.origin.position.x, info.origin.position.y) == pytest.approx(origin)


def test_heights_outside_an_offset_map_are_refused_with_its_extent(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m = ideal_map([floor_slab((-7.3, -5.1), (12.2, 13.9), 1.37)], (-7.3, 12.2, 1.27), (-5.1, 13.9, 2.2), 0.05)
    path = m.save(tmp_path / "m.npz")
    for flag, value in (("--z-min", "0.2"), ("--z-max", "2.5")):
        for cmd in (["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav")],
                    ["analyze", str(path), "--out", str(tmp_path / "an")]):  # fmt: skip
            assert main([*cmd, flag, value]) == 1
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "outside the map's extent" in err and "z [1.300, 2.200] m" in err, err
    assert not (tmp_path / "nav").exists() and not (tmp_path / "an").exists()


def test_a_huge_extent_is_refused_before_it_allocates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two patches of floor 1 km apart (34 voxels) made a 20,003 x 20,003 cell map: 5.2 GB of memory, 84 s and a
    400 MB image (and as much in the bag); now the grid's size is checked before anything is allocated."""
    s = (
        Scene(0.05)
        .occupied((0, 0, 0), (5, 5, 1))
        .free((0, 0, 1), (5, 5, 6))
        .occupied((20000, 20000, 0), (20003, 20003, 1))
    )
    path = s.map().save(tmp_path / "far.npz")
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "20003 x 20003 cells of 0.05 m (400,120,009, at most 50,000,000)" in err, err
    assert "x [0.000, 1000.150] m" in err and not (tmp_path / "nav" / "map.pgm").exists()
    # The bag keeps its cloud and says why it has no /map, as for a map without a floor.
    assert main(["export", str(path), "--format", "pointcloud2-bag", "--out", str(tmp_path / "bag")]) == 0
    assert "no /map in the bag: the 2D map would be 20003 x 20003 cells" in capsys.readouterr().out
    bag_bytes = sum(p.stat().st_size for p in (tmp_path / "bag").iterdir())
    assert bag_bytes < 1_000_000
    # A long thin map of the same reach stays within the limit and is written.
    s = Scene(0.05).occupied((0, 0, 0), (5, 5, 1)).free((0, 0, 1), (5, 5, 6)).occupied((20000, 0, 0), (20003, 3, 1))
    line = s.map().save(tmp_path / "line.npz")
    assert main(["export", str(line), "--format", "nav2", "--out", str(tmp_path / "line")]) == 0
    with Image.open(tmp_path / "line" / "map.pgm") as img:
        assert img.size == (20003, 5)


def _voids(tmp_path: Path, m: VoxelMap) -> list[dict[str, Any]]:
    out = _analyze(tmp_path, m, "--robot-at", "0.2", "0.2", "0")
    doc = json.loads((out / "voids.json").read_text())
    assert doc["count"] == len(doc["voids"])
    voids: list[dict[str, Any]] = doc["voids"]
    for v in voids:
        assert set(v) >= {"rank", "volume_m3", "centroid_m", "bbox_min_m", "bbox_max_m", "robot_distance_m",
                          "look_from_m"}  # fmt: skip
    return voids


def _hollows() -> dict[str, tuple[list[Shape], list[Shape], list[Shape], tuple[float, float, float]]]:
    """Closed cavities of other sizes and shapes, each (solids, carved, cavity, true centroid): a 0.3 m cube
    (0.027 m^3), a flat space 0.82 x 0.82 x 0.12 m under a lid (0.081 m^3), a sphere of 0.2 m radius inside a
    block (0.034 m^3), and an L of two 0.3 m high arms (0.135 m^3)."""
    cube_w, cube = hollow("cube", (0.5, 0.5, 0.0), (0.9, 0.9, 0.4), 0.05)
    flat_w, flat = hollow("flat", (1.0, 0.4, 0.0), (1.9, 1.3, 0.2), 0.04)
    ball = Sphere("ball", center=(2.1, 1.5, 0.3), radius=0.2)
    arm_a_w, arm_a = hollow("arm_a", (0.5, 0.5, 0.0), (1.5, 0.9, 0.4), 0.05)
    arm_b_w, arm_b = hollow("arm_b", (0.5, 0.5, 0.0), (0.9, 1.5, 0.4), 0.05)
    a, b = 0.9 * 0.3, 0.3 * 0.6  # the arms' areas (the corner belongs to the first)
    l_centroid = (0.55 + (a * 0.45 + b * 0.15) / (a + b), 0.55 + (a * 0.15 + b * 0.6) / (a + b), 0.2)
    return {
        "cube": (list(cube_w), [], [cube], (0.7, 0.7, 0.2)),
        "flat": (list(flat_w), [], [flat], (1.45, 0.85, 0.1)),
        "sphere": ([block("block", (1.8, 1.2, 0.0), (2.4, 1.8, 0.6))], [ball], [ball], (2.1, 1.5, 0.3)),
        "L": ([*arm_a_w, *arm_b_w], [arm_a, arm_b], [arm_a, arm_b], l_centroid),
    }


@pytest.mark.parametrize("r", [0.05, 0.02])
@pytest.mark.parametrize("name", ["cube", "flat", "sphere", "L"])
def test_closed_cavities_of_other_sizes_and_shapes_are_found_near_their_centroid(
    tmp_path: Path, name: str, r: float
) -> None:
    solids, carved, cavity, centroid = _hollows()[name]
    floor = floor_slab((0.0, 3.0), (0.0, 2.5), 0.0)
    m = ideal_map([floor, *solids], (0.0, 0.0, -0.1), (3.0, 2.5, 1.0), r, carved=carved, unseen=cavity)
    (v,) = _voids(tmp_path, m)
    assert np.linalg.norm(np.subtract(v["centroid_m"], centroid)) <= 0.2, v
    # The unseen inside of its walls counts with it: at least the cavity, at most the solid around it.
    assert v["volume_m3"] >= 0.02 and v["look_from_m"] is not None


def test_a_cavity_seen_into_is_not_reported(tmp_path: Path) -> None:
    floor = floor_slab((0.0, 3.0), (0.0, 2.5), 0.0)
    walls, _ = hollow("box", (0.5, 0.5, 0.0), (0.9, 0.9, 0.4), 0.05)
    # Open (its lid off) and seen into, and closed but seen into (its inside observed free, as through a slot).
    assert _voids(tmp_path / "open", ideal_map([floor, *walls[:-1]], (0, 0, -0.1), (3, 2.5, 1.0), 0.05)) == []
    assert _voids(tmp_path / "closed", ideal_map([floor, *walls], (0, 0, -0.1), (3, 2.5, 1.0), 0.05)) == []
