"""``tools/sonar_ceiling.py``'s decomposition of a map's false positives into carvable and not, on a hand-made
case: two sonar readings along one axis and a map of four voxels."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
from tool_modules import load_tool

from rescuemap.experiment.metrics import dilate_keys
from rescuemap.geometry.grid import indices_of, pack_keys
from rescuemap.mapping.fusion import Carve
from rescuemap.mapping.sensors import SONAR
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.02


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    return load_tool("sonar_ceiling")


def _key(x: float) -> int:
    return int(pack_keys(indices_of(np.array([[x, 0.0, 0.0]]), RES))[0])


def test_false_positives_split_by_whether_a_reading_carves_them(tool: ModuleType) -> None:
    # Readings of 1 m and 2 m along +x from the origin: the 2 m reading's Region II (r < 2 - 0.02 - 0.01) carves
    # the 1 m reading's arc; nothing reaches 3 m.
    carve = VoxelMap(RES, Carve(), model="constant", threads=1)
    carve.insert_readings(SONAR, np.repeat(np.eye(4)[None], 2, axis=0), [1.0, 2.0])
    carved = tool.carved_keys(carve)
    assert np.all(carved[1:] > carved[:-1])
    arc, behind, wall, faint = _key(1.0), _key(3.0), _key(2.0), _key(0.5)
    assert np.isin([arc, faint], carved).all() and not np.isin([behind, wall], carved).any()
    # A map calling the arc, a voxel behind everything and the wall occupied, and a carved voxel not (P 0.2).
    m = VoxelMap(RES, "dumb", threads=1)
    m.update_voxels(np.array([arc, behind, wall, faint]), [1.0, 1.0, 1.0, 0.2])
    near_own = dilate_keys(np.array([wall], np.int64), 1)
    d = tool.decompose(m, 0.5, near_own, carved)
    # Two false positives (arc, behind), one of them carvable: without it, 1 of 2 occupied voxels is right.
    assert d == {"false_positive": 2, "carvable": 1, "not_carvable": 1, "carvable_share": 0.5,
                 "precision_own_uncarved": 0.5}  # fmt: skip


def test_a_map_read_with_more_carves_is_a_copy(tool: ModuleType) -> None:
    carve = VoxelMap(RES, Carve(), model="constant", threads=1)
    carve.insert_readings(SONAR, np.repeat(np.eye(4)[None], 2, axis=0), [1.0, 2.0])
    two = tool.with_carves(carve, 2)
    assert two.fusion == Carve(carves=2) and carve.fusion == Carve()
    # The 1 m arc, hit once and carved once, is occupied at k = 2 only.
    p1, p2 = carve.probability_of_keys([_key(1.0)]), two.probability_of_keys([_key(1.0)])
    assert p1.tolist() == [0.5] and p2.tolist() == pytest.approx([2 / 3])
