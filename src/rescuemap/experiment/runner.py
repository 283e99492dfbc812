"""The thesis's experiment (thesis 4, SPEC §6), resumable: scans, reference and test maps, evaluation.

For each position of the arena the agent runs one raster scan that records the noisy readings and the ideal
readings of the same rays (:func:`rescuemap.agent.scan.run_scan`). Every *run* is one (position, sensor, variant):
a reference map from the ideal readings and sensors and a test map from the noisy ones, both saved, then
evaluated (:mod:`rescuemap.experiment.evaluate`). The variants are the configured methods with the thesis's sensor model
(``runs`` of ``results.json``) and two extra variants (``variants``): Bayes with Murphy's prior 0.5 instead of
the thesis's 0.98 (the prior's effect), and log-odds with the bounded sensor model (the model's effect).

Layout of the output folder (every file written atomically, temporary name then rename)::

    manifest.json            the configuration and the plan; written first, checked on --resume
    truth.npz                the arena's true surface voxels on the map grid (rescuemap.experiment.truthfile)
    scans/position_N.npz     one scan per position (noisy and ideal readings, poses)
    maps/RUN_reference.npz   the maps (rescuemap map files)
    maps/RUN_noisy.npz
    runs/RUN.json            the record of a finished run: the journal of the experiment
    results.json             every record, the thesis's tables and the weighted means; written last

A run is finished when its record exists; ``resume=True`` skips every finished scan and run, so an
interrupted experiment (Ctrl-C, a crash) loses at most the runs under way. Each position's scan uses its own
simulator and noise stream (seeded from the noise seed and the position's index), so the results do not
depend on the order the work is done in, or on whether it was interrupted.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rescuemap.agent.scan import Scan, build_map, drive_route, raster, run_scan
from rescuemap.arenas import get_arena
from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import map_counts, readings_per_voxel, thesis_statistics, truth_metrics
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.mapping.fusion import Bayes, Count, Fusion
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig

__all__ = [
    "FORMAT_NAME",
    "RunKey",
    "map_bounds",
    "plan",
    "run_experiment",
    "run_one",
    "scan_position",
]

FORMAT_NAME = "rescuemap-experiment"
FORMAT_VERSION = 1
Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class RunKey:
    """One run: a position, a sensor (``sonar``, ``ir``, ``both``) and a variant.

    ``method`` is the fusion method's name; ``variant`` names the variant (the method's name for the main
    runs, ``bayes_prior0.5`` or ``logodds_bounded`` for an extra one); ``bounded`` picks the bounded sensor model;
    ``prior`` overrides the Bayes prior (None: the configured one).
    """

    position: str
    sensor: str
    method: str
    variant: str
    bounded: bool = False
    prior: float | None = None

    @property
    def main(self) -> bool:
        """Whether this is one of the thesis's runs (``runs`` of results.json) rather than an extra variant."""
        return self.variant == self.method

    @property
    def name(self) -> str:
        return f"p{self.position}_{self.sensor}_{self.variant}"

    def fusion(self, config: ExperimentConfig) -> Fusion:
        if self.prior is not None:
            return Bayes(prior=self.prior)
        return config.fusion.fusion(self.method)


def plan(config: ExperimentConfig) -> list[RunKey]:
    """Every run of the experiment, main runs first, in a fixed order."""
    keys = [RunKey(p, s, m, m) for p in config.positions for s in config.sensors for m in config.fusion.methods]
    if config.fusion.extra_variants:
        extra: list[tuple[str, str, bool, float | None]] = [
            ("bayes", "bayes_prior0.5", False, 0.5),
            ("logodds", "logodds_bounded", True, None),
        ]
        keys += [RunKey(p, s, m, v, b, pr) for p in config.positions for s in config.sensors for m, v, b, pr in extra]
    return keys


def map_bounds(config: ExperimentConfig) -> Bounds:
    """The box every map covers: the arena's solids' bounds grown by ``[map] margin_m``."""
    lo, hi = get_arena(config.arena, config.arena_seed).bounds()
    g = config.map.margin_m
    return (
        (float(lo[0] - g), float(lo[1] - g), float(lo[2] - g)),
        (float(hi[0] + g), float(hi[1] + g), float(hi[2] + g)),
    )


def _config_digest(config: ExperimentConfig) -> str:
    return hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()


def _noise_seed(config: ExperimentConfig, index: int) -> int:
    return int(np.random.SeedSequence([config.noise.seed, index]).generate_state(1)[0])


# ----------------------------------------------------------------------------------------------- the tasks
_queue: Any = None


def _report(n: int) -> None:
    if _queue is not None and n:
        _queue.put(n)


class _Terminated(BaseException):
    """Raised in a worker by SIGTERM, so that the files it was writing are removed as the stack unwinds."""


_busy = False


def _on_sigterm(signum: int, frame: Any) -> None:
    if not _busy:  # waiting for work: nothing to clean up (and no traceback from the pool's loop)
        os._exit(128 + signal.SIGTERM)
    raise _Terminated


def _init_worker(queue: Any) -> None:
    """Workers report progress on ``queue`` and leave Ctrl-C to the main process, which stops them (SIGTERM)."""
    global _queue
    _queue = queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)


def _in_worker(fn: Callable[..., Any], *args: Any) -> Any:
    """Run a task in a worker; stopped by SIGTERM, the worker exits once its temporary files are gone (without
    that, SIGTERM's default action would kill it mid-write and leave them behind)."""
    global _busy
    try:
        _busy = True
        return fn(*args)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _busy = False


def scan_position(config: ExperimentConfig, position: str, path: Path | None = None) -> Scan:
    """Run the agent's raster at ``position`` in a new simulator and save the scan to ``path``.

    With ``move = "place"`` the robot is put down at the position; with ``"drive"`` it is put down at the
    previous position and driven there by wheel commands along the configured route, then turned to the
    position's heading (the scan is taken from wherever it stopped: the agent uses the ground-truth pose).
    """
    index = config.positions.index(position)
    sim = SimConfig(
        noise_seed=_noise_seed(config, index), error_scale=config.noise.error_scale, noise=config.noise.kind
    )
    drive = config.move == "drive" and index > 0
    backend = MujocoBackend(
        config.arena, arena_seed=config.arena_seed, config=sim, sonar=config.sonar, ir=config.ir,
        start=config.positions[index - 1] if drive else position,
    )  # fmt: skip
    if drive:
        goal = backend.arena.position(position)
        drive_route(backend, [*config.route_to(index), (goal.x, goal.y)], goal.yaw)
    pans, tilts = raster(config.scan)
    done = [0]

    def on_stop(k: int) -> None:
        if k % 50 == 0 or k == pans.size:
            _report(2 * (k - done[0]))
            done[0] = k

    scan = run_scan(
        backend, pans, tilts, position=position, settle_timeout_s=config.scan.settle_timeout_s, on_stop=on_stop
    )
    if path is not None:
        scan.save(path)
    return scan


def _make_truth(config: ExperimentConfig, path: Path) -> None:
    arena = get_arena(config.arena, config.arena_seed)
    save_truth(Truth.from_arena(arena, config.map.resolution_m, map_bounds(config)), path)


_cache: dict[str, Any] = {}


def _cached(path: Path, load: Callable[[Path], Any]) -> Any:
    key = f"{path}:{path.stat().st_mtime_ns}"
    if key not in _cache:
        if len(_cache) > 4:
            _cache.clear()
        _cache[key] = load(path)
    return _cache[key]


def _position_number(p: str) -> int | str:
    return int(p) if p.isdigit() else p


def run_one(config: ExperimentConfig, key: RunKey, scan: Scan, truth: Truth, maps_dir: Path | None) -> dict[str, Any]:
    """Build the reference and the test map of run ``key`` from ``scan``, save them under ``maps_dir`` and
    evaluate them; returns the run's record (see ``results.json`` in the module docstring)."""
    specs = config.specs
    fusion = key.fusion(config)
    record: dict[str, Any] = {
        "name": key.name,
        "position": _position_number(key.position),
        "sensor": key.sensor,
        "method": key.method,
        "variant": key.variant,
        "sensor_model": "bounded" if key.bounded else "thesis",
        "fusion": fusion.to_dict(),
    }
    maps = {}

    def build(ideal: bool, fuse_with: Fusion, **extra: Any) -> VoxelMap:
        return build_map(
            scan, key.sensor, ideal=ideal, fusion=fuse_with, specs=specs, resolution_m=config.map.resolution_m,
            max_occupied=config.map.max_occupied, bounded_model=key.bounded, bounds_m=map_bounds(config), **extra,
        )  # fmt: skip

    for kind in ("reference", "noisy"):
        t0 = time.perf_counter()
        meta = {
            "arena": config.arena, "arena_seed": config.arena_seed, "position": key.position, "sensor": key.sensor,
            "variant": key.variant, "ideal": kind == "reference", "readings": 0,
        }  # fmt: skip
        m = build(kind == "reference", fusion, metadata=meta, on_readings=_report)
        m.metadata["readings"] = int(m.stats.readings)
        seconds = time.perf_counter() - t0
        if maps_dir is not None:
            m.save(maps_dir / f"{key.name}_{kind}.npz")
        maps[kind] = m
        t0 = time.perf_counter()
        tm = truth_metrics(
            m, truth, threshold=config.evaluation.threshold, tolerance_voxels=config.evaluation.tolerance_voxels
        )
        counts = map_counts(m)
        if kind == "noisy":
            # The same readings counted per voxel: how many readings the test map's voxels rest on.
            tally = build(False, Count(errorless=fusion.binary))
            counts.update(readings_per_voxel(m, tally, threshold=config.evaluation.threshold))
        prefix = "" if kind == "noisy" else "reference_"
        for k, v in {**tm.to_dict(), **counts}.items():
            record[prefix + k] = v
        record[prefix + "seconds"] = seconds
        record[prefix + "evaluation_seconds"] = time.perf_counter() - t0
        record[prefix + "map"] = f"maps/{key.name}_{kind}.npz"
    record.update(thesis_statistics(maps["noisy"], maps["reference"]).to_dict())
    return record


def _run_task(config: ExperimentConfig, key: RunKey, out: Path) -> dict[str, Any]:
    scan = _cached(out / "scans" / f"position_{key.position}.npz", Scan.load)
    truth = _cached(out / "truth.npz", load_truth)
    record = run_one(config, key, scan, truth, out / "maps")
    write_text_atomic(out / "runs" / f"{key.name}.json", json.dumps(record, indent=1, allow_nan=True) + "\n")
    return record


def _scan_task(config: ExperimentConfig, position: str, out: Path) -> dict[str, Any]:
    t0 = time.perf_counter()
    scan = scan_position(config, position, out / "scans" / f"position_{position}.npz")
    goal = get_arena(config.arena, config.arena_seed).position(position)
    pose = scan.sonar.base2world[0]
    info = {
        "position": _position_number(position),
        "moved_by": "drive" if config.move == "drive" and config.positions.index(position) > 0 else "place",
        "pose_error_m": float(np.hypot(pose[0, 3] - goal.x, pose[1, 3] - goal.y)),
        "stops": len(scan),
        "settle_simulated_s": scan.settle_s,
        "sonar_no_return": int(np.count_nonzero(scan.sonar.distance_m >= config.sonar.max_range_m)),
        "ir_no_return": int(np.count_nonzero(scan.ir.distance_m >= config.ir.max_range_m)),
        "scan_seconds": time.perf_counter() - t0,
    }
    write_text_atomic(out / "scans" / f"position_{position}.json", json.dumps(info, indent=1) + "\n")
    return info


# --------------------------------------------------------------------------------------------- the runner
def _check_manifest(out: Path, config: ExperimentConfig, resume: bool) -> None:
    path = out / "manifest.json"
    if path.exists():
        if not resume:
            raise ConfigError(f"{out} already holds an experiment: pass --resume to go on with it, or another --out")
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise ConfigError(f"{path}: unreadable manifest ({err})") from err
        if old.get("config_sha256") != _config_digest(config):
            raise ConfigError(f"{path}: the experiment there was run with another configuration; use another --out")
        return
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": config.to_dict(),
        "config_sha256": _config_digest(config),
        "runs": [k.name for k in plan(config)],
    }
    write_text_atomic(path, json.dumps(manifest, indent=1) + "\n")


def _units(key: RunKey, stops: int) -> int:
    """Readings a run fuses: its reference and its test map, two readings a stop for 'both'."""
    return 2 * stops * (2 if key.sensor == "both" else 1)


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run (or, with ``resume``, finish) the experiment into folder ``out``; returns ``results.json``'s content.

    ``progress(done, total)`` is called as readings are taken and fused (``total`` counts both). Work runs in
    ``[experiment] workers`` processes. Raises :class:`ConfigError` if ``out`` holds another experiment.
    """
    out = Path(out)
    for sub in ("scans", "maps", "runs"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    _check_manifest(out, config, resume)
    keys = plan(config)
    pans, _ = raster(config.scan)
    stops = pans.size
    total = 2 * stops * len(config.positions) + sum(_units(k, stops) for k in keys)
    done = 0
    scans_todo = [p for p in config.positions if not (out / "scans" / f"position_{p}.json").exists()]
    runs_todo = [k for k in keys if not (out / "runs" / f"{k.name}.json").exists()]
    done += 2 * stops * (len(config.positions) - len(scans_todo))
    done += sum(_units(k, stops) for k in keys if k not in runs_todo)
    if progress is not None:
        progress(done, total)
    t0 = time.perf_counter()
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    pool = ProcessPoolExecutor(max_workers=config.workers, mp_context=ctx, initializer=_init_worker, initargs=(queue,))
    try:
        done = _schedule(pool, config, out, scans_todo, runs_todo, queue, done, total, progress)
    except BaseException:
        # Ctrl-C or a failed task: drop the queued work and stop the runs under way (their outputs are
        # written atomically, so nothing half-written stays behind; --resume redoes them).
        workers = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in workers:
            proc.terminate()
        for proc in workers:  # each removes what it was writing (see _in_worker), then exits
            proc.join(timeout=60)
        raise
    pool.shutdown(wait=True)
    results = collect_results(config, out)
    results["timing"] = {"experiment_seconds": time.perf_counter() - t0, "resumed": bool(resume)}
    write_text_atomic(out / "results.json", json.dumps(results, indent=1, allow_nan=True) + "\n")
    return results


#: Relative cost of a run by sensor: runs are queued dearest first so that the cheap IR runs fill the end.
_COST = {"both": 0, "sonar": 1, "ir": 2}


def _schedule(
    pool: ProcessPoolExecutor,
    config: ExperimentConfig,
    out: Path,
    scans_todo: list[str],
    runs_todo: list[RunKey],
    queue: Any,
    done: int,
    total: int,
    progress: Progress | None,
) -> int:
    """Run the truth, the scans and the runs in the pool, each run once its scan and the truth exist;
    count the progress the workers report; re-raise the first task error."""
    pending: dict[Future[Any], str] = {}
    truth_ready = (out / "truth.npz").exists()
    if not truth_ready:
        pending[pool.submit(_in_worker, _make_truth, config, out / "truth.npz")] = "truth"
    ready = {p for p in config.positions if p not in scans_todo}
    for p in scans_todo:
        pending[pool.submit(_in_worker, _scan_task, config, p, out)] = f"scan {p}"
    waiting = sorted(runs_todo, key=lambda k: _COST[k.sensor])

    def submit_ready() -> None:
        if not truth_ready:
            return
        for k in [k for k in waiting if k.position in ready]:
            waiting.remove(k)
            pending[pool.submit(_in_worker, _run_task, config, k, out)] = k.name

    submit_ready()
    while pending:
        finished, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
        while not queue.empty():
            done += int(queue.get_nowait())
        if progress is not None:
            progress(min(done, total), total)
        for f in finished:
            what = pending.pop(f)
            f.result()
            if what == "truth":
                truth_ready = True
            elif what.startswith("scan "):
                ready.add(what[5:])
        submit_ready()
    return done


def collect_results(config: ExperimentConfig, out: Path) -> dict[str, Any]:
    """``results.json``'s content from the run records in ``out/runs`` (the thesis's tables computed here)."""
    keys = plan(config)
    records = []
    for k in keys:
        path = out / "runs" / f"{k.name}.json"
        records.append(json.loads(path.read_text(encoding="utf-8")))
    scans = [json.loads((out / "scans" / f"position_{p}.json").read_text(encoding="utf-8")) for p in config.positions]
    main = [r for r, k in zip(records, keys, strict=True) if k.main]
    extra = [r for r, k in zip(records, keys, strict=True) if not k.main]
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": config.to_dict(),
        "runs": main,
        "variants": extra,
        "weighted": _weighted(records),
        "dumb_minus_bayes": _dumb_minus_bayes(main),
        "scans": scans,
    }


def _weighted(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per sensor and variant, the thesis statistics over all positions, weighted by common voxels."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["sensor"], r["variant"]), []).append(r)
    out = []
    for (sensor, variant), rs in groups.items():
        n = np.array([r["common_voxels"] for r in rs], dtype=np.float64)
        m = np.array([r["abs_error_mean"] for r in rs])
        sd = np.array([r["abs_error_std"] for r in rs])
        ok = n > 0
        if not np.any(ok):
            continue
        mw = float(np.sum(n[ok] * m[ok]) / n[ok].sum())
        sw = float(math.sqrt(np.sum(n[ok] * (sd[ok] ** 2 + (m[ok] - mw) ** 2)) / n[ok].sum()))
        out.append({"sensor": sensor, "variant": variant, "abs_error_mean_w": mw, "abs_error_std_w": sw,
                    "common_voxels": int(n.sum())})  # fmt: skip
    return out


def _dumb_minus_bayes(main: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The thesis's table: dumb minus Bayesian, of the mean and std of the absolute error, per position and
    sensor (> 0: Bayesian is closer to its reference)."""
    by = {(r["position"], r["sensor"], r["method"]): r for r in main}
    out = []
    for (pos, sensor, method), r in by.items():
        b = by.get((pos, sensor, "bayes"))
        if method != "dumb" or b is None:
            continue
        out.append({
            "position": pos, "sensor": sensor,
            "abs_error_mean": r["abs_error_mean"] - b["abs_error_mean"],
            "abs_error_std": r["abs_error_std"] - b["abs_error_std"],
            "f1": r["f1"] - b["f1"],
        })  # fmt: skip
    return out
