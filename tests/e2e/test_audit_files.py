"""Issue 16 audited with mutations its fuzzers did not try (``tests/fuzz`` mutates maps, clouds, trees and bags):
scan files, visibility files, truth files and ``terrain.npz`` with every byte flipped in turn, a member whose
``.npy`` header declares 2^40 rows, members of another dtype or number of dimensions inside a valid archive,
values out of range; and experiment and sweep TOML configurations that are not UTF-8.

Each must be refused with the project's own error, one line naming the file and the problem (never a numpy or
zlib traceback, never 8 TiB asked of the allocator), or read back whole.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from voxel_scenes import box_room

from rescuemap.agent.scan import Scan
from rescuemap.agent.scanfile import load_scan
from rescuemap.analysis.analyze import analyze_map
from rescuemap.analysis.traversability import Traversability
from rescuemap.cli import main
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.config import default_toml, load_config
from rescuemap.experiment.sweep.config import load_sweep_config, sweep_toml
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import load_truth, save_truth
from rescuemap.experiment.visibility import Visibility, load_visibility, save_visibility
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR


def _scan(n: int = 4) -> Scan:
    base = np.repeat(pose_to_transform(1.0, 2.0, 0.1, yaw=0.5)[None], n, axis=0)
    pan, tilt = np.linspace(-0.2, 0.2, n), np.full(n, -0.1)
    stamp = 10.0 + 0.5 * np.arange(n, dtype=np.float64)
    batches = []
    sonar_m = 1.5 + 0.25 * np.arange(n, dtype=np.float64)
    for spec, d in ((SONAR, sonar_m), (IR, np.full(n, 2.0, dtype=np.float64))):
        batches.append(ReadingBatch(spec.name, stamp, d, sensor2world(base, pan, tilt, spec.mount_xyz_m), base,
                                    pan, tilt))  # fmt: skip
    return Scan("2", batches[0], batches[1], batches[0].distance_m - 0.01, batches[1].distance_m, 1.25)


def _visibility() -> Visibility:
    return Visibility(
        resolution_m=0.02, mask=np.array([10, 20, 30, 40], np.int64), free=np.array([1, 5], np.int64),
        occupied=np.array([7], np.int64), stop_origins_m=np.zeros((2, 3, 3)),
        stop_axes=np.tile(np.array([1.0, 0.0, 0.0]), (2, 3, 1)), heldout_every=5,
        mask_sonar=np.array([10, 20, 30], np.int64), mask_ir=np.array([20, 40], np.int64),
    )  # fmt: skip


def _truth() -> Truth:
    """A 6 x 6 x 6 grid of 0.1 m whose surface is a 2 x 2 x 1 patch of voxels."""
    ijk = np.array([[i, j, 2] for i in (2, 3) for j in (2, 3)], np.int64)
    return Truth.from_surface("audit", 0, 0.1, (0, 0, 0), (6, 6, 6), np.sort(pack_keys(ijk)))


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Callable[[Path], Any]]]:
    tmp = tmp_path_factory.mktemp("seeds")
    trav = analyze_map(box_room(0.1).map()).traversability
    return {
        "scan": (_scan().save(tmp / "scan.npz"), load_scan),
        "visibility": (save_visibility(_visibility(), tmp / "vis.npz"), load_visibility),
        "terrain": (trav.save(tmp / "terrain.npz"), Traversability.load),
        "truth": (save_truth(_truth(), tmp / "truth.npz"), load_truth),
    }


def _refused(read: Callable[[Path], Any], path: Path, *words: str) -> str:
    with pytest.raises(MapFormatError) as info:
        read(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _archive(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for n, raw in members.items():
            z.writestr(n, raw)
    return path


def _npy(a: np.ndarray) -> bytes:
    b = io.BytesIO()
    np.save(b, a, allow_pickle=False)
    return b.getvalue()


@pytest.mark.parametrize("kind", ["scan", "visibility", "terrain", "truth"])
def test_every_flipped_byte_is_refused_in_one_line_or_reads_back(
    files: dict[str, tuple[Path, Callable[[Path], Any]]], tmp_path: Path, kind: str
) -> None:
    """Before: a flipped byte in a deflate stream raised zlib.error, one in a compression field
    NotImplementedError, both as tracebacks (visibility and terrain files; scan files the second)."""
    seed, read = files[kind]
    raw = seed.read_bytes()
    path = tmp_path / seed.name
    step = max(1, len(raw) // 1500)
    messages: list[tuple[int, str]] = []
    for at in range(0, len(raw), step):
        b = bytearray(raw)
        b[at] ^= 0xFF
        path.write_bytes(bytes(b))
        try:
            read(path)
        except MapFormatError as err:
            messages.append((at, str(err)))
    bad = [(at, m) for at, m in messages if not m.startswith(f"{path}: ") or "\n" in m]
    assert not bad, bad[:3]
    assert len(messages) > 0.5 * len(range(0, len(raw), step))
    assert sorted(p.name for p in tmp_path.iterdir()) == [seed.name]


@pytest.mark.parametrize("kind", ["scan", "visibility", "terrain", "truth"])
def test_a_member_declaring_2_40_rows_is_refused_before_it_allocates(
    files: dict[str, tuple[Path, Callable[[Path], Any]]], tmp_path: Path, kind: str
) -> None:
    """Before: MemoryError ('Unable to allocate 8.00 TiB') for every member so damaged (truth files too)."""
    seed, read = files[kind]
    members = _members(seed)
    for name, raw in members.items():
        a = np.load(io.BytesIO(raw), allow_pickle=False)
        tail = "" if a.ndim <= 1 else ", ".join(str(s) for s in a.shape[1:])
        header = f"{{'descr': '{a.dtype.str}', 'fortran_order': False, 'shape': ({2**40}, {tail}), }}"
        header = header.ljust(118) + "\n"
        huge = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + raw[len(raw) - a.nbytes :]
        path = _archive(tmp_path / f"{name}.npz", {**members, name: huge})
        _refused(read, path, name.removesuffix(".npy"))


@pytest.mark.parametrize(
    ("kind", "member", "value"),
    [
        ("visibility", "mask_delta", np.array([10, 10, 10, 10], np.int8)),  # int8 wraps keys past 127
        ("visibility", "mask_delta", np.array([10.0, 10.0, 10.0, 10.5])),  # cast to 10
        ("visibility", "free_delta", np.array([1 + 2j, 4])),  # the imaginary part dropped
        ("visibility", "mask_ir_delta", np.array([[20, 20]], np.int64)),  # 2-D, flattened by cumsum
        ("visibility", "stop_axes", np.ones((2, 3, 3), np.float32)),
        ("visibility", "version", np.array("3")),
        ("terrain", "cost", np.zeros((4, 5), np.int64)),
        ("terrain", "step_m", np.zeros((8, 4, 5), np.complex128)),
        ("terrain", "measured", np.zeros((4, 5), np.uint8)),
        ("scan", "sonar.distance_m", np.array(["1.5", "1.75", "2.0", "2.25"])),
    ],
)
def test_a_member_of_another_type_is_refused_not_cast(
    files: dict[str, tuple[Path, Callable[[Path], Any]]], tmp_path: Path, kind: str, member: str, value: np.ndarray
) -> None:
    """Before: each of these loaded (cast silently, a different mask or cost than the file's writer meant)."""
    seed, read = files[kind]
    path = _archive(tmp_path / seed.name, {**_members(seed), f"{member}.npy": _npy(value)})
    _refused(read, path, member)


@pytest.mark.parametrize(
    ("member", "value", "problem"),
    [("cost", 101, "cost"), ("cost", -2, "cost"), ("obstacle", 8, "obstacle"), ("ground_m", -np.inf, "ground_m")],
)
def test_terrain_values_out_of_range_are_refused(
    files: dict[str, tuple[Path, Callable[[Path], Any]]], tmp_path: Path, member: str, value: float, problem: str
) -> None:
    seed, read = files["terrain"]
    members = _members(seed)
    a = np.load(io.BytesIO(members[f"{member}.npy"]), allow_pickle=False).copy()
    a.reshape(-1)[3] = value
    path = _archive(tmp_path / seed.name, {**members, f"{member}.npy": _npy(a)})
    _refused(read, path, problem)


@pytest.mark.parametrize("which", ["experiment", "sweep"])
def test_a_configuration_that_is_not_utf8_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], which: str
) -> None:
    """Before: UnicodeDecodeError escaped load_config and load_sweep_config."""
    text = (default_toml() if which == "experiment" else sweep_toml()).encode()
    path = tmp_path / f"{which}.toml"
    path.write_bytes(text[:200] + b"\xbf\xe2" + text[200:])
    load = load_config if which == "experiment" else load_sweep_config
    with pytest.raises(ConfigError, match=r"^" + str(path) + r": not UTF-8 text \(byte 200"):
        load(path)
    if which == "experiment":
        assert main(["config", "--check", str(path)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{path}: not UTF-8 text" in err, err


def test_a_map_member_with_a_20_kb_npy_header_is_one_line_on_the_terminal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: numpy's 'Header info length (20001) is large ...' came through over three lines."""
    m = box_room(0.1).map()
    members = _members(m.save(tmp_path / "m.npz"))
    a = np.load(io.BytesIO(members["values.npy"]), allow_pickle=False)
    header = f"{{'descr': '{a.dtype.str}', 'fortran_order': False, 'shape': ({a.size},), }}".ljust(20000) + "\n"
    members["values.npy"] = b"\x93NUMPY\x02\x00" + len(header).to_bytes(4, "little") + header.encode() + a.tobytes()
    bad = _archive(tmp_path / "bad.npz", members)
    assert main(["export", str(bad), "--format", "nav2", "--out", str(tmp_path / "nav")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rescuemap: error: {bad}: truncated or corrupt map file"), err
    assert "Header info length (20001) is large" in err and not (tmp_path / "nav").exists()


@pytest.mark.parametrize("suffix", ["ply", "pcd"])
def test_a_cloud_with_a_point_beyond_the_grid_names_the_file_and_the_point(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    """Before: 'points lie outside the addressable grid (+-20972 m at 0.02 m)', without the file."""
    from rescuemap.io.pcd import write_pcd
    from rescuemap.io.ply import write_ply

    write = write_ply if suffix == "ply" else write_pcd
    cloud = write(tmp_path / f"far.{suffix}", np.array([[0.0, 0.0, 0.0], [3.0e4, -2.0, 1.0]]), np.array([0.9, 0.9]))
    assert main(["import", str(cloud), "--out", str(tmp_path / "m.npz")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rescuemap: error: {cloud}: points lie outside"), err
    assert "its farthest point is (30000, -2, 1) m" in err and not (tmp_path / "m.npz").exists()
