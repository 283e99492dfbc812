"""Mutated inputs through ``rescuemap map-bag`` and ``rescuemap export``, as a stranger would hand them over: bags
truncated or with flipped bytes, without ``/tf``, with NaN / -1 / +-inf ranges or a wrong ``frame_id``, empty;
map files truncated or with a field removed, retyped or cut; exports into a missing or refusing folder.

Each refusal is one line on stderr, ``rescuemap: error: FILE: ...`` naming the problem, exit code 1 (the CLI's
convention for a user error), no traceback, and nothing written: no output, no temporary file beside it.
"""

from __future__ import annotations

import math
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_scenes import scan_batches

from rescuemap.cli import main
from rescuemap.io.bags import open_bag, write_readings_bag
from rescuemap.io.pcd import read_pcd
from rescuemap.io.ply import read_ply
from rescuemap.mapping.voxelmap import VoxelMap


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small PTZ raster (81 stops) as a ROS 1 file, a ROS 2 sqlite3 folder and an MCAP folder."""
    tmp = tmp_path_factory.mktemp("bags")
    b = scan_batches(np.pi / 8)
    return {storage: write_readings_bag(tmp / (f"{storage}.bag" if storage == "ros1" else storage), b,
                                        storage=storage)
            for storage in ("ros1", "sqlite3", "mcap")}  # fmt: skip


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], file: Path, *problem: str) -> str:
    """Run ``argv``: exit 1 and one line ``rescuemap: error: FILE: ...`` holding every ``problem``; returns it."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rescuemap: error: {file}: "), err
    for p in problem:
        assert p in err, err
    return err


def _nothing_written(folder: Path, *kept: str) -> None:
    assert sorted(p.name for p in folder.iterdir()) == sorted(kept)


def _data_file(bag: Path) -> Path:
    return bag if bag.is_file() else next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))


def _copy_with(bag: Path, dst: Path, data: bytes) -> Path:
    """A copy of ``bag`` at ``dst`` whose data file holds ``data`` (a ROS 2 folder keeps its metadata)."""
    if bag.is_file():
        dst.write_bytes(data)
        return dst
    dst.mkdir()
    for p in bag.iterdir():
        (dst / p.name).write_bytes(data if p == _data_file(bag) else p.read_bytes())
    return dst


@pytest.mark.parametrize(
    ("storage", "fractions"),
    [("ros1", (0.0, 13, 100, 1 / 3, 1 / 2, -1)), ("sqlite3", (0.0, 100, 1 / 2)), ("mcap", (0.0, 8, 200, 1 / 2, -20))],
)
def test_a_truncated_bag_is_one_line_naming_it(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], storage: str, fractions: tuple[float]
) -> None:
    raw = _data_file(bags[storage]).read_bytes()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for k, f in enumerate(fractions):
        # A float is a share of the file, an int a byte offset (negative: from the end).
        cut = int(len(raw) * f) if isinstance(f, float) else (f if f >= 0 else len(raw) + f)
        bag = _copy_with(bags[storage], tmp_path / f"t{k}{'.bag' if storage == 'ros1' else ''}", raw[:cut])
        _refused(capsys, ["map-bag", str(bag), "--out", str(out_dir / "m.npz")], bag, "cannot read the bag (")
    _nothing_written(out_dir)


def test_a_sqlite_bag_cut_in_its_last_free_bytes_still_reads_whole(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Not every cut is damage: the last page of this database has no row in its final 10 bytes, and SQLite
    # reads every message; the map is the whole bag's.
    raw = _data_file(bags["sqlite3"]).read_bytes()
    bag = _copy_with(bags["sqlite3"], tmp_path / "cut", raw[:-10])
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "m.npz")]) == 0
    assert "readings fused 162, skipped 0" in capsys.readouterr().out


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_flipped_bytes_give_one_line_naming_the_bag_or_a_whole_map(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], storage: str
) -> None:
    raw = _data_file(bags[storage]).read_bytes()
    rng = np.random.default_rng(7)
    refused = 0
    for k in range(6):
        data = bytearray(raw)
        for i in rng.integers(0, len(data), 20).tolist():
            data[i] ^= 0xFF
        bag = _copy_with(bags[storage], tmp_path / f"f{k}{'.bag' if storage == 'ros1' else ''}", bytes(data))
        out = tmp_path / f"m{k}.npz"
        code = main(["map-bag", str(bag), "--out", str(out)])
        cap = capsys.readouterr()
        if code == 0:  # flips that fell in values: a map of what was read, complete
            assert VoxelMap.load(out) is not None
            continue
        refused += 1
        assert code == 1 and cap.err.count("\n") == 1 and cap.err.startswith(f"rescuemap: error: {bag}: "), cap.err
        assert not out.exists()
    assert refused >= 3  # 20 flips in a 50 kB bag mostly hit its index, headers or names


def _rewrite(src: Path, dst: Path, keep: Callable[[str], bool], fix: Callable[[str, Any], Any] | None = None) -> Path:
    """``src`` (ROS 1) copied to ``dst`` with only the topics ``keep`` accepts, each message through ``fix``."""
    from rosbags.highlevel import AnyReader

    with AnyReader([src]) as r, open_bag(dst, storage="ros1") as bw:
        for c, t, raw in r.messages():
            if keep(c.topic):
                msg = r.deserialize(raw, c.msgtype)
                bw.write(c.topic, c.msgtype, fix(c.topic, msg) if fix else msg, t, latched=c.topic == "/tf_static")
    return dst


def test_a_bag_without_tf_is_refused_not_mapped_at_one_pose(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Before: exit 0, every reading of the raster fused at the mounts' pose in ptz_tilt (5,382 voxels of nothing).
    bag = _rewrite(bags["ros1"], tmp_path / "notf.bag", lambda t: t != "/tf")
    out = tmp_path / "out"
    out.mkdir()
    static = (
        "the sensor frames (ir, sonar) reach 'ptz_tilt', the root of their tf tree, by static transforms only "
        "(the bag has no /tf topic): every reading would be mapped at one pose; give --fixed-frame ptz_tilt"
    )
    _refused(capsys, ["map-bag", str(bag), "--out", str(out / "m.npz")], bag, static)
    _nothing_written(out)
    # Asked for, the sensor's own frame is a map (a sensor that does not move).
    assert main(["map-bag", str(bag), "--out", str(out / "m.npz"), "--fixed-frame", "ptz_tilt"]) == 0
    assert "fixed frame ptz_tilt" in capsys.readouterr().out
    bag = _rewrite(bags["ros1"], tmp_path / "nostatic.bag", lambda t: t != "/tf_static")
    missing = "frame 'sonar' (the sensor frame of 81 of 81 messages on /sonar, the first message 0) is not in the tf"
    _refused(capsys, ["map-bag", str(bag), "--out", str(out / "n.npz")], bag, missing)
    bag = _rewrite(bags["ros1"], tmp_path / "none.bag", lambda t: not t.startswith("/tf"))
    _refused(capsys, ["map-bag", str(bag), "--out", str(out / "n.npz")], bag, "no transforms on /tf or /tf_static")
    _nothing_written(out, "m.npz")


def _ranges(values: list[float], topics: tuple[str, ...] = ("/sonar",)) -> Callable[[str, Any], Any]:
    """A ``fix`` that gives the messages of ``topics`` the ``values`` in turn."""
    count = [0]

    def fix(topic: str, msg: Any) -> Any:
        if topic in topics:
            msg.range = values[count[0] % len(values)]
            count[0] += 1
        return msg

    return fix


def test_rep_117_and_negative_ranges_are_counted_by_reason_and_mapped_around(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _rewrite(bags["ros1"], tmp_path / "v.bag", lambda t: True,
                   _ranges([math.nan, -1.0, math.inf, -math.inf, 1.5, 1e30]))  # fmt: skip
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "m.npz")]) == 0
    text = capsys.readouterr().out
    # 81 sonar messages, six values in turn: NaN 14 (invalid), -1 14 and 1e30 13 (outside [min, max]), +inf 14
    # (REP 117's no return, fused as free space), -inf 13 (too close), 1.5 m 13 (valid).
    counted = (
        "/sonar: sonar cone (ULTRASOUND), frame sonar: 81 messages, 27 fused (14 no return), skipped: invalid "
        "14 (first: message 0), out_of_range 27 (first: message 1), too_close 13 (first: message 3)"
    )
    assert counted in text
    assert "/ir: IR line (INFRARED), frame ir: 81 messages, 81 fused" in text
    # Nothing usable at all: refused, nothing written.
    bag = _rewrite(bags["ros1"], tmp_path / "nan.bag", lambda t: True, _ranges([math.nan, -1.0], ("/sonar", "/ir")))
    _refused(capsys, ["map-bag", str(bag), "--out", str(tmp_path / "n.npz")], bag, "no reading could be fused",
             "'invalid': ", "'out_of_range': ", "no map written")  # fmt: skip
    assert not (tmp_path / "n.npz").exists()


def test_a_wrong_frame_id_names_the_topic_the_count_and_the_first_message(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    count = [0]

    def typo(topic: str, msg: Any) -> Any:
        if topic == "/sonar":
            count[0] += 1
            if count[0] % 10 == 0:
                msg.header.frame_id = "sonar_lnik"
        return msg

    bag = _rewrite(bags["ros1"], tmp_path / "wf.bag", lambda t: True, typo)
    out = tmp_path / "out"
    out.mkdir()
    named = (
        "frame 'sonar_lnik' (the sensor frame of 8 of 81 messages on /sonar, the first message 9) is not in the "
        "tf tree (frames present in /tf and /tf_static: base_link, ir, ptz_pan, ptz_tilt, sonar, world)"
    )
    _refused(capsys, ["map-bag", str(bag), "--out", str(out / "m.npz")], bag, named)
    _nothing_written(out)


def test_empty_bags_files_and_folders_are_one_line_each(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open_bag(tmp_path / "empty.bag", storage="ros1"):
        pass
    with open_bag(tmp_path / "empty", storage="mcap"):
        pass
    (tmp_path / "zero.bag").write_bytes(b"")
    (tmp_path / "folder").mkdir()
    (tmp_path / "out").mkdir()
    out = str(tmp_path / "out" / "m.npz")
    for name in ("empty.bag", "empty"):
        _refused(capsys, ["map-bag", str(tmp_path / name), "--out", out], tmp_path / name,
                 "no sensor_msgs/Range topics (topics: none)")  # fmt: skip
    _refused(capsys, ["map-bag", str(tmp_path / "zero.bag"), "--out", out], tmp_path / "zero.bag",
             "cannot read the bag (AnyReaderError: File ", "seems to be empty")  # fmt: skip
    _refused(capsys, ["map-bag", str(tmp_path / "folder"), "--out", out], tmp_path / "folder",
             "cannot read the bag (FileNotFoundError: Expected metadata file")  # fmt: skip
    _nothing_written(tmp_path / "out")


def test_a_broken_metadata_yaml_is_one_line(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Before: five lines, the YAML parser's caret under the column.
    bag = _copy_with(bags["sqlite3"], tmp_path / "b", _data_file(bags["sqlite3"]).read_bytes())
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    _refused(capsys, ["map-bag", str(bag), "--out", str(tmp_path / "m.npz")], bag,
             "cannot read the bag (AnyReaderError: Could not load YAML from")  # fmt: skip
    assert not (tmp_path / "m.npz").exists()


@pytest.fixture(scope="module")
def map_file(bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("map") / "m.npz"
    assert main(["map-bag", str(bags["ros1"]), "--out", str(out), "--no-progress"]) == 0
    return out


def test_a_truncated_map_is_one_line_naming_it(
    map_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = map_file.read_bytes()
    for cut in (0, 10, len(raw) // 4, len(raw) // 2, len(raw) - 30, len(raw) - 1):
        src = tmp_path / f"t{cut}.npz"
        src.write_bytes(raw[:cut])
        _refused(capsys, ["export", str(src), "--format", "ply", "--out", str(tmp_path / "o.ply")], src,
                 "truncated or corrupt map file")  # fmt: skip
        src.unlink()
    _nothing_written(tmp_path)


def test_a_map_with_a_field_removed_retyped_or_cut_is_one_line_naming_it(
    map_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with zipfile.ZipFile(map_file) as z:
        assert sorted(z.namelist()) == ["header.npy", "keys_delta.npy", "values.npy"]
    arrays = dict(np.load(map_file, allow_pickle=False))
    n = arrays["values"].size
    wrong = "arrays have wrong types or lengths"
    cases: list[tuple[dict[str, np.ndarray], str]] = [
        ({k: v for k, v in arrays.items() if k != "values"}, "not a rescuemap map file (missing values)"),
        ({k: v for k, v in arrays.items() if k != "header"}, "not a rescuemap map file (missing header)"),
        (arrays | {"values": arrays["values"].astype(np.int32)}, f"{wrong} (values: int32({n},))"),
        (arrays | {"keys_delta": arrays["keys_delta"].astype(np.float32)}, f"{wrong} (keys_delta: float32"),
        (arrays | {"values": arrays["values"][:-1]}, f"header says {n} voxels, file holds {n - 1} (values)"),
        (arrays | {"header": arrays["header"][:-1]}, "truncated or corrupt map file (JSONDecodeError"),
        (arrays | {"header": np.zeros(3)}, f"{wrong} (header: float64(3,))"),
    ]
    for k, (fields, problem) in enumerate(cases):
        src = tmp_path / f"m{k}.npz"
        np.savez(src, allow_pickle=True, **fields)  # the default, named: mypy would match **fields against it
        _refused(capsys, ["export", str(src), "--format", "pcd", "--out", str(tmp_path / "o.pcd")], src, problem)
        src.unlink()
    _nothing_written(tmp_path)


@pytest.mark.parametrize(("fmt", "read"), [("ply", read_ply), ("pcd", read_pcd)])
def test_an_export_into_a_missing_folder_makes_it_and_writes_the_file_whole(
    map_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, read: Callable[[Path], Any]
) -> None:
    # As every output of rescuemap: the missing folders are made (mkdir -p), the file written atomically into it.
    out = tmp_path / "new" / "deeper" / f"m.{fmt}"
    assert main(["export", str(map_file), "--format", fmt, "--out", str(out)]) == 0
    assert len(read(out).points) == len(VoxelMap.load(map_file).occupied(0.7)) > 0
    _nothing_written(out.parent, out.name)


@pytest.mark.parametrize("fmt", ["ply", "pcd"])
def test_an_export_into_a_folder_that_refuses_is_one_line_and_leaves_nothing(
    map_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fmt: str
) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    out = folder / f"m.{fmt}"
    if os.geteuid() != 0:  # a read-only folder refuses everyone but root
        folder.chmod(0o500)
    else:
        real_open = os.open

        def refusing(path: Any, flags: int, *args: Any, **kw: Any) -> int:
            # A new file in the folder, unnamed (O_TMPFILE opens the folder) or named: refused, as 0500 would.
            new = flags & os.O_CREAT or flags & os.O_TMPFILE == os.O_TMPFILE
            if new and folder in (Path(str(path)), Path(str(path)).parent):
                raise PermissionError(13, "Permission denied")
            return real_open(path, flags, *args, **kw)

        monkeypatch.setattr(os, "open", refusing)
    try:
        assert main(["export", str(map_file), "--format", fmt, "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert err == f"rescuemap: error: --out {out}: cannot write in {folder} (Permission denied)\n"
        _nothing_written(folder)
    finally:
        folder.chmod(0o700)
