"""``rescuemap sweep``: a factorial of mapping runs on the Dask engine, resumable, with its report."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from rescuemap.atomic import check_output
from rescuemap.experiment.engine import Engine, EngineConfig, default_workers
from rescuemap.experiment.sweep.config import SweepConfig, load_sweep_config, sweep_toml
from rescuemap.experiment.sweep.plan import plan
from rescuemap.experiment.sweep.records import SweepFolder
from rescuemap.experiment.sweep.report import write_sweep_report
from rescuemap.experiment.sweep.run import estimate, run_sweep

from ._common import engine_args, engine_config, note_dashboard, task_bar

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a factorial of mapping runs (arenas, seeds, positions, noise, sensors, methods) on Dask",
        description="Run every combination of the axes of a sweep's configuration (see --default-config): one "
        "task per scene, noise draw and variant, each writing its record under DIR/records/, then DIR/sweep.json "
        "and the report DIR/sweep.html and DIR/sweep.md. Runs on local workers, or on a Dask cluster with "
        "--scheduler (DIR must then be a folder the workers share).",
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--config", metavar="FILE", help="the sweep's TOML configuration")
    what.add_argument(
        "--default-config",
        action="store_true",
        help="print the default sweep (about 10 minutes on a 2-core laptop) and exit",
    )
    p.add_argument("--out", metavar="DIR", help="folder for the records, sweep.json and the report")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    engine_args(p)
    p.add_argument("--resume", action="store_true", help="go on with an interrupted sweep in DIR")
    p.add_argument(
        "--dry-run", action="store_true", help="print the task count and an estimated time (a short calibration)"
    )
    p.add_argument("--no-report", action="store_true", help="write sweep.json only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep, parser=p)


def _sweep(args: argparse.Namespace) -> int:
    if args.default_config:
        sys.stdout.write(sweep_toml())
        return 0
    sweep = load_sweep_config(args.config)
    engine = engine_config(args)
    if args.dry_run:
        return _dry_run(args, sweep, engine)
    if args.out is None:
        args.parser.error("--out DIR is needed to run a sweep (or --dry-run to see what it costs)")
    # An existing folder is the sweep's own business (--resume, or a refusal naming it).
    out = check_output(args.out, force=True, folder=True)
    note_dashboard(engine)
    t0 = time.perf_counter()
    with task_bar("tasks", "task", disable=args.no_progress) as on_progress:
        results = run_sweep(sweep, out, resume=args.resume, progress=on_progress, engine=engine)
    elapsed = time.perf_counter() - t0
    workers = f"{results.workers} worker{'s' if results.workers != 1 else ''}"
    print(f"{len(results.records)} tasks in {elapsed:.1f} s on {workers}: {out / 'sweep.json'}")
    if not args.no_report:
        path = write_sweep_report(out, results)
        print(f"report: {path} and {out / 'sweep.md'}")
    return 0


def _dry_run(args: argparse.Namespace, sweep: SweepConfig, engine: EngineConfig) -> int:
    done = len(SweepFolder(Path(args.out)).finished(plan(sweep))) if args.out and args.resume else 0
    if engine.scheduler is not None:
        with Engine(engine) as e:
            workers = e.workers
        where = f"the {workers} workers of the cluster at {engine.scheduler}"
    else:
        workers = engine.workers or default_workers()
        where = f"{workers} local workers"
    print("calibrating on this machine (one scene on a coarser raster) ...", file=sys.stderr)
    est = estimate(sweep, max(1, workers), done=done)
    print(
        f"{est.tasks} tasks: {est.scenes} scenes × {est.draws} noise draws × {est.variants} variants "
        f"({est.scenes} scan{'s' if est.scenes != 1 else ''}, {est.truths} truth{'s' if est.truths != 1 else ''})"
        f"{f'; {done} done, {est.todo} left' if done else ''}"
    )
    print(
        f"estimated {est.wall_s / 60:.1f} min on {where} ({est.work_s / 60:.1f} worker-minutes: a scan "
        f"{est.scan_s:.1f} s, a truth {est.truth_s:.1f} s, a task {est.task_s:.2f} s on average; calibrated in "
        f"{est.calibration_s:.1f} s here)"
    )
    if workers == 0:
        print("rescuemap: note: the cluster has no workers yet", file=sys.stderr)
    return 0
