"""Helpers shared by the sub-command modules: progress bars, the engine's options, JSON output."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

from tqdm import tqdm

from rescuemap.experiment.engine import EngineConfig, Progress, Tick

__all__ = [
    "CtrlC",
    "engine_args",
    "engine_config",
    "note_dashboard",
    "print_json",
    "progress",
    "sigint_handled",
    "simulated_raster",
    "task_bar",
]


def progress(total: int, desc: str, unit: str = "reading", *, disable: bool = False) -> Any:
    """A progress bar on stderr with counts, rate and time left."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=disable, dynamic_ncols=True)


@contextlib.contextmanager
def task_bar(desc: str, unit: str, *, disable: bool = False) -> Iterator[Progress]:
    """A progress bar for the engine's work (:class:`~rescuemap.experiment.engine.Tick`): units done of all,
    their rate and the time left, and beside them the tasks (unless the unit is the task) and the workers."""
    bar = progress(0, desc, unit, disable=disable)

    def on_tick(t: Tick) -> None:
        if bar.total != t.total:
            bar.total = t.total
            bar.refresh()
        tasks = "" if unit == "task" else f"{t.tasks_done}/{t.tasks} tasks, "
        bar.set_postfix_str(f"{tasks}{t.workers} worker{'s' if t.workers != 1 else ''}", refresh=False)
        bar.update(t.done - bar.n)

    try:
        yield on_tick
    finally:
        bar.close()


def engine_args(p: argparse.ArgumentParser) -> None:
    """The options of the engine, but ``--workers`` (each command says what its default is)."""
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786) instead of local workers",
    )
    p.add_argument(
        "--dashboard", action="store_true", help="serve Dask's dashboard on 127.0.0.1:8787 (local workers; bokeh)"
    )


def engine_config(args: argparse.Namespace, default_workers: int | None = None) -> EngineConfig:
    """The engine the options ask for: ``--scheduler``'s cluster, or ``--workers`` local processes (default
    ``default_workers``; None: one per core).

    Raises:
        ConfigError: the options contradict each other or a value is out of range.
    """
    if args.scheduler is not None:
        return EngineConfig(workers=args.workers, scheduler=args.scheduler, dashboard=args.dashboard)
    workers = args.workers if args.workers is not None else default_workers
    return EngineConfig(workers=workers, dashboard=args.dashboard)


def note_dashboard(engine: EngineConfig) -> None:
    """Say where Dask's dashboard is, when one was asked for (it serves while the command runs)."""
    if engine.dashboard:
        print("Dask's dashboard, while this runs: http://127.0.0.1:8787/status", file=sys.stderr)


def raster_args(p: argparse.ArgumentParser) -> None:
    """The simulated PTZ raster's options (``record``, ``live``): ``--step-deg``, ``--pan-deg``, ``--tilt-deg``."""
    p.add_argument("--step-deg", type=float, default=None, help="raster step in degrees (default: the agent's, "
                   "half the sonar beam)")  # fmt: skip
    p.add_argument("--pan-deg", type=float, nargs=2, default=(-90.0, 90.0), metavar=("MIN", "MAX"),
                   help="pan range (default -90 90)")  # fmt: skip
    p.add_argument("--tilt-deg", type=float, nargs=2, default=(-90.0, 90.0), metavar=("MIN", "MAX"),
                   help="tilt range, positive down (default -90 90)")  # fmt: skip


def scan_config(args: argparse.Namespace) -> Any:
    """The :class:`~rescuemap.agent.scan.ScanConfig` of :func:`raster_args`' options (degrees to radians).

    Raises:
        ConfigError: a range or step the scan refuses.
    """
    import math

    from rescuemap.agent.scan import ScanConfig

    rad = [math.radians(v) for v in (*args.pan_deg, *args.tilt_deg)]
    step = {} if args.step_deg is None else {"step_rad": math.radians(args.step_deg)}
    return ScanConfig(pan_min_rad=rad[0], pan_max_rad=rad[1], tilt_min_rad=rad[2], tilt_max_rad=rad[3], **step)


def simulated_raster(args: argparse.Namespace) -> tuple[Any, Any, Any, float]:
    """The simulated robot (``--arena``, ``--arena-seed``, ``--position``, noise ``--seed``) and its raster of
    :func:`raster_args`' options (``record``, ``live``): the backend, the pans, the tilts and the settle timeout.

    Raises:
        ConfigError: as :func:`scan_config`, or an unknown arena or position.
    """
    from rescuemap.agent.scan import raster
    from rescuemap.sim import MujocoBackend, SimConfig

    scan_cfg = scan_config(args)
    pans, tilts = raster(scan_cfg)
    backend = MujocoBackend(args.arena, arena_seed=args.arena_seed, config=SimConfig(noise_seed=args.seed),
                            start=args.position)  # fmt: skip
    return backend, pans, tilts, scan_cfg.settle_timeout_s


def print_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    json.dump(obj, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")


@contextlib.contextmanager
def sigint_handled(handler: Any) -> Iterator[None]:
    """SIGINT handled by ``handler`` (a function, or ``signal.SIG_IGN``) inside, the previous handler back after;
    only the main thread has signal handlers: elsewhere, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class CtrlC:
    """Ctrl-C that cannot be lost: inside :meth:`watch`, SIGINT raises KeyboardInterrupt as usual and also marks the
    request, which :meth:`check` raises again. A KeyboardInterrupt raised while Python runs a finalizer (a
    ``__del__``, such as a zip file's being collected) is printed as "Exception ignored" and swallowed, so a loop
    that calls :meth:`check` at each step stops even then."""

    def __init__(self) -> None:
        self.requested = False

    def _handler(self, signum: int, frame: object) -> None:
        self.requested = True
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def watch(self) -> Iterator[CtrlC]:
        """Install the handler (:func:`sigint_handled`)."""
        with sigint_handled(self._handler):
            yield self

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C came, whether or not its first KeyboardInterrupt got through.

        Raises:
            KeyboardInterrupt: Ctrl-C was pressed inside :meth:`watch`.
        """
        if self.requested:
            raise KeyboardInterrupt
