"""The visibility record and its file: each sensor's own mask beside the mask of both, older versions refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.experiment.visibility import (
    VISIBILITY_VERSION,
    Visibility,
    check_visibility,
    load_visibility,
    save_visibility,
)


def _vis(sonar: list[int], ir: list[int], mask: list[int] | None = None) -> Visibility:
    both = sorted(set(sonar) | set(ir)) if mask is None else mask
    return Visibility(
        resolution_m=0.02, mask=np.array(both, np.int64), free=np.array([1, 5], np.int64),
        occupied=np.array([7], np.int64), stop_origins_m=np.zeros((2, 3, 3)),
        stop_axes=np.tile(np.array([1.0, 0.0, 0.0]), (2, 3, 1)), heldout_every=5,
        mask_sonar=np.array(sonar, np.int64), mask_ir=np.array(ir, np.int64),
    )  # fmt: skip


def test_each_sensors_mask_and_the_mask_of_both() -> None:
    v = _vis([10, 20, 30], [20, 40])
    assert v.mask.tolist() == [10, 20, 30, 40]
    assert v.mask_of("sonar").tolist() == [10, 20, 30] and v.mask_of("ir").tolist() == [20, 40]
    assert v.mask_of("both") is v.mask
    with pytest.raises(ConfigError, match="sensor"):
        v.mask_of("lidar")


def test_a_mask_that_is_not_the_union_of_the_sensors_is_refused() -> None:
    with pytest.raises(ArrayError, match="union of mask_sonar and mask_ir"):
        _vis([10, 20], [30], mask=[10, 20])
    with pytest.raises(ArrayError, match="mask_ir keys must be sorted and unique"):
        _vis([10], [40, 20])


def test_the_file_keeps_every_mask(tmp_path: Path) -> None:
    v = _vis([10, 20, 30], [20, 40])
    w = load_visibility(save_visibility(v, tmp_path / "v.npz"))
    for name in ("mask", "mask_sonar", "mask_ir", "free", "occupied", "stop_origins_m", "stop_axes"):
        np.testing.assert_array_equal(getattr(w, name), getattr(v, name))
    assert (w.resolution_m, w.heldout_every) == (0.02, 5) and VISIBILITY_VERSION == 5


@pytest.mark.parametrize(
    ("version", "lacks"),
    [
        (1, "the stops' frames"),
        (2, "each sensor's own mask"),
        (3, "masks of the mapped stops alone"),
        (4, "first-echo masks"),
    ],
)
def test_older_versions_are_refused_naming_what_they_lack(tmp_path: Path, version: int, lacks: str) -> None:
    v = _vis([10, 20, 30], [20, 40])
    path = save_visibility(v, tmp_path / "v.npz")
    with np.load(path) as z:
        parts = {k: z[k] for k in z.files if not k.startswith(("mask_sonar", "mask_ir"))}
    parts["version"] = np.array(version)
    old = tmp_path / "old.npz"
    np.savez(old, **parts)
    # The header check a resumed experiment makes before any work refuses it alike.
    for read in (load_visibility, check_visibility):
        with pytest.raises(MapFormatError, match=rf"old.npz: visibility version {version} lacks {lacks}.*version 5"):
            read(old)
    parts["version"] = np.array(9)
    np.savez(old, **parts)
    for read in (load_visibility, check_visibility):
        with pytest.raises(MapFormatError, match="version 9 is not a visibility file"):
            read(old)


def test_the_header_check_passes_this_version_and_names_a_missing_file(tmp_path: Path) -> None:
    check_visibility(save_visibility(_vis([10], [20]), tmp_path / "v.npz"))
    with pytest.raises(MapFormatError, match=r"gone\.npz: not a readable visibility file"):
        check_visibility(tmp_path / "gone.npz")
