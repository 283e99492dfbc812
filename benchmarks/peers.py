"""The peers of the mapping core in ``bench_core``: OctoMap (``pyoctomap``) and DUFOMap (``dufomap``), and the two
workloads they share with us.

* **The single-origin cloud** (:func:`ir_rays`): rays of 0.3-5 m in random directions from one point; rays share
  the voxels near it.
* **A robot's clouds** (:func:`corridor_clouds`): ``poses`` sensor positions along a corridor (2 m wide, 2.5 m
  high, 14 m long), each with ``rays`` rays in random directions ending on its walls within 4.9 m: the clouds a
  robot driving through it takes, whose rays share fewer voxels.

Each peer is called as fast as it goes: OctoMap with one ``insertPointCloud(lazy_eval=True)`` per cloud and
``updateInnerOccupancy()`` at the end; DUFOMap with ``dufomap(res, 0, 0, num_threads=1)`` and one
``run(points_f32, pose, cloud_transform=False)`` per cloud (TOOL-FACTS); the bench also times it with
``num_threads=2``, which on these workloads gives it no speed-up (measured in session 14: within noise). Both
update a voxel once per *cloud*; we fuse every reading on its own (the thesis's semantics), so we do more updates
for the same rays.

*Agreement* is the share of our occupied voxels (P > 0.5) that the peer also calls occupied: for OctoMap, its
``isNodeOccupied`` at the voxel's centre; DUFOMap keeps no occupancy, only which voxels rays have seen free, so
for it a voxel is occupied when it holds a ray's end point and DUFOMap does not label its centre free
(``segment``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

#: The corridor of :func:`corridor_clouds`: (lo, hi) corners, metres.
CORRIDOR = (np.array([-2.0, -1.0, 0.0]), np.array([12.0, 1.0, 2.5]))


def ir_rays(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin (3,), unit directions (n, 3), distances (n,) metres) of the single-origin cloud."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.array([0.013, 0.021, 0.034]), d, rng.uniform(0.3, 5.0, n)


def corridor_clouds(poses: int, rays: int, seed: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origins (poses, 3), unit directions (poses, rays, 3), distances (poses, rays) metres) of a robot's clouds.

    Origins are evenly spaced along the corridor's axis, 0.5 m up; each ray ends where it leaves the corridor,
    and only rays ending within 4.9 m are kept (directions are drawn until each cloud has ``rays``).
    """
    rng = np.random.default_rng(seed)
    lo, hi = CORRIDOR
    xs = np.linspace(0.0, 10.0, poses)
    origins = np.column_stack([xs, np.full(poses, 0.013), np.full(poses, 0.5)])
    dirs = np.empty((poses, rays, 3))
    dist = np.empty((poses, rays))
    for i, o in enumerate(origins):
        got = 0
        while got < rays:
            d = rng.normal(size=(2 * rays, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            with np.errstate(divide="ignore"):
                t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf)).min(axis=1)
            keep = np.flatnonzero(t < 4.9)[: rays - got]
            dirs[i, got : got + keep.size] = d[keep]
            dist[i, got : got + keep.size] = t[keep]
            got += keep.size
    return origins, dirs, dist


def poses_along(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Sensor poses (n, 4, 4) at ``origin`` ((3,) or (n, 3)) looking along ``dirs`` (n, 3) (their +x axes)."""
    n = dirs.shape[0]
    helper = np.where(np.abs(dirs[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    y = np.cross(helper, dirs)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(dirs, y)
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = dirs, y, z, origin, 1.0
    return T


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """DUFOMap logs its configuration to the process's stderr (glog) on every construction: silence it."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def octomap_clouds(res: float, origins: np.ndarray, ends: list[np.ndarray]) -> Any:
    """An OctoMap tree of the clouds ``ends`` (each (m, 3) end points) seen from ``origins`` (c, 3), its fastest
    call."""
    import pyoctomap

    tree = pyoctomap.OcTree(res)
    for o, pts in zip(origins, ends, strict=True):
        tree.insertPointCloud(
            np.ascontiguousarray(pts, dtype=np.float64), np.ascontiguousarray(o, dtype=np.float64), max_range=-1.0,
            lazy_eval=True,
        )  # fmt: skip
    tree.updateInnerOccupancy()
    return tree


def dufomap_clouds(res: float, origins: np.ndarray, ends: list[np.ndarray], threads: int = 1) -> Any:
    """A DUFOMap of the clouds ``ends`` (each (m, 3) end points, world) from ``origins`` (c, 3), on ``threads``
    threads (its ``num_threads``; the bench measures 1 and 2)."""
    import dufomap

    with _quiet_stderr():
        d = dufomap.dufomap(res, 0.0, 0, num_threads=threads)
    for o, pts in zip(origins, ends, strict=True):
        pose = np.eye(4)
        pose[:3, 3] = o
        d.run(np.ascontiguousarray(pts, dtype=np.float32), pose, cloud_transform=False)
    return d


def octomap_agreement(tree: Any, centers: np.ndarray) -> float:
    """Share of ``centers`` (n, 3) that the OctoMap ``tree`` calls occupied."""
    hits = 0
    for c in centers:
        node = tree.search(np.ascontiguousarray(c, dtype=np.float64))
        hits += node is not None and tree.isNodeOccupied(node)
    return hits / max(len(centers), 1)


def dufomap_agreement(d: Any, centers: np.ndarray, ends: np.ndarray, res: float) -> float:
    """Share of ``centers`` (n, 3) that hold one of the end points ``ends`` (m, 3) and that DUFOMap ``d`` does not
    label free."""
    end_keys = {tuple(k) for k in np.floor(ends / res).astype(np.int64).tolist()}
    has_end = np.array([tuple(k) in end_keys for k in np.floor(centers / res).astype(np.int64).tolist()], bool)
    free = np.asarray(d.segment(np.ascontiguousarray(centers, dtype=np.float32), np.eye(4), cloud_transform=False))
    return float(np.mean(has_end & (free == 0))) if len(centers) else float("nan")


def octomap_query_rate(tree: Any, points: np.ndarray) -> float:
    """Points per second of OctoMap's point look-up (``search`` and ``getOccupancy``, one Python call a point)."""
    import time

    t0 = time.perf_counter()
    for p in points:
        node = tree.search(p)
        if node is not None:
            node.getOccupancy()
    return len(points) / (time.perf_counter() - t0)


def octomap_castray_rate(tree: Any, origins: np.ndarray, dirs: np.ndarray, max_range: float) -> tuple[float, float]:
    """Rays per second of OctoMap's ``castRay`` from ``origins`` (n, 3) along ``dirs`` (n, 3) (unknown cells
    passed through, one Python call a ray), and the share of rays that hit."""
    import time

    end = np.zeros(3)
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.ascontiguousarray(dirs, dtype=np.float64)
    hits = 0
    t0 = time.perf_counter()
    for i in range(len(d)):
        hits += bool(tree.castRay(o[i], d[i], end, True, max_range))
    return len(d) / (time.perf_counter() - t0), hits / max(len(d), 1)
