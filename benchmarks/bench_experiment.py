"""The experiment end to end: ``rescuemap experiment`` wall time, full and ``--quick``, against the simulation.

The issue's budgets on the 2-core machine: the full experiment (3 positions x 3 sensors x 3 methods, ideal
and noisy, 0.02 m, plus the two extra variants) under 5 minutes, ``--quick`` under 1 minute. The baseline,
measured in the same run, is the simulation alone: the same rasters scanned from the three positions, one
after the other, with nothing fused (what any mapping on top of the simulator costs at least). The report
(figures, the embedded CPU section) is not timed here; ``make demo`` adds about 20 s for it.

The truth (the arena's true surface voxels and their distance grid, ``Truth.from_arena``) is the longest
serial step of the experiment, so it has rows of its own at the experiment's resolution: ours against the
way it was built before (every surface sample tested against every solid's box, ``np.unique`` over index
rows, scipy's ``distance_transform_edt``), measured in the same run; the two give the same surface voxels and
the same distances (``tests/experiment/test_truth_grid.py``). The compiled distance transform is warmed up
first (numba caches it on disk, so only the very first run after an install compiles it).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
from scipy import ndimage

import rescuemap.arenas.arena as arena_module
from rescuemap.arenas import Arena, get_arena
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.runner import run_experiment
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.work import map_bounds, scan_position
from rescuemap.geometry.grid import indices_of, pack_keys

NAME = "experiment"
BUDGET_FULL_S = 300.0
BUDGET_QUICK_S = 60.0


def _experiment_s(config: ExperimentConfig) -> tuple[float, int]:
    with tempfile.TemporaryDirectory(prefix="rescuemap-bench-") as d:
        t0 = time.perf_counter()
        results = run_experiment(config, Path(d) / "run")
        return time.perf_counter() - t0, len(results.records)


def _simulation_s(config: ExperimentConfig) -> float:
    t0 = time.perf_counter()
    for p in config.positions:
        scan_position(config, p)
    return time.perf_counter() - t0


def _truth_as_before(arena: Arena, res: float, bounds: tuple[tuple[float, ...], tuple[float, ...]]) -> Truth:
    """``Truth.from_arena`` as it was before the truth was made fast (the baseline)."""
    with mock.patch.object(arena_module, "_BUCKET_MIN_POINTS", sys.maxsize):  # every sample against every box
        pts, normals, _ = arena.sample_surface_with_normals(res / 2, np.random.default_rng(0))
    pts = pts - normals * (res / 20)
    lo_i = indices_of(np.asarray(bounds[0]), res)[0]
    hi_i = indices_of(np.asarray(bounds[1]), res)[0]
    shape = tuple(int(v) for v in hi_i - lo_i + 1)
    idx = indices_of(pts, res) - lo_i
    idx = np.unique(idx[np.all((idx >= 0) & (idx < np.array(shape)), axis=1)], axis=0)
    grid = np.ones(shape, dtype=bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = False
    dist = ndimage.distance_transform_edt(grid, sampling=res).astype(np.float32)
    return Truth(arena.name, arena.seed, res, lo_i, np.sort(pack_keys(idx + lo_i)), dist)


def truth_rows(config: ExperimentConfig, repeats: int) -> tuple[list[list[str]], dict[str, Any]]:
    """Rows and data of the truth's build time at ``config``'s resolution: ours (median of ``repeats``)
    against the old way (once: it is the slow one, and its spread does not change the ratio)."""
    arena = get_arena(config.arena, config.arena_seed)
    res, bounds = config.map.resolution_m, map_bounds(config)
    Truth.from_arena(arena, 0.1, bounds)  # compiles (or loads) the distance transform
    times, truth = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        truth = Truth.from_arena(arena, res, bounds)
        times.append(time.perf_counter() - t0)
    ours = statistics.median(times)
    t0 = time.perf_counter()
    old = _truth_as_before(arena, res, bounds)
    before = time.perf_counter() - t0
    assert truth is not None
    same = bool(np.array_equal(truth.surface_keys, old.surface_keys))
    err = float(np.max(np.abs(truth.distance_m.astype(np.float64) - old.distance_m)))
    rows = [
        [
            f"truth of {config.arena} at {res} m, {truth.surface_keys.size} surface voxels (s)",
            f"{ours:.2f}",
            f"{before:.2f} (before)",
            f"{before / ours:.1f}x faster; keys {'equal' if same else 'DIFFER'}, max |dd| {err:.1g} m",
        ]
    ]
    data = {"truth_s": ours, "truth_before_s": before, "truth_keys_equal": same, "truth_max_distance_diff_m": err}
    return rows, data


def _rows(label: str, wall: float, sim: float, budget: float, runs: int) -> list[list[str]]:
    return [
        [
            f"{label} experiment, {runs} runs (s)",
            f"{wall:.1f}",
            f"budget {budget:.0f}",
            f"{budget / wall:.1f}x under budget" if wall < budget else "OVER BUDGET",
        ],
        [f"  {label} simulation alone, 3 positions (s)", f"{sim:.1f}", "-", f"experiment = {wall / sim:.1f}x it"],
    ]


def run(quick: bool) -> dict[str, Any]:
    full = ExperimentConfig()
    small = full.quick()
    repeats = 1 if quick else 3
    t_rows, t_data = truth_rows(full, repeats)
    q = [_experiment_s(small) for _ in range(repeats)]
    q_wall = statistics.median(t for t, _ in q)
    q_sim = statistics.median(_simulation_s(small) for _ in range(repeats))
    rows = t_rows + _rows("--quick", q_wall, q_sim, BUDGET_QUICK_S, q[0][1])
    data: dict[str, Any] = {"quick_s": q_wall, "quick_simulation_s": q_sim, "quick_repeats": repeats, **t_data}
    if not quick:
        f_wall, f_runs = _experiment_s(full)
        f_sim = _simulation_s(full)
        rows += _rows("full", f_wall, f_sim, BUDGET_FULL_S, f_runs)
        data.update({"full_s": f_wall, "full_simulation_s": f_sim})
    else:
        rows.append(["full experiment", "-", f"budget {BUDGET_FULL_S:.0f}", "skipped in quick mode"])
    return {"rows": rows, "data": data}
