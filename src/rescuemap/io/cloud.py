"""What the point-cloud readers (:mod:`.ply`, :mod:`.pcd`) return: the points with a finite position, their
``probability`` field if the file has one, and how many points were dropped for a NaN or infinite coordinate
(PCL's "no point" in an organised cloud, or a damaged file), so that an import can say so."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["PointCloud", "finite_cloud"]


class PointCloud(NamedTuple):
    """``points`` (n, 3) float64 metres in the file's frame, all finite; ``probability`` (n,) float64 or None;
    ``dropped`` the points of the file left out because a coordinate was NaN or infinite."""

    points: NDArray[np.float64]
    probability: NDArray[np.float64] | None
    dropped: int


def finite_cloud(points: NDArray[np.float64], probability: NDArray[np.float64] | None) -> PointCloud:
    """The cloud of ``points`` (n, 3) and ``probability`` (n,) or None without its non-finite points."""
    keep = np.all(np.isfinite(points), axis=1)
    prob = None if probability is None else probability[keep]
    return PointCloud(points[keep], prob, int(keep.size - np.count_nonzero(keep)))
