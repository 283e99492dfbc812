"""Killing ``rescuemap sweep`` mid-run (SIGKILL or SIGTERM of its main process) leaves neither a Dask worker nor
a temporary file behind within 10 s (issue 16, the kill test)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from leftovers import assert_nothing_left, command, dask_workers


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killing_a_sweep_leaves_no_worker_and_no_temporary_file(
    small_sweep: Path, tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "out"
    args = ["sweep", "--config", str(small_sweep), "--out", str(out), "--workers", "2", "--no-progress", "--no-report"]
    with command(args, tmp_path, watched=[out]) as cmd:
        # At work: both workers up, the output folder made, and a moment for the first tasks to begin.
        cmd.wait_until(lambda: len(dask_workers(cmd.proc.pid)) == 2 and (out / "records").is_dir())
        time.sleep(2.0)
        assert len(cmd.seen) >= 3  # the two workers and the janitor of their scratch folder
        assert_nothing_left(cmd, sig)
