"""A sweep on the engine, resumable, and its estimate.

:func:`run_sweep` submits one scan per scene, one noisy copy of it per draw, one truth per arena, debris seed
and resolution, what each scene's scan could see per resolution, and one task per (scene, draw, variant), each
task depending on its draw's readings, its truth and its scene's visibility: a scan shared by several variants
is computed once per scene (and its noise once per draw), and Dask sends it to the workers that need it. Scans,
truths and visibilities go first; the rest runs scene by scene, draw by draw,
in the plan's order, so that a draw's readings are dropped once its tasks are done.

A task is finished when its record exists: ``resume`` skips those, and an interrupted sweep loses only the
tasks under way. The records do not depend on the number of workers or on the order tasks finish in, and
``sweep.json`` lists them in the plan's order.

:func:`estimate` says what a sweep will cost before it runs: the tasks it holds and the time they take, from a
short calibration on this machine (one scene scanned on a raster 3 times coarser, one task per sensor and
resolution on it, each truth's resolution once), scaled to the raster's stops.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, replace
from itertools import groupby
from pathlib import Path
from typing import Any

from rescuemap.agent.scan import raster
from rescuemap.atomic import remove_temporaries
from rescuemap.experiment.engine import Engine, EngineConfig, Progress, default_workers
from rescuemap.experiment.folder import tables_digest
from rescuemap.experiment.sweep.config import SweepConfig
from rescuemap.experiment.sweep.evaluation import evaluate
from rescuemap.experiment.sweep.plan import Draw, SweepTask, Variant, draws, methods, plan, scenes, variants
from rescuemap.experiment.sweep.records import SweepFolder, SweepResults
from rescuemap.experiment.sweep.work import noisy_scan, run_task, scan_scene, truth_of, visibility_of

__all__ = ["Estimate", "estimate", "run_sweep"]

#: Scans and truths before the tasks that wait for them.
_FIRST = 10
#: What a local cluster takes to start, seconds (TOOL-FACTS: about 3 s for 2 processes).
_STARTUP_S = 3.0


def run_sweep(
    sweep: SweepConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: Progress | None = None,
    engine: EngineConfig | None = None,
) -> SweepResults:
    """Run (or, with ``resume``, finish) ``sweep`` into folder ``out``; returns what ``sweep.json`` holds.

    ``progress`` counts tasks. The work runs on ``engine`` (default: a local cluster, one worker per core); on
    a cluster of other machines ``out`` must be a folder they share.

    Raises:
        ConfigError: ``out`` holds another sweep (or one, without ``resume``).
        SimulationError: a scene's simulation failed.
        MapFormatError: a record of an interrupted sweep is corrupt.
        EngineError: the engine failed (no scheduler at the address, a task that kept killing its workers).
    """
    folder = SweepFolder(Path(out).resolve())  # the workers find it by its full name
    tasks = plan(sweep)
    folder.start(sweep, len(tasks), resume=resume)
    engine = engine if engine is not None else EngineConfig()
    t0 = time.perf_counter()
    if engine.scheduler is None:
        remove_temporaries(folder.records)  # left by the workers of a sweep that was killed
    try:
        finished = folder.finished(tasks)
        todo = [t for t in tasks if t.name not in finished]
        with Engine(engine) as e:
            units = _submit(e, sweep, folder, todo)
            e.drain(units, progress, done=len(finished), total=len(tasks))
            workers = e.workers
        remove_temporaries(folder.records)  # every task is done: a temporary file left is a dead worker's
    finally:
        if engine.scheduler is None:  # our workers are gone: what they were writing when stopped is garbage
            remove_temporaries(folder.records)
    records = tuple(folder.read_record(t.name) for t in tasks)
    results = SweepResults(sweep, records, time.perf_counter() - t0, workers, resume)
    folder.write_results(results)
    return results


def _submit(e: Engine, sweep: SweepConfig, folder: SweepFolder, todo: list[SweepTask]) -> dict[Any, int]:
    """Submit what the tasks ``todo`` need and the tasks; returns each task's future (worth one task)."""
    # Keys name the computation: this sweep into this folder (a shared scheduler may hold others).
    token = hashlib.sha256(f"{tables_digest(sweep.to_dict())}\0{folder.root}".encode()).hexdigest()[:10]
    truths: dict[tuple[str, int, float], Any] = {}
    units: dict[Any, int] = {}
    for scene, of_scene in groupby(todo, key=lambda t: t.scene):
        scan = e.submit(scan_scene, sweep, scene, key=f"scan-{scene.name}-{token}", priority=_FIRST)
        seen: dict[float, Any] = {}
        for draw, of_draw in groupby(of_scene, key=lambda t: t.draw):
            readings = e.submit(noisy_scan, sweep, scene, draw, scan, key=f"noisy-{scene.name}-{draw.name}-{token}")
            for task in of_draw:
                r = task.variant.resolution_m
                where = (scene.arena, scene.arena_seed, r)
                if where not in truths:
                    key = f"truth-{scene.arena}-{scene.arena_seed}-r{r!r}-{token}"
                    truths[where] = e.submit(truth_of, sweep, scene, r, key=key, priority=_FIRST)
                if r not in seen:
                    key = f"visible-{scene.name}-r{r!r}-{token}"
                    seen[r] = e.submit(visibility_of, sweep, scene, scan, truths[where], key=key, priority=_FIRST)
                args = (sweep, task, readings, truths[where], seen[r], folder)
                units[e.submit(run_task, *args, key=f"task-{task.name}-{token}")] = 1
    return units


# ------------------------------------------------------------------------------------------ the estimate
@dataclass(frozen=True)
class Estimate:
    """What a sweep costs: its tasks (``todo`` of them left), scenes, draws, variants and truths; the seconds
    a scene's scan, a truth and a task take on one worker; the workers; and the calibration's own seconds."""

    tasks: int
    todo: int
    scenes: int
    draws: int
    variants: int
    truths: int
    scan_s: float
    truth_s: float
    task_s: float
    workers: int
    calibration_s: float

    @property
    def work_s(self) -> float:
        """Worker-seconds of what is left (a resumed sweep scans every scene again)."""
        if self.todo == 0:
            return 0.0
        return self.scenes * self.scan_s + self.truths * self.truth_s + self.todo * self.task_s

    @property
    def wall_s(self) -> float:
        """Wall seconds on :attr:`workers` workers, the cluster's start included."""
        return _STARTUP_S + self.work_s / self.workers


def estimate(sweep: SweepConfig, workers: int | None = None, *, done: int = 0) -> Estimate:
    """The cost of ``sweep`` on ``workers`` workers (default: one per core), ``done`` of its tasks finished,
    from a calibration on this machine (see the module docstring; a few seconds).

    Raises:
        SimulationError: the calibration's scan failed.
    """
    t_start = time.perf_counter()
    scene = scenes(sweep)[0]
    coarse = replace(sweep, scan=replace(sweep.scan, step_rad=min(math.pi, 3 * sweep.scan.step_rad)))
    stops, coarse_stops = raster(sweep.scan)[0].size, raster(coarse.scan)[0].size
    t0 = time.perf_counter()
    ideal = scan_scene(coarse, scene)
    scan_s = (time.perf_counter() - t0) * stops / coarse_stops
    draw = Draw(sweep.noise_seeds[0], max(sweep.noise_scales))
    readings = noisy_scan(coarse, scene, draw, ideal)
    truth_s: dict[float, float] = {}
    per_variant: dict[tuple[str, float], float] = {}
    fusion, model = methods(sweep)[0]
    for r in sweep.resolutions_m:
        t0 = time.perf_counter()
        truth = truth_of(coarse, scene, r)
        vis = visibility_of(coarse, scene, ideal, truth)
        truth_s[r] = time.perf_counter() - t0
        for sensor in sweep.sensors:
            task = SweepTask(scene, draw, Variant(sensor, fusion, model, r))
            times = []
            for _ in range(2):  # the first call may load (or compile) the kernels
                t0 = time.perf_counter()
                evaluate(task.experiment(coarse), task.run_key(), readings, truth, vis)
                times.append(time.perf_counter() - t0)
            per_variant[(sensor, r)] = times[-1] * stops / coarse_stops
    vs = variants(sweep)
    task_s = sum(per_variant[(v.sensor, v.resolution_m)] for v in vs) / len(vs)
    n_truths = len(sweep.arenas) * len(sweep.arena_seeds) * len(sweep.resolutions_m)
    tasks = len(scenes(sweep)) * len(draws(sweep)) * len(vs)
    return Estimate(
        tasks=tasks,
        todo=tasks - done,
        scenes=len(scenes(sweep)),
        draws=len(draws(sweep)),
        variants=len(vs),
        truths=n_truths,
        scan_s=scan_s,
        truth_s=sum(truth_s.values()) / len(truth_s),
        task_s=task_s,
        workers=workers if workers is not None else default_workers(),
        calibration_s=time.perf_counter() - t_start,
    )
