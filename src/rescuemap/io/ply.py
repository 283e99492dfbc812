"""PLY point clouds (x, y, z, probability): the format CloudCompare, MeshLab, Open3D and Blender open.

Written binary little-endian by default (``ascii=True`` for text), one vertex per voxel centre in ``world``
metres with the voxel's P(occupied) as a float property ``probability``. The reader accepts what the writer
produces and plain PLY vertex clouds from other tools (any of float/double/uchar... x, y, z properties);
vertices with a NaN or infinite coordinate are dropped and counted (:class:`~rescuemap.io.cloud.PointCloud`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import ArrayLike

from rescuemap.atomic import write_atomic
from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, MapFormatError
from rescuemap.io.cloud import PointCloud, finite_cloud

__all__ = ["read_ply", "write_ply"]

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def write_ply(
    path: str | os.PathLike[str],
    points: ArrayLike,
    probability: ArrayLike | None = None,
    *,
    ascii: bool = False,
    comment: str = "rescuemap voxel map",
) -> Path:
    """Write ``points`` (n, 3) metres (and ``probability`` (n,)) as a PLY file, atomically.

    Raises:
        ArrayError: ``points`` is not (n, 3) or not finite, or ``probability`` is not one number per point.
    """
    pts = check_array("PLY points", points, (None, 3))
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if probability is not None:
        prob = check_array("PLY probability", probability, (None,), finite=False)
        if prob.shape[0] != pts.shape[0]:
            raise ArrayError(f"{pts.shape[0]} points but {prob.shape[0]} probabilities")
        fields.append(("probability", "<f4"))
    data = np.empty(pts.shape[0], dtype=fields)
    data["x"], data["y"], data["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if probability is not None:
        data["probability"] = prob
    fmt = "ascii" if ascii else "binary_little_endian"
    header = ["ply", f"format {fmt} 1.0", f"comment {comment}", f"element vertex {pts.shape[0]}"]
    header += [f"property float {name}" for name, _ in fields]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii")

    def writer(f: IO[bytes]) -> None:
        f.write(head)
        if ascii:
            np.savetxt(f, np.column_stack([data[n] for n, _ in fields]), fmt="%.7g")
        else:
            f.write(data.tobytes())

    target = Path(path)
    write_atomic(target, writer)
    return target


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read the vertices of a PLY file: points (n, 3), probability (n,) or None, and how many vertices were
    dropped for a NaN or infinite coordinate.

    Raises:
        MapFormatError: the file cannot be read, its header is malformed (a negative count, a property named
            twice), the vertex element is missing or lacks x, y, z, or the body is shorter than the header says;
            the message names the file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise MapFormatError(f"{p}: cannot read ({err})") from err
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise MapFormatError(f"{p}: not a PLY file (no 'ply' magic or no end_header line)")
    newline = raw.find(b"\n", end)
    # A file that stops right after end_header has an empty body (what its vertex count must then allow).
    body_start = len(raw) if newline < 0 else newline + 1
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for n, line in enumerate(lines, 1):
        words = line.split()
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                if words[1] == "list":
                    raise MapFormatError(f"{p}: line {n}: list properties are not supported in a point cloud")
                elements[-1][2].append((words[-1], _PLY_TYPES[words[1]]))
        except (IndexError, KeyError, ValueError) as err:
            raise MapFormatError(f"{p}: line {n}: malformed PLY header line {line!r}") from err
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MapFormatError(f"{p}: unsupported PLY format {fmt!r}")
    if not elements or elements[0][0] != "vertex":
        raise MapFormatError(f"{p}: the first element must be 'vertex'")
    _, count, props = elements[0]
    if count < 0:
        raise MapFormatError(f"{p}: the vertex element announces {count} vertices")
    names = [name for name, _ in props]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise MapFormatError(f"{p}: the vertex element names a property twice: {', '.join(twice)}")
    if not {"x", "y", "z"} <= set(names):
        raise MapFormatError(f"{p}: vertex element lacks x, y, z")
    body = raw[body_start:]
    if fmt == "ascii":
        text = body.decode("ascii", errors="replace").split()
        if len(text) < count * len(props):
            raise MapFormatError(f"{p}: truncated: {count} vertices announced, body too short")
        try:
            table = np.asarray(text[: count * len(props)], dtype=np.float64).reshape(count, len(props))
        except ValueError as err:
            raise MapFormatError(f"{p}: malformed ASCII vertex data") from err
        cols = {name: table[:, i] for i, name in enumerate(names)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(name, order + t) for name, t in props])
        if len(body) < count * dtype.itemsize:
            raise MapFormatError(
                f"{p}: truncated: {count} vertices need {count * dtype.itemsize} bytes, body has {len(body)}"
            )
        arr = np.frombuffer(body, dtype=dtype, count=count)
        with np.errstate(invalid="ignore"):  # a signalling NaN in the file warns as it widens; it is dropped below
            cols = {name: arr[name].astype(np.float64) for name in names}
    return finite_cloud(np.column_stack([cols["x"], cols["y"], cols["z"]]), cols.get("probability"))
