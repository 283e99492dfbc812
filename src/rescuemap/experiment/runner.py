"""The thesis's experiment (thesis 4, SPEC §6) on the engine, resumable: what is left to do, as Dask tasks.

:func:`run_experiment` submits to the engine (:mod:`rescuemap.experiment.engine`) the truth, one scan per
position and every run of the plan (:mod:`rescuemap.experiment.plan`), each run depending on its position's
scan and on the truth: Dask starts a run once both exist and sends them to the worker that runs it. The work
itself is :mod:`rescuemap.experiment.work`'s, the files are those of :mod:`rescuemap.experiment.folder`, and
the tables are computed from the run records at the end (:mod:`rescuemap.experiment.aggregate`).

A scan or a run is finished when its record exists; ``resume=True`` skips every finished one (a finished scan
that runs still need is read back from its file), so an interrupted experiment (Ctrl-C, a crash, a killed
worker) loses at most the runs under way. Since every position's scan has its own seeded simulator, the results
depend neither on the order the work is done in, nor on the number of workers, nor on whether it was
interrupted.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rescuemap.agent.scan import Scan, raster
from rescuemap.atomic import remove_temporaries
from rescuemap.experiment import aggregate
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.engine import Engine, EngineConfig, Progress
from rescuemap.experiment.folder import ExperimentFolder, config_digest
from rescuemap.experiment.plan import RunKey, plan
from rescuemap.experiment.records import Results, Timing
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.experiment.work import make_truth, run_one, scan_position, scan_record

__all__ = ["collect_results", "run_experiment"]

#: Relative cost of a run by sensor: the dearest run first, so that the cheap IR runs fill the end.
_COST = {"both": 0, "sonar": 1, "ir": 2}
#: The truth and the scans come before every run.
_FIRST = 10


# ----------------------------------------------------------------------- the tasks, run on the workers
def _truth_task(config: ExperimentConfig, folder: ExperimentFolder) -> Truth:
    truth = make_truth(config)
    save_truth(truth, folder.truth)
    return truth


def _scan_task(config: ExperimentConfig, position: str, folder: ExperimentFolder) -> Scan:
    t0 = time.perf_counter()
    scan = scan_position(config, position, folder.scan(position))
    folder.write_scan(scan_record(config, scan, time.perf_counter() - t0))
    return scan


def _run_task(config: ExperimentConfig, key: RunKey, scan: Scan, truth: Truth, folder: ExperimentFolder) -> None:
    folder.write_run(run_one(config, key, scan, truth, folder))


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
    engine: EngineConfig | None = None,
) -> Results:
    """Run (or, with ``resume``, finish) the experiment into folder ``out``; returns what ``results.json`` holds.

    ``progress`` hears of the readings taken and fused (a task's when it finishes) and of the tasks. The work
    runs on ``engine`` (default: a local cluster of ``[experiment] workers`` processes); on a cluster of other
    machines ``out`` must be a folder they share.

    Raises:
        ConfigError: ``out`` holds another experiment (or one, without ``resume``).
        SimulationError: a scan's simulation failed.
        MapFormatError: a file of an interrupted experiment is corrupt.
        EngineError: the engine failed (no scheduler at the address, a task that kept killing its workers).
    """
    folder = ExperimentFolder(Path(out).resolve())  # the workers find it by its full name
    folder.create()
    keys = plan(config)
    folder.start(config, [k.name for k in keys], resume=resume)
    stops = raster(config.scan)[0].size
    total = 2 * stops * len(config.positions) + sum(_units(k, stops) for k in keys)
    scans_todo = [p for p in config.positions if not folder.scan_record(p).exists()]
    runs_todo = [k for k in keys if not folder.run_record(k.name).exists()]
    done = 2 * stops * (len(config.positions) - len(scans_todo))
    done += sum(_units(k, stops) for k in keys if k not in runs_todo)
    engine = engine if engine is not None else EngineConfig(workers=config.workers)
    t0 = time.perf_counter()
    if engine.scheduler is None:
        remove_temporaries(folder.root)  # left by the workers of a run that was killed
    try:
        with Engine(engine) as e:
            units = _submit(e, config, folder, scans_todo, runs_todo, stops)
            e.drain(units, progress, done=done, total=total)
    finally:
        if engine.scheduler is None:  # our workers are gone: what they were writing when stopped is garbage
            remove_temporaries(folder.root)
    results = replace(
        collect_results(config, folder.root), timing=Timing(experiment_seconds=time.perf_counter() - t0, resumed=resume)
    )
    folder.write_results(results)
    return results


def _submit(
    e: Engine,
    config: ExperimentConfig,
    folder: ExperimentFolder,
    scans_todo: list[str],
    runs_todo: list[RunKey],
    stops: int,
) -> dict[Any, int]:
    """Submit the scans left and the runs left (with the truth and the finished scans they need); returns each
    future with the readings it is worth."""
    # Keys name the computation: this configuration into this folder (a shared scheduler may hold others).
    token = hashlib.sha256(f"{config_digest(config)}\0{folder.root}".encode()).hexdigest()[:10]
    units: dict[Any, int] = {}
    scans: dict[str, Any] = {}
    for p in scans_todo:
        scans[p] = e.submit(_scan_task, config, p, folder, key=f"scan-p{p}-{token}", priority=_FIRST)
        units[scans[p]] = 2 * stops
    if not runs_todo:
        return units
    if folder.truth.exists():
        truth = e.submit(load_truth, folder.truth, key=f"truth-load-{token}", priority=_FIRST)
    else:
        truth = e.submit(_truth_task, config, folder, key=f"truth-{token}", priority=_FIRST)
    for p in {k.position for k in runs_todo} - set(scans):
        scans[p] = e.submit(Scan.load, folder.scan(p), key=f"scan-load-p{p}-{token}", priority=_FIRST)
    for k in runs_todo:
        args = (config, k, scans[k.position], truth, folder)
        units[e.submit(_run_task, *args, key=f"run-{k.name}-{token}", priority=-_COST[k.sensor])] = _units(k, stops)
    return units


def collect_results(config: ExperimentConfig, out: str | Path) -> Results:
    """What ``results.json`` holds (without the timing) from the records in ``out`` of a finished experiment.

    Raises:
        MapFormatError: a record is missing or corrupt; the message names its file.
    """
    folder = ExperimentFolder(Path(out))
    records = [folder.read_run(k.name) for k in plan(config)]
    scans = [folder.read_scan(p) for p in config.positions]
    return aggregate.results(config, records, scans)
