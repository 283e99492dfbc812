"""The thesis's experiment (thesis 4, SPEC §6) on the engine, resumable: what is left to do, as Dask tasks.

:func:`run_experiment` submits to the engine (:mod:`rescuemap.experiment.engine`) the truth of each arena seed,
one scan per arena seed and position, what that scan could see (its visibility, which needs the truth), and
every run of the plan (:mod:`rescuemap.experiment.plan`). A run depends on its scene's scan and visibility and on
its arena's truth; a run of noise seed k > 0 also on its cell's seed 0, which builds the reference map they all
share (the later seeds read it from the folder). Dask starts a task once what it depends on exists and sends
those results to the worker that runs it. The work itself is :mod:`rescuemap.experiment.work`'s, the files are
those of :mod:`rescuemap.experiment.folder`, and the tables are computed from the run records at the end
(:mod:`rescuemap.experiment.aggregate`).

A scan or a run is finished when its record exists (a scan's record is written after its visibility);
``resume=True`` skips every finished one (a finished scan that runs still need is read back from its files), so
an interrupted experiment (Ctrl-C, a crash, a killed worker) loses at most the runs under way. Since every
position's scan has its own seeded simulator and every noise seed its own stream, the results depend neither on
the order the work is done in, nor on the number of workers, nor on whether it was interrupted.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rescuemap.agent.scan import Scan, raster
from rescuemap.atomic import remove_temporaries
from rescuemap.experiment import aggregate
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.engine import Engine, EngineConfig, Progress
from rescuemap.experiment.folder import ExperimentFolder, config_digest
from rescuemap.experiment.plan import RunKey, plan, scenes
from rescuemap.experiment.records import Results, Timing
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.experiment.visibility import Visibility, check_visibility, load_visibility, save_visibility
from rescuemap.experiment.visible import heldout_stops
from rescuemap.experiment.work import make_truth, make_visibility, run_one, scan_position, scan_record

__all__ = ["collect_results", "run_experiment"]

#: Relative cost of a run by sensor: the dearest run first, so that the cheap IR runs fill the end.
_COST = {"both": 0, "sonar": 1, "ir": 2}
#: The truths, the scans and their visibility come before every run.
_FIRST = 10


# ----------------------------------------------------------------------- the tasks, run on the workers
@dataclass(frozen=True)
class _Scanned:
    """A scan and the seconds it took (its record is written once its visibility is saved)."""

    scan: Scan
    seconds: float


def _truth_task(config: ExperimentConfig, arena_seed: int, folder: ExperimentFolder) -> Truth:
    truth = make_truth(config, arena_seed)
    save_truth(truth, folder.truth(arena_seed))
    return truth


def _scan_task(config: ExperimentConfig, arena_seed: int, position: str, folder: ExperimentFolder) -> _Scanned:
    t0 = time.perf_counter()
    scan = scan_position(config, position, folder.scan(arena_seed, position), arena_seed=arena_seed)
    return _Scanned(scan, time.perf_counter() - t0)


def _visibility_task(
    config: ExperimentConfig, arena_seed: int, scanned: _Scanned, truth: Truth, folder: ExperimentFolder
) -> Visibility:
    """What the scan could see; then the scan's record, which marks the scan finished."""
    vis = make_visibility(config, scanned.scan, truth, arena_seed)
    save_visibility(vis, folder.visibility(arena_seed, scanned.scan.position))
    folder.write_scan(scan_record(config, scanned.scan, scanned.seconds, arena_seed))
    return vis


def _scan_of(scanned: _Scanned) -> Scan:
    return scanned.scan


def _run_task(
    config: ExperimentConfig,
    key: RunKey,
    scan: Scan,
    truth: Truth,
    vis: Visibility,
    folder: ExperimentFolder,
    after: Any = None,
) -> None:
    """One run; ``after`` is the future of the cell's seed 0 for a later seed (only waited for)."""
    folder.write_run(run_one(config, key, scan, truth, vis, folder))


# ------------------------------------------------------------------------------------------ the runner
def _units(key: RunKey, kept: int) -> int:
    """Readings a run fuses, ``kept`` being the stops left after the held-out ones: one a stop and sensor for
    each map it builds (two for 'both'). Seed 0 builds the cell's reference, the test map and the test map's
    counts; a later seed its test map only (it reads the reference), so that the bar's rate is the rate at which
    readings are fused."""
    return kept * (2 if key.sensor == "both" else 1) * (3 if key.seed == 0 else 1)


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
    kept = stops - int(np.count_nonzero(heldout_stops(stops, config.evaluation.heldout_every)))
    all_scenes = scenes(config)
    total = 2 * stops * len(all_scenes) + sum(_units(k, kept) for k in keys)
    scans_todo = [s for s in all_scenes if not folder.scan_record(*s).exists()]
    for a, p in sorted(set(all_scenes) - set(scans_todo)):
        # Before any work: a finished scene's visibility of an older version judged its runs against other masks.
        check_visibility(folder.visibility(a, p))
    runs_todo = [k for k in keys if not folder.run_record(k.name).exists()]
    done = 2 * stops * (len(all_scenes) - len(scans_todo))
    done += sum(_units(k, kept) for k in keys if k not in runs_todo)
    engine = engine if engine is not None else EngineConfig(workers=config.workers)
    t0 = time.perf_counter()
    remove_temporaries(folder.root)  # left by the workers of a run that was killed (a live writer's are locked)
    try:
        with Engine(engine) as e:
            units = _submit(e, config, folder, scans_todo, runs_todo, stops, kept)
            e.drain(units, progress, done=done, total=total)
    finally:
        remove_temporaries(folder.root)  # what workers stopped mid-write left
    results = replace(
        collect_results(config, folder.root), timing=Timing(experiment_seconds=time.perf_counter() - t0, resumed=resume)
    )
    folder.write_results(results)
    return results


def _submit(
    e: Engine,
    config: ExperimentConfig,
    folder: ExperimentFolder,
    scans_todo: list[tuple[int, str]],
    runs_todo: list[RunKey],
    stops: int,
    kept: int,
) -> dict[Any, int]:
    """Submit the scans left and the runs left, with the truths and the finished scans they need; returns each
    future to wait for with the readings it is worth."""
    # Keys name the computation: this configuration into this folder (a shared scheduler may hold others).
    token = hashlib.sha256(f"{config_digest(config)}\0{folder.root}".encode()).hexdigest()[:10]
    units: dict[Any, int] = {}
    truths: dict[int, Any] = {}

    def truth(a: int) -> Any:
        if a not in truths:
            path = folder.truth(a)
            if path.exists():
                truths[a] = e.submit(load_truth, path, key=f"truth-load-a{a}-{token}", priority=_FIRST)
            else:
                truths[a] = e.submit(_truth_task, config, a, folder, key=f"truth-a{a}-{token}", priority=_FIRST)
        return truths[a]

    scans: dict[tuple[int, str], tuple[Any, Any]] = {}
    for a, p in scans_todo:
        name = f"a{a}-p{p}-{token}"
        scanned = e.submit(_scan_task, config, a, p, folder, key=f"scan-{name}", priority=_FIRST)
        vis = e.submit(_visibility_task, config, a, scanned, truth(a), folder, key=f"visible-{name}", priority=_FIRST)
        scan = e.submit(_scan_of, scanned, key=f"scan-of-{name}", priority=_FIRST)
        scans[a, p] = scan, vis
        units[vis] = 2 * stops
    for a, p in sorted({k.scene for k in runs_todo} - set(scans)):
        name = f"a{a}-p{p}-{token}"
        scan = e.submit(Scan.load, folder.scan(a, p), key=f"scan-load-{name}", priority=_FIRST)
        vis = e.submit(load_visibility, folder.visibility(a, p), key=f"visible-load-{name}", priority=_FIRST)
        scans[a, p] = scan, vis
    first: dict[str, Any] = {}
    for k in sorted(runs_todo, key=lambda k: k.seed):  # a cell's seed 0 is submitted before its later seeds
        scan, vis = scans[k.scene]
        args = (config, k, scan, truth(k.arena_seed), vis, folder, first.get(k.cell))
        priority = -(3 * (k.seed > 0) + _COST[k.sensor])  # seeds 0 first: the later ones wait for them
        future = e.submit(_run_task, *args, key=f"run-{k.name}-{token}", priority=priority)
        if k.seed == 0:
            first[k.cell] = future
        units[future] = _units(k, kept)
    return units


def collect_results(config: ExperimentConfig, out: str | Path) -> Results:
    """What ``results.json`` holds (without the timing) from the records in ``out`` of a finished experiment.

    Raises:
        MapFormatError: a record is missing or corrupt; the message names its file.
    """
    folder = ExperimentFolder(Path(out))
    records = [folder.read_run(k.name) for k in plan(config)]
    scans = [folder.read_scan(a, p) for a, p in scenes(config)]
    return aggregate.results(config, records, scans)
