"""The mapping core beside OctoMap and DUFOMap: IR lines, sonar cones, voxel updates, memory per voxel, queries.

Workloads (seeded, the same for both libraries):

* **IR lines**: 100,000 rays of 0.3-5 m in random directions from one origin (TOOL-FACTS' measurement). OctoMap
  (PyPI ``pyoctomap``, its C++ core) inserts the same end points with its fastest call, one
  ``insertPointCloud(lazy_eval=True)`` + ``updateInnerOccupancy()``; note that OctoMap then updates each voxel
  once per *cloud*, while we update it once per *reading* (the thesis's semantics), so we do more updates.
* **Sonar cones**: the thesis's raster scan (pan and tilt +-90 deg in steps of half the beam) of a synthetic box
  room, every method; "steady" re-inserts the same scan into the built map (a robot rescanning).
* **Memory**: resident memory (RSS) of a fresh process before and after building the IR map, per voxel; the same
  for OctoMap, beside OctoMap's own count (``memoryUsage()`` / leaves); DUFOMap's growth (it counts no voxels).
* **Peers** (:mod:`benchmarks.peers`): OctoMap and DUFOMap on the same single-origin cloud and on a robot's clouds
  (100 poses x 1,000 rays along a corridor), with the share of our occupied voxels each also calls occupied.
* **Threads**: the same IR and sonar work on a map of 2 threads (``VoxelMap(threads=2)``); every other figure of
  ours is of one thread. Beside the wall-clock rate, ``ir_2_threads_cpu_bound_ratio``: one thread's CPU time over
  the busiest of two threads' (the ratio two free cores give; the load average is printed beside it).
* **Queries**: ``probability_at`` for 1 M random points around the single-origin cloud's map and ``cast_ray`` for
  100,000 rays from the corridor's poses into the map of its clouds, beside OctoMap's ``search`` and ``castRay`` on
  its map of the same rays (one Python call per point or ray: its interface).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.peers import (
    corridor_clouds,
    dufomap_agreement,
    dufomap_clouds,
    ir_rays,
    octomap_agreement,
    octomap_castray_rate,
    octomap_clouds,
    octomap_query_rate,
    poses_along,
)

__all__ = ["NAME", "ir_rays", "poses_along", "run"]

NAME = "core"
RESOLUTIONS = (0.05, 0.02, 0.01)
METHODS = ("dumb", "bayes", "logodds")


def _median_time(fn: Any, repeats: int, clock: Callable[[], float] = time.perf_counter) -> tuple[float, Any]:
    """The median over ``repeats`` calls of ``fn`` of the time ``clock`` measures (wall clock by default;
    ``time.process_time`` for CPU time on a loaded machine), and the last call's result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = clock()
        out = fn()
        times.append(clock() - t0)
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
    # 100 rays: past insert.GROUPED_FROM, so that the grouped path's kernel is loaded before rss0 too.
    warm = VoxelMap({res}, "logodds", threads=1)
    warm.insert_readings(IR, poses_along(origin, dirs[:100]), dist[:100]); del warm
    poses = poses_along(origin, dirs)
    rss0 = proc.memory_info().rss
    m = VoxelMap({res}, "logodds", threads=1); m.insert_readings(IR, poses, dist)
    rss1 = proc.memory_info().rss
    print(json.dumps({{"voxels": len(m), "rss_bytes": rss1 - rss0, "own_bytes": m.nbytes}}))
elif {which!r} == "dufomap":
    from benchmarks.peers import dufomap_clouds
    pts = np.ascontiguousarray(origin + dirs * dist[:, None])
    dufomap_clouds({res}, origin[None], [pts[:20]])
    rss0 = proc.memory_info().rss
    d = dufomap_clouds({res}, origin[None], [pts])
    rss1 = proc.memory_info().rss
    print(json.dumps({{"voxels": 0, "rss_bytes": rss1 - rss0, "own_bytes": 0}}))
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
    v = r["voxels"] or float("nan")
    return {
        "voxels": r["voxels"],
        "rss_bytes": r["rss_bytes"],
        "rss_bytes_per_voxel": r["rss_bytes"] / v,
        "own_bytes_per_voxel": r["own_bytes"] / v,
    }


def _ours_clouds(res: float, origins: np.ndarray, poses: list[np.ndarray], dist: list[np.ndarray], threads: int) -> Any:
    from rescuemap.mapping.sensors import IR
    from rescuemap.mapping.voxelmap import VoxelMap

    m = VoxelMap(res, "logodds", threads=threads)
    for T, d in zip(poses, dist, strict=True):
        m.insert_readings(IR, T, d)  # one call per cloud, as a robot gives them
    return m


def _peers(res: float, rep: int, quick: bool, rec: dict[str, Any], ours_map: Any, origin: np.ndarray,
           dirs: np.ndarray, dist: np.ndarray) -> None:  # fmt: skip
    """DUFOMap and OctoMap on both workloads, the agreement of the maps, and our 2-thread figures of the clouds."""
    from rescuemap.mapping.sensors import IR
    from rescuemap.mapping.voxelmap import VoxelMap

    n_rays = dist.size

    def ours_build(k: int) -> None:
        VoxelMap(res, "logodds", threads=1).insert_readings(IR, poses_along(origin, dirs[:k]), dist[:k])

    ends = origin + dirs * dist[:, None]
    t_d, duf = _median_time(lambda: dufomap_clouds(res, origin[None], [ends]), rep)
    rec["dufomap_rays_per_s"] = n_rays / t_d
    rec["ir_vs_dufomap_ratio"] = rec["ir_rays_per_s"] / rec["dufomap_rays_per_s"]
    rec["ir_2_threads_vs_dufomap_ratio"] = rec["ir_rays_per_s_2_threads"] / rec["dufomap_rays_per_s"]
    # DUFOMap on two threads too: our default map uses the cores available, so its own two threads are the fair
    # peer of our two.
    t_d2, _ = _median_time(lambda: dufomap_clouds(res, origin[None], [ends], threads=2), rep)
    rec["dufomap_rays_per_s_2_threads"] = n_rays / t_d2
    # How each side's time grows with the rays of the one cloud: ours with every reading's voxels (each fused on
    # its own), DUFOMap's hardly at all (its free space is marked once per cloud), so the ratio above is one of
    # the ray count chosen. A tenth of the rays, the same origin and directions.
    tenth = max(n_rays // 10, 1)
    t_o10, _ = _median_time(lambda: ours_build(tenth), rep)
    t_d10, _ = _median_time(lambda: dufomap_clouds(res, origin[None], [ends[:tenth]]), rep)
    rec["ir_seconds_tenth_of_the_rays"] = t_o10
    rec["dufomap_seconds_tenth_of_the_rays"] = t_d10
    rec["ir_seconds_all_the_rays"] = n_rays / rec["ir_rays_per_s"]
    rec["dufomap_seconds_all_the_rays"] = t_d
    occ = ours_map.occupied(0.5)
    sample = occ[np.random.default_rng(1).permutation(len(occ))[:20_000]]
    rec["dufomap_agreement"] = dufomap_agreement(duf, sample, ends, res)
    tree = octomap_clouds(res, origin[None], [ends])
    rec["octomap_agreement"] = octomap_agreement(tree, sample)
    # A robot's clouds: 100 poses x 1,000 rays along a corridor.
    n_poses, per = (20, 1000) if quick else (100, 1000)
    c_orig, c_dirs, c_dist = corridor_clouds(n_poses, per)
    c_poses = [poses_along(o, d) for o, d in zip(c_orig, c_dirs, strict=True)]
    c_ends = [o + d * r[:, None] for o, d, r in zip(c_orig, c_dirs, c_dist, strict=True)]
    c_list = list(c_dist)
    n_c = n_poses * per
    for threads, key in ((1, "ir_clouds_rays_per_s"), (2, "ir_clouds_rays_per_s_2_threads")):
        t_c, m = _median_time(lambda th=threads: _ours_clouds(res, c_orig, c_poses, c_list, th), rep)
        rec[key] = n_c / t_c
    t_dc, duf_c = _median_time(lambda: dufomap_clouds(res, c_orig, c_ends), rep)
    rec["dufomap_clouds_rays_per_s"] = n_c / t_dc
    t_dc2, _ = _median_time(lambda: dufomap_clouds(res, c_orig, c_ends, threads=2), rep)
    rec["dufomap_clouds_rays_per_s_2_threads"] = n_c / t_dc2
    # OctoMap is slow at 0.01 m: a fifth of the clouds gives its rate.
    k = n_poses if res >= 0.02 else max(1, n_poses // 5)
    t_oc, c_tree = _median_time(lambda: octomap_clouds(res, c_orig[:k], c_ends[:k]), 1)
    rec["octomap_clouds_rays_per_s"] = k * per / t_oc
    rec["ir_vs_dufomap_ratio_clouds"] = rec["ir_clouds_rays_per_s"] / rec["dufomap_clouds_rays_per_s"]
    rec["ir_2_threads_vs_dufomap_ratio_clouds"] = (
        rec["ir_clouds_rays_per_s_2_threads"] / rec["dufomap_clouds_rays_per_s"]
    )
    rec["ir_vs_octomap_ratio_clouds"] = rec["ir_clouds_rays_per_s"] / rec["octomap_clouds_rays_per_s"]
    c_occ = m.occupied(0.5)
    c_sample = c_occ[np.random.default_rng(2).permutation(len(c_occ))[:20_000]]
    rec["dufomap_agreement_clouds"] = dufomap_agreement(duf_c, c_sample, np.concatenate(c_ends), res)
    # Queries, on the single-origin map, beside OctoMap's tree of the same rays.
    rng = np.random.default_rng(3)
    pts = rng.uniform(origin - 5.0, origin + 5.0, (100_000 if quick else 1_000_000, 3))
    t_q, _ = _median_time(lambda: ours_map.probability_at(pts), 3)
    rec["query_points_per_s"] = len(pts) / t_q
    rec["octomap_query_points_per_s"] = octomap_query_rate(tree, pts[:100_000])
    # Ray casts in the corridor, where both maps hold the same walls: 100,000 rays from the clouds' origins.
    ours_k = m if k == n_poses else _ours_clouds(res, c_orig[:k], c_poses[:k], c_list[:k], 1)
    q_dirs = rng.normal(size=(100_000, 3))
    q_dirs /= np.linalg.norm(q_dirs, axis=1, keepdims=True)
    q_orig = c_orig[:k][np.arange(len(q_dirs)) % k]
    t_r, hits = _median_time(lambda: ours_k.cast_ray(q_orig, q_dirs, 5.0), 3)
    rec["castray_rays_per_s"] = len(q_dirs) / t_r
    rec["castray_hit_share"] = float(np.mean(hits.hit))
    n_oct = 20_000
    rec["octomap_castray_rays_per_s"], rec["octomap_castray_hit_share"] = octomap_castray_rate(
        c_tree, q_orig[:n_oct], q_dirs[:n_oct], 5.0
    )
    rec["query_vs_octomap_ratio"] = rec["query_points_per_s"] / rec["octomap_query_points_per_s"]
    rec["castray_vs_octomap_ratio"] = rec["castray_rays_per_s"] / rec["octomap_castray_rays_per_s"]


def _peer_rows(rec: dict[str, Any], r: str) -> list[list[str]]:
    return [
        [f"IR rays/s, single-origin cloud ({r})", f"{rec['ir_rays_per_s']:,.0f}",
         f"DUFOMap {rec['dufomap_rays_per_s']:,.0f}",
         f"x{rec['ir_vs_dufomap_ratio']:.2f} (target x1 at 0.02 m); "
         f"2 threads x{rec['ir_2_threads_vs_dufomap_ratio']:.2f} (DUFOMap's 2 threads "
         f"{rec['dufomap_rays_per_s_2_threads']:,.0f})"],
        [f"single-origin cloud, seconds for a tenth / all of its rays ({r})",
         f"{rec['ir_seconds_tenth_of_the_rays']:.3f} / {rec['ir_seconds_all_the_rays']:.3f}",
         f"DUFOMap {rec['dufomap_seconds_tenth_of_the_rays']:.3f} / {rec['dufomap_seconds_all_the_rays']:.3f}",
         f"x{rec['ir_seconds_all_the_rays'] / rec['ir_seconds_tenth_of_the_rays']:.1f} ours, "
         f"x{rec['dufomap_seconds_all_the_rays'] / rec['dufomap_seconds_tenth_of_the_rays']:.1f} DUFOMap's "
         f"for x10 rays"],
        [f"IR rays/s, 2 threads ({r})", f"{rec['ir_rays_per_s_2_threads']:,.0f}",
         f"1 thread {rec['ir_rays_per_s']:,.0f}",
         f"x{rec['ir_rays_per_s_2_threads'] / rec['ir_rays_per_s']:.2f} (target x1.7); CPU-bound "
         f"x{rec['ir_2_threads_cpu_bound_ratio']:.2f}, load {os.getloadavg()[0]:.1f}"],
        [f"IR rays/s, a robot's clouds ({r})", f"{rec['ir_clouds_rays_per_s']:,.0f}",
         f"DUFOMap {rec['dufomap_clouds_rays_per_s']:,.0f}, OctoMap {rec['octomap_clouds_rays_per_s']:,.0f}",
         f"x{rec['ir_vs_dufomap_ratio_clouds']:.2f} DUFOMap (target x1.5), x{rec['ir_vs_octomap_ratio_clouds']:.1f} "
         f"OctoMap; 2 threads x{rec['ir_2_threads_vs_dufomap_ratio_clouds']:.2f} (DUFOMap's 2 threads "
         f"{rec['dufomap_clouds_rays_per_s_2_threads']:,.0f})"],
        [f"our occupied voxels the peer calls occupied ({r})", f"DUFOMap {rec['dufomap_agreement']:.1%}",
         f"OctoMap {rec['octomap_agreement']:.1%}", f"clouds: DUFOMap {rec['dufomap_agreement_clouds']:.1%}"],
        [f"probability_at points/s ({r})", f"{rec['query_points_per_s']:,.0f}",
         f"OctoMap {rec['octomap_query_points_per_s']:,.0f}", f"x{rec['query_vs_octomap_ratio']:.1f} (target x5)"],
        [f"cast_ray rays/s ({r})", f"{rec['castray_rays_per_s']:,.0f}",
         f"OctoMap {rec['octomap_castray_rays_per_s']:,.0f}",
         f"x{rec['castray_vs_octomap_ratio']:.1f} (target x5); hits: ours {rec['castray_hit_share']:.0%}, "
         f"OctoMap {rec['octomap_castray_hit_share']:.0%}"],
    ]  # fmt: skip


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
        for threads in (1, 2):
            VoxelMap(0.05, method, threads=threads).insert_readings(IR, ir_poses[:100], dist[:100])
            VoxelMap(0.05, method, threads=threads).insert_readings(SONAR, scan[:100], scan_dist[:100])

    records: list[dict[str, Any]] = []
    rows: list[list[str]] = []
    for res in RESOLUTIONS:
        rep = 1 if res < 0.02 else repeats
        rec: dict[str, Any] = {"resolution_m": res, "ir_rays": n_rays, "sonar_readings": len(scan)}
        for method in METHODS:
            cpu: dict[int, list[float]] = {1: [], 2: []}

            def ir_build(
                method: str = method, res: float = res, threads: int = 1, cpu: dict[int, list[float]] = cpu
            ) -> tuple[int, VoxelMap]:
                m = VoxelMap(res, method, threads=threads)
                p0, c0 = time.process_time(), time.thread_time()
                st = m.insert_readings(IR, ir_poses, dist)
                main = time.thread_time() - c0
                # The busiest thread's CPU time: this one's, or the helper's (the process's less this one's).
                cpu[threads].append(max(main, time.process_time() - p0 - main))
                return st.voxel_updates, m

            t, (updates, ir_map) = _median_time(ir_build, rep)
            rec[f"ir_{method}_rays_per_s"] = n_rays / t
            rec[f"ir_{method}_voxel_updates_per_s"] = updates / t
            rec["ir_voxels"] = len(ir_map)
            if method == "logodds":
                t2, (_, ir_map2) = _median_time(lambda ir_build=ir_build: ir_build(threads=2), rep)
                rec["ir_rays_per_s_2_threads"] = n_rays / t2
                # What two free cores would give: one thread's CPU time over the busiest thread's of two. On a
                # machine shared with other work the wall-clock ratio above says more about the others' load.
                rec["ir_2_threads_cpu_bound_ratio"] = statistics.median(cpu[1]) / statistics.median(cpu[2])
                if ir_map2 != ir_map:  # pragma: no cover - the tests pin it; a bench that measured a wrong map lies
                    raise AssertionError("the 2-thread map differs from the 1-thread map")
                logodds_map = ir_map

            def sonar_build(method: str = method, res: float = res, threads: int = 1) -> tuple[int, VoxelMap]:
                m = VoxelMap(res, method, threads=threads)
                return m.insert_readings(SONAR, scan, scan_dist).voxel_updates, m

            # A scan takes a fraction of a second: more repeats, so that the median stands on this noisy machine.
            sonar_rep = 1 if quick else 7
            t, (updates, m) = _median_time(sonar_build, sonar_rep)
            rec[f"sonar_{method}_cones_per_s"] = len(scan) / t
            rec[f"sonar_{method}_voxel_updates_per_s"] = updates / t
            t_steady, st = _median_time(lambda m=m: m.insert_readings(SONAR, scan, scan_dist), sonar_rep)
            rec[f"sonar_{method}_steady_voxel_updates_per_s"] = st.voxel_updates / t_steady
            if method == "bayes":
                t2, _ = _median_time(lambda sonar_build=sonar_build: sonar_build(threads=2), sonar_rep)
                rec["sonar_voxel_updates_per_s_2_threads"] = updates / t2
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
        rec["sonar_steady_voxel_updates_per_s"] = rec["sonar_bayes_steady_voxel_updates_per_s"]
        _peers(res, rep, quick, rec, logodds_map, origin, dirs, dist)
        ours = _memory_child("ours", res, n_rays)
        octo = _memory_child("octomap", res, n_rays)
        duf = _memory_child("dufomap", res, n_rays)
        rec["bytes_per_voxel"] = ours["rss_bytes_per_voxel"]
        rec["bytes_per_voxel_own_count"] = ours["own_bytes_per_voxel"]
        rec["octomap_rss_bytes_per_voxel"] = octo["rss_bytes_per_voxel"]
        rec["octomap_own_bytes_per_voxel"] = octo["own_bytes_per_voxel"]
        rec["dufomap_rss_bytes"] = duf["rss_bytes"]
        rec["dufomap_rss_bytes_per_our_voxel"] = duf["rss_bytes"] / ours["voxels"]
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
               f"{rec[f'sonar_{mth}_cones_per_s']:,.0f} cones/s (target 50 M / steady 60 M upd/s at 0.02 m)"]
              for mth in METHODS],
            [f"sonar voxel updates/s, bayes, 2 threads ({r})",
             f"{rec['sonar_voxel_updates_per_s_2_threads'] / 1e6:.1f} M",
             f"1 thread {rec['sonar_voxel_updates_per_s'] / 1e6:.1f} M",
             f"x{rec['sonar_voxel_updates_per_s_2_threads'] / rec['sonar_voxel_updates_per_s']:.2f}"],
            *_peer_rows(rec, r),
            [f"bytes per voxel, RSS ({r})", f"{rec['bytes_per_voxel']:.1f}",
             f"OctoMap {rec['octomap_rss_bytes_per_voxel']:.1f} (own count {rec['octomap_own_bytes_per_voxel']:.1f})",
             f"own count {rec['bytes_per_voxel_own_count']:.1f} (target <= 8); DUFOMap "
             f"{rec['dufomap_rss_bytes_per_our_voxel']:.1f} per voxel of ours"],
        ]  # fmt: skip
    return {"rows": rows, "data": {"records": records, "quick": quick}}
