"""The scan file: a :class:`~rescuemap.agent.scan.Scan` on disk (``.npz``), the experiment's record of one raster.

Version 2 (written): an ``.npz`` archive of

* ``header``: UTF-8 JSON bytes (uint8) ``{"format": "rescuemap-scan", "version": 2, "position", "settle_s",
  "count", "sha256"}``; ``count`` is the number of stops, ``sha256`` the digest of every array below in
  :data:`ARRAYS` order, each as little-endian float64 bytes;
* per sensor (``sonar``, ``ir``): ``<sensor>.stamp_s`` (n,) s, ``<sensor>.distance_m`` (n,) m,
  ``<sensor>.sensor2world`` (n, 4, 4), ``<sensor>.base2world`` (n, 4, 4), ``<sensor>.pan_rad`` (n,),
  ``<sensor>.tilt_rad`` (n,), the fields of :class:`~rescuemap.mapping.readings.ReadingBatch`;
* ``sonar_ideal_m``, ``ir_ideal_m`` (n,) m, NaN where the backend gave no ideal reading.

Version 1 is the same arrays without a header (the files written before the format had a name), with the
position and ``settle_s`` as 0-d arrays of their own; it is read, never written, and has no checksum.

Files are written to a temporary name beside the target and renamed (:mod:`rescuemap.atomic`). Reading checks
the format name, the version, every array's presence, dtype and shape, the count and (version 2) the checksum
before a scan is built; any failure is a :class:`~rescuemap.errors.MapFormatError` naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.atomic import atomic_path
from rescuemap.checks import read_npz
from rescuemap.errors import MapFormatError
from rescuemap.mapping.readings import ReadingBatch

from .scan import Scan

__all__ = ["ARRAYS", "FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "load_scan", "save_scan"]

FORMAT_NAME = "rescuemap-scan"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
_SENSORS = ("sonar", "ir")
_FIELDS = ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad")
#: The arrays of a scan file, in checksum order, with their shape after the number of stops.
ARRAYS: dict[str, tuple[int, ...]] = {
    **{f"{s}.{f}": (4, 4) if f.endswith("2world") else () for s in _SENSORS for f in _FIELDS},
    "sonar_ideal_m": (),
    "ir_ideal_m": (),
}
_V1_SCALARS = ("position", "settle_s")


def _arrays(scan: Scan) -> dict[str, NDArray[np.float64]]:
    out = {f"{s}.{f}": getattr(getattr(scan, s), f) for s in _SENSORS for f in _FIELDS}
    out["sonar_ideal_m"] = scan.sonar_ideal_m
    out["ir_ideal_m"] = scan.ir_ideal_m
    return {k: np.ascontiguousarray(out[k], dtype=np.float64) for k in ARRAYS}


def _checksum(arrays: dict[str, NDArray[np.float64]]) -> str:
    h = hashlib.sha256()
    for name in ARRAYS:
        h.update(np.ascontiguousarray(arrays[name], dtype="<f8").tobytes())
    return h.hexdigest()


def save_scan(scan: Scan, path: str | os.PathLike[str]) -> Path:
    """Write ``scan`` to ``path`` (``.npz``) atomically, in version :data:`FORMAT_VERSION`; returns the path."""
    arrays = _arrays(scan)
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "position": scan.position,
        "settle_s": float(scan.settle_s),
        "count": len(scan),
        "sha256": _checksum(arrays),
    }
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    members: dict[str, Any] = {"header": blob, **arrays}
    target = Path(path)
    # Written through a file object, so that the temporary file needs no .npz suffix and can have no name: a
    # worker killed mid-save (Dask ends it at once when the main process dies) leaves nothing.
    with atomic_path(target) as tmp, open(tmp, "wb") as f:
        np.savez(f, **members)
    return target


#: Every member a scan file of any version may hold, with its dtype and number of dimensions
#: (:func:`~rescuemap.checks.read_npz`): the header bytes, version 1's 0-d scalars, and the arrays, whose dtype
#: and shape :func:`load_scan` checks itself (it names the shape the stops give).
_MEMBERS: dict[str, tuple[str | None, int | None]] = {
    "header": ("u1", 1),
    **dict.fromkeys(ARRAYS, (None, None)),
    "position": ("U", 0),
    "settle_s": ("f8", 0),
}


def _read(p: Path) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The header (version 1: made from its 0-d arrays) and the arrays of the file ``p``."""
    z, members = read_npz(p, "scan file", _MEMBERS)
    names = set(members)
    try:
        if "header" in names:
            header = json.loads(bytes(z["header"]).decode("utf-8"))
            if not isinstance(header, dict):
                raise MapFormatError(f"{p}: not a rescuemap scan file (its header is not a JSON object)")
        elif set(_V1_SCALARS) <= names and set(ARRAYS) <= names:
            header = {"format": FORMAT_NAME, "version": 1, "position": str(z["position"]),
                      "settle_s": float(z["settle_s"])}  # fmt: skip
        else:
            raise MapFormatError(f"{p}: not a rescuemap scan file (no header; members {', '.join(members)})")
    except (ValueError, UnicodeDecodeError) as err:
        raise MapFormatError(f"{p}: not a readable scan file ({type(err).__name__}: {err})") from err
    missing = sorted(set(ARRAYS) - names)
    if missing:
        raise MapFormatError(f"{p}: scan file lacks {', '.join(missing)}")
    return header, {k: z[k] for k in ARRAYS}


def load_scan(path: str | os.PathLike[str]) -> Scan:
    """Read a scan file of any of :data:`READABLE_VERSIONS`.

    Raises:
        MapFormatError: the file is missing, not an ``.npz``, truncated or corrupt, of another format or of an
            unknown version, lacks an array, holds one of the wrong dtype or shape, or (version 2) fails its
            count or checksum; the message names the file.
    """
    p = Path(path)
    header, arrays = _read(p)
    if header.get("format") != FORMAT_NAME:
        raise MapFormatError(f"{p}: not a rescuemap scan file (format {header.get('format')!r})")
    version = header.get("version")
    if version not in READABLE_VERSIONS:
        raise MapFormatError(f"{p}: scan format version {version!r} is not one of {READABLE_VERSIONS}")
    # Every array has one row per stop: the sonar's distances say how many.
    n = arrays["sonar.distance_m"].shape[0] if arrays["sonar.distance_m"].ndim else 0
    for name, tail in ARRAYS.items():
        a = arrays[name]
        if a.dtype != np.float64 or a.shape != (n, *tail):
            raise MapFormatError(f"{p}: {name} is {a.dtype}{a.shape}, expected float64{(n, *tail)}")
    if version >= 2:
        if header.get("count") != n:
            raise MapFormatError(f"{p}: header says {header.get('count')!r} stops, the file holds {n}")
        if header.get("sha256") != _checksum(arrays):
            raise MapFormatError(f"{p}: checksum mismatch (the file is corrupt)")
    try:
        batches = [ReadingBatch(s, *(arrays[f"{s}.{f}"] for f in _FIELDS)) for s in _SENSORS]
        return Scan(str(header["position"]), batches[0], batches[1], arrays["sonar_ideal_m"], arrays["ir_ideal_m"],
                    float(header["settle_s"]))  # fmt: skip
    except (KeyError, TypeError, ValueError) as err:
        raise MapFormatError(f"{p}: not a valid scan ({type(err).__name__}: {err})") from err
