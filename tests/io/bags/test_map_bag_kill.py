"""Killing ``rescuemap map-bag`` of a bag that takes a second or more (SIGKILL or SIGTERM of its main process),
while it reads and maps and while it saves the map: no process and no temporary file is left within 10 s, and an earlier
map at ``--out`` stays as it was (issue 16, the kill test)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from bag_scenes import scan_batches
from leftovers import assert_nothing_left, command, open_under

from rescuemap.io.bags import write_readings_bag


@pytest.fixture(scope="module")
def big_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A raster of 8,281 stops of the box room, sonar and IR (16,562 readings): seconds to map at 0.02 m."""
    return write_readings_bag(tmp_path_factory.mktemp("kill") / "big", scan_batches(np.radians(2.0)))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
@pytest.mark.parametrize("when", ["mapping", "saving"])
def test_killing_map_bag_leaves_no_process_and_no_temporary(
    big_bag: Path, tmp_path: Path, sig: signal.Signals, when: str
) -> None:
    maps = tmp_path / "maps"
    maps.mkdir()
    out = maps / "m.npz"
    out.write_bytes(b"the earlier map")
    args = ["map-bag", str(big_bag), "--out", str(out), "--force", "--no-progress"]
    with command(args, tmp_path, watched=[maps]) as cmd:
        if when == "mapping":  # the bag being read and its readings fused, before any save
            cmd.wait_until(lambda: open_under(cmd.proc.pid, big_bag))
            # A quiet machine reads and maps this bag in about a second, a loaded one in tens: kill early.
            time.sleep(0.1)
            assert cmd.proc.poll() is None and not open_under(cmd.proc.pid, maps)
        else:  # the map's file being written (its temporary has no name: only the process's descriptor shows it)
            cmd.wait_until(lambda: open_under(cmd.proc.pid, maps, min_bytes=1), freeze=True)
        assert_nothing_left(cmd, sig)
    assert sorted(p.name for p in maps.iterdir()) == ["m.npz"] and out.read_bytes() == b"the earlier map"
