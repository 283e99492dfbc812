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
    np.savez(path, header=blob, allow_pickle=True, **arrays)  # the default, named: mypy would match **arrays against it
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
        ({"bounds_m": [[0.0, 0.0]]}, r"bad header \(ConfigError: bounds_m must be null or two corners of three "),
        ({"bounds_m": "abc"}, r"bad header \(ConfigError: bounds_m must be null or two corners .* got 'abc'\)"),
        ({"bounds_m": [[0, 0, 0], [1, 1, float("nan")]]}, r"bad header \(ConfigError: bounds_m must be null"),
        ({"metadata": [1]}, r"bad header \(ConfigError: metadata must be a table, got list\)"),
        ({"count": -1}, r"bad header \(count must be a whole number >= 0, got -1\)"),
        ({"count": 2.5}, r"bad header \(count must be a whole number >= 0, got 2.5\)"),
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
    with pytest.raises(MapFormatError, match=r"arrays have wrong types or lengths \(values: float64\(24,\)\)"):
        read_map(_write_raw(tmp_path / "f64.npz", header, keys_delta=deltas, values=values.astype(np.float64)))
    with pytest.raises(MapFormatError, match=r"header says 24 voxels, file holds 23 \(keys_delta\)"):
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


def test_a_header_that_is_a_number_or_a_string_is_refused(tmp_path: Path) -> None:
    _, deltas, values = _good()
    for blob, kind in ((b"17", "int"), (b'"map"', "str"), (b"null", "NoneType")):
        path = tmp_path / f"{kind}.npz"
        np.savez(path, header=np.frombuffer(blob, np.uint8), keys_delta=deltas, values=values)
        with pytest.raises(MapFormatError, match=rf"not a rescuemap map file \(format '{kind}'\)"):
            read_map(path)


def test_nan_and_infinite_values_are_refused(tmp_path: Path) -> None:
    header, deltas, values = _good()
    values[[3, 7, 9]] = [np.nan, np.inf, -np.inf]
    header["sha256"] = checksum(np.cumsum(deltas), values)
    path = _write_raw(tmp_path / "nan.npz", header, keys_delta=deltas, values=values)
    with pytest.raises(MapFormatError, match=r"nan\.npz: 3 values are NaN or infinite \(first: voxel 3\)"):
        VoxelMap.load(path)


def _npy_declaring(shape: tuple[int, ...], dtype: str, data: bytes = b"") -> bytes:
    """An .npy member whose header declares ``shape`` whatever data follows."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def test_declared_shapes_are_checked_against_the_count_before_any_data_is_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    header, deltas, values = _good()
    path = golden_map().save(tmp_path / "m.npz")
    reads: list[int] = []
    real_read = zipfile.ZipExtFile.read

    def counting_read(self: zipfile.ZipExtFile, n: int = -1) -> bytes:
        reads.append(n)
        return real_read(self, n)

    huge = tmp_path / "huge.npz"
    with zipfile.ZipFile(huge, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("header.npy", _npy_declaring((len(json.dumps(header)),), "|u1", json.dumps(header).encode()))
        z.writestr("keys_delta.npy", _npy_declaring((1 << 40,), "<i8", deltas.tobytes()))
        z.writestr("values.npy", _npy_declaring((24,), "<f4", values.tobytes()))
    monkeypatch.setattr(zipfile.ZipExtFile, "read", counting_read)
    with pytest.raises(MapFormatError, match=r"huge\.npz: header says 24 voxels, file holds 1099511627776"):
        read_map(huge)
    assert max(reads) < 1 << 20  # nothing near the declared 8 TiB was asked for
    # The count itself inflated, the shapes agreeing: the zip's own sizes give it away before the data is read.
    header["count"] = 1 << 27
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("header.npy", _npy_declaring((len(json.dumps(header)),), "|u1", json.dumps(header).encode()))
        z.writestr("keys_delta.npy", _npy_declaring((1 << 27,), "<i8", deltas.tobytes()))
        z.writestr("values.npy", _npy_declaring((1 << 27,), "<f4", values.tobytes()))
    reads.clear()
    with pytest.raises(MapFormatError, match=r"bomb\.npz: truncated or corrupt map file \(member keys_delta declares "
                       r"1073741824 bytes of data, holds 192\)"):  # fmt: skip
        read_map(bomb)
    assert max(reads) < 1 << 20
    assert read_map(path).keys.size == 24


def test_a_zip_member_that_claims_more_than_deflate_can_give_is_refused(tmp_path: Path) -> None:
    path = golden_map().save(tmp_path / "m.npz")
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("values.npy")
    # The central directory's uncompressed size of values.npy (offset 24 in its record), set to 1 GiB.
    cd = raw.rfind(b"PK\x01\x02" + raw[raw.find(b"PK\x01\x02") + 4 : raw.find(b"PK\x01\x02") + 6])
    at = raw.find(b"values.npy", cd) - 46
    assert int.from_bytes(raw[at + 24 : at + 28], "little") in (info.file_size, 0xFFFFFFFF)
    raw[at + 24 : at + 28] = (1 << 30).to_bytes(4, "little")
    bad = tmp_path / "claims.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(MapFormatError, match=r"claims\.npz: truncated or corrupt map file"):
        read_map(bad)


def test_random_bytes_folders_and_unreadable_files_get_their_own_messages(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    noise = tmp_path / "noise.npz"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(MapFormatError, match=r"noise\.npz: truncated or corrupt map file") as info:
        read_map(noise)
    assert "allow_pickle" not in str(info.value)
    (tmp_path / "sub").mkdir()
    with pytest.raises(MapFormatError, match=r"sub: is a folder, not a map file"):
        read_map(tmp_path / "sub")
    path = golden_map().save(tmp_path / "m.npz")

    def refuse(*_: object, **__: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(zipfile, "ZipFile", refuse)
    with pytest.raises(MapFormatError, match=r"m\.npz: cannot read the map file \(permission denied\)") as info:
        read_map(path)
    assert "corrupt" not in str(info.value)


def test_flipped_bytes_give_map_format_errors_only(tmp_path: Path) -> None:
    golden = golden_map()
    raw = golden.save(tmp_path / "m.npz").read_bytes()
    rng = np.random.default_rng(16)
    path = tmp_path / "f.npz"
    refused = 0
    for _ in range(300):
        data = bytearray(raw)
        for i in rng.integers(0, len(data), rng.integers(1, 4)):
            data[i] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(data))
        try:
            loaded = VoxelMap.load(path)
        except MapFormatError:
            refused += 1
            continue
        # A flip the format does not check (a zip timestamp, a comment) must leave the map as it was.
        assert loaded == golden
    assert refused > 200


if __name__ == "__main__":  # writes the golden file of the current version (see the module docstring)
    golden_map().save(GOLDEN.with_name(f"map_v{FORMAT_VERSION}.npz"))
