"""The simulator: a full raster scan from one position, sonar rays per second, physics steps per second.

The scan is the issue's target: pan and tilt over +-90 degrees in 73 x 73 = 5329 PTZ poses (a step of pi/72,
about half the sonar beam), serpentine (each row runs back the way the last one came), with servo settling
and both sensors read at every pose; the budget is 30 s on the 2-core machine.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from rescuemap.sim import MujocoBackend, SimConfig

NAME = "sim"
BUDGET_S = 30.0
N_ANGLES = 73


def _scan(backend: MujocoBackend) -> tuple[float, float, int]:
    angles = np.linspace(-np.pi / 2, np.pi / 2, N_ANGLES)
    backend.place("1")
    t_sim0 = backend.time()
    t0 = time.perf_counter()
    n = 0
    for i, tilt in enumerate(angles):
        for pan in angles if i % 2 == 0 else angles[::-1]:
            backend.set_ptz(float(pan), float(tilt))
            backend.settle()
            backend.read_sonar()
            backend.read_ir()
            n += 1
    return time.perf_counter() - t0, backend.time() - t_sim0, n


def _rays(backend: MujocoBackend, calls: int) -> dict[str, float]:
    """Sonar rays per second: the backend's 161-ray mj_multiRay calls vs the same rays one mj_ray each."""
    rng = np.random.default_rng(0)
    backend.place("1")
    poses = rng.uniform(-np.pi / 2, np.pi / 2, (20, 2))
    sonar = backend.sonar_rangefinder
    m, d = backend.model, backend.data
    multi, single = [], []
    geomid = np.zeros(1, dtype=np.int32)
    for pan, tilt in poses:
        backend.set_ptz(float(pan), float(tilt))
        backend.settle()
        backend.pose()
        t0 = time.perf_counter()
        for _ in range(calls):
            sonar.cast()
        multi.append(calls * sonar.n_rays / (time.perf_counter() - t0))
        pnt, R = sonar.origin_and_axes()
        dirs = sonar.directions @ R.T
        t0 = time.perf_counter()
        for _ in range(max(1, calls // 10)):
            for v in dirs:
                mujoco.mj_ray(m, d, pnt, v, sonar.geomgroup, 1, -1, geomid)
        single.append(max(1, calls // 10) * sonar.n_rays / (time.perf_counter() - t0))
    # Thousands of rays from one origin in one call (the best case of mj_multiRay).
    pnt, R = sonar.origin_and_axes()
    n_big = 20000
    v = rng.normal(size=(n_big, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    vec, dist, gid = v.ravel().copy(), np.zeros(n_big), np.zeros(n_big, dtype=np.int32)
    t0 = time.perf_counter()
    for _ in range(5):
        mujoco.mj_multiRay(m, d, pnt, vec, sonar.geomgroup, 1, -1, gid, dist, None, n_big, 5.0)
    big = 5 * n_big / (time.perf_counter() - t0)
    return {"multi": statistics.median(multi), "single": statistics.median(single), "big": big}


def _steps_per_s(backend: MujocoBackend, n: int) -> float:
    backend.place("1")
    backend.drive(0.0, 0.0)
    t0 = time.perf_counter()
    backend.step(n * backend.config.timestep_s)
    return n / (time.perf_counter() - t0)


def _true_geometry(arena: Any, n_points: int) -> dict[str, float]:
    """Sampling the true surface at 2 cm, and exact surface distances vs a k-d tree on 2 cm samples."""
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    samples = arena.sample_surface(0.02, rng)
    t_sample = time.perf_counter() - t0
    lo, hi = arena.bounds()
    near = samples[rng.choice(len(samples), n_points)] + rng.normal(0.0, 0.05, (n_points, 3))
    far = rng.uniform(lo, hi, (n_points, 3))
    queries = np.vstack((near, far))
    arena.surface_distance(queries[:10])  # builds the pruning index once
    t0 = time.perf_counter()
    arena.surface_distance(queries)
    t_exact = time.perf_counter() - t0
    tree = cKDTree(samples)
    t0 = time.perf_counter()
    tree.query(queries)
    t_tree = time.perf_counter() - t0
    return {
        "samples": len(samples),
        "sample_s": t_sample,
        "exact_pps": len(queries) / t_exact,
        "tree_pps": len(queries) / t_tree,
    }


def run(quick: bool) -> dict[str, Any]:
    backend = MujocoBackend("yellow", config=SimConfig(noise_seed=0))
    repeats = 1 if quick else 3
    scans = [_scan(backend) for _ in range(repeats)]
    wall = statistics.median(s[0] for s in scans)
    sim_s, poses = scans[0][1], scans[0][2]
    rays = _rays(backend, 50 if quick else 200)
    steps = _steps_per_s(backend, 5000 if quick else 20000)
    n_rays = backend.sonar_rangefinder.n_rays
    geo = _true_geometry(backend.arena, 20000 if quick else 100000)
    rows = [
        [
            f"full scan, {poses} PTZ poses, settle + sonar + IR (s)",
            f"{wall:.1f}",
            f"budget {BUDGET_S:.0f}",
            f"{BUDGET_S / wall:.1f}x under budget" if wall < BUDGET_S else "OVER BUDGET",
        ],
        [
            "  PTZ poses per second",
            f"{poses / wall:.0f}",
            "-",
            f"simulated {sim_s:.0f} s ({sim_s / poses * 1e3:.0f} ms/pose)",
        ],
        [
            f"sonar rays/s, mj_multiRay, {n_rays} rays per call",
            f"{rays['multi'] / 1e6:.2f} M",
            f"{rays['single'] / 1e6:.2f} M (mj_ray each)",
            f"{rays['multi'] / rays['single']:.1f}x",
        ],
        [
            "rays/s, mj_multiRay, 20000 rays per call",
            f"{rays['big'] / 1e6:.2f} M",
            "-",
            "best case, one origin",
        ],
        [
            "physics steps/s (robot in the yellow arena, 2 ms)",
            f"{steps:.0f}",
            "-",
            f"{steps * backend.config.timestep_s:.0f}x real time",
        ],
        ["yellow true surface sampled at 2 cm (s)", f"{geo['sample_s']:.2f}", "-", f"{geo['samples']} points"],
        [
            "exact surface_distance, points/s",
            f"{geo['exact_pps'] / 1e3:.0f} k",
            f"{geo['tree_pps'] / 1e3:.0f} k (k-d tree query, 2 cm)",
            f"{geo['exact_pps'] / geo['tree_pps']:.2f}x",
        ],
    ]
    data = {
        "scan_seconds": round(wall, 3),
        "scan_seconds_all": [round(s[0], 3) for s in scans],
        "scan_poses": poses,
        "scan_sim_seconds": round(sim_s, 3),
        "budget_seconds": BUDGET_S,
        "sonar_rays_per_call": n_rays,
        "sonar_rays_per_second_multiray": round(rays["multi"]),
        "sonar_rays_per_second_single_ray": round(rays["single"]),
        "rays_per_second_20000_per_call": round(rays["big"]),
        "physics_steps_per_second": round(steps),
        "surface_samples_2cm": geo["samples"],
        "surface_sampling_seconds_2cm": round(geo["sample_s"], 3),
        "surface_distance_points_per_second": round(geo["exact_pps"]),
        "kdtree_distance_points_per_second": round(geo["tree_pps"]),
    }
    return {"rows": rows, "data": data}
