"""The engine the experiment and the sweeps run on: Dask ``distributed``, on this machine or on a cluster.

:class:`Engine` is a context manager. By default it starts a ``LocalCluster`` on 127.0.0.1: one worker
process per core, one thread each (numba's threads set to match), no dashboard unless asked. With a scheduler
address (``tcp://host:8786``) it connects to an existing cluster instead, through the same code path: a local
cluster is reached by its address too.

* **Tasks** are submitted with a name (their Dask key, so that the dashboard and the scheduler's logs say what
  runs) and a priority; futures among a task's arguments are its dependencies, resolved by Dask on the worker
  that runs it (a scan computed once is sent to the workers that need it). :meth:`Engine.drain` waits for
  futures as they finish, reports progress (:class:`Tick`) and raises the first task's error.
* **A worker that dies** (killed, out of memory, its machine gone) has its tasks and the results it held
  rescheduled by Dask on the other workers; a task that kills three workers in a row fails with
  :class:`~rescuemap.errors.EngineError`. Tasks are therefore written to be run more than once: their results
  depend only on their arguments, and what they write is written atomically (the sweep's records once).
* **Workers of a local cluster** reuse the compiled kernels: they inherit the environment, so they resolve the
  same numba disk cache as this process (:mod:`rescuemap._jitcache`, under ``NUMBA_CACHE_DIR`` or the user's
  cache), and only the first worker to need a kernel compiles it. They ignore Ctrl-C, which reaches the whole
  process group (this process stops them), and they watch this process: if it dies (SIGKILL, SIGTERM) they
  exit within a second (:mod:`rescuemap.experiment._worker`). Dask's scratch space (the scheduler's and every
  worker's folder) lies in a temporary folder of the engine's own, which a small janitor process removes when
  the engine closes, or when this process dies (SIGKILL included): a run leaves none of it.
* **Stopping**: leaving the context closes the client (the scheduler drops the tasks nobody waits for) and the
  local cluster, if it is ours; on an error or Ctrl-C that stops the tasks under way. A local worker stopped
  mid-task may leave a temporary file; the caller removes them once the cluster is closed
  (:attr:`Engine.local`, :func:`rescuemap.atomic.remove_temporaries`).

``distributed`` is imported when an engine starts, not when this module is imported (importing it configures
logging).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

from rescuemap.checks import check_int, check_positive
from rescuemap.errors import ConfigError, EngineError

__all__ = ["NO_WORKERS_S", "Engine", "EngineConfig", "Progress", "Tick", "default_workers"]

_ADDRESS = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")
#: How long the progress may stay silent while tasks run, seconds.
_POLL_S = 0.25
#: How often the number of workers is asked of the scheduler, seconds.
_WORKERS_EVERY_S = 1.0
#: How long a local cluster may have no worker before the engine gives up, seconds: its nannies restart a
#: worker that died within seconds, so a cluster without any for this long will not get one.
NO_WORKERS_S = 60.0
#: The janitor of a local cluster's scratch folder (argv[1]): it waits on a pipe from the engine's process, then
#: removes the folder. Told "closed", the workers are gone: once. At the end of the pipe without a word, the
#: process died (nothing of it can clean up after a SIGKILL) and its workers are dying too (Dask's exit at once,
#: without unwinding): again and again for a few seconds, so that a worker's last files go as well.
_JANITOR = """
import shutil, sys, time
word = sys.stdin.buffer.read()
until = time.monotonic() + (0 if word == b"closed" else 3)
while True:
    shutil.rmtree(sys.argv[1], ignore_errors=True)
    if time.monotonic() >= until:
        break
    time.sleep(0.2)
"""


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class EngineConfig:
    """Where the work runs: ``workers`` local processes (None: one per core), or the cluster whose scheduler is
    at ``scheduler`` (``tcp://host:port``; ``host:port`` means tcp); ``dashboard`` serves Dask's dashboard on
    127.0.0.1:8787 for a local cluster; ``connect_timeout_s`` bounds the wait for a scheduler.

    Raises:
        ConfigError: ``workers`` outside [1, 256], ``scheduler`` given with ``workers`` or ``dashboard``, an
            address that is not ``tcp://host:port``, or a timeout that is not > 0.
    """

    workers: int | None = None
    scheduler: str | None = None
    dashboard: bool = False
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.workers is not None:
            check_int("--workers", self.workers, 1, 256)
        if self.scheduler is not None:
            if self.workers is not None:
                raise ConfigError("--workers starts local workers; with --scheduler the cluster's workers run")
            if self.dashboard:
                raise ConfigError("--dashboard serves a local cluster's; a cluster's dashboard is its scheduler's")
            address = self.scheduler if "://" in self.scheduler else f"tcp://{self.scheduler}"
            if not isinstance(self.scheduler, str) or not _ADDRESS.match(address):
                raise ConfigError(f"--scheduler must be an address like tcp://host:8786, got {self.scheduler!r}")
            object.__setattr__(self, "scheduler", address)
        check_positive("connect_timeout_s", self.connect_timeout_s)


@dataclass(frozen=True)
class Tick:
    """Progress: ``done`` of ``total`` units of work (what a unit is, the caller says: readings, tasks),
    ``tasks_done`` of the ``tasks`` being waited for, and the workers the cluster has now."""

    done: int
    total: int
    tasks_done: int
    tasks: int
    workers: int


#: Called as the work goes.
Progress = Callable[[Tick], None]


class Engine:
    """The Dask engine of :class:`EngineConfig` (see the module docstring); use it as a context manager.

    Raises:
        EngineError: (on entering) no scheduler answers at the address, or the local cluster did not start.
        ConfigError: (on entering) a dashboard was asked for but Dask's needs ``bokeh``, which is not installed.
    """

    def __init__(self, config: EngineConfig | None = None) -> None:
        self.config = config if config is not None else EngineConfig()
        self._cluster: Any = None
        self._client: Any = None
        self._scratch: str | None = None
        self._janitor: subprocess.Popen[bytes] | None = None
        self._workers = 0
        self._workers_at = -math.inf

    # ----------------------------------------------------------------------------------------- lifetime
    def __enter__(self) -> Self:
        try:
            self._start()
        except BaseException:
            self._close()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        self._close()

    def _start(self) -> None:
        import distributed

        from rescuemap.experiment._worker import WorkerSetup

        dask: Any = distributed  # partly typed: used untyped, behind the engine's tests

        cfg = self.config
        if cfg.scheduler is not None:
            try:
                self._client = dask.Client(cfg.scheduler, timeout=cfg.connect_timeout_s, set_as_default=False)
            except (OSError, TimeoutError) as err:
                raise EngineError(
                    f"no Dask scheduler answers at {cfg.scheduler} within {cfg.connect_timeout_s:g} s ({err})"
                ) from err
            self._client.register_plugin(WorkerSetup(parent_pid=None))
            return
        if cfg.dashboard and not _has("bokeh"):
            raise ConfigError("--dashboard needs Dask's dashboard, which needs bokeh: pip install bokeh")
        n = cfg.workers if cfg.workers is not None else default_workers()
        try:
            with warnings.catch_warnings():
                # The scheduler's HTTP server (health checks, no dashboard) takes another port on 127.0.0.1 when
                # 8787 is taken, by another cluster say, and says so: nothing the user needs to hear about.
                warnings.filterwarnings("ignore", message="Port 8787 is already in use")
                self._cluster = self._local_cluster(dask, n)
        except (OSError, TimeoutError, RuntimeError) as err:
            raise EngineError(f"the local Dask cluster of {n} workers did not start ({err})") from err
        self._client = dask.Client(self._cluster.scheduler_address, set_as_default=False)
        self._client.register_plugin(WorkerSetup(parent_pid=os.getpid()))

    def _local_cluster(self, dask: Any, n: int) -> Any:
        """``n`` worker processes on 127.0.0.1, one thread each, quiet (task errors reach the caller as
        exceptions, not as log lines), their scratch space and the scheduler's in a folder of this engine's own."""
        import dask as dask_core

        self._scratch = tempfile.mkdtemp(prefix="rescuemap-dask-")
        self._janitor = subprocess.Popen([sys.executable, "-I", "-c", _JANITOR, self._scratch], stdin=subprocess.PIPE,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        with dask_core.config.set({"temporary-directory": self._scratch}):  # the scheduler's folder goes there too
            return dask.LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:8787" if self.config.dashboard else None,
                silence_logs=logging.CRITICAL,
                # Read by numba when a worker first imports it: no more threads than the worker has.
                env={"NUMBA_NUM_THREADS": "1"},
                local_directory=self._scratch,  # a worker a nanny restarts later, out of the block, as well
            )

    def _close(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            # The scheduler forgets the tasks nobody waits for: those not started are dropped, those running
            # finish on a cluster of others' (their results dropped) and stop with our workers on a local one.
            _quietly(client.close)
        if cluster is not None:
            # Errors while a cluster is torn down mid-task (closed connections) say nothing the caller needs.
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
            _quietly(cluster.close)
        janitor, self._janitor = self._janitor, None
        if janitor is not None and janitor.stdin is not None:
            with contextlib.suppress(OSError):  # a janitor that is gone: the folder is removed below
                janitor.stdin.write(b"closed")
                janitor.stdin.close()
            janitor.wait()
        if self._scratch is not None:
            shutil.rmtree(self._scratch, ignore_errors=True)  # gone already, unless the janitor could not start
            self._scratch = None

    # ----------------------------------------------------------------------------------------- the cluster
    @property
    def local(self) -> bool:
        """Whether the workers are this engine's own (a local cluster, closed with it)."""
        return self.config.scheduler is None

    @property
    def address(self) -> str:
        """The scheduler's address."""
        return str(self._live().scheduler.address)

    @property
    def workers(self) -> int:
        """How many workers the cluster has (asked of the scheduler at most once a second)."""
        now = time.monotonic()
        if now - self._workers_at >= _WORKERS_EVERY_S:
            self._workers = len(self._live().scheduler_info(n_workers=-1).get("workers", {}))
            self._workers_at = now
        return self._workers

    def run_on_workers(self, fn: Callable[[], Any]) -> dict[str, Any]:
        """``fn()`` run on every worker now: its result by worker address (for checks and tests)."""
        return dict(self._live().run(fn))

    def _live(self) -> Any:
        if self._client is None:
            raise EngineError("the engine is not running: use it in a 'with' block")
        return self._client

    # ----------------------------------------------------------------------------------------- the tasks
    def submit(self, fn: Callable[..., Any], *args: Any, key: str, priority: int = 0) -> Any:
        """Run ``fn(*args)`` on a worker: a Dask future named ``key`` (unique per computation: a key Dask
        already holds is that computation's result). Futures among ``args`` are resolved first; a higher
        ``priority`` runs earlier. ``fn`` and the arguments must pickle."""
        return self._live().submit(fn, *args, key=key, priority=priority, pure=False, retries=0)

    def drain(
        self, units: Mapping[Any, int], progress: Progress | None = None, *, done: int = 0, total: int | None = None
    ) -> None:
        """Wait for every future of ``units``, each worth its number of units of work, and report
        ``progress`` as they finish (``done`` units were done before, of ``total``: by default ``done`` plus
        those of ``units``).

        Raises:
            RescuemapError: the first task that failed raised it (any other error of a task is re-raised too).
            EngineError: a task kept killing its workers, or was lost with the scheduler, or a local cluster has
                had no worker for :data:`NO_WORKERS_S`.
        """
        import distributed

        dask: Any = distributed

        client = self._live()
        total = done + sum(units.values()) if total is None else total
        pending, finished = set(units), 0
        workerless_since = time.monotonic()
        while True:
            workers = self.workers
            if progress is not None:
                progress(Tick(min(done, total), total, finished, len(units), workers))
            if not pending:
                return
            if workers or not self.local:  # a cluster of others' may wait for its workers to join
                workerless_since = time.monotonic()
            elif time.monotonic() - workerless_since > NO_WORKERS_S:
                raise EngineError(
                    f"the local Dask cluster has had no worker for {NO_WORKERS_S:g} s: they failed to start or "
                    "kept dying"
                )
            try:
                with client.as_current():
                    ready, pending = dask.wait(pending, timeout=_POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for future in ready:
                if future.status == "error":
                    err = future.exception()
                    if isinstance(err, dask.KilledWorker):
                        raise EngineError(f"task {future.key} failed: {err}") from err
                    raise err.with_traceback(future.traceback())
                if future.status != "finished":
                    raise EngineError(f"task {future.key} was {future.status} (did the scheduler go away?)")
                done += units[future]
                finished += 1


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _quietly(fn: Callable[[], Any]) -> None:
    """Run a step of tearing the engine down; its failure (a cluster already gone) must not hide why."""
    try:
        fn()
    except Exception:  # best effort while stopping: the error that stopped us is the one to see
        logging.getLogger(__name__).debug("engine teardown step failed", exc_info=True)
