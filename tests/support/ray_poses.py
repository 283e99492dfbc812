"""Sensor poses that look along given directions: the mapping tests' random rays."""

import numpy as np
from numpy.typing import NDArray

from rescuemap.geometry.frames import transform_from


def poses_along(origins: NDArray[np.float64], dirs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses (n, 4, 4) at ``origins`` (n, 3) whose +x axes point along ``dirs`` (n, 3)."""
    out = []
    for o, d in zip(origins, dirs, strict=True):
        d = d / np.linalg.norm(d)
        a = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        y = np.cross(a, d)
        y /= np.linalg.norm(y)
        out.append(transform_from(np.column_stack([d, y, np.cross(d, y)]), o))
    return np.stack(out)
