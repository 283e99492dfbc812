"""Voids in maps of known voxels: a closed box is one, of its exact volume; open, seen into, or under the floor
it is not; voids.json round trip."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from voxel_scenes import Scene, shell

from rescuemap.analysis.voids import Void, find_voids, read_voids, write_voids
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.errors import ArrayError, ConfigError, MapFormatError

R = 0.05
INSIDE = ((11, 11, 1), (19, 19, 8))  # the inside of the box: 8 x 8 x 7 voxels


def box_scene() -> Scene:
    """A floor, free air, and a closed box (faces one voxel thick) whose inside was never seen."""
    s = Scene(R).occupied((0, 0, -1), (30, 30, 0)).free((0, 0, 0), (30, 30, 16))
    shell(s, (10, 10, 0), (20, 20, 9))
    return s.clear(*INSIDE)


def voids_of(s: Scene, **kw: object) -> tuple[Void, ...]:
    return find_voids(voxel_states(s.map(), max_height_m=1.0), **kw)  # type: ignore[arg-type]


def test_a_closed_box_is_one_void_of_its_volume() -> None:
    (v,) = voids_of(box_scene(), robot_xyz_m=(0.0, 0.0, 0.0))
    assert v.rank == 1 and v.voxels == 8 * 8 * 7
    assert v.volume_m3 == pytest.approx(448 * R**3)  # 0.056 m^3
    assert v.centroid_m == pytest.approx((0.75, 0.75, 0.225))
    assert v.bbox_min_m == pytest.approx((0.55, 0.55, 0.05)) and v.bbox_max_m == pytest.approx((0.95, 0.95, 0.40))
    assert v.robot_distance_m == pytest.approx(math.sqrt(0.75**2 + 0.75**2 + 0.225**2))
    # To look from: a free voxel just outside a face, two voxels from the nearest voxel inside.
    assert v.look_from_distance_m == pytest.approx(2 * R)
    ijk = np.floor(np.asarray(v.look_from_m) / R).astype(int)
    assert box_scene().voxels[tuple(ijk)] < 0.5


def test_a_gap_narrower_than_the_closing_keeps_it_closed_a_wide_one_opens_it() -> None:
    narrow = box_scene().clear((14, 14, 8), (16, 16, 9))  # 2 x 2 voxels of the lid unseen
    (v,) = voids_of(narrow)
    assert 448 <= v.voxels <= 448 + 4  # the unseen lid voxels count with it
    assert voids_of(narrow, closing_m=0.0) == ()  # with nothing closed, 2 x 2 voxels are a way in
    wide = box_scene().clear((12, 12, 8), (18, 18, 9))  # 6 x 6 voxels: 0.3 m, wider than twice 0.1 m
    assert voids_of(wide) == ()


def test_seen_into_under_the_floor_or_small_is_no_void() -> None:
    seen = box_scene().free((13, 13, 3), (17, 17, 6))  # a ray went inside
    assert voids_of(seen) == ()
    assert voids_of(box_scene(), min_volume_m3=0.06) == ()
    # A closed box below the floor's top: nothing there is ever a void.
    s = Scene(R).occupied((0, 0, -1), (30, 30, 0)).free((0, 0, 0), (30, 30, 16))
    shell(s, (10, 10, -10), (20, 20, -1)).clear((11, 11, -9), (19, 19, -2))
    assert voids_of(s) == ()


def test_parameters_are_checked() -> None:
    st = voxel_states(box_scene().map())
    with pytest.raises(ConfigError, match="closing_m must be >= 0"):
        find_voids(st, closing_m=-0.1)
    with pytest.raises(ArrayError, match=r"robot_xyz_m must have shape \(3,\)"):
        find_voids(st, robot_xyz_m=(1.0, 2.0))


def test_voids_json_round_trip_and_errors(tmp_path: Path) -> None:
    voids = voids_of(box_scene(), robot_xyz_m=(0.0, 0.0, 0.0))
    path = write_voids(tmp_path / "voids.json", voids, map="box.npz", closing_m=0.1)
    doc = json.loads(path.read_text())
    assert doc["format"] == "rescuemap-voids" and doc["count"] == 1
    assert set(doc["voids"][0]) == {"rank", "volume_m3", "voxels", "centroid_m", "bbox_min_m", "bbox_max_m",
                                    "robot_distance_m", "look_from_m", "look_from_distance_m"}  # fmt: skip
    back, about = read_voids(path)
    assert back == voids and about == {"map": "box.npz", "closing_m": 0.1}
    with pytest.raises(MapFormatError, match="no such voids file"):
        read_voids(tmp_path / "none.json")
    (tmp_path / "x.json").write_text('{"format": "rescuemap-voids", "version": 1, "count": 2, "voids": []}')
    with pytest.raises(MapFormatError, match="count 2 does not match"):
        read_voids(tmp_path / "x.json")
    (tmp_path / "y.json").write_text('{"format": "rescuemap-voids", "version": 1, "count": 1, "voids": [{}]}')
    with pytest.raises(MapFormatError, match="a void entry is malformed"):
        read_voids(tmp_path / "y.json")
