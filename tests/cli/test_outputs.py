"""The command line's outputs: one policy for existing files (refuse unless --force), private permissions, OS
errors as one-line messages checked before the work starts, and what an import dropped (issue 16)."""

import errno
import fcntl
import os
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from temporaries import CHILD_WITHOUT_PROC

from rescuemap.atomic import check_output, write_bytes_atomic
from rescuemap.cli import main
from rescuemap.errors import ConfigError
from rescuemap.mapping.voxelmap import VoxelMap

XYZ = b"property float x\nproperty float y\nproperty float z\n"


def _cloud(path: Path) -> Path:
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 4\n" + XYZ + b"end_header\n"
                     b"0 0 0\nnan 1 1\n1 inf 2\n0.5 0.5 0.5\n")  # fmt: skip
    return path


def test_import_says_how_many_nan_points_it_dropped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = _cloud(tmp_path / "c.ply")
    assert main(["import", str(src), "--out", str(tmp_path / "m.npz"), "--resolution", "0.1"]) == 0
    assert "(2 voxels from 2 points of c.ply, 0.1 m; 2 points with a NaN or infinite coordinate dropped)" in (
        capsys.readouterr().out
    )
    assert VoxelMap.load(tmp_path / "m.npz").metadata["dropped_points"] == 2


def _map(tmp_path: Path) -> Path:
    from rescuemap.geometry.grid import pack_keys

    m = VoxelMap(0.1, "dumb")
    m.update_voxels(pack_keys(np.array([[0, 0, 0], [1, 2, 3]])), np.array([0.9, 0.2]))
    return m.save(tmp_path / "m.npz")


EXPORTS = [("ply", "o.ply"), ("pcd", "o.pcd"), ("bt", "o.bt"), ("pointcloud2-bag", "o_bag")]


@pytest.mark.parametrize(("fmt", "name"), EXPORTS)
def test_export_refuses_to_overwrite_unless_forced(
    tmp_path: Path, fmt: str, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _map(tmp_path)
    out = tmp_path / name
    assert main(["export", str(src), "--format", fmt, "--out", str(out)]) == 0
    before = sorted(p.name for p in tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(["export", str(src), "--format", fmt, "--out", str(out)]) == 1
    assert f"--out {out} exists already (give --force to replace it)" in capsys.readouterr().err
    assert main(["export", str(src), "--format", fmt, "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing left beside it


def test_import_and_map_bag_refuse_to_overwrite_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _cloud(tmp_path / "c.ply")
    out = tmp_path / "m.npz"
    out.write_bytes(b"keep me")
    assert main(["import", str(src), "--out", str(out)]) == 1
    assert f"--out {out} exists already (give --force to replace it)" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me"
    assert main(["import", str(src), "--out", str(out), "--force"]) == 0
    assert main(["map-bag", str(tmp_path / "nobag"), "--out", str(out)]) == 1
    assert f"--out {out} exists already" in capsys.readouterr().err  # checked before the bag is even opened


@pytest.mark.parametrize("umask", [0o022, 0o000])
def test_outputs_are_private_whatever_the_umask(tmp_path: Path, umask: int) -> None:
    src = _map(tmp_path)
    old = os.umask(umask)
    try:
        for fmt, name in EXPORTS:
            assert main(["export", str(src), "--format", fmt, "--out", str(tmp_path / name)]) == 0
        shared = tmp_path / "shared.ply"
        shared.write_bytes(b"old")
        shared.chmod(0o644)
        assert main(["export", str(src), "--format", "ply", "--out", str(shared), "--force"]) == 0
    finally:
        os.umask(old)
    for name in ("o.ply", "o.pcd", "o.bt", "shared.ply"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o600, name
    bag = tmp_path / "o_bag"
    assert stat.S_IMODE(bag.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in bag.rglob("*") if f.is_file())


def test_a_stale_temporary_file_is_removed_by_the_next_save(tmp_path: Path) -> None:
    target = tmp_path / "m.npz"
    stale = tmp_path / ".m.npz.k3j_9xq2.tmp.npz"  # what a save killed half-way leaves
    stale.write_bytes(b"half a map")
    other = tmp_path / ".m.npz.b.abcdefgh.tmp"  # a temporary of another file (m.npz.b): not ours to remove
    other.write_bytes(b"x")
    live = tmp_path / ".m.npz.liveone1.tmp"
    fd = os.open(live, os.O_CREAT | os.O_WRONLY, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a save under way elsewhere holds its lock
    try:
        write_bytes_atomic(target, b"new")
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, "m.npz"])
    finally:
        os.close(fd)
    write_bytes_atomic(target, b"newer")
    assert sorted(p.name for p in tmp_path.iterdir()) == [other.name, "m.npz"]


@pytest.mark.parametrize("mode", ["unnamed", "no /proc"])
def test_a_killed_save_leaves_nothing_or_a_temporary_that_the_next_save_removes(tmp_path: Path, mode: str) -> None:
    code = (CHILD_WITHOUT_PROC if mode != "unnamed" else "") + (
        "import os, sys\n"
        "from rescuemap.atomic import atomic_path\n"
        "with atomic_path(sys.argv[1]) as tmp:\n"
        "    open(tmp, 'wb').write(b'half')\n"
        "    os.kill(os.getpid(), 9)\n"
    )
    target = tmp_path / "m.bin"
    env = os.environ | {"PYTHONPATH": os.pathsep.join(sys.path)}
    assert subprocess.run([sys.executable, "-c", code, str(target)], env=env, check=False).returncode == -9
    if mode == "unnamed":  # Linux: the temporary file had no name, and went with the process
        assert list(tmp_path.iterdir()) == []
    else:  # where the OS has no unnamed files: mkstemp's hidden name stays until the next save of the file
        (left,) = tmp_path.iterdir()
        assert left.name.startswith(".m.bin.") and left.name.endswith(".tmp")
    write_bytes_atomic(target, b"whole")
    assert [p.name for p in tmp_path.iterdir()] == ["m.bin"] and target.read_bytes() == b"whole"


def test_an_out_that_is_a_folder_or_in_a_folder_that_refuses_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    src = _map(tmp_path)
    folder = tmp_path / "dir"
    folder.mkdir()
    assert main(["export", str(src), "--format", "ply", "--out", str(folder)]) == 1
    assert capsys.readouterr().err == f"rescuemap: error: --out {folder} is a folder; give the name of a file\n"
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["export", str(src), "--format", "pointcloud2-bag", "--out", str(afile), "--force"]) == 1
    assert capsys.readouterr().err == f"rescuemap: error: --out {afile} is a file; give the name of a folder\n"
    assert main(["import", str(_cloud(tmp_path / "c.ply")), "--out", str(afile / "m.npz")]) == 1
    assert capsys.readouterr().err == f"rescuemap: error: --out {afile / 'm.npz'}: {afile} is a file, not a folder\n"
    real_open = os.open

    def refusing(path: Any, flags: int, *args: Any, **kw: Any) -> int:
        # A new file in the folder, unnamed (O_TMPFILE opens the folder itself) or by mkstemp: refused, as a
        # read-only folder would (root is let in whatever the permissions say).
        new = flags & os.O_CREAT or flags & os.O_TMPFILE == os.O_TMPFILE
        if new and folder in (Path(str(path)), Path(str(path)).parent):
            raise PermissionError(13, "Permission denied")
        return real_open(path, flags, *args, **kw)

    monkeypatch.setattr(os, "open", refusing)
    loads: list[object] = []
    monkeypatch.setattr(VoxelMap, "load", lambda *a: loads.append(a))
    assert main(["export", str(src), "--format", "ply", "--out", str(folder / "o.ply")]) == 1
    assert capsys.readouterr().err == (
        f"rescuemap: error: --out {folder / 'o.ply'}: cannot write in {folder} (Permission denied)\n"
    )
    assert loads == []  # refused before the map was read


def test_a_full_disk_is_one_line_naming_the_file_and_leaves_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    src = _map(tmp_path)
    real_fsync = os.fsync

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    for fmt, name in (("ply", "o.ply"), ("bt", "o.bt")):
        out = tmp_path / name
        assert main(["export", str(src), "--format", fmt, "--out", str(out)]) == 1
        assert capsys.readouterr().err == f"rescuemap: error: cannot write {out}: No space left on device\n"
    assert main(["import", str(_cloud(tmp_path / "c.ply")), "--out", str(tmp_path / "i.npz")]) == 1
    assert "cannot write" in capsys.readouterr().err
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.ply", "m.npz"]


@pytest.mark.skipif(not Path("/dev/full").is_char_device(), reason="no /dev/full")
def test_a_device_as_an_output_is_refused_not_replaced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Only the check is run: were it to pass, a save would rename a file over /dev/full (as root, it can).
    with pytest.raises(ConfigError, match=r"^--out /dev/full is not a regular file$"):
        check_output("/dev/full", force=True)
    assert Path("/dev/full").is_char_device()


def test_experiment_out_naming_a_file_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "results"
    afile.write_text("x")
    assert main(["experiment", "--quick", "--out", str(afile), "--no-progress"]) == 1
    assert capsys.readouterr().err == f"rescuemap: error: --out {afile} is a file; give the name of a folder\n"


def test_resume_reads_the_finished_records_before_the_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rescuemap.experiment.config import ExperimentConfig
    from rescuemap.experiment.folder import ExperimentFolder
    from rescuemap.experiment.plan import plan, scenes

    config = ExperimentConfig().quick()
    folder = ExperimentFolder(tmp_path / "exp")
    folder.create()
    run = folder.run_record(plan(config)[0].name)
    run.write_text("{ not json")
    assert main(["experiment", "--quick", "--out", str(folder.root), "--resume", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"rescuemap: error: {run}: not readable JSON") and err.count("\n") == 1
    run.unlink()
    scan = folder.scan(*scenes(config)[0])
    folder.scan_record(*scenes(config)[0]).write_text("{}")
    assert main(["experiment", "--quick", "--out", str(folder.root), "--resume", "--no-progress"]) == 1
    assert f"{folder.scan_record(*scenes(config)[0])}: not a ScanRecord" in capsys.readouterr().err
    assert not scan.exists()
