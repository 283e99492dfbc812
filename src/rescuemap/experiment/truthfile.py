"""The truth file: a :class:`~rescuemap.experiment.truth.Truth` on disk, format ``rescuemap-truth``.

A ``.npz`` (a zip of ``.npy`` members, deflated; zip checks each member's CRC-32 as it is read) holding, in
version 2, the one written:

==========================  ===============================================================================
``format``, ``version``     ``"rescuemap-truth"``, 2
``arena``, ``seed``         which arena (a string, an integer)
``resolution_m``            the grid's voxel edge, metres
``lo_index`` (3,) int64     voxel index of the grid's first cell
``shape`` (3,) int64        cells of the grid along x, y, z
``surface_keys_delta`` (s,) the sorted packed keys of the true surface voxels as differences (the first from
                            0), int64: they deflate to about a megabyte where the distance grid takes 40-70
==========================  ===============================================================================

The distances are not stored: they are the distance transform of the surface, recomputed on load (a second
at 0.02 m). Version 1 (read only, written before the format had a name) held ``surface_keys`` and the distance
grid ``distance_m`` itself, and no ``format`` or ``version``.

Every length and type is checked before it is used; a file that fails a check raises
:class:`~rescuemap.errors.MapFormatError` naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.atomic import atomic_path
from rescuemap.checks import read_npz
from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.experiment.truth import MAX_CELLS, Truth

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "load_truth", "save_truth"]

FORMAT_NAME = "rescuemap-truth"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)

_V1 = ("arena", "seed", "resolution_m", "lo_index", "surface_keys", "distance_m")
_V2 = ("format", "version", "arena", "seed", "resolution_m", "lo_index", "shape", "surface_keys_delta")


def save_truth(truth: Truth, path: str | Path) -> Path:
    """Write ``truth`` to ``path`` (``.npz``) in version 2, atomically (a temporary file, then renamed);
    returns the path."""
    keys = np.ascontiguousarray(truth.surface_keys, np.int64)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: the temporary stays unnamed
        np.savez_compressed(
            f, format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION), arena=np.array(truth.arena),
            seed=np.array(truth.seed), resolution_m=np.array(truth.resolution_m), lo_index=truth.lo_index,
            shape=np.array(truth.shape, np.int64), surface_keys_delta=np.diff(keys, prepend=np.int64(0)),
        )  # fmt: skip
    return Path(path)


def load_truth(path: str | Path) -> Truth:
    """The truth in the file ``path`` (version 1 or 2).

    Raises:
        MapFormatError: the file is missing, not a truth file, of another version, truncated or corrupt, or
            what it holds is inconsistent (keys outside the grid, not ascending); the message names the file.
    """
    p = Path(path)
    try:
        with open(p, "rb") as f:
            one_array = f.read(6) == b"\x93NUMPY"
    except OSError:
        one_array = False  # read_npz names what is wrong with the file
    if one_array:
        raise MapFormatError(f"{p}: not a truth file (one .npy array, not an .npz)")
    # Every member's declared size is checked before its data is read (a damaged header once asked for 8 TiB);
    # their types are checked below, by what each must hold.
    _, names = read_npz(p, "truth file", {})
    members, _ = read_npz(p, "truth file", dict.fromkeys(names, (None, None)))
    version = 1 if "format" not in members and "distance_m" in members else _scalar(p, members, "version", int)
    if version == 1:
        _require(p, members, _V1)
    else:
        _require(p, members, ("format",))
        if _scalar(p, members, "format", str) != FORMAT_NAME:
            raise MapFormatError(f"{p}: not a truth file (format {members['format']!r})")
        if version not in READABLE_VERSIONS:
            raise MapFormatError(f"{p}: truth format version {version} is not one of {READABLE_VERSIONS}")
        _require(p, members, _V2)
    head = (_scalar(p, members, "arena", str), _scalar(p, members, "seed", int))
    resolution_m = _scalar(p, members, "resolution_m", float)
    lo_index = _ints(p, members, "lo_index")
    grid: NDArray[Any] | None = None
    if version == 1:
        grid = members["distance_m"]
        if grid.ndim != 3 or grid.dtype.kind != "f":
            raise MapFormatError(f"{p}: distance_m must be a 3-D float grid, got {grid.dtype}{grid.shape}")
        keys, cells = _ints(p, members, "surface_keys"), (int(grid.shape[0]), int(grid.shape[1]), int(grid.shape[2]))
    else:
        keys, shape = np.cumsum(_ints(p, members, "surface_keys_delta")), _ints(p, members, "shape")
        if shape.shape != (3,):
            raise MapFormatError(f"{p}: shape must be 3 counts, got {shape.shape} (a corrupt file)")
        cells = (int(shape[0]), int(shape[1]), int(shape[2]))
    try:
        return Truth.from_surface(*head, resolution_m, lo_index, cells, keys, distance_m=grid)
    except (ArrayError, ConfigError) as err:
        raise MapFormatError(f"{p}: {err} (a corrupt file)") from err


def _require(p: Path, members: dict[str, Any], names: tuple[str, ...]) -> None:
    missing = [n for n in names if n not in members]
    if missing:
        raise MapFormatError(f"{p}: not a truth file (missing {', '.join(missing)})")


def _scalar(p: Path, members: dict[str, Any], name: str, kind: type[Any]) -> Any:
    _require(p, members, (name,))
    a = members[name]
    want = {str: "U", int: "iu", float: "fiu"}[kind]
    if a.shape != () or a.dtype.kind not in want:
        raise MapFormatError(f"{p}: {name} must be one {kind.__name__}, got {a.dtype}{a.shape} (a corrupt file)")
    return kind(a[()])


def _ints(p: Path, members: dict[str, Any], name: str) -> NDArray[np.int64]:
    a = members[name]
    if a.dtype != np.int64 or a.ndim != 1 or a.size > MAX_CELLS:
        raise MapFormatError(f"{p}: {name} must be a list of int64, got {a.dtype}{a.shape} (a corrupt file)")
    return np.asarray(a, dtype=np.int64)
