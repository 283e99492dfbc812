"""Killing ``rescuemap live`` mid-run (SIGKILL or SIGTERM of its main process), while it saves its map every
0.3 s and writes an MCAP, serves Foxglove and our viewer: no process and no temporary file is left within 10 s,
and the map file is the last complete save (issue 16, the kill test)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from leftovers import assert_nothing_left, command, open_under

from rescuemap.mapping.voxelmap import VoxelMap

#: 46 x 46 stops of the yellow arena: far longer than the test waits.
LONG = ["live", "--arena", "yellow", "--step-deg", "4", "--no-progress", "--save-every", "0.3"]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
@pytest.mark.parametrize("mcap", [False, True], ids=["out", "out+mcap+servers"])
def test_killing_live_leaves_no_process_no_temporary_and_the_last_saved_map(
    tmp_path: Path, sig: signal.Signals, mcap: bool
) -> None:
    run = tmp_path / "run"
    run.mkdir()
    out = run / "live.npz"
    args = [*LONG, "--out", str(out)]
    if mcap:  # the MCAP is written the whole run through: an open (unnamed) file of the folder
        args += ["--mcap", str(run / "run.mcap"), "--foxglove", "0", "--view", "0"]
    with command(args, tmp_path, watched=[run]) as cmd:
        cmd.wait_until(lambda: out.exists() and (not mcap or open_under(cmd.proc.pid, run)))
        assert_nothing_left(cmd, sig)
    assert len(VoxelMap.load(out)) > 0  # a complete map: the last save before the kill
    assert sorted(p.name for p in run.iterdir()) == ["live.npz"]  # the MCAP under way was never published
