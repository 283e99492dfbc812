"""The truth file: round trip, its format name and version, version-1 files, and every kind of damage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import MapFormatError
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.truthfile import FORMAT_NAME, FORMAT_VERSION, load_truth, save_truth


def _same(a: Truth, b: Truth) -> bool:
    return (
        (a.arena, a.seed, a.resolution_m) == (b.arena, b.seed, b.resolution_m)
        and np.array_equal(a.lo_index, b.lo_index)
        and np.array_equal(a.surface_keys, b.surface_keys)
        and np.array_equal(a.distance_m, b.distance_m)
    )


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_round_trip_names_its_format_and_holds_the_surface_only(truth: Truth, tmp_path: Path) -> None:
    path = save_truth(truth, tmp_path / "t.npz")
    assert path == tmp_path / "t.npz" and [p.name for p in tmp_path.iterdir()] == ["t.npz"]  # no temporary left
    assert _same(load_truth(path), truth)
    parts = _members(path)
    assert str(parts["format"]) == FORMAT_NAME == "rescuemap-truth" and int(parts["version"]) == FORMAT_VERSION == 2
    assert sorted(parts) == sorted(
        ["format", "version", "arena", "seed", "resolution_m", "lo_index", "shape", "surface_keys_delta"]
    )
    assert np.array_equal(np.cumsum(parts["surface_keys_delta"]), truth.surface_keys)
    # The distance grid is recomputed on load, not stored.
    assert path.stat().st_size < truth.surface_keys.nbytes + 4096 < truth.distance_m.nbytes


def test_files_of_version_1_still_load(truth: Truth, tmp_path: Path) -> None:
    old = tmp_path / "v1.npz"
    np.savez(
        old, arena=np.array(truth.arena), seed=np.array(truth.seed), resolution_m=np.array(truth.resolution_m),
        lo_index=truth.lo_index, surface_keys=truth.surface_keys, distance_m=truth.distance_m,
    )  # fmt: skip
    assert _same(load_truth(old), truth)


def _rewrite(truth: Truth, tmp_path: Path, **change: object) -> Path:
    parts = _members(save_truth(truth, tmp_path / "t.npz"))
    parts.update({k: np.asarray(v) for k, v in change.items() if v is not None})
    for k in [k for k, v in change.items() if v is None]:
        del parts[k]
    np.savez(tmp_path / "bad.npz", **parts)  # type: ignore[arg-type]
    return tmp_path / "bad.npz"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"shape": np.array([1, 1, 1], np.int64)}, r"bad.npz: surface voxels outside the truth's grid \(1, 1, 1\)"),
        ({"format": "rescuemap-map"}, r"bad.npz: not a truth file \(format"),
        ({"version": 3}, r"bad.npz: truth format version 3 is not one of \(1, 2\)"),
        ({"surface_keys_delta": None}, r"bad.npz: not a truth file \(missing surface_keys_delta\)"),
        ({"surface_keys_delta": np.array([5.0, 1.0])}, r"surface_keys_delta must be a list of int64, got float64"),
        ({"surface_keys_delta": "descending"}, "bad.npz: surface keys are not strictly ascending"),
        ({"shape": np.array([4, 4], np.int64)}, r"shape must be 3 counts, got \(2,\)"),
        ({"seed": np.array([1, 2])}, r"seed must be one int, got int64\(2,\)"),
        ({"resolution_m": 0.0}, r"bad.npz: resolution_m must be within \[0.005, 1.0\]"),
        ({"lo_index": np.array([0, 0], np.int64)}, r"lo_index must have shape \(3,\)"),
    ],
)
def test_an_inconsistent_file_is_named(truth: Truth, tmp_path: Path, change: dict[str, object], match: str) -> None:
    if isinstance(change.get("surface_keys_delta"), str):  # two voxels of the grid, in the wrong order
        first, second = truth.surface_keys[:2]
        change = {"surface_keys_delta": np.array([second, first - second], np.int64)}
    with pytest.raises(MapFormatError, match=match):
        load_truth(_rewrite(truth, tmp_path, **change))


def test_what_is_not_a_truth_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match=r"none.npz: no such truth file"):
        load_truth(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(MapFormatError, match=r"junk.npz: not a readable truth file"):
        load_truth(tmp_path / "junk.npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(MapFormatError, match=r"one.npy: not a truth file \(one .npy array"):
        load_truth(tmp_path / "one.npy")
    np.savez(tmp_path / "other.npz", values=np.zeros(3))
    with pytest.raises(MapFormatError, match=r"other.npz: not a truth file \(missing version\)"):
        load_truth(tmp_path / "other.npz")


def test_a_damaged_file_is_refused_or_reads_back_the_same(truth: Truth, tmp_path: Path) -> None:
    data = save_truth(truth, tmp_path / "t.npz").read_bytes()
    bad = tmp_path / "bad.npz"
    for n in range(0, len(data), max(1, len(data) // 97)):  # truncated anywhere
        bad.write_bytes(data[:n])
        with pytest.raises(MapFormatError, match=r"bad\.npz: "):
            load_truth(bad)
    refused = 0
    rng = np.random.default_rng(0)
    for i in rng.choice(len(data), 300, replace=False):  # one byte flipped: zip's CRC-32s catch the members'
        damaged = bytearray(data)
        damaged[i] ^= 0xFF
        bad.write_bytes(bytes(damaged))
        try:
            back = load_truth(bad)
        except MapFormatError:
            refused += 1
        else:
            assert _same(back, truth), f"byte {i} flipped changed the truth without an error"
    assert refused > 150
