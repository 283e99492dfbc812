"""The thesis's experiment (thesis 4, SPEC §6), resumable: what is left to do, in which order, in which process.

:func:`run_experiment` schedules the truth of each arena seed, one scan per arena seed and position (with what
it could see) and every run of the plan
(:mod:`rescuemap.experiment.plan`) in a pool of workers (:mod:`rescuemap.experiment.pool`), each run once its
scan and the truth exist; the work itself is :mod:`rescuemap.experiment.work`'s, the files are those of
:mod:`rescuemap.experiment.folder`, and the tables are computed from the run records at the end
(:mod:`rescuemap.experiment.aggregate`).

A scan or a run is finished when its record exists; ``resume=True`` skips every finished one, so an
interrupted experiment (Ctrl-C, a crash) loses at most the runs under way. Since every position's scan has its
own seeded simulator, the results do not depend on the order the work is done in, or on whether it was
interrupted.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path

from rescuemap.agent.scan import Scan, raster
from rescuemap.experiment import aggregate
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.folder import ExperimentFolder
from rescuemap.experiment.plan import RunKey, plan, scenes
from rescuemap.experiment.pool import WorkerPool, report_progress
from rescuemap.experiment.records import Results, Timing
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.experiment.visibility import Visibility, load_visibility, save_visibility
from rescuemap.experiment.work import make_truth, make_visibility, run_one, scan_position, scan_record

__all__ = ["Progress", "collect_results", "run_experiment"]

#: Called with (readings done, readings in all) as the experiment goes.
Progress = Callable[[int, int], None]

#: Relative cost of a run by sensor: runs are queued dearest first so that the cheap IR runs fill the end.
_COST = {"both": 0, "sonar": 1, "ir": 2}


# ----------------------------------------------------------------------- the tasks, run in the workers
@functools.lru_cache(maxsize=3)
def _scan_at(path: Path, mtime_ns: int) -> Scan:
    """A scan file, loaded once per worker for the runs of its position (the time stamp keys a new file)."""
    return Scan.load(path)


@functools.lru_cache(maxsize=1)
def _truth_at(path: Path, mtime_ns: int) -> Truth:
    return load_truth(path)


@functools.lru_cache(maxsize=3)
def _visibility_at(path: Path, mtime_ns: int) -> Visibility:
    return load_visibility(path)


def _truth_task(config: ExperimentConfig, arena_seed: int, folder: ExperimentFolder) -> None:
    save_truth(make_truth(config, arena_seed), folder.truth(arena_seed))


def _scan_task(config: ExperimentConfig, arena_seed: int, position: str, folder: ExperimentFolder) -> None:
    """Scan a position, then find what the scan could see (which needs the truth, built first)."""
    t0 = time.perf_counter()
    scan = scan_position(
        config, position, folder.scan(arena_seed, position), arena_seed=arena_seed, on_readings=report_progress
    )
    seconds = time.perf_counter() - t0
    truth_path = folder.truth(arena_seed)
    truth = _truth_at(truth_path, truth_path.stat().st_mtime_ns)
    save_visibility(make_visibility(config, scan, truth, arena_seed), folder.visibility(arena_seed, position))
    folder.write_scan(scan_record(config, scan, seconds, arena_seed))


def _run_task(config: ExperimentConfig, key: RunKey, folder: ExperimentFolder) -> None:
    a, p = key.scene
    scan_path, truth_path, vis_path = folder.scan(a, p), folder.truth(a), folder.visibility(a, p)
    scan = _scan_at(scan_path, scan_path.stat().st_mtime_ns)
    truth = _truth_at(truth_path, truth_path.stat().st_mtime_ns)
    vis = _visibility_at(vis_path, vis_path.stat().st_mtime_ns)
    folder.write_run(run_one(config, key, scan, truth, vis, folder, on_readings=report_progress))


@dataclass(frozen=True)
class _Truth:
    """The task that builds the truth of an arena seed."""

    arena_seed: int


@dataclass(frozen=True)
class _Scan:
    """The task that scans ``position`` of the arena of ``arena_seed``."""

    arena_seed: int
    position: str


_Task = _Truth | _Scan | RunKey


# ------------------------------------------------------------------------------------------ the runner
def _units(key: RunKey, stops: int) -> int:
    """Readings a run fuses: its reference and its test map, two readings a stop for 'both'."""
    return 2 * stops * (2 if key.sensor == "both" else 1)


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: Progress | None = None,
) -> Results:
    """Run (or, with ``resume``, finish) the experiment into folder ``out``; returns what ``results.json`` holds.

    ``progress(done, total)`` is called as readings are taken and fused (``total`` counts both). Work runs in
    ``[experiment] workers`` processes.

    Raises:
        ConfigError: ``out`` holds another experiment (or one, without ``resume``).
        SimulationError: a scan's simulation failed.
        MapFormatError: a file of an interrupted experiment is corrupt.
    """
    folder = ExperimentFolder(Path(out))
    folder.create()
    keys = plan(config)
    folder.start(config, [k.name for k in keys], resume=resume)
    stops = raster(config.scan)[0].size
    all_scenes = scenes(config)
    total = 2 * stops * len(all_scenes) + sum(_units(k, stops) for k in keys)
    scans_todo = [s for s in all_scenes if not folder.scan_record(*s).exists()]
    runs_todo = [k for k in keys if not folder.run_record(k.name).exists()]
    done = 2 * stops * (len(all_scenes) - len(scans_todo))
    done += sum(_units(k, stops) for k in keys if k not in runs_todo)
    if progress is not None:
        progress(done, total)
    t0 = time.perf_counter()
    with WorkerPool(config.workers) as pool:
        _schedule(pool, config, folder, scans_todo, runs_todo, done, total, progress)
    results = replace(
        collect_results(config, folder.root), timing=Timing(experiment_seconds=time.perf_counter() - t0, resumed=resume)
    )
    folder.write_results(results)
    return results


def _schedule(
    pool: WorkerPool,
    config: ExperimentConfig,
    folder: ExperimentFolder,
    scans_todo: list[tuple[int, str]],
    runs_todo: list[RunKey],
    done: int,
    total: int,
    progress: Progress | None,
) -> None:
    """Run the truths, the scans and the runs in the pool: a scan once its arena's truth exists, a run once its
    scan does, and a later noise seed of a cell once its seed 0 has built the cell's reference map; count the
    progress the workers report; re-raise the first task error."""
    pending: dict[Future[None], _Task] = {}
    truths = {a: folder.truth(a).exists() for a in config.arena_seed_list}
    for a, ok in truths.items():
        if not ok:
            pending[pool.submit(_truth_task, config, a, folder)] = _Truth(a)
    ready = {s for s in scenes(config) if s not in scans_todo}
    unscanned = list(scans_todo)
    cells_done = {k.cell for k in plan(config) if k.seed == 0 and k not in runs_todo}
    waiting = sorted(runs_todo, key=lambda k: (k.seed > 0, _COST[k.sensor]))

    def submit_ready() -> None:
        for s in [s for s in unscanned if truths[s[0]]]:
            unscanned.remove(s)
            pending[pool.submit(_scan_task, config, *s, folder)] = _Scan(*s)
        for k in [k for k in waiting if k.scene in ready and (k.seed == 0 or k.cell in cells_done)]:
            waiting.remove(k)
            pending[pool.submit(_run_task, config, k, folder)] = k

    submit_ready()
    while pending:
        finished = pool.wait(set(pending), timeout_s=0.25)
        done += pool.progress()
        if progress is not None:
            progress(min(done, total), total)
        for f in finished:
            task = pending.pop(f)
            f.result()
            if isinstance(task, _Truth):
                truths[task.arena_seed] = True
            elif isinstance(task, _Scan):
                ready.add((task.arena_seed, task.position))
            elif task.seed == 0:
                cells_done.add(task.cell)
        submit_ready()


def collect_results(config: ExperimentConfig, out: str | Path) -> Results:
    """What ``results.json`` holds (without the timing) from the records in ``out`` of a finished experiment.

    Raises:
        MapFormatError: a record is missing or corrupt; the message names its file.
    """
    folder = ExperimentFolder(Path(out))
    records = [folder.read_run(k.name) for k in plan(config)]
    scans = [folder.read_scan(a, p) for a, p in scenes(config)]
    return aggregate.results(config, records, scans)
