"""``rescuemap experiment``, ``rescuemap evaluate`` and ``rescuemap config``: the thesis's experiment end to end."""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rescuemap.atomic import check_output
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, MapConfig, default_toml, load_config
from rescuemap.experiment.evaluate import kl_maps, map_counts, map_sensor, thesis_statistics, truth_metrics
from rescuemap.experiment.report import write_report
from rescuemap.experiment.runner import run_experiment
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.work import arena_box
from rescuemap.mapping.presets import map_threshold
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
        help="evaluate a saved map: against the arena's true geometry and what could be seen, and a reference",
        description="Print MAP's counts; with --truth ARENA its precision, completeness (against the visible-"
        "surface mask of the position it was scanned from), F1, recall_seen, pr_auc, f1_best, the same against the "
        "mask of the map's own sensor (completeness_own, precision_own, f1_own, pr_auc_own), the held-out "
        "beams and distances; with --reference its thesis statistics and KL divergence. The arena (seed) and "
        "position default from the map's metadata (the experiment's maps carry them). The mask comes from the "
        "experiment's folder beside the map, or is cast anew from a scan at the position.",
    )
    e.add_argument("map", metavar="MAP", help="a rescuemap map file (.npz)")
    e.add_argument("--reference", metavar="MAP2", help="the reference map (ideal sensors)")
    e.add_argument("--truth", metavar="ARENA", help="an arena name (yellow, orange, red); default: the map's")
    e.add_argument("--position", metavar="N", help="the position it was scanned from (default: the map's)")
    e.add_argument("--arena-seed", type=int, default=None, help="the arena's seed (default: the map's, or 0)")
    e.add_argument("--threshold", type=float, default=None, help="occupied means P > it (default: the threshold "
                   "of the map's preset, 0.7 for the default one, as export's; else 0.5)")  # fmt: skip
    e.add_argument("--tolerance-voxels", type=int, default=1, help="a voxel this close is right (default 1)")
    e.add_argument("--json", action="store_true", help="print JSON (default: one 'key: value' a line)")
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
    p.add_argument("--seeds", type=int, default=None, help="noise seeds per cell (default: [noise] seeds, 5)")
    p.add_argument("--arena-seeds", type=int, default=None, help="arena seeds (default: [experiment] arena_seeds)")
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
    if args.seeds is not None:
        if not (1 <= args.seeds <= 1000):
            raise ConfigError(f"--seeds must be within [1, 1000], got {args.seeds}")
        config = replace(config, noise=replace(config.noise, seeds=args.seeds))
    if args.arena_seeds is not None:
        if not (1 <= args.arena_seeds <= 1000):
            raise ConfigError(f"--arena-seeds must be within [1, 1000], got {args.arena_seeds}")
        config = replace(config, arena_seeds=args.arena_seeds)
    return config


def run_cli_experiment(args: argparse.Namespace) -> int:
    """Run the experiment as the options in ``args`` say, with a progress bar; print where the report is."""
    config = _load(args)
    # An existing folder is the experiment's own business (--resume, or a refusal naming it).
    out = check_output(args.out, force=True, folder=True)
    if args.resume:
        _check_finished(config, out)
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


def _check_finished(config: ExperimentConfig, out: Path) -> None:
    """Read every record and scan a resumed experiment would take as finished, before any work: a damaged one
    is found now, naming it, not after hours at the report."""
    from rescuemap.agent.scanfile import load_scan
    from rescuemap.experiment.folder import ExperimentFolder
    from rescuemap.experiment.plan import plan, scenes

    folder = ExperimentFolder(out)
    for arena_seed, position in scenes(config):
        if folder.scan_record(arena_seed, position).exists():
            folder.read_scan(arena_seed, position)
            load_scan(folder.scan(arena_seed, position))
    for key in plan(config):
        if folder.run_record(key.name).exists():
            folder.read_run(key.name)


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


def _visibility_for(m: VoxelMap, map_path: Path, arena: str, arena_seed: int, position: str, truth: Truth) -> Any:
    """The visibility of the map's position: the experiment's file beside the map, or cast from a new scan (also
    when that file is of an older version, which lacks what is judged now: the note says so)."""
    from rescuemap.errors import MapFormatError
    from rescuemap.experiment.visibility import load_visibility

    beside = map_path.resolve().parent.parent / "scans" / f"a{arena_seed}_position_{position}_visible.npz"
    if beside.is_file():
        try:
            vis = load_visibility(beside)
        except MapFormatError as err:
            print(f"rescuemap: note: {err}", file=sys.stderr)
        else:
            if vis.resolution_m == m.resolution_m:
                return vis
    from rescuemap.experiment.work import make_visibility, scan_position

    print(f"rescuemap: note: casting the visible-surface mask of position {position} anew", file=sys.stderr)
    every = int(m.metadata.get("heldout_every", 5))
    config = ExperimentConfig(arena=arena, arena_seed=arena_seed, positions=(position,))
    config = replace(config, evaluation=replace(config.evaluation, heldout_every=max(2, every)))
    scan = scan_position(config, position, arena_seed=arena_seed)
    return make_visibility(config, scan, truth, arena_seed)


def _evaluate(args: argparse.Namespace) -> int:
    m = VoxelMap.load(args.map)
    out: dict[str, Any] = {"map": args.map, **map_counts(m).to_dict()}
    if "readings" in m.metadata:
        out["readings"] = m.metadata["readings"]
    if args.threshold is None:
        args.threshold = map_threshold(m.method, m.model)
    out["threshold_operator"] = f"P > {args.threshold}"
    if args.reference:
        ref = VoxelMap.load(args.reference)
        out["reference"] = args.reference
        out.update(thesis_statistics(m, ref).to_dict())
        out["kl_to_reference"] = kl_maps(m, ref)
    arena_name = args.truth or m.metadata.get("arena")
    if arena_name:
        from rescuemap.arenas import get_arena

        seed = args.arena_seed if args.arena_seed is not None else int(m.metadata.get("arena_seed", 0))
        position = args.position or m.metadata.get("position")
        if position is None:
            raise ConfigError("--position N is needed: the map does not say which position it was scanned from")
        arena = get_arena(str(arena_name), seed)
        arena.position(str(position))  # an unknown position is refused here, before any work
        bounds = m.bounds_m or arena_box(arena, MapConfig().margin_m)  # the experiment's maps' box
        truth = Truth.from_arena(arena, m.resolution_m, bounds)
        vis = _visibility_for(m, Path(args.map), str(arena_name), seed, str(position), truth)
        j = truth_metrics(m, truth, vis, threshold=args.threshold, tolerance_voxels=args.tolerance_voxels)
        out["range_from"] = map_sensor(m)
        out["truth"] = {"arena": arena_name, "seed": seed, "position": str(position)}
        out.update(j.truth.to_dict())
        out.update(j.heldout.to_dict())
        out.update(j.ranges.to_dict())
        if "heldout_every" not in m.metadata:
            out["heldout_note"] = "the map may hold the held-out stops' readings: the held-out figures flatter it"
    if not args.reference and not arena_name:
        print("rescuemap: note: give --reference and/or --truth for more than counts", file=sys.stderr)
    if args.json:
        print_json(_finite(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v if not isinstance(v, float) else round(v, 6)}")
    return 0


def _config(args: argparse.Namespace) -> int:
    config = load_config(args.check) if args.check else ExperimentConfig()
    if args.check:  # the names a run would look up first: a check that passes them must not fail the run
        from rescuemap.arenas import get_arena

        try:
            arena = get_arena(config.arena, config.arena_seed)
            for position in config.positions:
                arena.position(position)
        except ConfigError as err:
            raise ConfigError(f"{args.check}: {err}") from err
    sys.stdout.write(default_toml(config))
    return 0
