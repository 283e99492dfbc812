"""Atomic writes: a temporary file without a name where the OS has them (a kill leaves nothing), a named one
where it has not, and the same guarantees from both: private files whatever the umask, a record published once
whatever writes it again, a folder cleared of the temporary files of killed writers but never of a live
writer's (issue 16, items 6 and 7)."""

from __future__ import annotations

import fcntl
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

import numpy as np
import pytest
from temporaries import CHILD_WITHOUT_PROC, MODES, use_temporaries

from rescuemap.atomic import (
    abandon_temporaries,
    atomic_path,
    remove_temporaries,
    write_atomic,
    write_bytes_atomic,
    write_text_atomic,
    write_text_once,
)
from rescuemap.mapping.voxelmap import VoxelMap


@pytest.fixture(params=MODES)
def unnamed(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> bool:
    """Each test below once with unnamed temporaries and once for every way an OS can refuse them."""
    return use_temporaries(monkeypatch, request.param)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_save_under_way_has_no_name_where_the_os_allows(tmp_path: Path, unnamed: bool) -> None:
    (tmp_path / "m.bin").write_bytes(b"old")
    with atomic_path(tmp_path / "m.bin") as tmp:
        tmp.write_bytes(b"new")
        hidden = [n for n in _names(tmp_path) if n != "m.bin"]
        assert (hidden == []) is unnamed and str(tmp).startswith("/proc/self/fd/") is unnamed
        assert (tmp_path / "m.bin").read_bytes() == b"old"  # the target is untouched until the end
    assert _names(tmp_path) == ["m.bin"] and (tmp_path / "m.bin").read_bytes() == b"new"


def test_a_writer_that_insists_on_an_extension_gets_a_named_temporary(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "a.npz", suffix=".npz") as tmp:
        np.savez(tmp, x=np.arange(3))  # appends .npz to a name without it
        assert tmp.name.startswith(".a.npz.") and tmp.name.endswith(".tmp.npz") and tmp.parent == tmp_path
    assert _names(tmp_path) == ["a.npz"] and np.load(tmp_path / "a.npz")["x"].tolist() == [0, 1, 2]


@pytest.mark.parametrize("umask", [0o022, 0o000, 0o277])
def test_files_are_private_whatever_the_umask_and_replacing_a_shared_one(
    tmp_path: Path, unnamed: bool, umask: int
) -> None:
    shared = tmp_path / "shared.json"
    shared.write_text("old")
    shared.chmod(0o644)
    old = os.umask(umask)
    try:
        write_text_atomic(tmp_path / "new.json", "{}")
        write_text_atomic(shared, "{}")
        assert write_text_once(tmp_path / "once.json", "{}")
    finally:
        os.umask(old)
    for name in ("new.json", "shared.json", "once.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o600, name
    assert _names(tmp_path) == ["new.json", "once.json", "shared.json"]


def test_a_file_written_once_keeps_its_first_content(tmp_path: Path, unnamed: bool) -> None:
    target = tmp_path / "records" / "task.json"
    assert write_text_once(target, '{"f1": 0.5}\n') is True
    assert write_text_once(target, '{"f1": 0.9}\n') is False  # a task run again after its worker died
    assert target.read_text() == '{"f1": 0.5}\n'
    assert stat.S_IMODE(target.stat().st_mode) == 0o600  # private, as every output
    assert _names(target.parent) == ["task.json"]  # no temporary left
    # Two writers racing: the second finds the name taken at its link, and its file goes.
    with atomic_path(tmp_path / "other") as tmp:  # the first writer's link happens while the second writes
        tmp.write_bytes(b"")
        assert write_text_once(tmp_path / "race.json", "first") is True
    assert write_text_once(tmp_path / "race.json", "second") is False
    assert (tmp_path / "race.json").read_text() == "first" and _names(tmp_path) == ["other", "race.json", "records"]


def test_a_failed_write_leaves_the_target_and_nothing_else(tmp_path: Path, unnamed: bool) -> None:
    target = tmp_path / "m.bin"
    target.write_bytes(b"old")

    def half_then_fail(f: IO[bytes]) -> None:
        f.write(b"half")
        raise ZeroDivisionError

    with pytest.raises(ZeroDivisionError):
        write_atomic(target, half_then_fail)
    assert _names(tmp_path) == ["m.bin"] and target.read_bytes() == b"old"


def test_the_temporaries_of_killed_writers_go_and_a_live_writers_stay(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    dead = [tmp_path / ".a.json.k3j_9xq2.tmp", tmp_path / "maps" / ".m.npz.abcdefgh.tmp.npz"]
    for p in dead:
        p.write_bytes(b"half")
    kept = [tmp_path / "a.json", tmp_path / ".hidden", tmp_path / "maps" / "x.tmp"]  # not temporaries of ours
    for p in kept:
        p.write_bytes(b"x")
    live = tmp_path / "maps" / ".r.npz.liveone1.tmp.npz"
    fd = os.open(live, os.O_CREAT | os.O_WRONLY, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a write under way (another worker) holds its lock
    try:
        assert remove_temporaries(tmp_path) == 2
        assert not any(p.exists() for p in dead) and all(p.exists() for p in kept) and live.exists()
    finally:
        os.close(fd)
    assert remove_temporaries(tmp_path) == 1 and not live.exists()  # its writer is gone now


def test_abandon_temporaries_removes_the_saves_under_way_and_nothing_else(tmp_path: Path, unnamed: bool) -> None:
    """What a worker does before ``os._exit`` when its main process is gone: the temporary file of a save in
    progress goes (an unnamed one has nothing to remove: it ends with the process), the target and the files
    already published stay."""
    write_text_atomic(tmp_path / "done.json", "{}")
    (tmp_path / "target.json").write_text("old")
    with atomic_path(tmp_path / "target.json") as tmp:
        tmp.write_text("half")
        assert abandon_temporaries() == (0 if unnamed else 1)
        assert tmp.exists() is unnamed
        assert abandon_temporaries() == 0  # each once
        tmp.write_text("half")  # the writer goes on (it would not, in a process ending now): it publishes
    assert _names(tmp_path) == ["done.json", "target.json"]


#: A child that saves a small map, then (the same save, :func:`write_map`) a map of argv[2] voxels over it,
#: printing "saving" before the big save (made without the cost of fusing its voxels).
_BIG_SAVE = """
import dataclasses, sys
import numpy as np
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.mapfile import write_map
from rescuemap.mapping.voxelmap import VoxelMap
target, n = sys.argv[1], int(sys.argv[2])
small = VoxelMap(0.1, "dumb")
small.update_voxels(pack_keys(np.array([[0, 0, 0], [1, 2, 3]])), np.array([0.9, 0.2]))
small.save(target)
keys = np.arange(n, dtype=np.int64) * 7
values = np.random.default_rng(0).random(n).astype(np.float32)
print("saving", flush=True)
write_map(target, dataclasses.replace(small.contents(), keys=keys, values=values))
print("saved", flush=True)
"""


def _writing(pid: int, folder: Path) -> bool:
    """Whether process ``pid`` holds a file of ``folder`` open that has grown past a megabyte."""
    fds = Path(f"/proc/{pid}/fd")
    for fd in fds.iterdir():
        try:
            if os.readlink(fd).startswith(f"{folder}{os.sep}") and fd.stat().st_size > 1 << 20:
                return True
        except OSError:
            continue
    return False


@pytest.mark.parametrize("mode", ["unnamed", pytest.param("no /proc", marks=pytest.mark.slow)])
def test_a_big_save_killed_half_way_leaves_only_the_earlier_file(tmp_path: Path, mode: str) -> None:
    target = tmp_path / "m.npz"
    code = (CHILD_WITHOUT_PROC if mode != "unnamed" else "") + _BIG_SAVE
    env = os.environ | {"PYTHONPATH": os.pathsep.join(sys.path)}
    child = subprocess.Popen([sys.executable, "-c", code, str(target), "4000000"], env=env,
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert child.stdout is not None and child.stdout.readline() == "saving\n"
        deadline = time.monotonic() + 60
        while not _writing(child.pid, tmp_path):
            assert time.monotonic() < deadline and child.poll() is None, "the save ended before it was killed"
            time.sleep(0.005)
        child.send_signal(signal.SIGKILL)
        assert child.wait(timeout=10) == -signal.SIGKILL
    finally:
        child.kill()
        child.wait()
    left = [n for n in _names(tmp_path) if n != "m.npz"]
    if mode == "unnamed":
        assert left == []  # nothing at all: the unnamed file went with its process
    else:
        assert len(left) == 1 and left[0].startswith(".m.npz.") and ".tmp" in left[0]  # what mkstemp leaves
        write_bytes_atomic(tmp_path / "m.npz.other", b"")
        VoxelMap.load(target).save(target)  # the next save of that file removes it
        assert _names(tmp_path) == ["m.npz", "m.npz.other"]
    assert len(VoxelMap.load(target)) == 2  # the earlier, complete map
