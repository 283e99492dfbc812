"""Writing a map as a PointCloud2 refuses points it cannot write, naming what is wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ArrayError
from rescuemap.io.pointcloud2 import read_pointcloud2_bag, write_pointcloud2_bag


def test_bad_points_are_array_errors_and_nothing_is_written(tmp_path: Path) -> None:
    with pytest.raises(ArrayError, match="2 points but 3 probabilities"):
        write_pointcloud2_bag(tmp_path / "a", np.zeros((2, 3)), [0.5, 0.5, 0.5])
    with pytest.raises(ArrayError, match="points must be finite, got nan at flat index 4"):
        write_pointcloud2_bag(tmp_path / "a", [[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]], [0.5, 0.5])
    with pytest.raises(ArrayError, match=r"points must have shape \(n, 3\), got \(2, 2\)"):
        write_pointcloud2_bag(tmp_path / "a", np.zeros((2, 2)), [0.5, 0.5])
    assert list(tmp_path.iterdir()) == []


def test_one_point_may_be_given_as_a_vector(tmp_path: Path) -> None:
    path = write_pointcloud2_bag(tmp_path / "one", [1.0, 2.0, 3.0], [0.75])
    ((frame, msg),) = read_pointcloud2_bag(path)
    assert frame == "world" and int(msg.width) == 1
