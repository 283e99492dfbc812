"""PCD point clouds (PCL's format, v0.7): x, y, z and P(occupied) as a field ``probability``.

Written ``DATA binary`` (or ``ascii``), one point per voxel centre in the map's frame, float32 fields. The reader
takes what PCL, CloudCompare and Open3D write: ``ascii``, ``binary`` and ``binary_compressed`` (LZF, fields
stored one after another), any of the types F/I/U of sizes 1, 2, 4, 8, fields with COUNT > 1 (their first
element is kept). Only x, y, z and ``probability`` are returned; other fields (rgb, normals...) are read past.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.atomic import write_atomic
from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, MapFormatError
from rescuemap.io.cloud import PointCloud, finite_cloud

__all__ = ["lzf_decompress", "read_pcd", "write_pcd"]

_KINDS = {"F": "f", "I": "i", "U": "u"}
#: The sizes (bytes) each TYPE may have in a PCD file.
_SIZES = {"F": (4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}
#: LZF gives at most 264 bytes for a 3-byte back reference: a header that claims more is corrupt.
_LZF_MAX_RATIO = 88


def write_pcd(
    path: str | os.PathLike[str], points: ArrayLike, probability: ArrayLike | None = None, *, ascii: bool = False
) -> Path:
    """Write ``points`` (n, 3) metres (and ``probability`` (n,)) as a PCD v0.7 file, atomically.

    Raises:
        ArrayError: ``points`` is not (n, 3) or not finite, or ``probability`` is not one number per point.
    """
    pts = check_array("PCD points", points, (None, 3))
    names = ["x", "y", "z"]
    cols = [pts[:, 0], pts[:, 1], pts[:, 2]]
    if probability is not None:
        prob = check_array("PCD probability", probability, (None,), finite=False)
        if prob.shape[0] != pts.shape[0]:
            raise ArrayError(f"{pts.shape[0]} points but {prob.shape[0]} probabilities")
        names.append("probability")
        cols.append(prob)
    data = np.empty(pts.shape[0], dtype=[(n, "<f4") for n in names])
    for n, c in zip(names, cols, strict=True):
        data[n] = c
    k = len(names)
    header = "\n".join([
        "# .PCD v0.7 - Point Cloud Data file format (rescuemap voxel map)",
        "VERSION 0.7",
        "FIELDS " + " ".join(names),
        "SIZE " + " ".join(["4"] * k),
        "TYPE " + " ".join(["F"] * k),
        "COUNT " + " ".join(["1"] * k),
        f"WIDTH {pts.shape[0]}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {pts.shape[0]}",
        f"DATA {'ascii' if ascii else 'binary'}",
    ]) + "\n"  # fmt: skip

    def writer(f: IO[bytes]) -> None:
        f.write(header.encode("ascii"))
        if ascii:
            np.savetxt(f, np.column_stack([data[n] for n in names]), fmt="%.7g")
        else:
            f.write(data.tobytes())

    target = Path(path)
    write_atomic(target, writer)
    return target


@kernel
def _lzf(src: NDArray[np.uint8], out: NDArray[np.uint8]) -> int:
    """LZF decompression (liblzf's format) of ``src`` into ``out``; returns bytes written or -1 if corrupt."""
    i = 0
    o = 0
    n = src.size
    m = out.size
    while i < n:
        ctrl = int(src[i])
        i += 1
        if ctrl < 32:  # a literal run of ctrl + 1 bytes
            length = ctrl + 1
            if i + length > n or o + length > m:
                return -1
            for k in range(length):
                out[o + k] = src[i + k]
            i += length
            o += length
        else:  # a back reference
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    return -1
                length += int(src[i])
                i += 1
            if i >= n:
                return -1
            ref = o - ((ctrl & 0x1F) << 8) - int(src[i]) - 1
            i += 1
            length += 2
            if ref < 0 or o + length > m:
                return -1
            for k in range(length):  # byte by byte: the reference may overlap the output
                out[o + k] = out[ref + k]
            o += length
    return o


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decompress LZF ``data`` to exactly ``size`` bytes.

    Raises:
        MapFormatError: ``data`` is corrupt (a reference before the start, a run past either end) or does not
            decompress to ``size`` bytes.
    """
    out = np.empty(size, np.uint8)
    got = _lzf(np.frombuffer(data, np.uint8), out)
    if got != size:
        raise MapFormatError(f"LZF data decompresses to {got} bytes, header says {size}")
    return out.tobytes()


def read_pcd(path: str | os.PathLike[str]) -> PointCloud:
    """Read a PCD file: points (n, 3), probability (n,) or None, and how many points were dropped.

    Points with a NaN coordinate (PCL's "no point" in organised clouds) are dropped and counted.

    Raises:
        MapFormatError: the file cannot be read, its header is malformed (the message names the line: a COUNT
            below 1, a SIZE its TYPE cannot have, a negative POINTS) or lacks an x, y or z field, its DATA kind
            is unknown, its body is shorter than the header announces, or its compressed body is corrupt or
            claims more than LZF can give; the message names the file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise MapFormatError(f"{p}: cannot read ({err})") from err
    fields: dict[str, list[str]] = {}
    pos = 0
    line_no = 0
    data_kind = None
    while pos < len(raw):
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise MapFormatError(f"{p}: header ends before its DATA line")
        line = raw[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        line_no += 1
        if not line or line.startswith("#"):
            continue
        words = line.split()
        fields[words[0].upper()] = words[1:]
        if words[0].upper() == "DATA":
            data_kind = words[1].lower() if len(words) > 1 else ""
            break
    if data_kind is None:
        raise MapFormatError(f"{p}: not a PCD file (no DATA line)")
    try:
        names = fields["FIELDS"]
        sizes = [int(v) for v in fields["SIZE"]]
        types = [v.upper() for v in fields["TYPE"]]
        counts = [int(v) for v in fields.get("COUNT", ["1"] * len(names))]
        width = int(fields["WIDTH"][0])
        height = int(fields.get("HEIGHT", ["1"])[0])
        npts = int(fields.get("POINTS", [str(width * height)])[0])
        if not (len(names) == len(sizes) == len(types) == len(counts)):
            raise ValueError("FIELDS, SIZE, TYPE and COUNT differ in length")
        if npts < 0 or min(counts, default=1) < 1:
            raise ValueError(f"POINTS {npts} and COUNT {' '.join(map(str, counts))} must be >= 0 and >= 1")
        odd = [f"{t}{s}" for t, s in zip(types, sizes, strict=True) if s not in _SIZES.get(t, ())]
        if odd:
            raise ValueError(f"TYPE and SIZE {', '.join(odd)} are not among F4 F8 I1-I8 U1-U8")
        dtypes = [np.dtype(f"<{_KINDS[t]}{s}") for t, s in zip(types, sizes, strict=True)]
    except (KeyError, IndexError, ValueError, TypeError) as err:
        raise MapFormatError(f"{p}: malformed PCD header before line {line_no} ({err})") from err
    if not {"x", "y", "z"} <= set(names):
        raise MapFormatError(f"{p}: PCD fields {names} lack x, y, z")
    body = raw[pos:]
    cols: dict[str, NDArray[np.float64]] = {}
    if data_kind == "ascii":
        total = sum(counts)
        text = body.decode("ascii", errors="replace").split()
        if len(text) < npts * total:
            raise MapFormatError(f"{p}: truncated: {npts} points announced, ASCII body too short")
        try:
            table = np.asarray(text[: npts * total], dtype=np.float64).reshape(npts, total)
        except ValueError as err:
            raise MapFormatError(f"{p}: malformed ASCII point data") from err
        at = np.cumsum([0, *counts])
        cols = {n: table[:, at[i]] for i, n in enumerate(names)}
    elif data_kind in ("binary", "binary_compressed"):
        itemsize = sum(dt.itemsize * c for dt, c in zip(dtypes, counts, strict=True))
        if data_kind == "binary_compressed":
            if len(body) < 8:
                raise MapFormatError(f"{p}: truncated binary_compressed body")
            csize, usize = np.frombuffer(body[:8], "<u4").tolist()
            if usize != npts * itemsize or len(body) < 8 + csize or usize > _LZF_MAX_RATIO * csize + 32:
                raise MapFormatError(f"{p}: binary_compressed sizes ({csize} -> {usize} bytes) do not fit "
                                     f"{npts} points of {itemsize} bytes")  # fmt: skip
            try:
                plain = lzf_decompress(body[8 : 8 + csize], usize)
            except MapFormatError as err:
                raise MapFormatError(f"{p}: corrupt LZF data ({err})") from err
            off = 0
            for n, dt, c in zip(names, dtypes, counts, strict=True):
                block = np.frombuffer(plain, dt, count=npts * c, offset=off).reshape(npts, c)
                with np.errstate(invalid="ignore"):
                    cols[n] = block[:, 0].astype(np.float64)
                off += npts * c * dt.itemsize
        else:
            if len(body) < npts * itemsize:
                raise MapFormatError(f"{p}: truncated: {npts} points need {npts * itemsize} bytes, body has "
                                     f"{len(body)}")  # fmt: skip
            rec = np.dtype([(f"f{i}", dt, (c,)) for i, (dt, c) in enumerate(zip(dtypes, counts, strict=True))])
            arr = np.frombuffer(body, rec, count=npts)
            with np.errstate(invalid="ignore"):  # a signalling NaN warns as it widens; it is dropped below
                cols = {n: arr[f"f{i}"][:, 0].astype(np.float64) for i, n in enumerate(names)}
    else:
        raise MapFormatError(f"{p}: unknown PCD DATA kind {data_kind!r} (ascii, binary, binary_compressed)")
    return finite_cloud(np.column_stack([cols["x"], cols["y"], cols["z"]]), cols.get("probability"))
