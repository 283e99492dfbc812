"""The full experiment's time budget from CPU time: every kind of run timed in one process, summed over the plan.

On a shared machine the wall clock of ``make demo`` says little about an idle one, but the CPU seconds of its work
do: this tool scans one position at full size (or ``--quick``), builds its truth and visibility, then runs every
kind of run of that position (sensor x variant) twice, noise seed 0 (which builds the cell's reference map and
the test map's counts too) and seed 1 (which reads the reference), each timed with ``time.process_time`` and
split into the phases of :func:`rescuemap.experiment.work.run_one` (building maps, judging them against the
truth, the comparisons with the reference, files). It then sums over the plan as if every position cost what
this one does, and predicts the wall time on ``--cores`` free cores as (CPU s of the runs, the scans, their
visibility and the truth) / cores, plus the report (serial, ``--report-s``)::

    python tools/experiment_budget.py [--quick] [--position 1] [--cores 2] [--report-s 60] [--only both/bayes ...]

Numba runs with one thread, as in the engine's workers; one untimed run per sensor comes first (``--cold``: none),
so that numba's compiles or cache loads are not counted in the first kind of run. The other positions' scans
are taken to cost what this one's does. Writes its maps to a temporary folder, removed at the end.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: as a worker of the engine runs

import rescuemap.experiment.work as work
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.folder import ExperimentFolder
from rescuemap.experiment.plan import RunKey, cells, plan
from rescuemap.mapping.voxelmap import VoxelMap

#: The phases of a run timed apart: the functions run_one calls, by their names in rescuemap.experiment.work.
PHASES = ("seeded_scan", "build_map", "truth_metrics", "thesis_by_prior", "thesis_statistics", "kl_maps",
          "readings_per_voxel", "map_counts")  # fmt: skip


class Clock:
    """CPU seconds by (kind of run, seed 0 or later, phase)."""

    def __init__(self) -> None:
        self.seconds: collections.defaultdict[tuple[str, bool, str], float] = collections.defaultdict(float)
        self.now: tuple[str, bool] | None = None

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                if self.now is not None:
                    self.seconds[(*self.now, name)] += time.process_time() - t0

        return timed


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the --quick experiment (2 noise seeds)")
    ap.add_argument("--position", default=None, help="the position to scan (default: the first)")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--report-s", type=float, default=60.0, help="the report's seconds (serial), added")
    ap.add_argument("--only", nargs="*", default=[], help="kinds of run to time (sensor/variant), default all")
    ap.add_argument("--cold", action="store_true", help="no untimed warm-up run per sensor (numba's compiles)")
    args = ap.parse_args(argv)
    config = ExperimentConfig()
    if args.quick:
        config = config.quick()
    position = args.position or config.positions[0]
    clock = Clock()
    for name in PHASES:
        setattr(work, name, clock.wrap(name, getattr(work, name)))
    VoxelMap.save = clock.wrap("save", VoxelMap.save)  # type: ignore[method-assign]
    VoxelMap.load = classmethod(clock.wrap("load", VoxelMap.load.__func__))  # type: ignore[assignment,method-assign,attr-defined]

    t0 = time.process_time()
    truth = work.make_truth(config)
    t_truth = time.process_time() - t0
    t0 = time.process_time()
    scan = work.scan_position(config, position)
    t_scan = time.process_time() - t0
    t0 = time.process_time()
    vis = work.make_visibility(config, scan, truth)
    t_vis = time.process_time() - t0
    print(f"truth {t_truth:.2f} CPU s, scan {t_scan:.2f}, visibility {t_vis:.2f}", flush=True)

    runs: dict[str, dict[bool, float]] = {}
    with tempfile.TemporaryDirectory(prefix="rescuemap-budget-") as d:
        if not args.cold:
            # One untimed run of each sensor first: numba compiles a kernel (or loads it from its disk cache) the
            # first time it is called, which a worker of a long experiment pays once, not in every kind of run.
            warm = ExperimentFolder(Path(d) / "warm")
            warm.create()
            for sensor in config.sensors:
                key = next(k for k in cells(config) if k.position == position and k.sensor == sensor)
                for seed in (0, 1):
                    work.run_one(config, replace(key, seed=seed), scan, truth, vis, warm)
        folder = ExperimentFolder(Path(d) / "timed")
        folder.create()
        for key in cells(config):
            kind = f"{key.sensor}/{key.variant}"
            if key.position != position or (args.only and kind not in args.only):
                continue
            runs[kind] = {}
            for later in (False, True):
                clock.now = (kind, later)
                t0 = time.process_time()
                work.run_one(config, replace(key, seed=int(later)), scan, truth, vis, folder)
                runs[kind][later] = time.process_time() - t0
                clock.now = None
            phases = {f"{n}{'@1' if s else '@0'}": round(v, 2) for (k, s, n), v in clock.seconds.items() if k == kind}
            print(f"{kind}: seed 0 {runs[kind][False]:.2f} CPU s, seed 1 {runs[kind][True]:.2f}; {phases}", flush=True)

    count: collections.Counter[tuple[str, bool]] = collections.Counter()
    keys: list[RunKey] = [k for k in plan(config) if k.position == position]
    for k in keys:
        count[(f"{k.sensor}/{k.variant}", k.seed > 0)] += 1
    one = sum(runs[kind][later] * n for (kind, later), n in count.items() if kind in runs)
    by_phase: collections.defaultdict[str, float] = collections.defaultdict(float)
    for (kind, later, name), v in clock.seconds.items():
        by_phase[name] += v * count[(kind, later)]
    positions = len(config.positions) * config.arena_seeds
    runs_s = one * positions
    rest = t_truth * config.arena_seeds + (t_scan + t_vis) * positions
    print(f"runs of position {position}: {one:.1f} CPU s ({sum(count.values())} runs of the plan)")
    print("  by phase: " + ", ".join(f"{n} {v:.1f}" for n, v in sorted(by_phase.items(), key=lambda x: -x[1])))
    print(f"the plan's {len(plan(config))} runs: about {runs_s:.0f} CPU s; truth, scans and visibility {rest:.0f}")
    wall = (runs_s + rest) / args.cores + args.report_s
    print(f"predicted wall time on {args.cores} free cores: {wall:.0f} s ({wall / 60:.1f} min), report included")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
