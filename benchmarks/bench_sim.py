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


def run(quick: bool) -> dict[str, Any]:
    backend = MujocoBackend("yellow", config=SimConfig(noise_seed=0))
    repeats = 1 if quick else 3
    scans = [_scan(backend) for _ in range(repeats)]
    wall = statistics.median(s[0] for s in scans)
    sim_s, poses = scans[0][1], scans[0][2]
    rays = _rays(backend, 50 if quick else 200)
    steps = _steps_per_s(backend, 5000 if quick else 20000)
    n_rays = backend.sonar_rangefinder.n_rays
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
    }
    return {"rows": rows, "data": data}
