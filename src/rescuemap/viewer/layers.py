"""What the viewer shows: one map as plain arrays (a layer), its decimation, and its binary wire form.

A :class:`MapLayer` holds voxel centres ``(n, 3)`` float64 metres in frame ``world`` (REP 103: x forward,
y left, z up), their ``P(occupied)`` ``(n,)``, the grid resolution, the fusion method and the robot's scan
positions. :func:`layer_from_map` is the one adapter from a loaded map store object.

**Point budget** (project default :data:`DEFAULT_POINT_BUDGET` = 1,000,000 points per layer, chosen by
measurement: in software WebGL, SwiftShader, a frame of 1 M points takes about 0.5 s, 2 M about 1 s; a real
GPU draws either at interactive rates): a layer with more voxels is decimated before it leaves Python.
The rule is deterministic, so counts computed here match what the page draws: keep the first ``budget``
entries of a permutation of ``range(n)`` drawn by numpy's ``PCG64`` seeded with :data:`DECIMATION_SEED`,
sorted back into map order (:func:`decimation_indices`).
A seeded subset rather than a stride avoids moire stripes on sorted voxel keys. The page enlarges the points
of a decimated layer by the cube root of ``n / budget`` so that surfaces stay closed.

Wire form of a layer (:func:`encode_layer`, little-endian): a 16-byte header ``b"RMV1"``, ``uint32 count``,
``uint32 total``, ``uint32 0``; then ``count * 3`` float32 positions (x, y, z per voxel), then ``count``
float32 probabilities. float32 is what the page compares against its filters, so the Python mirror of the
filters (:mod:`rescuemap.viewer.view_state`) works on the same float32 values.
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_finite, check_int, check_positive, check_range
from rescuemap.errors import ArrayError, ConfigError, MapFormatError

if TYPE_CHECKING:
    from rescuemap.mapping.models import ModelChoice

__all__ = [
    "DECIMATION_SEED",
    "DEFAULT_POINT_BUDGET",
    "HEADER_SIZE",
    "MAGIC",
    "MapLayer",
    "MapLike",
    "RobotPosition",
    "decimate",
    "decimation_indices",
    "encode_layer",
    "layer_from_map",
    "layer_stats",
    "load_layer",
]

#: Points per layer sent to the page at most (project default; see the module docstring).
DEFAULT_POINT_BUDGET = 1_000_000
#: Seed of the permutation that picks the kept voxels of a decimated layer.
DECIMATION_SEED = 0
MAGIC = b"RMV1"
HEADER_SIZE = 16
#: Largest count the uint32 header can carry.
MAX_POINTS = 2**32 - 1
METHODS = ("dumb", "bayes", "logodds", "unknown")


@dataclass(frozen=True)
class RobotPosition:
    """A named robot pose in ``world``: position (metres) and heading ``yaw_rad`` about +z.

    Raises:
        ConfigError: ``name`` is empty or not a string, or a coordinate or the heading is not a finite number.
    """

    name: str
    x: float
    y: float
    z: float
    yaw_rad: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"robot position name must be a non-empty string, got {self.name!r}")
        for attr in ("x", "y", "z", "yaw_rad"):
            value = check_finite(f"robot position {self.name!r} {attr}", getattr(self, attr))
            object.__setattr__(self, attr, value)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RobotPosition:
        """From a map's metadata entry ``{"name", "x", "y", "z", "yaw"}`` (yaw in radians).

        Raises:
            ConfigError: the entry lacks a key, or a value is not valid for :class:`RobotPosition`.
        """
        missing = [k for k in ("name", "x", "y", "z", "yaw") if k not in d]
        if missing:
            raise ConfigError(f"robot position {dict(d)!r} lacks {', '.join(missing)}")
        return cls(str(d["name"]), d["x"], d["y"], d["z"], d["yaw"])

    def to_json(self) -> dict[str, Any]:
        """The form sent to the page."""
        return {"name": self.name, "x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw_rad}


@dataclass(frozen=True, eq=False)
class MapLayer:
    """One map as the viewer sees it.

    ``centers``: (n, 3) float64, metres, frame ``world``; ``probabilities``: (n,) float64 in [0, 1];
    ``resolution_m``: edge of a voxel (metres); ``method``: ``dumb``, ``bayes``, ``logodds`` or ``unknown``;
    ``name``: shown on the page; ``positions``: the robot's scan positions; ``occupied_threshold``: the P above
    which the page counts a voxel occupied (the map's preset's, as ``rescuemap export`` exports it:
    :func:`~rescuemap.mapping.presets.map_threshold`; 0.5 for a layer of no map).

    Raises:
        ArrayError: ``centers`` is not (n, 3) or not finite, there is not one probability per centre, a
            probability lies outside [0, 1], or there are more voxels than the wire form's count can carry.
        ConfigError: ``method`` is unknown, ``resolution_m`` is not a finite number > 0, or
            ``occupied_threshold`` is not within [0, 1).
    """

    centers: NDArray[np.float64]
    probabilities: NDArray[np.float64]
    resolution_m: float
    method: str = "unknown"
    name: str = "map"
    positions: tuple[RobotPosition, ...] = field(default_factory=tuple)
    occupied_threshold: float = 0.5

    def __post_init__(self) -> None:
        c = np.array(self.centers, dtype=np.float64, order="C", copy=True)  # ours: made read-only below
        p = np.array(self.probabilities, dtype=np.float64, copy=True).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 3:
            raise ArrayError(f"layer {self.name!r}: centers must have shape (n, 3), got {c.shape}")
        if c.shape[0] != p.shape[0]:
            raise ArrayError(f"layer {self.name!r}: {c.shape[0]} centers but {p.shape[0]} probabilities")
        if c.shape[0] > MAX_POINTS:
            raise ArrayError(f"layer {self.name!r}: {c.shape[0]} voxels exceed {MAX_POINTS}")
        if not np.all(np.isfinite(c)):
            raise ArrayError(f"layer {self.name!r}: centers must be finite")
        if not np.all((p >= 0.0) & (p <= 1.0)):
            raise ArrayError(f"layer {self.name!r}: probabilities must lie in [0, 1]")
        if self.method not in METHODS:
            raise ConfigError(f"layer {self.name!r}: method must be one of {', '.join(METHODS)}; got {self.method!r}")
        c.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "probabilities", p)
        object.__setattr__(self, "resolution_m", check_positive("resolution_m", self.resolution_m))
        object.__setattr__(self, "positions", tuple(self.positions))
        t = check_range("occupied_threshold", self.occupied_threshold, 0.0, 1.0)
        if t >= 1.0:
            raise ConfigError(f"layer {self.name!r}: occupied_threshold must lie in [0, 1), got {t}")
        object.__setattr__(self, "occupied_threshold", t)

    def __len__(self) -> int:
        return int(self.probabilities.shape[0])


class MapLike(Protocol):
    """What :func:`layer_from_map` needs of a map store (``rescuemap.mapping.voxelmap.VoxelMap`` has it)."""

    @property
    def resolution_m(self) -> float: ...
    @property
    def method(self) -> str: ...
    @property
    def metadata(self) -> dict[str, Any]: ...
    @property
    def model(self) -> ModelChoice: ...

    def __len__(self) -> int: ...
    def centers(self) -> NDArray[np.float64]: ...
    def probabilities(self) -> NDArray[np.float64]: ...


def layer_from_map(m: MapLike, name: str = "map") -> MapLayer:
    """The viewer's layer of a loaded map: its centres, probabilities, resolution, method, positions and the
    occupied threshold of its preset (:func:`~rescuemap.mapping.presets.map_threshold`: 0.7 for the default's).

    Raises:
        ConfigError: the map's ``robot_positions`` metadata is not a list of valid positions, or its
            resolution is not a finite number > 0.
        ArrayError: the map's centres or probabilities are not valid for :class:`MapLayer`.
    """
    raw = m.metadata.get("robot_positions", []) if isinstance(m.metadata, Mapping) else []
    if not isinstance(raw, Sequence) or isinstance(raw, str | bytes):
        raise ConfigError(f"map {name!r}: metadata robot_positions must be a list, got {type(raw).__name__}")
    from rescuemap.mapping.presets import map_threshold

    positions = tuple(RobotPosition.from_dict(d) for d in raw)
    method = str(m.method) if str(m.method) in METHODS else "unknown"
    return MapLayer(m.centers(), m.probabilities(), float(m.resolution_m), method, name, positions,
                    map_threshold(str(m.method), m.model))  # fmt: skip


def load_layer(path: str | os.PathLike[str]) -> MapLayer:
    """Load a map file (``.npz`` written by the map store) as a layer named after the file.

    Raises:
        MapFormatError: the file does not exist or is not a readable map file.
        ConfigError: its ``robot_positions`` metadata is not a list of valid positions.
    """
    p = Path(path)
    if not p.is_file():
        raise MapFormatError(f"map file {str(p)!r} does not exist")
    from rescuemap.mapping.voxelmap import VoxelMap  # imported on use: it brings numba, which the server needs not

    return layer_from_map(VoxelMap.load(p), name=p.stem)


def decimation_indices(n: int, budget: int) -> NDArray[np.int64]:
    """Indices (m,) int64, increasing, of the voxels kept of ``n`` under ``budget``; m = min(n, budget).

    Raises:
        ConfigError: ``n`` is not an integer within [0, 2**32 - 1] or ``budget`` within [1, 2**32 - 1].
    """
    check_int("n", n, 0, MAX_POINTS)
    check_int("budget", budget, 1, MAX_POINTS)
    if n <= budget:
        return np.arange(n, dtype=np.int64)
    rng = np.random.Generator(np.random.PCG64(DECIMATION_SEED))
    keep = rng.permutation(n)[:budget]
    keep.sort()
    return keep.astype(np.int64)


def decimate(layer: MapLayer, budget: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Positions (m, 3) float32 metres in ``world`` and probabilities (m,) float32 the page receives.

    Raises:
        ConfigError: ``budget`` is not an integer within [1, 2**32 - 1].
    """
    keep = decimation_indices(len(layer), budget)
    if keep.shape[0] == len(layer):
        return layer.centers.astype(np.float32), layer.probabilities.astype(np.float32)
    return layer.centers[keep].astype(np.float32), layer.probabilities[keep].astype(np.float32)


def encode_layer(positions: NDArray[np.float32], probabilities: NDArray[np.float32], total: int) -> bytes:
    """The wire form (module docstring) of decimated ``positions`` (m, 3) and ``probabilities`` (m,).

    Raises:
        ArrayError: ``positions`` is not one row of three per probability.
    """
    m = int(probabilities.shape[0])
    if positions.shape != (m, 3):
        raise ArrayError(f"positions must have shape ({m}, 3), got {positions.shape}")
    header = MAGIC + struct.pack("<III", m, total, 0)
    pos = np.ascontiguousarray(positions, dtype="<f4").tobytes()
    prob = np.ascontiguousarray(probabilities, dtype="<f4").tobytes()
    return b"".join((header, pos, prob))


def layer_stats(layer: MapLayer) -> dict[str, Any]:
    """Statistics of the whole map shown in the state panel: count, P min/mean/std/max, the voxels above the
    layer's occupied threshold (and that threshold), bounds (metres)."""
    p = layer.probabilities
    n = len(layer)
    if n == 0:
        lo = hi = [0.0, 0.0, 0.0]
        pst = {"min": math.nan, "mean": math.nan, "std": math.nan, "max": math.nan}
    else:
        lo = layer.centers.min(axis=0).tolist()
        hi = layer.centers.max(axis=0).tolist()
        pst = {"min": float(p.min()), "mean": float(p.mean()), "std": float(p.std()), "max": float(p.max())}
    return {
        "total": n,
        "p": {k: (None if math.isnan(v) else v) for k, v in pst.items()},
        "occupied": int(np.count_nonzero(p > layer.occupied_threshold)),
        "occupied_threshold": layer.occupied_threshold,
        "bounds_min": lo,
        "bounds_max": hi,
    }
