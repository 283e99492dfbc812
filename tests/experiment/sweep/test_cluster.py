"""A sweep on a real Dask cluster on 127.0.0.1: a ``dask scheduler`` and two ``dask worker`` processes, one of
them killed mid-sweep. Every record is there exactly once and equal to those of the same sweep on a local
cluster of one worker: the results depend neither on the number of workers nor on the order tasks finish in,
nor on a worker dying. Ctrl-C stops a sweep cleanly and --resume finishes it to the same records."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

import rescuemap
from rescuemap.cli import main
from rescuemap.experiment.engine import Engine, EngineConfig
from rescuemap.experiment.sweep.config import load_sweep_config
from rescuemap.experiment.sweep.plan import plan
from rescuemap.experiment.sweep.records import SweepFolder, SweepResults

from ._configs import sweep_toml

pytestmark = pytest.mark.slow

#: 24 tasks of about 0.1-0.3 s: long enough to kill a worker in the middle, short enough for a test.
SWEEP_TOML = sweep_toml(["2"], 0.05, 0.1)
CLI = "import sys; from rescuemap.cli import main; sys.exit(main(sys.argv[1:]))"


def _env() -> dict[str, str]:
    """This environment, with this copy of the package first on the path of the processes it starts."""
    src = str(Path(rescuemap.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _records(out: Path) -> list[Path]:
    return sorted((out / "records").glob("*.json")) if (out / "records").is_dir() else []


def _same(a: SweepResults, b: SweepResults) -> bool:
    return len(a.records) == len(b.records) and all(x.same_result(y) for x, y in zip(a.records, b.records, strict=True))


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_text(SWEEP_TOML)
    return path


@pytest.fixture(scope="module")
def reference(config: Path, tmp_path_factory: pytest.TempPathFactory) -> SweepResults:
    """The sweep on a local cluster of one worker, undisturbed."""
    out = tmp_path_factory.mktemp("reference") / "out"
    assert main(["sweep", "--config", str(config), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    return SweepFolder(out).read_results()


@contextlib.contextmanager
def _cluster(tmp: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, each in a session of its own."""
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    assert dask, "the dask command comes with distributed"
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    log = open(tmp / "cluster.log", "wb")  # noqa: SIM115 - open for the cluster's lifetime
    commands = [[dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"]]
    commands += [
        [dask, "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{n}",
         "--local-directory", str(tmp / f"w{n}")]
        for n in (1, 2)
    ]  # fmt: skip
    try:
        # The workers retry until the scheduler listens (distributed's connect timeout, 30 s).
        procs += [subprocess.Popen(c, env=_env(), stdout=log, stderr=log, start_new_session=True) for c in commands]
        deadline = time.monotonic() + 60
        with Engine(EngineConfig(scheduler=address, connect_timeout_s=30)) as e:
            while e.workers < 2 and time.monotonic() < deadline:
                time.sleep(0.2)
            assert e.workers == 2, (tmp / "cluster.log").read_text(errors="replace")
        yield address, procs[1:]
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        log.close()


def test_a_worker_killed_mid_sweep_loses_nothing(config: Path, reference: SweepResults, tmp_path: Path) -> None:
    out = tmp_path / "out"
    total = len(plan(load_sweep_config(config)))
    with _cluster(tmp_path) as (address, workers):
        sweep = subprocess.Popen(
            [sys.executable, "-c", CLI, "sweep", "--config", str(config), "--out", str(out), "--scheduler", address,
             "--no-report", "--no-progress"],
            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 120
        while len(_records(out)) < 6 and sweep.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        killed_at = len(_records(out))
        os.killpg(workers[0].pid, signal.SIGKILL)  # the worker and its nanny, mid-task
        stdout, stderr = sweep.communicate(timeout=180)
    assert sweep.returncode == 0, stderr
    assert 6 <= killed_at < total, "the sweep was not under way when the worker was killed"
    assert f"{total} tasks in" in stdout and "on 1 worker:" in stdout  # the other worker finished the sweep
    names = [p.stem for p in _records(out)]
    assert sorted(names) == sorted(t.name for t in plan(load_sweep_config(config)))  # each task exactly once
    assert not list((out / "records").glob(".*.tmp*")), "a temporary file of the killed worker was left"
    results = SweepFolder(out).read_results()
    assert _same(results, reference)
    assert results.workers == 1 and reference.workers == 1


def test_ctrl_c_stops_a_sweep_cleanly_and_resume_finishes_it(
    config: Path, reference: SweepResults, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI, "sweep", "--config", str(config), "--out", str(out), "--workers", "2",
         "--no-report", "--no-progress"],
        env=_env(), start_new_session=True, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while len(_records(out)) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "rescuemap: interrupted" in err and "Traceback" not in err
    assert not list((out / "records").glob(".*.tmp*")), "a temporary file was left behind"
    done = len(_records(out))
    assert 4 <= done < len(reference.records) and not (out / "sweep.json").exists()
    args = ["sweep", "--config", str(config), "--out", str(out), "--workers", "2", "--no-report", "--no-progress"]
    assert main([*args, "--resume"]) == 0
    assert _same(SweepFolder(out).read_results(), reference)
