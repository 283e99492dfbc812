"""Readings made ready for the sensor model's kernels: the one preparation behind the map and ``reading_voxels``.

A reading that will touch voxels becomes a *beam*: where it starts, which way it looks, how far it reached
(``inf`` for a no-return) and the half width of its Region I (:class:`Beams`). What the kernels need besides,
each sensor's shape and the model's parameters, is a :class:`BeamModel`. Both are NamedTuples of arrays and
numbers, so that each passes into the compiled kernels as one argument and the kernels read their inputs by
name.

:func:`prepare_beams` is the only place where a reading is checked and turned into a beam, for one reading
(:func:`~rescuemap.mapping.sensor_model.reading_voxels`) as for a million
(:meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`):

* every pose must be a finite rigid transform (:class:`PoseError` naming the first that is not);
* readings are classified by REP 117 (:func:`~rescuemap.mapping.sensors.classify_readings`); only valid and
  no-return readings become beams, in the order given;
* a beam's error E is its sensor's curve (:meth:`SensorSpec.error_at`) or the reading's own ``error_m``; it is
  zero for a no-return (which has no Region I), for an ideal sensor and for the dumb method's 0/1 values;
* its Region I half width is E for a line and E + res/2 for a cone (see :mod:`.sensor_model`);
* its origin must lie far enough inside the addressable grid that every voxel within its sensor's range has a
  key (:mod:`rescuemap.geometry.grid`).
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, ConfigError, PoseError, ReadingError
from rescuemap.geometry.frames import BAD_LAST_ROW, NOT_FINITE, transform_fault
from rescuemap.geometry.grid import INDEX_LIMIT, check_resolution
from rescuemap.mapping.models import PARAMS, Bounded, Murphy, SensorModel
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec, classify_readings

__all__ = [
    "ANGULAR_AXIS",
    "ANGULAR_CONE",
    "ANGULAR_ZERO",
    "BeamModel",
    "Beams",
    "angular_mode",
    "beam_model",
    "check_max_occupied",
    "prepare_beams",
]

#: Angular term modes of the kernels: 0 -> the term is zero (thesis's wording for the IR), 1 -> (beta -
#: alpha)/beta (a cone), 2 -> 1 (a line read as the axis of a cone, alpha = 0).
ANGULAR_ZERO = 0
ANGULAR_CONE = 1
ANGULAR_AXIS = 2
# Plain ints: looking up an IntEnum member costs a microsecond, paid on every one-reading call.
_VALID, _NO_RETURN = int(ReadingStatus.VALID), int(ReadingStatus.NO_RETURN)


class BeamModel(NamedTuple):
    """Each sensor's beam shape and the model's parameters, as the kernels take them.

    Attributes:
        cone: (s,) bool, sensor ``s`` is a cone (else a line).
        half_angle_rad: (s,) float64 beta, radians (0 for a line).
        max_range_m: (s,) float64 R, metres.
        angular: (s,) int64 angular-term mode (``ANGULAR_*``).
        model_code: (s,) int64 each sensor's inverse model (``code`` of :mod:`rescuemap.mapping.models`).
        model_params: (s, PARAMS) float64 each sensor's model parameters (:meth:`SensorModel.row`).
        binary: the dumb method's values, 1 in Region I and 0 in Region II (and the error taken as zero).
        resolution_m: voxel edge, metres.
    """

    cone: NDArray[np.bool_]
    half_angle_rad: NDArray[np.float64]
    max_range_m: NDArray[np.float64]
    angular: NDArray[np.int64]
    model_code: NDArray[np.int64]
    model_params: NDArray[np.float64]
    binary: bool
    resolution_m: float


class Beams(NamedTuple):
    """The readings that touch voxels, in the order given, as the kernels take them.

    Attributes:
        sensor: (n,) int64 index of each beam's sensor in its :class:`BeamModel`.
        origin: (n, 3) float64 sensor origins, metres in ``world``.
        axis: (n, 3) float64 unit beam axes in ``world``.
        reading: (n,) float64 distance A, metres; ``inf`` for a no-return (carve free space to R).
        band: (n,) float64 half width of Region I, metres (E, plus half a voxel for a cone; 0 for a no-return).
    """

    sensor: NDArray[np.int64]
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]
    reading: NDArray[np.float64]
    band: NDArray[np.float64]


def angular_mode(cone: bool, angular_term: bool) -> int:
    """The kernels' angular-term mode of a cone or a line, with or without the term."""
    if not angular_term:
        return ANGULAR_ZERO
    return ANGULAR_CONE if cone else ANGULAR_AXIS


def check_max_occupied(value: object) -> float:
    """The cap of Region I as a float.

    Raises:
        ConfigError: ``value`` is not a number in (0, 1].
    """
    v = float(value) if isinstance(value, numbers.Real) and not isinstance(value, bool) else math.nan
    if not (0.0 < v <= 1.0):
        raise ConfigError(f"max_occupied must be within (0, 1], got {value!r}")
    return v


def beam_model(
    specs: Sequence[SensorSpec],
    resolution_m: float,
    *,
    models: Sequence[SensorModel] | None = None,
    max_occupied: float = 0.98,
    bounded: bool = False,
    binary: bool = False,
) -> BeamModel:
    """The :class:`BeamModel` of sensors ``specs`` on a grid of ``resolution_m`` metres (its arrays read-only).

    ``models`` gives each sensor's inverse model; without it every sensor has Murphy's (or, with ``bounded``, the
    bounded form) with ``max_occupied``.

    Raises:
        ConfigError: the resolution is outside 1 mm to 1 m, ``max_occupied`` outside (0, 1], or ``models`` is
            not one model per sensor.
    """
    if models is None:
        one = (Bounded if bounded else Murphy)(max_occupied=check_max_occupied(max_occupied))
        models = [one] * len(specs)
    if len(models) != len(specs) or not all(isinstance(m, SensorModel) for m in models):
        raise ConfigError(f"need one sensor model per sensor: {len(specs)} sensors, got {models!r}")
    return _beam_model(tuple(specs), check_resolution(resolution_m), tuple(models), bool(binary))


# A map builds the model of its sensors on every call, most often the same one: kept, it costs a dictionary look-up.
@functools.lru_cache(maxsize=64)
def _beam_model(
    specs: tuple[SensorSpec, ...], resolution_m: float, models: tuple[SensorModel, ...], binary: bool
) -> BeamModel:
    cone = np.array([s.kind == "cone" for s in specs], np.bool_)
    # A cone always uses its angular term; a line takes it as 1 or 0 (SensorSpec.angular_term).
    angular = np.array([angular_mode(s.kind == "cone", s.kind == "cone" or s.angular_term) for s in specs], np.int64)
    half_angle = np.array([s.half_angle_rad for s in specs], np.float64)
    max_range = np.array([s.max_range_m for s in specs], np.float64)
    code = np.array([m.code for m in models], np.int64)
    params = np.array([m.row() for m in models], np.float64).reshape(len(models), PARAMS)
    for arr in (cone, half_angle, max_range, angular, code, params):
        arr.flags.writeable = False  # shared by every caller of the cache
    return BeamModel(cone, half_angle, max_range, angular, code, params, binary, resolution_m)


def _check_poses(poses: NDArray[np.float64]) -> None:
    """Raise PoseError naming the first pose (n, 4, 4) that is not a finite rigid transform."""
    i, what, err = transform_fault(poses)
    if i < 0:
        return
    if what == NOT_FINITE:
        why = "is not finite"
    elif what == BAD_LAST_ROW:
        why = "has a last row other than (0, 0, 0, 1)"
    else:
        why = f"has a rotation that is not orthonormal with det +1 (|R^T R - I| = {err:.3g})"
    raise PoseError(f"sensor pose {i} {why}")


def _sensor_indices(sensor: ArrayLike, n: int, sensors: int) -> NDArray[np.int64]:
    which = np.asarray(sensor).reshape(-1)
    if which.shape != (n,) or not np.issubdtype(which.dtype, np.integer):
        raise ArrayError(f"need one integer sensor index per reading; got {which.dtype}{which.shape} for {n} readings")
    if which.size and not (which.min() >= 0 and which.max() < sensors):
        raise ArrayError(f"sensor indices must lie in [0, {sensors}), got {which.min()}..{which.max()}")
    return which.astype(np.int64)


def _own_errors(error_m: ArrayLike, n: int) -> NDArray[np.float64]:
    own = check_array("error_m", error_m, (n,), finite=False)
    bad = ~(np.isnan(own) | ((own >= 0.0) & np.isfinite(own)))
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ArrayError(f"error_m needs one finite error >= 0 (or NaN) per reading, metres; reading {i} is {own[i]}")
    return own


def prepare_beams(
    specs: Sequence[SensorSpec],
    model: BeamModel,
    sensor: ArrayLike,
    sensor2world: ArrayLike,
    distances_m: ArrayLike,
    *,
    error_m: ArrayLike | None = None,
    ideal: bool = False,
    strict: bool = False,
) -> tuple[Beams, NDArray[np.int8]]:
    """The beams of readings of several sensors, and the REP 117 status of every reading.

    Args:
        specs: the sensors; ``model`` is their :func:`beam_model`.
        model: the beam model (its resolution, and ``binary``, which takes the error as zero).
        sensor: (n,) int, reading ``i`` is of ``specs[sensor[i]]``.
        sensor2world: (n, 4, 4) pose of each reading's sensor frame in ``world`` (it looks along its +x).
        distances_m: (n,) readings in metres, REP 117 values allowed (NaN, +-Inf).
        error_m: (n,) metres, optional: each reading's own error E instead of its sensor's curve; NaN keeps the
            curve for that reading.
        ideal: take every error as zero (the ideal sensors of the reference maps).
        strict: raise on a reading that is not valid or a no-return, instead of only classifying it.

    Returns:
        ``(beams, status)``: the :class:`Beams` of the valid and no-return readings, in order, and the (n,) int8
        :class:`~rescuemap.mapping.sensors.ReadingStatus` of every reading.

    Raises:
        ConfigError: ``model`` is of another number of sensors than ``specs``.
        ArrayError: the arrays' shapes disagree, a sensor index is not an integer in range, or an ``error_m``
            is negative or infinite.
        PoseError: a pose is not a finite rigid transform, or a beam's origin lies outside the addressable grid.
        ReadingError: with ``strict``, a reading is NaN, -Inf or out of range (the first is named).
    """
    if model.cone.size != len(specs):
        raise ConfigError(f"the beam model is of {model.cone.size} sensors, not of the {len(specs)} given")
    dist = check_array("distances_m", distances_m, (None,), finite=False)
    n = dist.size
    which = _sensor_indices(sensor, n, len(specs))
    poses = check_array("sensor2world", sensor2world, (n, 4, 4), finite=False)
    own = None if error_m is None else _own_errors(error_m, n)
    _check_poses(poses)
    status = np.empty(n, np.int8)
    for k, spec in enumerate(specs):
        sel = which == k
        status[sel] = classify_readings(dist[sel], spec)
    use = (status == _VALID) | (status == _NO_RETURN)
    if strict and not np.all(use):
        i = int(np.argmin(use))
        spec = specs[int(which[i])]
        raise ReadingError(
            f"{spec.name} reading {i} = {float(dist[i])} m is {ReadingStatus(int(status[i])).name.lower()} "
            f"(valid: {spec.min_range_m} <= d < {spec.max_range_m}, or +inf/max for no return)"
        )
    which = which[use]
    reading = np.where(status[use] == _NO_RETURN, np.inf, dist[use])
    err = np.zeros(reading.size)
    if not (ideal or model.binary):
        seen = np.isfinite(reading)
        for k, spec in enumerate(specs):
            sel = seen & (which == k)
            err[sel] = spec.error_at(reading[sel])
        if own is not None:
            err = np.where(seen & ~np.isnan(own[use]), own[use], err)
    res = model.resolution_m
    band = err + np.where(model.cone[which] & np.isfinite(reading), 0.5 * res, 0.0)
    origin = np.ascontiguousarray(poses[use, :3, 3])
    axes = poses[use, :3, 0]
    axis = np.ascontiguousarray(axes / np.linalg.norm(axes, axis=1, keepdims=True))
    # Every voxel within the sensor's range must have a key: the origin keeps R inside the grid's edge.
    limit = (INDEX_LIMIT - 1) * res - model.max_range_m[which]
    off = ~np.all(np.abs(origin) < limit[:, None], axis=1)
    if np.any(off):
        b = int(np.argmax(off))
        i = int(np.flatnonzero(use)[b])
        raise PoseError(
            f"sensor pose {i}: origin {origin[b].tolist()} lies outside the addressable grid at {res} m "
            f"(|x|, |y|, |z| < {limit[b]:.0f} m for a {model.max_range_m[which[b]]} m range)"
        )
    return Beams(which, origin, axis, np.ascontiguousarray(reading), band), status
