"""The experiment end to end: ``rescuemap experiment`` wall time, full and ``--quick``, against the simulation.

The issue's budgets on the 2-core machine: the full experiment (3 positions x 3 sensors x 3 methods, ideal
and noisy, 0.02 m, plus the two extra variants) under 5 minutes, ``--quick`` under 1 minute. The baseline,
measured in the same run, is the simulation alone: the same rasters scanned from the three positions, one
after the other, with nothing fused (what any mapping on top of the simulator costs at least). The report
(figures, the embedded CPU section) is not timed here; ``make demo`` adds about 20 s for it.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from rescuemap.experiment import run_experiment, scan_position
from rescuemap.experiment_config import ExperimentConfig

NAME = "experiment"
BUDGET_FULL_S = 300.0
BUDGET_QUICK_S = 60.0


def _experiment_s(config: ExperimentConfig) -> tuple[float, int]:
    with tempfile.TemporaryDirectory(prefix="rescuemap-bench-") as d:
        t0 = time.perf_counter()
        results = run_experiment(config, Path(d) / "run")
        return time.perf_counter() - t0, len(results["runs"]) + len(results["variants"])


def _simulation_s(config: ExperimentConfig) -> float:
    t0 = time.perf_counter()
    for p in config.positions:
        scan_position(config, p)
    return time.perf_counter() - t0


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
    q = [_experiment_s(small) for _ in range(repeats)]
    q_wall = statistics.median(t for t, _ in q)
    q_sim = statistics.median(_simulation_s(small) for _ in range(repeats))
    rows = _rows("--quick", q_wall, q_sim, BUDGET_QUICK_S, q[0][1])
    data: dict[str, Any] = {"quick_s": q_wall, "quick_simulation_s": q_sim, "quick_repeats": repeats}
    if not quick:
        f_wall, f_runs = _experiment_s(full)
        f_sim = _simulation_s(full)
        rows += _rows("full", f_wall, f_sim, BUDGET_FULL_S, f_runs)
        data.update({"full_s": f_wall, "full_simulation_s": f_sim})
    else:
        rows.append(["full experiment", "-", f"budget {BUDGET_FULL_S:.0f}", "skipped in quick mode"])
    return {"rows": rows, "data": data}
