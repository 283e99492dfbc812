"""The thesis's experiment (thesis 4, SPEC §6), resumable: what is left to do, in which order, in which process.

:func:`run_experiment` schedules the truth, one scan per position and every run of the plan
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
from rescuemap.experiment.plan import RunKey, plan
from rescuemap.experiment.pool import WorkerPool, report_progress
from rescuemap.experiment.records import Results, Timing
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.experiment.work import make_truth, run_one, scan_position, scan_record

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


def _truth_task(config: ExperimentConfig, folder: ExperimentFolder) -> None:
    save_truth(make_truth(config), folder.truth)


def _scan_task(config: ExperimentConfig, position: str, folder: ExperimentFolder) -> None:
    t0 = time.perf_counter()
    scan = scan_position(config, position, folder.scan(position), on_readings=report_progress)
    folder.write_scan(scan_record(config, scan, time.perf_counter() - t0))


def _run_task(config: ExperimentConfig, key: RunKey, folder: ExperimentFolder) -> None:
    scan_path, truth_path = folder.scan(key.position), folder.truth
    scan = _scan_at(scan_path, scan_path.stat().st_mtime_ns)
    truth = _truth_at(truth_path, truth_path.stat().st_mtime_ns)
    folder.write_run(run_one(config, key, scan, truth, folder, on_readings=report_progress))


@dataclass(frozen=True)
class _Truth:
    """The task that builds the truth."""


@dataclass(frozen=True)
class _Scan:
    """The task that scans ``position``."""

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
    total = 2 * stops * len(config.positions) + sum(_units(k, stops) for k in keys)
    scans_todo = [p for p in config.positions if not folder.scan_record(p).exists()]
    runs_todo = [k for k in keys if not folder.run_record(k.name).exists()]
    done = 2 * stops * (len(config.positions) - len(scans_todo))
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
    scans_todo: list[str],
    runs_todo: list[RunKey],
    done: int,
    total: int,
    progress: Progress | None,
) -> None:
    """Run the truth, the scans and the runs in the pool, each run once its scan and the truth exist;
    count the progress the workers report; re-raise the first task error."""
    pending: dict[Future[None], _Task] = {}
    truth_ready = folder.truth.exists()
    if not truth_ready:
        pending[pool.submit(_truth_task, config, folder)] = _Truth()
    ready = {p for p in config.positions if p not in scans_todo}
    for p in scans_todo:
        pending[pool.submit(_scan_task, config, p, folder)] = _Scan(p)
    waiting = sorted(runs_todo, key=lambda k: _COST[k.sensor])

    def submit_ready() -> None:
        if not truth_ready:
            return
        for k in [k for k in waiting if k.position in ready]:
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
                truth_ready = True
            elif isinstance(task, _Scan):
                ready.add(task.position)
        submit_ready()


def collect_results(config: ExperimentConfig, out: str | Path) -> Results:
    """What ``results.json`` holds (without the timing) from the records in ``out`` of a finished experiment.

    Raises:
        MapFormatError: a record is missing or corrupt; the message names its file.
    """
    folder = ExperimentFolder(Path(out))
    records = [folder.read_run(k.name) for k in plan(config)]
    scans = [folder.read_scan(p) for p in config.positions]
    return aggregate.results(config, records, scans)
