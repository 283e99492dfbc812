"""The dense box of voxel states and the floor, on maps of known voxels."""

from __future__ import annotations

import numpy as np
import pytest
from voxel_scenes import Scene

from rescuemap.analysis.voxelstates import FREE, OCCUPIED, UNKNOWN, floor_height, occupied_threshold_of, voxel_states
from rescuemap.errors import AnalysisError, ConfigError
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.presets import preset
from rescuemap.mapping.voxelmap import VoxelMap

R = 0.05


def test_states_box_and_floor() -> None:
    s = Scene(R).occupied((0, 0, -1), (10, 6, 0)).free((0, 0, 0), (10, 6, 4)).occupied((4, 2, 0), (5, 3, 3))
    st = voxel_states(s.map(), max_height_m=0.5)
    assert st.floor_m == pytest.approx(0.0)  # the top of layer k = -1
    # x, y: the occupied voxels plus one on each side; z: one below the lowest occupied, 0.5 m above the floor.
    assert st.origin_ijk == (-1, -1, -2)
    assert st.shape == (12, 8, 13)  # k from -2 to 10
    a, b = 4 + 1, 2 + 1
    assert st.state[a, b, 1] == OCCUPIED and st.state[a, b, 2:5].tolist() == [OCCUPIED] * 3
    assert st.state[a, b, 5] == FREE and st.state[a, b, 6] == UNKNOWN
    assert st.state[0, 0, 1] == UNKNOWN
    np.testing.assert_allclose(st.centers(np.array([[a, b, 2]])), [[4.5 * R, 2.5 * R, 0.5 * R]])


def test_a_floor_on_a_layer_boundary_is_the_top_of_the_upper_layer() -> None:
    """Hits of a floor at z = 0 fall into layers -1 and 0 about equally: everything above layer 0 is above it."""
    s = Scene(R).occupied((0, 0, -1), (10, 4, 0)).occupied((0, 4, 0), (10, 7, 1))
    m = s.map()
    assert floor_height(m.indices(), m.probabilities() > 0.5, R) == pytest.approx(0.05)
    # A layer with fewer than a quarter of the columns of the most common one is noise, not floor.
    s = Scene(R).occupied((0, 0, -1), (10, 10, 0)).occupied((0, 0, 0), (2, 2, 1))
    s.clear((0, 0, -1), (2, 2, 0))
    m = s.map()
    assert floor_height(m.indices(), m.probabilities() > 0.5, R) == pytest.approx(0.0)


def test_maps_that_cannot_be_analysed() -> None:
    with pytest.raises(AnalysisError, match="no occupied voxel: there is no ground"):
        voxel_states(Scene(R).free((0, 0, 0), (5, 5, 5)).map())
    with pytest.raises(AnalysisError, match=r"too small to analyse: its occupied voxels span 2 x 9 columns"):
        voxel_states(Scene(R).occupied((0, 0, 0), (2, 9, 1)).map())
    with pytest.raises(AnalysisError, match=r"too large to analyse at 0.05 m: its box of 12 x 12 x 43 voxels"):
        voxel_states(Scene(R).occupied((0, 0, 0), (10, 10, 1)).map(), max_voxels=1000)


def test_the_threshold_is_the_maps_own_unless_given() -> None:
    """A voxel is occupied above the threshold of the map's preset, as ``rescuemap export`` exports it: 0.7 for a
    map of the default preset (a voxel at 0.65, one weak hit, is free), 0.5 for the thesis's and a map of no
    preset; a threshold given wins."""
    s = Scene(R).occupied((0, 0, -1), (10, 6, 0)).free((0, 0, 0), (10, 6, 4))
    s.set((4, 2, 0), (5, 3, 1), 0.65)
    ijk = np.array(sorted(s.voxels), dtype=np.int64)
    keys = pack_keys(ijk)
    order = np.argsort(keys)
    p = np.array([s.voxels[tuple(v)] for v in ijk.tolist()])[order]
    for name, want in (("default", 0.7), ("thesis", 0.5)):
        pr = preset(name)
        m = VoxelMap(R, pr.method, model=pr.model)
        m.update_voxels(keys[order], p)
        assert occupied_threshold_of(m) == pr.occupied_threshold == want
        st = voxel_states(m, max_height_m=0.5)
        assert st.threshold == want and st.state[5, 3, 2] == (FREE if want == 0.7 else OCCUPIED)
        assert voxel_states(m, max_height_m=0.5, threshold=0.5).state[5, 3, 2] == OCCUPIED
    assert occupied_threshold_of(Scene(R).map()) == 0.5  # the dumb mean: no preset
    with pytest.raises(ConfigError, match="threshold"):
        occupied_threshold_of(Scene(R).map(), 1.5)
