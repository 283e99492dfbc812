"""The atomic writes the engine's tasks rely on: a record published once whatever writes it again, and a folder
cleared of the temporary files of killed writers but never of a live writer's."""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path

from rescuemap.atomic import remove_temporaries, write_text_once


def test_a_file_written_once_keeps_its_first_content(tmp_path: Path) -> None:
    target = tmp_path / "records" / "task.json"
    assert write_text_once(target, '{"f1": 0.5}\n') is True
    assert write_text_once(target, '{"f1": 0.9}\n') is False  # a task run again after its worker died
    assert target.read_text() == '{"f1": 0.5}\n'
    assert stat.S_IMODE(target.stat().st_mode) == 0o600  # private, as every output
    assert [p.name for p in target.parent.iterdir()] == ["task.json"]  # no temporary left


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


def test_abandon_temporaries_removes_the_saves_under_way_and_nothing_else(tmp_path: Path) -> None:
    """What a worker does before ``os._exit`` when its main process is gone: the temporary file of a save in
    progress goes, the target and the files already published stay."""
    from rescuemap.atomic import abandon_temporaries, atomic_path, write_text_atomic

    write_text_atomic(tmp_path / "done.json", "{}")
    (tmp_path / "target.json").write_text("old")
    with atomic_path(tmp_path / "target.json") as tmp:
        tmp.write_text("half")
        assert abandon_temporaries() == 1
        assert not tmp.exists()
        assert abandon_temporaries() == 0  # each once
        tmp.write_text("half")  # the writer goes on (it would not, in a process ending now): it publishes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["done.json", "target.json"]
