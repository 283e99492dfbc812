"""Which occupied voxels are evidence of a surface: the error band, one reading's support, seen-through bands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from voxel_scenes import Scene

from rescuemap.analysis.evidence import error_band_m, line_hits, one_reading_support, surface_states
from rescuemap.analysis.voxelstates import FREE, OCCUPIED, UNKNOWN, VoxelStates, voxel_states
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.frames import pose_to_transform
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

R = 0.05


def test_error_band_is_twice_the_error() -> None:
    assert error_band_m(2.0) == pytest.approx(0.04)  # E(2 m) = 0.05 * 2 / 5
    np.testing.assert_allclose(error_band_m([0.0, 1.0, 5.0], (IR, SONAR)), [0.0, 0.02, 0.1])


def test_one_reading_support_is_the_models_region_one() -> None:
    """Log-odds from 0.5 with the bounded model: one line reading gives its hit 0.5 + m (0.98 - 0.5), with
    Murphy's m = ((R - d)/R + 1)/2 on the axis: 0.95 at 0.5 m, 0.8 at 2 m, 0.7 at 3 m (at the nearest voxel of
    its Region I, up to E and a voxel before the reading: 2e-3 of P at 0.02 m)."""
    m = VoxelMap(0.02, "logodds")
    got = one_reading_support(m, [0.5, 2.0, 3.0])
    np.testing.assert_allclose(got, [0.5 + 0.95 * 0.48, 0.5 + 0.8 * 0.48, 0.5 + 0.7 * 0.48], atol=2e-3)
    # Murphy's own model (no bound) gives m * 0.98 itself.
    murphy = VoxelMap(0.02, "logodds", model="murphy")
    assert one_reading_support(murphy, 2.0) == pytest.approx(0.8 * 0.98, abs=2e-3)


def scene() -> Scene:
    s = Scene(R).occupied((0, 0, -1), (20, 10, 0)).free((0, 0, 0), (20, 10, 8))
    s.occupied((4, 4, 0), (8, 8, 3))  # a post four voxels wide: a solid
    s.occupied((12, 4, 4), (13, 5, 5))  # one voxel in the air, free on both sides: a band hanging there
    s.set((15, 4, 0), (16, 5, 1), 0.6)  # occupied, but weaker than one reading
    return s


def logodds_map(s: Scene) -> VoxelMap:
    """The scene's voxels in a log-odds map (a 0/1 fusion has no support to judge)."""
    m = VoxelMap(R, "logodds")
    keys = np.array(sorted(s.voxels), dtype=np.int64)
    k = pack_keys(keys)
    order = np.argsort(k)
    p = np.array([s.voxels[tuple(v)] for v in keys.tolist()])[order]
    m.update_voxels(k[order], p)  # fused into the prior 0.5: the values themselves
    return m


def test_surface_states_drop_weak_and_seen_through_voxels() -> None:
    m = logodds_map(scene())
    # At 0.5 the weak voxel (0.6) is occupied; the map's own threshold (its preset's, 0.7) would make it free.
    states = voxel_states(m, max_height_m=0.5, threshold=0.5)
    # About 4 m from the post: a band of 0.08 m (two voxels), and one reading's support 0.78 (below the 0.9 of
    # the scene's occupied voxels, above the weak one's 0.6).
    where = (3.0, -3.0, 0.15)
    out, dropped = surface_states(states, m, sensor_xyz_m=where)
    o = np.asarray(states.origin_ijk)

    def at(i: int, j: int, k: int) -> int:
        a, b, c = np.array([i, j, k]) - o
        return int(out.state[a, b, c])

    assert at(12, 4, 4) == UNKNOWN and at(15, 4, 0) == UNKNOWN
    assert at(4, 4, 2) == OCCUPIED and at(5, 5, 2) == OCCUPIED and at(2, 2, -1) == OCCUPIED  # the post, the floor
    assert at(12, 4, 3) == FREE  # nothing else changes
    assert int(dropped.sum()) == 2
    # Without the robot's position only the support is judged: the voxel in the air stays.
    out2, dropped2 = surface_states(states, m)
    assert int(dropped2.sum()) == 1 and out2.state[tuple(np.array([12, 4, 4]) - o)] == OCCUPIED


def test_surface_states_bad_position() -> None:
    m = logodds_map(scene())
    with pytest.raises(ArrayError, match="sensor_xyz_m"):
        surface_states(voxel_states(m, max_height_m=0.5), m, sensor_xyz_m=(1.0, np.nan, 0.0))


def test_line_hits_are_the_voxels_a_ray_crosses_within_its_error() -> None:
    """A ray along +x from (0, 0.125, 0.125) m reading 0.5 m: E = 0.005 m, so Region I is x in [0.495, 0.505] m,
    the voxels i = 9 and 10 of row j = k = 2 at 0.05 m; a no-return, a NaN and a ray along +y from (0.325, 0.125)
    reading 0.225 m (y = 0.35 +- 0.00225 m: j = 6 and 7 of i = 6) add only the latter's two."""
    m = logodds_map(scene())
    states = voxel_states(m, max_height_m=0.5)
    o = np.asarray(states.origin_ijk)
    east = pose_to_transform(0.0, 0.125, 0.125)
    poses = np.stack([east, east, east, pose_to_transform(0.325, 0.125, 0.125, yaw=np.pi / 2)])
    got = line_hits(states, IR, poses, [0.5, 5.0, np.nan, 0.225])
    want = {(9, 2, 2), (10, 2, 2), (6, 6, 2), (6, 7, 2)}
    assert {tuple(int(v) for v in ijk + o) for ijk in np.argwhere(got)} == want
    # With them, the surface evidence keeps only the occupied voxels they placed (here none: all else goes).
    out, dropped = surface_states(states, m, sensor_xyz_m=(0.0, 0.125, 0.125), placed=got)
    assert not (out.state == OCCUPIED).any() and dropped.sum() == (states.state == OCCUPIED).sum()
    with pytest.raises(ConfigError, match="line_hits takes a line sensor's readings; 'sonar' is a cone"):
        line_hits(states, SONAR, poses, [0.5] * 4)
    with pytest.raises(ArrayError, match="distance_m must have shape"):
        line_hits(states, IR, poses, [0.5])
    with pytest.raises(ArrayError, match="placed must have shape"):
        surface_states(states, m, placed=got[:-1])


@settings(max_examples=60, deadline=None)
@given(
    origin=st.tuples(*[st.floats(0.3, 0.7) for _ in range(3)]),
    yaw=st.floats(-math.pi, math.pi),
    pitch=st.floats(-1.2, 1.2),
    reading=st.floats(0.05, 0.25),
)
def test_line_hits_hold_the_hit_and_nothing_beyond_its_band(
    origin: tuple[float, float, float], yaw: float, pitch: float, reading: float
) -> None:
    """Any ray in a 1 m box of 0.02 m voxels: the voxel of the point at the reading is marked, and every marked
    voxel is one the ray crosses within E of it (its centre within E plus half a voxel's diagonal of the ray's
    band)."""
    r = 0.02
    states = VoxelStates(np.zeros((50, 50, 50), np.int8), (0, 0, 0), r, 0.0)
    pose = pose_to_transform(*origin, pitch=pitch, yaw=yaw)
    got = line_hits(states, IR, pose[None], [reading])
    ray = pose[:3, 0]
    hit = np.asarray(origin) + ray * reading
    assert got[tuple(np.floor(hit / r).astype(int))]
    centres = (np.argwhere(got) + 0.5) * r
    along = (centres - np.asarray(origin)) @ ray
    off = np.linalg.norm(centres - np.asarray(origin) - along[:, None] * ray, axis=1)
    e = float(IR.error_at(reading))
    reach = r * math.sqrt(3) / 2
    assert np.all(np.abs(along - reading) <= e + reach + 1e-9) and np.all(off <= reach + 1e-9)
