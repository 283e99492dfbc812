"""Obstacles, the nav2 cost and the traversable mask of a terrain of known heights, and terrain.npz."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.analysis.robot import MAPPER
from rescuemap.analysis.terrain import NEIGHBOURS, Terrain
from rescuemap.analysis.traversability import CLEARANCE, INSCRIBED, LETHAL, SLOPE, STEP, Traversability, traversability
from rescuemap.errors import ConfigError, MapFormatError

R = 0.05
N = 40


def steps(ground: np.ndarray) -> np.ndarray:
    out = np.full((8, *ground.shape), np.nan)
    for n, (dx, dy) in enumerate(NEIGHBOURS):
        for row in range(ground.shape[0]):
            for col in range(ground.shape[1]):
                if 0 <= row + dy < ground.shape[0] and 0 <= col + dx < ground.shape[1]:
                    out[n, row, col] = ground[row + dy, col + dx] - ground[row, col]
    return out


def flat_terrain() -> Terrain:
    """Flat floor at 0 with a 0.2 m post at (row 20, col 20), a low roof over (5, 30), a 10 degree patch around
    (30, 5) and an unknown corner."""
    ground = np.zeros((N, N))
    ground[20, 20] = 0.2
    ground[35:, 35:] = np.nan
    slope = np.zeros((N, N))
    slope[28:33, 3:8] = math.radians(10.0)
    slope[np.isnan(ground)] = np.nan
    clearance = np.full((N, N), np.inf)
    clearance[5, 30] = 0.2
    clearance[np.isnan(ground)] = np.nan
    return Terrain(ground, np.isfinite(ground), steps(ground), slope, clearance, R, (0.0, 0.0), 0.0)


@pytest.fixture(scope="module")
def trav() -> Traversability:
    return traversability(flat_terrain(), MAPPER)


def test_obstacles_by_reason(trav: Traversability) -> None:
    ob = trav.obstacle
    assert np.all(ob[19:22, 19:22] == STEP)  # the post and its eight neighbours step 0.2 m
    assert ob[5, 30] == CLEARANCE
    assert ob[30, 5] == 0  # 10 degrees is within the Mapper's 19.3
    steep = traversability(flat_terrain(), replace(MAPPER, max_slope_rad=math.radians(8.0)))
    assert np.all(steep.obstacle[28:33, 3:8] == SLOPE)
    assert int((ob != 0).sum()) == 10
    assert trav.counts()["obstacle_step"] == 9 and trav.counts()["obstacle_clearance"] == 1


def test_costs_as_nav2_inflates(trav: Traversability) -> None:
    c = trav.cost
    assert c[20, 20] == LETHAL and c[20, 21] == LETHAL
    assert c[20, 26] == INSCRIBED  # 0.25 m from the obstacle at (20, 21): within the inscribed 0.2515 m
    assert c[20, 27] == round(98 * math.exp(-3.0 * (0.30 - 0.2515)))  # 85
    assert c[20, 33] == round(98 * math.exp(-3.0 * (0.60 - 0.2515)))  # 34
    assert c[20, 34] == 0  # 0.65 m: beyond the circumscribed radius plus 0.2 m (0.639 m)
    assert c[30, 5] == round(50 * 10.0 / math.degrees(MAPPER.max_slope_rad))  # 26: harder going
    assert np.all(c[35:, 35:] == -1) and not trav.traversable[36, 36]
    assert trav.traversable[20, 27] and not trav.traversable[20, 26] and not trav.traversable[20, 20]


def test_costmap_and_file_round_trip(trav: Traversability, tmp_path: Path) -> None:
    g = trav.costmap()
    assert (g.width, g.height, g.resolution_m) == (N, N, R)
    assert np.array_equal(g.data, trav.cost)
    path = trav.save(tmp_path / "terrain.npz")
    back = Traversability.load(path)
    assert back.robot == MAPPER
    for name in ("ground_m", "slope_rad", "clearance_m"):
        np.testing.assert_array_equal(getattr(back.terrain, name), getattr(trav.terrain, name))
    np.testing.assert_allclose(back.terrain.step_m, trav.terrain.step_m, rtol=1e-6)  # stored as float32
    assert np.array_equal(back.cost, trav.cost) and np.array_equal(back.traversable, trav.traversable)
    assert np.array_equal(back.obstacle, trav.obstacle)
    assert [p.name for p in tmp_path.iterdir()] == ["terrain.npz"]  # written atomically: no temporary left


def test_bad_files_and_parameters(trav: Traversability, tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="no such terrain file"):
        Traversability.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(MapFormatError, match=r"not a readable terrain file \(not an \.npz archive\)"):
        Traversability.load(bad)
    other = tmp_path / "other.npz"
    # allow_pickle, the default, named: mypy would match the ** members against it
    np.savez(other, header=np.frombuffer(b'{"format": "x"}', np.uint8), allow_pickle=True, **{k: np.zeros(1) for k in (
        "ground_m", "measured", "step_m", "slope_rad", "clearance_m", "obstacle", "cost", "traversable")})  # fmt: skip
    with pytest.raises(MapFormatError, match="not a rescuemap terrain file"):
        Traversability.load(other)
    with pytest.raises(ConfigError, match="cost_scaling_per_m must be > 0"):
        traversability(trav.terrain, MAPPER, cost_scaling_per_m=0.0)
