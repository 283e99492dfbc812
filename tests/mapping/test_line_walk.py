import hashlib

import numpy as np
import pytest

from rescuemap.geometry.frames import transform_from
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import IR


def _lines() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """300 IR lines at 0.02 m: random directions from random origins, the six axis directions and the twelve
    face diagonals (direction components of 0, where the walk never steps along that axis, and exact ties
    between axes), readings of 0.3-5 m and a few no-returns."""
    rng = np.random.default_rng(19)
    d = rng.normal(size=(282, 3))
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[a, b, 0.0] for a in (1, -1) for b in (1, -1)], float)
    d = np.vstack([d, axes, diag, diag[:, [0, 2, 1]], diag[:, [2, 0, 1]]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origins = rng.uniform(-0.5, 0.5, (d.shape[0], 3))
    reading = np.asarray(rng.uniform(0.3, 5.0, size=d.shape[0]))
    reading[::37] = np.inf
    return origins, d, reading


def _pose(origin: np.ndarray, d: np.ndarray) -> np.ndarray:
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


@pytest.mark.parametrize(
    ("kind", "voxels", "digest"),
    [
        ("murphy", 62868, "266009b4ef216e71"),
        ("bounded", 62868, "5a127fb9bd48a223"),
        ("dumb", 62292, "3cffee31fa1f1958"),
    ],
)
def test_the_line_walk_s_output_is_pinned_to_the_bit(kind: str, voxels: int, digest: str) -> None:
    """The voxels, P and regions of 300 IR lines are those the walk gave when it kept its state in arrays
    (session 6's kernel), bit for bit: the same steps, ties broken as OctoMap does, and the same arithmetic
    (only division, multiplication and sums, which IEEE 754 rounds the same on every machine)."""
    kw: dict[str, object] = {"binary": True, "ideal": True} if kind == "dumb" else {"model": kind}
    h = hashlib.sha256()
    n = 0
    for o, d, a in zip(*_lines(), strict=True):
        v = reading_voxels(IR, _pose(o, d), float(a), 0.02, **kw)  # type: ignore[arg-type]
        h.update(v.keys.tobytes() + v.p_occupied.tobytes() + v.region.tobytes())
        n += v.keys.size
    assert (n, h.hexdigest()[:16]) == (voxels, digest)
