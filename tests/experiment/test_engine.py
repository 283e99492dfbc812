"""The engine: its options, tasks on a local Dask cluster, what its workers are set up with, errors, and that
killing the main process of a run leaves no worker behind."""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from leftovers import assert_nothing_left, command, dask_workers

from rescuemap._jitcache import cache_root
from rescuemap.errors import ConfigError, EngineError
from rescuemap.experiment import engine as engine_module
from rescuemap.experiment.engine import Engine, EngineConfig, Tick


def _square(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def _fail(x: int) -> None:
    raise ConfigError(f"task {x} failed")


def _worker_state() -> tuple[object, int, str]:
    import numba

    return signal.getsignal(signal.SIGINT), numba.get_num_threads(), str(cache_root())


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    with Engine(EngineConfig(workers=2)) as e:
        yield e


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"workers": 0}, r"--workers must be within \[1, 256\], got 0"),
        ({"scheduler": "8786"}, r"--scheduler must be an address like tcp://host:8786, got '8786'"),
        ({"scheduler": "tcp://a b:1"}, "--scheduler must be an address"),
        ({"scheduler": "tcp://127.0.0.1:8786", "workers": 2}, "--workers starts local workers"),
        ({"scheduler": "tcp://127.0.0.1:8786", "dashboard": True}, "--dashboard serves a local cluster's"),
        ({"connect_timeout_s": 0.0}, "connect_timeout_s must be > 0"),
    ],
)
def test_bad_options_are_refused(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        EngineConfig(**kwargs)  # type: ignore[arg-type]


def test_a_bare_host_and_port_means_tcp() -> None:
    assert EngineConfig(scheduler="127.0.0.1:8786").scheduler == "tcp://127.0.0.1:8786"


def test_tasks_run_in_worker_processes_and_progress_counts_them(engine: Engine) -> None:
    assert engine.local and engine.workers == 2 and engine.address.startswith("tcp://127.0.0.1:")
    futures = {engine.submit(_square, x, key=f"square-{x}"): 10 for x in range(5)}
    ticks: list[Tick] = []
    engine.drain(futures, ticks.append, done=7, total=57)
    assert ticks[0] == Tick(7, 57, 0, 5, 2) and ticks[-1] == Tick(57, 57, 5, 5, 2)
    assert all(a.done <= b.done for a, b in itertools.pairwise(ticks))
    results = sorted(f.result() for f in futures)
    assert [r for r, _ in results] == [0, 1, 4, 9, 16]
    assert all(pid != os.getpid() for _, pid in results)


def test_workers_leave_ctrl_c_to_us_match_numba_threads_and_share_our_kernel_cache(engine: Engine) -> None:
    states = engine.run_on_workers(_worker_state)
    assert len(states) == 2
    for sigint, threads, cache in states.values():
        assert sigint == signal.SIG_IGN  # Ctrl-C reaches the process group: the main process stops the cluster
        assert threads == 1  # one thread a worker, and numba's the same
        assert cache == str(cache_root())  # the compiled kernels are those this process would load


def test_a_tasks_error_reaches_the_caller_as_it_was_raised(engine: Engine) -> None:
    with pytest.raises(ConfigError, match="task 7 failed"):
        engine.drain({engine.submit(_fail, 7, key="fail-7"): 1})


def test_a_local_cluster_left_without_workers_is_an_engine_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(engine_module, "NO_WORKERS_S", 1.0)
    with Engine(EngineConfig(workers=1)) as e:
        e._cluster.scale(0)  # as if every worker had died and none came back
        deadline = time.monotonic() + 30
        while e.workers and time.monotonic() < deadline:
            time.sleep(0.2)
        with pytest.raises(EngineError, match="has had no worker for 1 s"):
            e.drain({e.submit(_square, 3, key="square-orphan"): 1})


def test_no_scheduler_at_the_address_is_an_engine_error() -> None:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(EngineError, match=rf"no Dask scheduler answers at tcp://127.0.0.1:{port} within 2 s"):
        Engine(EngineConfig(scheduler=f"tcp://127.0.0.1:{port}", connect_timeout_s=2.0)).__enter__()


@pytest.mark.skipif(importlib.util.find_spec("bokeh") is not None, reason="bokeh is installed: a dashboard can start")
def test_a_dashboard_needs_bokeh() -> None:
    with pytest.raises(ConfigError, match="--dashboard needs Dask's dashboard, which needs bokeh"):
        Engine(EngineConfig(workers=1, dashboard=True)).__enter__()


def test_an_engine_out_of_its_block_says_so() -> None:
    with pytest.raises(EngineError, match="not running"):
        Engine().submit(_square, 1, key="square-1")


# --------------------------------------------------------------------- no worker outlives the main process
#: A child that watches its parent as the engine's local workers do, and a parent that waits for it forever.
_WATCHER = """
import os, subprocess, sys, time
if sys.argv[1] == "child":
    from rescuemap.experiment._worker import _exit_with
    print(os.getpid(), flush=True)
    _exit_with(int(sys.argv[2]))
else:
    child = subprocess.Popen([sys.executable, "-c", sys.argv[2], "child", str(os.getpid()), sys.argv[2]],
                             stdout=sys.stdout)
    time.sleep(600)
"""


def test_a_worker_watching_its_parent_exits_when_the_parent_is_killed() -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c", _WATCHER, "parent", _WATCHER], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert parent.stdout is not None
        child = psutil.Process(int(parent.stdout.readline()))
        assert child.is_running() and child.ppid() == parent.pid
        parent.kill()
        parent.wait()
        gone, _ = psutil.wait_procs([child], timeout=5)  # it polls every PARENT_POLL_S = 0.5 s
        assert gone == [child]
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(parent.pid, signal.SIGKILL)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killing_the_main_process_leaves_no_worker_behind(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "run"
    args = ["experiment", "--quick", "--out", str(out), "--workers", "2", "--no-report", "--no-progress"]
    with command(args, tmp_path, watched=[out]) as cmd:
        # At work, the scans under way.
        cmd.wait_until(lambda: len(dask_workers(cmd.proc.pid)) >= 2 and bool(list(out.glob("scans/*.json"))), 120)
        assert len(dask_workers(cmd.proc.pid)) == 2
        # No process, no temporary file: a worker mid-save leaves none; Dask's scratch folder goes too.
        assert_nothing_left(cmd, sig)
