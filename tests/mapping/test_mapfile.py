"""The map's native format (mapping.mapfile): round trips, the files of earlier releases, refusal of bad files.

``data/map_v2.npz`` is :func:`golden_map` saved by the release before the format had a module of its own; the
current writer must give its members byte for byte. Should a new format version come, keep this file (it must
still load) and add one of the new version (``python tests/mapping/test_mapfile.py`` writes it, with the name
of the current version).
"""

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.mapfile import FORMAT_VERSION, MapContents, checksum, read_map, write_map
from rescuemap.mapping.voxelmap import VoxelMap

GOLDEN = Path(__file__).parent / "data" / "map_v2.npz"


def golden_map() -> VoxelMap:
    """A small map with every setting away from its default: 24 voxels of a Bayes map, prior 0.5."""
    ijk = np.array([[i, j, k] for i in (-3, 0, 2) for j in (-1, 4) for k in (-2, 0, 1, 7)])
    m = VoxelMap(
        0.05, {"name": "bayes", "prior": 0.5}, max_occupied=0.9, bounded_model=True,
        bounds_m=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), metadata={"position": 2, "sensor": "sonar"},
    )  # fmt: skip
    m.update_voxels(pack_keys(ijk), np.linspace(0.05, 0.95, len(ijk)))
    return m


def _members(path: Path) -> dict[str, tuple[int, bytes]]:
    """Each member's compression and bytes (the zip's timestamps aside)."""
    with zipfile.ZipFile(path) as z:
        return {i.filename: (i.compress_type, z.read(i)) for i in z.infolist()}


def _contents(**change: Any) -> MapContents:
    fields: dict[str, Any] = {
        "resolution_m": 0.02,
        "fusion": {"name": "logodds", "clamp_min": 0.12, "clamp_max": 0.97, "prior": 0.5},
        "max_occupied": 0.9,
        "bounded_model": True,
        "bounds_m": ((-1.0, -2.0, -3.0), (1.0, 2.0, 3.0)),
        "metadata": {"sensor": "ir", "positions": [1, 2]},
        "keys": np.array([-5, 3, 4, 1 << 40], np.int64),
        "values": np.array([0.5, -1.25, 2.0, 0.0], np.float32),
    }
    return MapContents(**(fields | change))


def _write_raw(path: Path, header: dict[str, Any], **arrays: np.ndarray) -> Path:
    """A file with the given header and members, as a careless or old writer would leave it."""
    blob = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(path, header=blob, **arrays)
    return path


def test_contents_round_trip(tmp_path: Path) -> None:
    c = _contents()
    back = read_map(write_map(tmp_path / "c.npz", c))
    assert (back.resolution_m, back.fusion, back.max_occupied, back.bounded_model, back.bounds_m, back.metadata) == (
        c.resolution_m, c.fusion, c.max_occupied, c.bounded_model, c.bounds_m, c.metadata,
    )  # fmt: skip
    assert back.keys.dtype == np.int64 and back.values.dtype == np.float32
    np.testing.assert_array_equal(back.keys, c.keys)
    np.testing.assert_array_equal(back.values, c.values)
    empty = read_map(write_map(tmp_path / "e.npz", _contents(keys=np.empty(0, np.int64), values=np.empty(0))))
    assert empty.keys.size == 0 and empty.values.dtype == np.float32 and empty.bounds_m is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz", "e.npz"]  # no temporary file left behind


def test_the_file_of_the_release_before_loads_and_is_written_byte_for_byte(tmp_path: Path) -> None:
    m = golden_map()
    loaded = VoxelMap.load(GOLDEN)
    assert loaded == m and loaded.metadata == m.metadata and loaded.bounds_m == m.bounds_m
    assert _members(m.save(tmp_path / "g.npz")) == _members(GOLDEN)
    assert m.header()["version"] == FORMAT_VERSION == 2
    header = json.loads(bytes(np.load(GOLDEN)["header"]))
    assert header["count"] == 24 and header["sha256"] == checksum(m.keys, m.values)


def test_version_1_still_loads_and_files_are_compact(tmp_path: Path) -> None:
    m = golden_map()
    m.update_voxels(pack_keys(np.stack(np.meshgrid(*[np.arange(4, 14)] * 3), -1)), np.full(1000, 0.7))
    path = m.save(tmp_path / "m.npz")
    assert path.stat().st_size < 0.6 * (m.keys.nbytes + m.values.nbytes)
    # A version-1 file (raw keys, uncompressed) written by an earlier release.
    header = m.header() | {"version": 1, "sha256": checksum(m.keys, m.values)}
    old = _write_raw(tmp_path / "v1.npz", header, keys=m.keys, values=m.values)
    assert VoxelMap.load(old) == m
    # Each version keeps its keys in its own member.
    with pytest.raises(MapFormatError, match=r"v1k\.npz: not a rescuemap map file \(missing keys_delta\)"):
        read_map(_write_raw(tmp_path / "v1k.npz", header | {"version": 2}, keys=m.keys, values=m.values))


def test_truncated_and_corrupt_files(tmp_path: Path) -> None:
    path = golden_map().save(tmp_path / "m.npz")
    raw = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(MapFormatError, match=r"cut\.npz: truncated or corrupt"):
        VoxelMap.load(cut)
    flipped = tmp_path / "flip.npz"
    with zipfile.ZipFile(path) as z, zipfile.ZipFile(flipped, "w") as out:
        for name in z.namelist():
            data = bytearray(z.read(name))
            if name == "values.npy":
                data[-1] ^= 0x55
            out.writestr(name, bytes(data))
    with pytest.raises(MapFormatError, match=r"flip\.npz: checksum mismatch"):
        VoxelMap.load(flipped)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(MapFormatError, match=r"other\.npz: not a rescuemap map file \(missing header\)"):
        VoxelMap.load(other)
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(MapFormatError, match=r"text\.npz: truncated or corrupt"):
        VoxelMap.load(text)
    with pytest.raises(MapFormatError, match="no such map file"):
        VoxelMap.load(tmp_path / "missing.npz")


def _good() -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    m = golden_map()
    header = m.header() | {"sha256": checksum(m.keys, m.values)}
    return header, np.diff(m.keys, prepend=np.int64(0)), m.values.copy()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"format": "other"}, r"not a rescuemap map file \(format 'other'\)"),
        ({"version": 3}, r"map format version 3 is not one of \(1, 2\)"),
        ({"version": True}, r"map format version True is not one of"),
        ({"count": 5}, "header says 5 voxels, file holds 24"),
        ({"sha256": "0" * 64}, "checksum mismatch"),
        ({"resolution_m": None}, r"bad header \(resolution_m must be a number"),
        ({"resolution_m": 5.0}, r"bad header \(resolution_m must be within"),
        ({"fusion": {"name": "mean"}}, r"bad header \(fusion method must be one of"),
        ({"fusion": "bayes"}, r"bad header \(ConfigError: fusion must be a table"),
        ({"bounds_m": [[0.0, 0.0]]}, r"bad header \(IndexError"),
        ({"max_occupied": 0.0}, r"bad header \(max_occupied must be within \(0, 1\]"),
    ],
)
def test_a_bad_header_is_refused(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    header, deltas, values = _good()
    path = _write_raw(tmp_path / "bad.npz", header | change, keys_delta=deltas, values=values)
    with pytest.raises(MapFormatError, match=r"bad\.npz: " + match):
        VoxelMap.load(path)


def test_a_header_that_is_not_a_table_or_lacks_a_setting_is_refused(tmp_path: Path) -> None:
    header, deltas, values = _good()
    path = tmp_path / "list.npz"
    np.savez(path, header=np.frombuffer(b"[1, 2]", np.uint8), keys_delta=deltas, values=values)
    with pytest.raises(MapFormatError, match=r"not a rescuemap map file \(format 'list'\)"):
        read_map(path)
    del header["resolution_m"]
    with pytest.raises(MapFormatError, match=r"bad header \(KeyError: 'resolution_m'\)"):
        read_map(_write_raw(tmp_path / "lack.npz", header, keys_delta=deltas, values=values))


def test_bad_arrays_are_refused(tmp_path: Path) -> None:
    header, deltas, values = _good()
    with pytest.raises(MapFormatError, match=r"arrays have wrong types or lengths \(int64\(24,\), float64\(24,\)\)"):
        read_map(_write_raw(tmp_path / "f64.npz", header, keys_delta=deltas, values=values.astype(np.float64)))
    with pytest.raises(MapFormatError, match=r"arrays have wrong types or lengths \(int64\(23,\), float32\(24,\)\)"):
        read_map(_write_raw(tmp_path / "short.npz", header, keys_delta=deltas[:-1], values=values))
    with pytest.raises(MapFormatError, match=r"not a rescuemap map file \(missing values\)"):
        read_map(_write_raw(tmp_path / "novalues.npz", header, keys_delta=deltas))
    # Keys out of order, with a checksum that matches them: refused all the same.
    swapped = np.cumsum(deltas)[[0, 2, 1, *range(3, 24)]]
    header["sha256"] = checksum(swapped, values)
    path = _write_raw(tmp_path / "order.npz", header, keys_delta=np.diff(swapped, prepend=np.int64(0)), values=values)
    with pytest.raises(MapFormatError, match=r"order\.npz: keys must be strictly ascending; key 2 is not above key 1"):
        read_map(path)


def test_contents_are_checked_at_construction() -> None:
    with pytest.raises(ArrayError, match="keys must be strictly ascending; key 1 is not above key 0"):
        _contents(keys=np.array([3, 3, 4, 5]))
    with pytest.raises(ArrayError, match=r"values must have shape \(4,\), got \(3,\)"):
        _contents(values=np.zeros(3, np.float32))
    with pytest.raises(ArrayError, match=r"keys must have shape \(n,\), got \(2, 2\)"):
        _contents(keys=np.zeros((2, 2), np.int64), values=np.zeros(2, np.float32))
    with pytest.raises(ConfigError, match="fusion must be a table with a method name"):
        _contents(fusion={"prior": 0.5})


if __name__ == "__main__":  # writes the golden file of the current version (see the module docstring)
    golden_map().save(GOLDEN.with_name(f"map_v{FORMAT_VERSION}.npz"))
