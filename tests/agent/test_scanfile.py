"""The scan file: round trip, today's unversioned files (version 1), and every way a file can be wrong."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rescuemap.agent.scan import Scan
from rescuemap.agent.scanfile import ARRAYS, FORMAT_NAME, FORMAT_VERSION, load_scan, save_scan
from rescuemap.errors import MapFormatError
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR


def _scan(n: int = 3) -> Scan:
    """A scan of ``n`` stops panning left from a robot at (1, 2, 0.1), ideal readings 1 cm off the noisy ones."""
    base = np.repeat(pose_to_transform(1.0, 2.0, 0.1, yaw=0.5)[None], n, axis=0)
    pan, tilt = np.linspace(-0.2, 0.2, n), np.full(n, -0.1)
    stamp = 10.0 + 0.5 * np.arange(n, dtype=np.float64)
    batches = []
    for spec, d in ((SONAR, 1.5 + 0.25 * np.arange(n, dtype=np.float64)), (IR, np.full(n, 2.0))):
        poses = sensor2world(base, pan, tilt, spec.mount_xyz_m)
        batches.append(ReadingBatch(spec.name, stamp, d, poses, base, pan, tilt))
    return Scan("2", batches[0], batches[1], batches[0].distance_m - 0.01, np.full(n, np.nan), 1.25)


def _assert_same(a: Scan, b: Scan) -> None:
    assert (a.position, a.settle_s, len(a)) == (b.position, b.settle_s, len(b))
    for sensor in ("sonar", "ir"):
        for f in ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad"):
            np.testing.assert_array_equal(getattr(getattr(a, sensor), f), getattr(getattr(b, sensor), f))
    np.testing.assert_array_equal(a.sonar_ideal_m, b.sonar_ideal_m)
    np.testing.assert_array_equal(a.ir_ideal_m, b.ir_ideal_m)  # NaN where not known, kept


def _write_v1(scan: Scan, path: Path) -> Path:
    """A scan file as ``Scan.save`` wrote it before the format had a name: no header, 0-d position and settle_s."""
    arrays = {"position": np.array(scan.position), "settle_s": np.array(scan.settle_s)}
    for name, b in (("sonar", scan.sonar), ("ir", scan.ir)):
        for f in ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad"):
            arrays[f"{name}.{f}"] = getattr(b, f)
    arrays["sonar_ideal_m"] = scan.sonar_ideal_m
    arrays["ir_ideal_m"] = scan.ir_ideal_m
    np.savez(path, allow_pickle=True, **arrays)  # the default, named: mypy would match **arrays against it
    return path


def _header(path: Path) -> dict[str, Any]:
    with np.load(path) as z:
        header: dict[str, Any] = json.loads(bytes(z["header"]).decode("utf-8"))
    return header


def _rewrite(path: Path, out: Path, **changes: np.ndarray | dict[str, Any] | None) -> Path:
    """``path`` with some members replaced (a header dict is written as JSON bytes) or, given None, removed."""
    with np.load(path) as z:
        members = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            del members[k]
        else:
            members[k] = np.frombuffer(json.dumps(v).encode(), np.uint8) if isinstance(v, dict) else v
    np.savez(out, **members)
    return out


def test_round_trip_keeps_every_value_and_names_the_format(tmp_path: Path) -> None:
    scan = _scan()
    path = scan.save(tmp_path / "s.npz")
    _assert_same(Scan.load(path), scan)
    h = _header(path)
    assert (h["format"], h["version"], h["position"], h["settle_s"], h["count"]) == ("rescuemap-scan", 2, "2", 1.25, 3)
    assert FORMAT_NAME == "rescuemap-scan" and FORMAT_VERSION == 2
    assert len(h["sha256"]) == 64
    # The methods and the module's functions are the same format.
    _assert_same(load_scan(save_scan(scan, tmp_path / "t.npz")), scan)


def test_an_empty_scan_round_trips(tmp_path: Path) -> None:
    scan = _scan(0)
    back = Scan.load(scan.save(tmp_path / "empty.npz"))
    assert len(back) == 0 and back.position == "2"


def test_the_write_is_atomic_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    _scan().save(tmp_path / "s.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]


def test_a_version_1_file_written_before_the_format_had_a_name_still_loads(tmp_path: Path) -> None:
    scan = _scan()
    _assert_same(Scan.load(_write_v1(scan, tmp_path / "old.npz")), scan)


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (
            {"header": {"format": "rescuemap-map", "version": 2}},
            r"not a rescuemap scan file \(format 'rescuemap-map'\)",
        ),
        ({"header": {"format": "rescuemap-scan", "version": 3}}, r"scan format version 3 is not one of \(1, 2\)"),
        ({"header": [1, 2]}, r"not a rescuemap scan file \(its header is not a JSON object\)"),
        ({"ir_ideal_m": None}, "scan file lacks ir_ideal_m"),
        ({"ir.pan_rad": np.zeros(2)}, r"ir\.pan_rad is float64\(2,\), expected float64\(3,\)"),
        ({"sonar.stamp_s": np.arange(3)}, r"sonar\.stamp_s is int64\(3,\), expected float64\(3,\)"),
        ({"sonar.distance_m": np.array([1.5, 1.75, 9.0])}, r"checksum mismatch \(the file is corrupt\)"),
    ],
)
def test_a_foreign_or_damaged_file_is_named_in_the_error(tmp_path: Path, damage: dict[str, Any], match: str) -> None:
    good = _scan().save(tmp_path / "good.npz")
    if isinstance(damage.get("header"), list):
        damage = {"header": np.frombuffer(json.dumps(damage["header"]).encode(), np.uint8)}
    elif "header" in damage:
        damage = {"header": {**_header(good), **damage["header"]}}
    bad = _rewrite(good, tmp_path / "bad.npz", **damage)
    with pytest.raises(MapFormatError, match=rf"bad\.npz: {match}"):
        Scan.load(bad)


def test_a_count_that_disagrees_with_the_arrays_is_refused(tmp_path: Path) -> None:
    good = _scan().save(tmp_path / "good.npz")
    bad = _rewrite(good, tmp_path / "bad.npz", header={**_header(good), "count": 4})
    with pytest.raises(MapFormatError, match=r"bad\.npz: header says 4 stops, the file holds 3"):
        load_scan(bad)


def test_a_file_that_is_no_scan_at_all_is_named(tmp_path: Path) -> None:
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MapFormatError, match=r"junk\.npz: not a readable scan file \(not an \.npz archive\)"):
        Scan.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", keys=np.arange(3))
    with pytest.raises(MapFormatError, match=r"other\.npz: not a rescuemap scan file \(no header; members keys\)"):
        Scan.load(tmp_path / "other.npz")
    with pytest.raises(MapFormatError, match=r"missing\.npz: no such scan file"):
        Scan.load(tmp_path / "missing.npz")


def test_a_truncated_file_is_corrupt(tmp_path: Path) -> None:
    data = _scan().save(tmp_path / "good.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFormatError, match=r"cut\.npz: not a readable scan file"):
        Scan.load(tmp_path / "cut.npz")
    assert zipfile.is_zipfile(tmp_path / "good.npz")


def test_the_checksum_covers_every_array(tmp_path: Path) -> None:
    good = _scan().save(tmp_path / "good.npz")
    for name in ARRAYS:
        with np.load(good) as z:
            changed = z[name].copy()
        changed.reshape(-1)[0] = 123.0
        bad = _rewrite(good, tmp_path / "bad.npz", **{name: changed})
        with pytest.raises(MapFormatError, match="checksum mismatch"):
            load_scan(bad)
