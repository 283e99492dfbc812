"""The process pool the experiment's work runs in: forked workers that report progress and stop cleanly.

Kept apart from the scheduling so that it can be swapped for another executor: :class:`WorkerPool` submits
functions, gathers the progress the workers report with :func:`report_progress`, and on an error or Ctrl-C
stops the workers so that nothing half-written stays behind. Workers leave Ctrl-C to the main process, which
stops them with SIGTERM; a worker that is running a task then unwinds its stack (removing the temporary files
of the atomic writes under way) and exits, one that is waiting exits at once.

What a worker process knows lives in one object, :data:`_worker`: its progress queue and whether it is busy.
In the main process it has no queue, and :func:`report_progress` does nothing.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import FrameType, TracebackType
from typing import Any, Self

__all__ = ["WorkerPool", "report_progress"]


class _Terminated(BaseException):
    """Raised in a worker by SIGTERM, so that the files it was writing are removed as the stack unwinds."""


class _WorkerState:
    """The state of this process as a worker: the queue it reports progress on (None in the main process)
    and whether a task is running."""

    def __init__(self) -> None:
        self.queue: Any = None
        self.busy = False

    def start(self, queue: Any) -> None:
        """Become a worker: report on ``queue``, ignore Ctrl-C, turn SIGTERM into :class:`_Terminated`."""
        self.queue = queue
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, self._on_sigterm)

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        if not self.busy:  # waiting for work: nothing to clean up (and no traceback from the pool's loop)
            os._exit(128 + signal.SIGTERM)
        raise _Terminated

    def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a task; stopped by SIGTERM, exit once its temporary files are gone (SIGTERM's default action
        would kill the worker mid-write and leave them behind)."""
        try:
            self.busy = True
            return fn(*args)
        except _Terminated:
            os._exit(128 + signal.SIGTERM)
        finally:
            self.busy = False


_worker = _WorkerState()


def _init_worker(queue: Any) -> None:
    _worker.start(queue)


def _run(fn: Callable[..., Any], *args: Any) -> Any:
    return _worker.run(fn, *args)


def report_progress(n: int) -> None:
    """Count ``n`` more readings done, from a task in a worker (nothing happens outside a pool)."""
    if _worker.queue is not None and n:
        _worker.queue.put(n)


class WorkerPool:
    """``workers`` forked processes; use it as a context manager: leaving it normally waits for the work,
    leaving it by an exception (a failed task, Ctrl-C) stops the workers first."""

    def __init__(self, workers: int) -> None:
        ctx = mp.get_context("fork")
        self._queue = ctx.Queue()
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(self._queue,)
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Run ``fn(*args)`` in a worker (``fn`` and the arguments must pickle)."""
        return self._pool.submit(_run, fn, *args)

    def wait(self, futures: set[Future[Any]], timeout_s: float) -> set[Future[Any]]:
        """The futures of ``futures`` done within ``timeout_s`` (at least one, unless the time ran out)."""
        done, _ = wait(futures, timeout=timeout_s, return_when=FIRST_COMPLETED)
        return done

    def progress(self) -> int:
        """The readings the workers reported since the last call."""
        n = 0
        while not self._queue.empty():
            n += int(self._queue.get_nowait())
        return n

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        if kind is None:
            self._pool.shutdown(wait=True)
            return
        # Drop the queued work and stop the tasks under way (their outputs are written atomically, so nothing
        # half-written stays behind; --resume redoes them).
        workers = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in workers:
            proc.terminate()
        for proc in workers:  # each removes what it was writing (see _WorkerState.run), then exits
            proc.join(timeout=60)
