"""The map's native file format (``.npz``, format ``rescuemap-map``), versioned; what ``VoxelMap.save``/``load`` use.

A map file is a zip of three ``.npy`` members that numpy opens as it is (``np.load``):

* ``header``: uint8, UTF-8 JSON with sorted keys: ``format`` (``rescuemap-map``), ``version``,
  ``resolution_m``, ``method`` (the fusion method's name), ``fusion`` (its name and parameters),
  ``max_occupied``, ``bounded_model``, ``sensor_model`` (the inverse model(s) and their parameters; absent
  when ``max_occupied`` and ``bounded_model`` say it all), ``deconvolve`` (the settings a sonar sweep was
  deconvolved with, :class:`~rescuemap.mapping.deconvolve.Deconvolution`; absent when none was), ``bounds_m``
  (two corners, or null),
  ``count`` (voxels), ``metadata`` (free JSON) and ``sha256``, the SHA-256 of the keys as little-endian int64
  followed by the values as little-endian float32;
* the keys (int64, strictly ascending): version 2 stores them as differences, ``keys_delta`` (the first one
  absolute: sorted keys differ by small steps and deflate about a hundredfold), version 1 as they are,
  ``keys``;
* ``values``: float32, one per key (a probability or a log-odds, as the method defines).

Version 2 (written) deflates every member at level 1; version 1 (still read) was uncompressed. A file is
written to a temporary name and renamed (:mod:`rescuemap.atomic`); on reading, every length, type, the voxel
count and the checksum are checked before anything is trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.atomic import atomic_path
from rescuemap.checks import check_array, read_npy_member
from rescuemap.errors import ArrayError, ConfigError, MapFormatError

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "MapContents", "checksum", "read_map", "write_map"]

FORMAT_NAME = "rescuemap-map"
FORMAT_VERSION = 2
#: Versions :func:`read_map` reads (1: raw keys, uncompressed; 2: delta-coded keys, deflated).
READABLE_VERSIONS = (1, 2)
#: The member that holds the keys, by version.
_KEY_MEMBER = {1: "keys", 2: "keys_delta"}

Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True, eq=False)
class MapContents:
    """What a map file holds: a map's settings and its voxels.

    Attributes:
        resolution_m: voxel edge, metres.
        fusion: the fusion method's name and parameters (``Fusion.to_dict()``; ``name`` is required).
        max_occupied: cap of Region I of the sensor model.
        bounded_model: whether the map uses the bounded form of the sensor model.
        bounds_m: ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` metres in ``world``, or None.
        metadata: free JSON-serialisable information.
        keys: (n,) int64 packed voxel keys, strictly ascending.
        values: (n,) float32 stored values beside ``keys``.
        sensor_model: the inverse model(s) as a JSON table (:func:`~rescuemap.mapping.models.models_to_json`), or
            None when ``max_occupied`` and ``bounded_model`` say it all (Murphy's or the bounded model, as every
            file written before models could be chosen): such a file is the same, byte for byte, as before.
        deconvolve: the settings a sonar sweep of the map was deconvolved with, as a JSON table
            (:meth:`~rescuemap.mapping.deconvolve.Deconvolution.to_dict`), or None when no sweep was: a map made
            without the deconvolution is the same, byte for byte, as before it existed.

    Raises:
        ConfigError: ``fusion`` is not a table with a ``name``.
        ArrayError: ``keys`` or ``values`` is not (n,) of its type, they differ in length, or the keys are not
            strictly ascending.
    """

    resolution_m: float
    fusion: dict[str, Any]
    max_occupied: float
    bounded_model: bool
    bounds_m: Bounds | None
    metadata: dict[str, Any]
    keys: NDArray[np.int64]
    values: NDArray[np.float32]
    sensor_model: dict[str, Any] | None = None
    deconvolve: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.fusion, dict) and isinstance(self.fusion.get("name"), str)):
            raise ConfigError(f"fusion must be a table with a method name, got {self.fusion!r}")
        keys = check_array("keys", self.keys, (None,), dtype=np.int64)
        values = check_array("values", self.values, (keys.size,), dtype=np.float32, finite=False)
        if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):
            i = int(np.argmin(keys[1:] > keys[:-1]))
            raise ArrayError(f"keys must be strictly ascending; key {i + 1} is not above key {i}")
        object.__setattr__(self, "keys", keys)
        object.__setattr__(self, "values", values)

    def header(self) -> dict[str, Any]:
        """The JSON header of the file (without the checksum); ``sensor_model`` and ``deconvolve`` only when set."""
        extra = {} if self.sensor_model is None else {"sensor_model": self.sensor_model}
        if self.deconvolve is not None:
            extra["deconvolve"] = self.deconvolve
        return {
            **extra,
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "resolution_m": self.resolution_m,
            "method": self.fusion["name"],
            "fusion": self.fusion,
            "max_occupied": self.max_occupied,
            "bounded_model": self.bounded_model,
            "bounds_m": [list(self.bounds_m[0]), list(self.bounds_m[1])] if self.bounds_m else None,
            "count": int(self.keys.size),
            "metadata": self.metadata,
        }


def checksum(keys: ArrayLike, values: ArrayLike) -> str:
    """The ``sha256`` of a header: keys (n,) as little-endian int64, then values (n,) as little-endian float32."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(keys, dtype="<i8").tobytes())
    h.update(np.ascontiguousarray(values, dtype="<f4").tobytes())
    return h.hexdigest()


def write_map(path: str | os.PathLike[str], contents: MapContents) -> Path:
    """Write ``contents`` to ``path`` in the current version, atomically (nothing is written if the metadata is
    not JSON-serialisable). Returns the path."""
    header = contents.header()
    header["sha256"] = checksum(contents.keys, contents.values)
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    deltas = np.diff(contents.keys, prepend=np.int64(0))
    target = Path(path)
    # The deltas deflate well at a fast level; the file stays a plain .npz for numpy. No suffix on the
    # temporary file: zipfile needs none, so it can be unnamed and a kill mid-save leaves nothing.
    with (
        atomic_path(target) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf,
    ):
        for name, arr in (("header", blob), (_KEY_MEMBER[FORMAT_VERSION], deltas), ("values", contents.values)):
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)
    return target


#: Largest JSON header read (metadata is free, but a header is settings, not data).
_MAX_HEADER_BYTES = 64 << 20
#: The dtype of each member, as written (little-endian).
_DTYPES = {"header": np.dtype("|u1"), "keys": np.dtype("<i8"), "keys_delta": np.dtype("<i8"), "values": np.dtype("<f4")}


def _read_member(p: Path, zf: zipfile.ZipFile, name: str, count: int | None) -> NDArray[Any]:
    """Member ``name`` as a 1-D array, its declared shape checked against ``count`` voxels (when given), its type
    against the format's, and its declared size against the zip's, all before its data is read
    (:func:`~rescuemap.checks.read_npy_member`)."""

    def check(shape: tuple[int, ...], fortran: bool, dtype: np.dtype[Any]) -> None:
        if fortran and len(shape) > 1:
            raise MapFormatError(f"{p}: member {name} is a Fortran-ordered array")
        if count is not None and shape != (count,):
            raise MapFormatError(f"{p}: header says {count} voxels, file holds {_describe(shape)} ({name})")
        if dtype != _DTYPES[name] or len(shape) != 1:
            raise MapFormatError(f"{p}: arrays have wrong types or lengths ({name}: {dtype}{shape})")
        if name == "header" and shape[0] > _MAX_HEADER_BYTES:
            raise MapFormatError(f"{p}: header of {shape[0]} bytes is over the limit of {_MAX_HEADER_BYTES}")

    return read_npy_member(p, "map file", zf, name, check)


def _describe(shape: tuple[int, ...]) -> str:
    return str(shape[0]) if len(shape) == 1 else f"an array of shape {shape}"


def _members(p: Path) -> tuple[dict[str, Any], NDArray[Any], NDArray[Any]]:
    """The header (checked for format, version and count), the keys (decoded) and the values of the file at
    ``p``; each array's declared type and shape are checked before its data is read."""
    with zipfile.ZipFile(p) as zf:
        names = {n.removesuffix(".npy") for n in zf.namelist() if n.endswith(".npy")}
        if "header" not in names:
            raise MapFormatError(f"{p}: not a rescuemap map file (missing header)")
        header = json.loads(bytes(_read_member(p, zf, "header", None)).decode("utf-8"))
        if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
            found = header.get("format") if isinstance(header, dict) else type(header).__name__
            raise MapFormatError(f"{p}: not a rescuemap map file (format {found!r})")
        version = header.get("version")
        if type(version) is not int or version not in READABLE_VERSIONS:
            raise MapFormatError(f"{p}: map format version {version!r} is not one of {READABLE_VERSIONS}")
        key_member = _KEY_MEMBER[version]
        missing = {key_member, "values"} - names
        if missing:
            raise MapFormatError(f"{p}: not a rescuemap map file (missing {', '.join(sorted(missing))})")
        count = header.get("count")
        if type(count) is not int or count < 0:
            raise MapFormatError(f"{p}: bad header (count must be a whole number >= 0, got {count!r})")
        keys = _read_member(p, zf, key_member, count)
        values = _read_member(p, zf, "values", count)
    bad = ~np.isfinite(values)
    if bad.any():
        raise MapFormatError(f"{p}: {int(np.count_nonzero(bad))} values are NaN or infinite (first: voxel "
                             f"{int(np.argmax(bad))}); the file is corrupt")  # fmt: skip
    if key_member == "keys_delta":
        keys = np.cumsum(keys)
    return header, keys, values


def _metadata(header: dict[str, Any]) -> dict[str, Any]:
    meta = header.get("metadata") or {}
    if not isinstance(meta, dict):
        raise ConfigError(f"metadata must be a table, got {type(meta).__name__}")
    return meta


def _bounds(header: dict[str, Any]) -> Bounds | None:
    b = header.get("bounds_m")
    if b is None:
        return None
    ok = isinstance(b, list) and len(b) == 2 and all(isinstance(c, list) and len(c) == 3 for c in b)
    if not ok or not all(type(v) in (int, float) and np.isfinite(v) for c in b for v in c):
        raise ConfigError(f"bounds_m must be null or two corners of three finite numbers, got {b!r}")
    return (tuple(b[0]), tuple(b[1]))


def read_map(path: str | os.PathLike[str]) -> MapContents:
    """The contents of the map file at ``path``, of any readable version.

    The settings are returned as the file holds them; the map made from them checks their values.

    Raises:
        MapFormatError: naming the file: it does not exist, is truncated or corrupt, is not a map file, is of
            an unknown version, its arrays have wrong types or lengths, its voxel count or checksum does not
            match, its values are NaN or infinite, its keys are not strictly ascending, or its header lacks a
            setting or holds one of the wrong kind; it is a folder or cannot be read (permission denied). Each
            array's declared shape is checked against the header's voxel count before its data is read, so a
            damaged count or shape never allocates what it claims.
    """
    p = Path(path)
    try:
        header, keys, values = _members(p)
    except MapFormatError:
        raise
    except FileNotFoundError as err:
        raise MapFormatError(f"{p}: no such map file") from err
    except IsADirectoryError as err:
        raise MapFormatError(f"{p}: is a folder, not a map file") from err
    except PermissionError as err:
        raise MapFormatError(f"{p}: cannot read the map file (permission denied)") from err
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError, NotImplementedError,
            RuntimeError) as err:  # fmt: skip
        # zipfile raises NotImplementedError for an unknown compression, RuntimeError for an encrypted member.
        raise MapFormatError(f"{p}: truncated or corrupt map file ({type(err).__name__}: {err})") from err
    if header.get("sha256") != checksum(keys, values):
        raise MapFormatError(f"{p}: checksum mismatch (the file is corrupt)")
    try:
        return MapContents(
            resolution_m=header["resolution_m"],
            fusion=header["fusion"],
            # Files written before these settings existed hold the defaults of their day.
            max_occupied=header.get("max_occupied", 0.98),
            bounded_model=bool(header.get("bounded_model", False)),
            bounds_m=_bounds(header),
            metadata=_metadata(header),
            keys=keys,
            values=values,
            sensor_model=header.get("sensor_model"),
            deconvolve=header.get("deconvolve"),
        )
    except ArrayError as err:
        raise MapFormatError(f"{p}: {err} (the file is corrupt)") from err
    except (ConfigError, KeyError, TypeError, IndexError) as err:
        raise MapFormatError(f"{p}: bad header ({type(err).__name__}: {err})") from err
