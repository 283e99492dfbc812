"""The worker pool: tasks run in forked workers, their progress is counted, a failure stops the pool."""

from __future__ import annotations

import os
import time

import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.pool import WorkerPool, report_progress


def _square(x: int) -> tuple[int, int]:
    report_progress(x)
    return x * x, os.getpid()


def _fail(x: int) -> None:
    raise ConfigError(f"task {x} failed")


def _sleep(seconds: float) -> None:
    time.sleep(seconds)


def test_tasks_run_in_workers_and_report_their_progress() -> None:
    report_progress(5)  # outside a pool: nothing to report to, nothing happens
    with WorkerPool(2) as pool:
        futures = [pool.submit(_square, x) for x in (1, 2, 3)]
        results = sorted(f.result(timeout=60) for f in futures)
        assert pool.wait(set(futures), timeout_s=1.0) == set(futures)
        reported, deadline = 0, time.monotonic() + 10
        while reported < 6 and time.monotonic() < deadline:  # the workers' queue may still be delivering
            reported += pool.progress()
            time.sleep(0.01)
    assert [r for r, _ in results] == [1, 4, 9]
    assert all(pid != os.getpid() for _, pid in results)
    assert reported == 6


def test_a_failed_task_stops_the_pool_and_its_error_reaches_the_caller() -> None:
    start = time.perf_counter()

    def run() -> None:
        with WorkerPool(2) as pool:
            pool.submit(_sleep, 30.0)
            pool.submit(_fail, 7).result(timeout=30)

    with pytest.raises(ConfigError, match="task 7 failed"):
        run()
    assert time.perf_counter() - start < 20  # the sleeping worker was stopped, not waited for
