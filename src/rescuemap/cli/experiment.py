"""``rescuemap experiment``, ``rescuemap evaluate`` and ``rescuemap config``: the thesis's experiment end to end."""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, MapConfig, default_toml, load_config
from rescuemap.experiment.evaluate import map_counts, thesis_statistics, truth_metrics
from rescuemap.experiment.report import write_report
from rescuemap.experiment.runner import run_experiment
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.work import arena_box
from rescuemap.mapping.voxelmap import VoxelMap

from ._common import engine_args, engine_config, note_dashboard, print_json, task_bar

__all__ = ["register", "run_cli_experiment"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run the thesis's experiment: 3 positions x 3 sensors x 3 methods, ideal and noisy, with a report",
        description="Scan each position of the arena, build reference (ideal) and test (noisy) maps for each "
        "sensor and fusion method, evaluate them (thesis statistics, true geometry) and write "
        "DIR/results.json, DIR/report.html and DIR/report.md.",
    )
    _experiment_args(p)
    p.set_defaults(func=_experiment)

    e = subparsers.add_parser(
        "evaluate",
        help="evaluate saved maps: against a reference map and/or the arena's true geometry",
        description="Print the thesis statistics of MAP against --reference, the true-geometry metrics against "
        "--truth ARENA and the map's counts, as JSON.",
    )
    e.add_argument("map", metavar="MAP", help="a rescuemap map file (.npz)")
    e.add_argument("--reference", metavar="MAP2", help="the reference map (ideal sensors)")
    e.add_argument("--truth", metavar="ARENA", help="an arena name (yellow, orange, red)")
    e.add_argument("--arena-seed", type=int, default=None, help="the arena's seed (default: the map's, or 0)")
    e.add_argument("--threshold", type=float, default=0.5, help="P above it is occupied (default 0.5)")
    e.add_argument("--tolerance-voxels", type=int, default=1, help="a voxel this close is right (default 1)")
    e.set_defaults(func=_evaluate)

    c = subparsers.add_parser(
        "config",
        help="print the experiment configuration (TOML), each value marked as the thesis's or ours",
        description="Print the default experiment configuration, or check and print a configuration file.",
    )
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--default", action="store_true", help="print the defaults")
    g.add_argument("--check", metavar="FILE", help="validate FILE and print it with the defaults filled in")
    c.set_defaults(func=_config)


def _experiment_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="a TOML configuration (see 'rescuemap config --default')")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the maps, results and report")
    p.add_argument("--quick", action="store_true", help="a smaller run: 4x coarser raster, 0.04 m voxels")
    p.add_argument("--resume", action="store_true", help="go on with an interrupted experiment in DIR")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the configuration's)")
    engine_args(p)
    p.add_argument("--no-report", action="store_true", help="write results.json only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _load(args: argparse.Namespace) -> ExperimentConfig:
    config = load_config(args.config) if args.config else ExperimentConfig()
    if args.quick:
        config = config.quick()
    if args.workers is not None:
        if not (1 <= args.workers <= 64):
            raise ConfigError(f"--workers must be within [1, 64], got {args.workers}")
        config = replace(config, workers=args.workers)
    return config


def run_cli_experiment(args: argparse.Namespace) -> int:
    """Run the experiment as the options in ``args`` say, with a progress bar; print where the report is."""
    config = _load(args)
    out = Path(args.out)
    engine = engine_config(args, default_workers=config.workers)
    note_dashboard(engine)
    t0 = time.perf_counter()
    with task_bar("readings", "reading", disable=args.no_progress) as on_progress:
        results = run_experiment(config, out, resume=args.resume, progress=on_progress, engine=engine)
    elapsed = time.perf_counter() - t0
    print(f"{len(results.runs)} runs (+{len(results.variants)} variants) in {elapsed:.1f} s: {out / 'results.json'}")
    if not args.no_report:
        path = write_report(out, results, config)
        print(f"report: {path} and {out / 'report.md'}")
    return 0


def _experiment(args: argparse.Namespace) -> int:
    return run_cli_experiment(args)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def _evaluate(args: argparse.Namespace) -> int:
    m = VoxelMap.load(args.map)
    out: dict[str, Any] = {"map": args.map, **map_counts(m).to_dict()}
    if "readings" in m.metadata:
        out["readings"] = m.metadata["readings"]
    if args.reference:
        ref = VoxelMap.load(args.reference)
        out["reference"] = args.reference
        out.update(thesis_statistics(m, ref).to_dict())
    if args.truth:
        from rescuemap.arenas import get_arena

        seed = args.arena_seed if args.arena_seed is not None else int(m.metadata.get("arena_seed", 0))
        arena = get_arena(args.truth, seed)
        bounds = m.bounds_m or arena_box(arena, MapConfig().margin_m)  # the experiment's maps' box
        truth = Truth.from_arena(arena, m.resolution_m, bounds)
        tm = truth_metrics(m, truth, threshold=args.threshold, tolerance_voxels=args.tolerance_voxels)
        out["truth"] = {"arena": args.truth, "seed": seed}
        out.update(tm.to_dict())
    if not args.reference and not args.truth:
        print("rescuemap: note: give --reference and/or --truth for more than counts", file=sys.stderr)
    print_json(_finite(out))
    return 0


def _config(args: argparse.Namespace) -> int:
    config = load_config(args.check) if args.check else ExperimentConfig()
    sys.stdout.write(default_toml(config))
    return 0
