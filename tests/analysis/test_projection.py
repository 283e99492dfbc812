"""The 2D map: a map's voxels between two heights, cell by cell against the voxels themselves."""

from __future__ import annotations

import numpy as np
import pytest
from voxel_scenes import P_OCC, Scene

from rescuemap.analysis.projection import Grid2D, map_extent, project
from rescuemap.analysis.robot import MAPPER
from rescuemap.errors import AnalysisError, ArrayError, ConfigError
from rescuemap.mapping.voxelmap import VoxelMap

R = 0.05


def scene() -> Scene:
    """A floor (layer -1) under 8 x 6 columns, free air above most of it, a post, a shelf above the band, a
    column with only its floor (unknown in the band) and a voxel of P 0.6 (occupied, 60 % in scale mode)."""
    s = Scene(R).occupied((0, 0, -1), (8, 6, 0)).free((0, 0, 0), (8, 6, 10))
    s.occupied((2, 1, 0), (3, 2, 3))  # a post 0.15 m high at column (2, 1)
    s.occupied((5, 4, 8), (6, 5, 9))  # a shelf at z 0.40-0.45, above the robot
    s.clear((7, 5, 0), (8, 6, 10))  # column (7, 5): floor only
    s.set((1, 4, 2), (2, 5, 3), 0.6)
    return s


def test_trinary_cells_match_the_voxels() -> None:
    m = scene().map()
    g = project(m)
    assert g.z_range_m == pytest.approx((0.0, MAPPER.height_m))  # from the floor's top to the robot's height
    assert (g.width, g.height) == (8, 6) and g.origin_xy_m == pytest.approx((0.0, 0.0))
    assert g.data[1, 2] == 100 and g.data[4, 1] == 100  # row = y, column = x
    assert g.data[4, 5] == 0  # the shelf is above the band
    assert g.data[5, 7] == -1  # nothing but floor: unknown
    assert int((g.data == 0).sum()) == 48 - 3
    # The same from the voxels, one column at a time.
    ijk, p = m.indices(), m.probabilities()
    cz = (ijk[:, 2] + 0.5) * R
    for row in range(g.height):
        for col in range(g.width):
            here = (ijk[:, 0] == col) & (ijk[:, 1] == row) & (cz >= 0.0) & (cz < MAPPER.height_m)
            want = -1 if not here.any() else (100 if (p[here] > 0.5).any() else 0)
            assert g.data[row, col] == want


def test_scale_mode_band_and_lookup() -> None:
    m = scene().map()
    g = project(m, mode="scale", z_min_m=0.0, z_max_m=0.45)
    assert g.data[4, 1] == 60 and g.data[1, 2] == round(100 * P_OCC)
    assert g.data[4, 5] == 90  # the shelf at z 0.40-0.45 has its centre at 0.425, in [0, 0.45)...
    g2 = project(m, mode="scale", z_min_m=0.0, z_max_m=0.42)
    assert g2.data[4, 5] == 10  # ...but not in [0, 0.42): free voxels of P 0.1 only
    assert project(m).value_at([[0.26, 0.21], [0.11, 0.06], [5.0, 5.0]]).tolist() == [0, 100, -1]
    assert g.extent_m == pytest.approx((0.0, 0.4, 0.0, 0.3))
    c = g.cell_centers()
    assert c.shape == (6, 8, 2) and c[1, 2] == pytest.approx([0.125, 0.075])


def test_heights_outside_the_map_are_refused_with_its_extent() -> None:
    m = scene().map()
    np.testing.assert_allclose(map_extent(m), [(0.0, 0.4), (0.0, 0.3), (-0.05, 0.5)])
    with pytest.raises(ConfigError, match=r"z_max_m 3.0 m lies outside the map's extent: x \[0.000, 0.400\] m, "
                       r"y \[0.000, 0.300\] m, z \[-0.050, 0.500\] m"):  # fmt: skip
        project(m, z_max_m=3.0)
    with pytest.raises(ConfigError, match=r"z_min_m 0\.3 m must be below z_max_m 0\.2 m"):
        project(m, z_min_m=0.3, z_max_m=0.2)
    with pytest.raises(ConfigError, match="mode must be one of trinary, scale"):
        project(m, mode="raw")
    with pytest.raises(AnalysisError, match="no ground"):
        project(Scene(R).free((0, 0, 0), (4, 4, 4)).map())
    with pytest.raises(ArrayError, match="holds no voxel"):
        project(VoxelMap(R))


def test_grid_values_are_checked() -> None:
    with pytest.raises(ArrayError, match=r"grid cell \(0, 1\) is 101"):
        Grid2D(np.array([[0, 101]]), R, (0.0, 0.0))
    with pytest.raises(ArrayError, match="2D array of integers"):
        Grid2D(np.zeros((2, 2)), R, (0.0, 0.0))  # type: ignore[arg-type]  # floats on purpose
    with pytest.raises(ConfigError, match="resolution_m must be > 0"):
        Grid2D(np.zeros((2, 2), np.int8), 0.0, (0.0, 0.0))


def test_default_heights_stay_within_the_map() -> None:
    m = Scene(R).occupied((0, 0, -1), (4, 4, 0)).free((0, 0, 0), (4, 4, 2)).map()  # voxels up to z = 0.10 m
    assert project(m).z_range_m == pytest.approx((0.0, 0.1))
    with pytest.raises(AnalysisError, match=r"holds nothing above its floor at 0\.000 m"):
        project(Scene(R).occupied((0, 0, -1), (4, 4, 0)).map())
