"""Sweeps on the engine: the same 40-task sweep on 1 and 2 workers, and the engine's overhead per task.

The sweep: 2 scenes of the yellow arena, one noise draw, the sonar and both sensors, 5 fusions (dumb, Bayes with
the thesis's prior and with 0.5, log-odds with OctoMap's clamping and a tighter one) and both sensor models, at
0.05 m on a raster twice as coarse as the thesis's: 40 tasks (each the experiment's run: a reference and a test
map, judged against the truth and what the scene could see), after two scans and their visibility. Each run
goes through :func:`~rescuemap.experiment.sweep.run.run_sweep` on a local cluster that is up and warm (its
workers have run a small sweep, so their kernels are loaded), connected to by its address as a remote cluster
would be: the times are the sweep's, not the cluster's start (about 3 s, once).

* ``sweep_speedup_2_workers`` = wall time on 1 worker / on 2 (issue 14's target: >= 1.7 on 2 cores).
* ``sweep_overhead_per_task_s`` = (wall time on 1 worker - the time the worker spent computing, every task of
  the sweep's graph included, as the scheduler's task stream records it) / tasks: what the engine adds per
  task (dispatch, moving the scans, the client's round trips, writing and reading the records). Target: < 5 %
  of the median task (``sweep_median_task_s``). Subtracting the worker's own compute time keeps the load of a
  shared machine, which slows the computing, out of the overhead; the wall time of the same work done in this
  process, one call after the other, is reported beside it (``sweep_in_process_s``).

Each figure is the median of repeats (3, or 1 with ``--quick``); the runs alternate so that a burst of load on
the shared machine does not fall on one of them only.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import distributed

from rescuemap.experiment.engine import Engine, EngineConfig
from rescuemap.experiment.sweep.config import FusionSpec, SweepConfig
from rescuemap.experiment.sweep.plan import draws, plan, scenes
from rescuemap.experiment.sweep.records import SweepFolder
from rescuemap.experiment.sweep.run import run_sweep
from rescuemap.experiment.sweep.work import noisy_scan, run_task, scan_scene, truth_of, visibility_of

NAME = "sweep"
SPEEDUP_TARGET = 1.7
OVERHEAD_TARGET = 0.05  # of the median task

_FUSIONS = (
    FusionSpec("dumb"),
    FusionSpec("bayes"),
    FusionSpec("bayes", (("prior", 0.5),)),
    FusionSpec("logodds"),
    FusionSpec("logodds", (("clamp_min", 0.2), ("clamp_max", 0.9))),
)
BASE = SweepConfig()
SWEEP = SweepConfig(
    arenas=("yellow",),
    positions=("1", "2"),
    noise_seeds=(0,),
    noise_scales=(1.0,),
    sensors=("sonar", "both"),
    fusions=_FUSIONS,
    resolutions_m=(0.05,),
    scan=replace(BASE.scan, step_rad=2 * BASE.scan.step_rad),
)
#: What warms a worker (or this process) up: the same kinds of task on a raster 8 times coarser.
WARM = replace(SWEEP, positions=("1",), fusions=_FUSIONS[:1] + _FUSIONS[3:4], scan=replace(BASE.scan, step_rad=0.35))


def serial(sweep: SweepConfig, out: Path) -> float:
    """Every task of ``sweep`` done in this process, one after the other, records written; seconds."""
    folder = SweepFolder(out)
    folder.start(sweep, len(plan(sweep)), resume=False)
    t0 = time.perf_counter()
    truths: dict[tuple[str, int, float], Any] = {}
    for scene in scenes(sweep):
        ideal = scan_scene(sweep, scene)
        readings = {d: noisy_scan(sweep, scene, d, ideal) for d in draws(sweep)}
        seen: dict[float, Any] = {}
        for task in (t for t in plan(sweep) if t.scene == scene):
            res = task.variant.resolution_m
            key = (scene.arena, scene.arena_seed, res)
            truth = truths.get(key) or truths.setdefault(key, truth_of(sweep, scene, res))
            vis = seen.get(res) or seen.setdefault(res, visibility_of(sweep, scene, ideal, truth))
            run_task(sweep, task, readings[task.draw], truth, vis, folder)
    return time.perf_counter() - t0


def _warm_worker() -> float:
    with tempfile.TemporaryDirectory(prefix="rescuemap-bench-warm-") as d:
        return serial(WARM, Path(d) / "warm")


def _on_cluster(e: Engine, out: Path, stream: Any = None) -> tuple[float, float, list[float]]:
    """The sweep through ``e``'s scheduler, connected to by address: its wall seconds, the seconds the workers
    spent computing (with ``stream``, a client of that scheduler with its task stream on; else NaN) and each
    task's seconds."""
    since = time.time()
    t0 = time.perf_counter()
    results = run_sweep(SWEEP, out, engine=EngineConfig(scheduler=e.address))
    wall = time.perf_counter() - t0
    if stream is None:
        return wall, math.nan, [r.seconds for r in results.records]
    computing = [
        s["stop"] - s["start"]
        for t in stream.get_task_stream(start=since)
        for s in t["startstops"]
        if s["action"] == "compute"
    ]
    return wall, sum(computing), [r.seconds for r in results.records]


def run(quick: bool) -> dict[str, Any]:
    repeats = 1 if quick else 3
    tasks = len(plan(SWEEP))
    walls: dict[str, list[float]] = {"serial": [], "1": [], "2": []}
    overheads: list[float] = []
    task_s: list[float] = []
    with contextlib.ExitStack() as stack:
        root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="rescuemap-bench-sweep-")))
        one, two = (stack.enter_context(Engine(EngineConfig(workers=n))) for n in (1, 2))
        dask: Any = distributed  # partly typed (Client untyped), as in rescuemap.experiment.engine
        stream = stack.enter_context(dask.Client(one.address, set_as_default=False))
        stream.get_task_stream()  # the scheduler records its task stream from now on
        serial(WARM, root / "warm")
        for e in (one, two):
            e.run_on_workers(_warm_worker)
        for n in range(repeats):
            walls["serial"].append(serial(SWEEP, root / f"serial{n}"))
            wall, compute, seconds = _on_cluster(one, root / f"one{n}", stream)
            walls["1"].append(wall)
            overheads.append((wall - compute) / tasks)
            task_s += seconds
            walls["2"].append(_on_cluster(two, root / f"two{n}")[0])
    t_serial, t1, t2 = (statistics.median(walls[k]) for k in ("serial", "1", "2"))
    speedup = t1 / t2
    overhead = statistics.median(overheads)
    median_task = statistics.median(task_s)
    share = overhead / median_task
    rows = [
        [f"sweep of {tasks} tasks, 1 worker (s)", f"{t1:.2f}", f"{t_serial:.2f} in this process", "-"],
        [
            f"sweep of {tasks} tasks, 2 workers (s)",
            f"{t2:.2f}",
            f"{t1:.2f} on 1 worker",
            f"speed-up {speedup:.2f}x (target >= {SPEEDUP_TARGET})" + ("" if speedup >= SPEEDUP_TARGET else " MISSED"),
        ],
        [
            "engine overhead per task (s)",
            f"{overhead:.4f}",
            f"median task {median_task:.3f} s",
            f"{100 * share:.1f} % of it (target < {100 * OVERHEAD_TARGET:.0f} %)"
            + ("" if share < OVERHEAD_TARGET else " MISSED"),
        ],
    ]
    data = {
        "sweep_speedup_2_workers": speedup,
        "sweep_overhead_per_task_s": overhead,
        "sweep_median_task_s": median_task,
        "sweep_overhead_share_of_median_task": share,
        "sweep_tasks": tasks,
        "sweep_1_worker_s": t1,
        "sweep_2_workers_s": t2,
        "sweep_in_process_s": t_serial,
        "repeats": repeats,
        "walls_s": walls,
        "overheads_per_task_s": overheads,
    }
    return {"rows": rows, "data": data}
