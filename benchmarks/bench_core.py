"""The mapping core beside OctoMap: IR lines, sonar cones, voxel updates and memory per voxel.

Workloads (seeded, the same for both libraries):

* **IR lines**: 100,000 rays of 0.3-5 m in random directions from one origin (TOOL-FACTS' measurement). OctoMap
  (PyPI ``pyoctomap``, its C++ core) inserts the same end points with its fastest call, one
  ``insertPointCloud(lazy_eval=True)`` + ``updateInnerOccupancy()``; note that OctoMap then updates each voxel
  once per *cloud*, while we update it once per *reading* (the thesis's semantics), so we do more updates.
* **Sonar cones**: the thesis's raster scan (pan and tilt +-90 deg in steps of half the beam) of a synthetic box
  room, every method; "steady" re-inserts the same scan into the built map (a robot rescanning).
* **Memory**: resident memory (RSS) of a fresh process before and after building the IR map, per voxel; the same
  for OctoMap, beside OctoMap's own count (``memoryUsage()`` / leaves).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

NAME = "core"
RESOLUTIONS = (0.05, 0.02, 0.01)
METHODS = ("dumb", "bayes", "logodds")


def ir_rays(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin (3,), unit directions (n, 3), distances (n,)) of the IR workload."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.array([0.013, 0.021, 0.034]), d, rng.uniform(0.3, 5.0, n)


def poses_along(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Sensor poses (n, 4, 4) at ``origin`` looking along ``dirs`` (n, 3) (their +x axes)."""
    n = dirs.shape[0]
    helper = np.where(np.abs(dirs[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    y = np.cross(helper, dirs)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(dirs, y)
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = dirs, y, z, origin, 1.0
    return T


def _median_time(fn: Any, repeats: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _octomap_cloud(res: float, origin: np.ndarray, dirs: np.ndarray, dist: np.ndarray) -> int:
    import pyoctomap

    tree = pyoctomap.OcTree(res)
    pts = np.ascontiguousarray(origin + dirs * dist[:, None], dtype=np.float64)
    tree.insertPointCloud(pts, np.ascontiguousarray(origin, dtype=np.float64), max_range=-1.0, lazy_eval=True)
    tree.updateInnerOccupancy()
    return int(tree.getNumLeafNodes())


def _octomap_per_ray(res: float, origin: np.ndarray, dirs: np.ndarray, dist: np.ndarray) -> int:
    """OctoMap with our semantics: each ray inserted as its own reading (lazy, inner nodes updated at the end)."""
    import pyoctomap

    tree = pyoctomap.OcTree(res)
    o = np.ascontiguousarray(origin, dtype=np.float64)
    pts = np.ascontiguousarray(origin + dirs * dist[:, None], dtype=np.float64)
    for i in range(pts.shape[0]):
        tree.insertPointCloud(pts[i : i + 1], o, max_range=-1.0, lazy_eval=True)
    tree.updateInnerOccupancy()
    return int(tree.getNumLeafNodes())


def _memory_child(which: str, res: float, n: int) -> dict[str, float]:
    """Run in a fresh process: RSS per voxel of one library building the IR map."""
    code = f"""
import json, numpy as np, psutil, sys
sys.path.insert(0, {os.getcwd()!r})
from benchmarks.bench_core import ir_rays, poses_along
origin, dirs, dist = ir_rays({n})
proc = psutil.Process()
if {which!r} == "ours":
    from rescuemap.mapping.sensors import IR
    from rescuemap.mapping.voxelmap import VoxelMap
    warm = VoxelMap({res}, "logodds"); warm.insert_readings(IR, poses_along(origin, dirs[:20]), dist[:20]); del warm
    poses = poses_along(origin, dirs)
    rss0 = proc.memory_info().rss
    m = VoxelMap({res}, "logodds"); m.insert_readings(IR, poses, dist)
    rss1 = proc.memory_info().rss
    print(json.dumps({{"voxels": len(m), "rss_bytes": rss1 - rss0, "own_bytes": m.nbytes}}))
else:
    import pyoctomap
    pts = np.ascontiguousarray(origin + dirs * dist[:, None])
    rss0 = proc.memory_info().rss
    t = pyoctomap.OcTree({res}); t.insertPointCloud(pts, origin.astype(float), max_range=-1.0, lazy_eval=True)
    t.updateInnerOccupancy()
    rss1 = proc.memory_info().rss
    print(json.dumps({{"voxels": t.getNumLeafNodes(), "rss_bytes": rss1 - rss0, "own_bytes": t.memoryUsage()}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {
        "voxels": r["voxels"],
        "rss_bytes_per_voxel": r["rss_bytes"] / r["voxels"],
        "own_bytes_per_voxel": r["own_bytes"] / r["voxels"],
    }


def run(quick: bool) -> dict[str, Any]:
    from rescuemap.arenas.synthetic import BoxRoom, raster_poses
    from rescuemap.mapping.sensors import IR, SONAR
    from rescuemap.mapping.voxelmap import VoxelMap

    n_rays = 10_000 if quick else 100_000
    repeats = 1 if quick else 3
    origin, dirs, dist = ir_rays(n_rays)
    ir_poses = poses_along(origin, dirs)
    room = BoxRoom()
    scan = raster_poses(SONAR, (0.8, 1.5, 0.0), SONAR.half_angle_rad)
    scan_dist = room.read(SONAR, scan, np.random.default_rng(0))
    # Compile every kernel before timing.
    for method in METHODS:
        VoxelMap(0.05, method).insert_readings(IR, ir_poses[:50], dist[:50])
        VoxelMap(0.05, method).insert_readings(SONAR, scan[:5], scan_dist[:5])

    records: list[dict[str, Any]] = []
    rows: list[list[str]] = []
    for res in RESOLUTIONS:
        rep = 1 if res < 0.02 else repeats
        rec: dict[str, Any] = {"resolution_m": res, "ir_rays": n_rays, "sonar_readings": len(scan)}
        for method in METHODS:

            def ir_build(method: str = method, res: float = res) -> tuple[int, int]:
                m = VoxelMap(res, method)
                st = m.insert_readings(IR, ir_poses, dist)
                return st.voxel_updates, len(m)

            t, (updates, voxels) = _median_time(ir_build, rep)
            rec[f"ir_{method}_rays_per_s"] = n_rays / t
            rec[f"ir_{method}_voxel_updates_per_s"] = updates / t
            rec["ir_voxels"] = voxels

            def sonar_build(method: str = method, res: float = res) -> tuple[int, VoxelMap]:
                m = VoxelMap(res, method)
                return m.insert_readings(SONAR, scan, scan_dist).voxel_updates, m

            # A scan takes a fraction of a second: more repeats, so that the median stands on this noisy machine.
            sonar_rep = 1 if quick else 7
            t, (updates, m) = _median_time(sonar_build, sonar_rep)
            rec[f"sonar_{method}_cones_per_s"] = len(scan) / t
            rec[f"sonar_{method}_voxel_updates_per_s"] = updates / t
            t_steady, st = _median_time(lambda m=m: m.insert_readings(SONAR, scan, scan_dist), sonar_rep)
            rec[f"sonar_{method}_steady_voxel_updates_per_s"] = st.voxel_updates / t_steady
        t_oct, leaves = _median_time(lambda res=res: _octomap_cloud(res, origin, dirs, dist), rep)
        rec["octomap_rays_per_s"] = n_rays / t_oct
        rec["octomap_leaves"] = leaves
        n_sub = min(n_rays, 5_000)
        t_ray, _ = _median_time(lambda res=res, k=n_sub: _octomap_per_ray(res, origin, dirs[:k], dist[:k]), 1)
        rec["octomap_per_ray_rays_per_s"] = n_sub / t_ray
        rec["ir_vs_octomap_per_ray_ratio"] = rec["ir_logodds_rays_per_s"] / rec["octomap_per_ray_rays_per_s"]
        rec["ir_rays_per_s"] = rec["ir_logodds_rays_per_s"]
        rec["ir_vs_octomap_ratio"] = rec["ir_rays_per_s"] / rec["octomap_rays_per_s"]
        rec["sonar_voxel_updates_per_s"] = rec["sonar_bayes_voxel_updates_per_s"]
        ours = _memory_child("ours", res, n_rays)
        octo = _memory_child("octomap", res, n_rays)
        rec["bytes_per_voxel"] = ours["rss_bytes_per_voxel"]
        rec["bytes_per_voxel_own_count"] = ours["own_bytes_per_voxel"]
        rec["octomap_rss_bytes_per_voxel"] = octo["rss_bytes_per_voxel"]
        rec["octomap_own_bytes_per_voxel"] = octo["own_bytes_per_voxel"]
        records.append(rec)
        r = f"{res:g} m"
        rows += [
            [f"IR rays/s, log-odds ({r})", f"{rec['ir_rays_per_s']:,.0f}", f"OctoMap {rec['octomap_rays_per_s']:,.0f}",
             f"x{rec['ir_vs_octomap_ratio']:.2f} (target x5 at 0.02 m)"],
            [f"IR rays/s, log-odds, one reading at a time ({r})", f"{rec['ir_rays_per_s']:,.0f}",
             f"OctoMap {rec['octomap_per_ray_rays_per_s']:,.0f} (a call per ray)",
             f"x{rec['ir_vs_octomap_per_ray_ratio']:.1f} (same semantics)"],
            *[[f"IR rays/s, {mth} ({r})", f"{rec[f'ir_{mth}_rays_per_s']:,.0f}", "", ""] for mth in ("dumb", "bayes")],
            *[[f"sonar voxel updates/s, {mth} ({r})", f"{rec[f'sonar_{mth}_voxel_updates_per_s'] / 1e6:.1f} M",
               f"steady {rec[f'sonar_{mth}_steady_voxel_updates_per_s'] / 1e6:.1f} M",
               f"{rec[f'sonar_{mth}_cones_per_s']:,.0f} cones/s (target 20 M upd/s at 0.02 m)"] for mth in METHODS],
            [f"bytes per voxel, RSS ({r})", f"{rec['bytes_per_voxel']:.1f}",
             f"OctoMap {rec['octomap_rss_bytes_per_voxel']:.1f} (own count {rec['octomap_own_bytes_per_voxel']:.1f})",
             f"own count {rec['bytes_per_voxel_own_count']:.1f} (target <= 16)"],
        ]  # fmt: skip
    return {"rows": rows, "data": {"records": records, "quick": quick}}
