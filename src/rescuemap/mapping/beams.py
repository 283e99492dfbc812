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
* its Region I half width is E for a line and E + res/2 for a cone (see :mod:`.sensor_model`); the kernels clip
  it at the sensor's reach (:attr:`BeamModel.reach_m`, R + E(R)), so however large a reading's own E is, its
  beam never reaches farther than one of the sensor's own curve;
* its voxels are *estimated from its geometry before anything is allocated* (:func:`beam_voxel_bound`, an upper
  bound, vectorised over the beams): a reading over the per-reading limit (``max_reading_voxels``, default
  :data:`MAX_READING_VOXELS`, from the memory bound :data:`READING_MEMORY_BYTES`) becomes no beam; its status is
  :data:`TOO_LARGE` (counted as ``too_large`` by the map; a :class:`ReadingError` with ``strict``);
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

from rescuemap._jitcache import kernel
from rescuemap.checks import check_array, check_int, check_range
from rescuemap.errors import ArrayError, ConfigError, PoseError, ReadingError
from rescuemap.geometry.frames import BAD_LAST_ROW, NOT_FINITE, transform_fault
from rescuemap.geometry.grid import INDEX_LIMIT, check_resolution
from rescuemap.mapping.models import PARAMS, Bounded, Murphy, SensorModel
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec, classify_readings, region_band

__all__ = [
    "ANGULAR_AXIS",
    "ANGULAR_CONE",
    "ANGULAR_ZERO",
    "BYTES_PER_READING_VOXEL",
    "MAX_READING_VOXELS",
    "READING_MEMORY_BYTES",
    "TOO_LARGE",
    "BeamModel",
    "Beams",
    "angular_mode",
    "beam_model",
    "beam_voxel_bound",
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
#: Status code (beside the :class:`ReadingStatus` codes) of a reading whose voxels, estimated from its geometry,
#: exceed the per-reading limit: it becomes no beam, nothing is allocated for it.
TOO_LARGE = max(int(s) for s in ReadingStatus) + 1
#: Bytes one reading may take per voxel it touches, at most: the thread's scratch buffers (a key, a value and a
#: region, 17 bytes per slot) grow to at most 4 slots per voxel while the old ones are still held (5 in all, 85
#: bytes), and the map's store adds a value and its share of a brick for each new voxel. Measured peaks stay
#: below this (``tests/mapping/test_reading_bound.py``).
BYTES_PER_READING_VOXEL = 128
#: Project default memory bound of one reading: 512 MiB.
READING_MEMORY_BYTES = 512 * 2**20
#: The default per-reading limit of voxels, from that bound (4,194,304: the thesis's sonar carving its whole 5 m
#: cone needs at most 0.29 M of them at 0.01 m, a 30-degree cone 1.5 M at 0.02 m).
MAX_READING_VOXELS = READING_MEMORY_BYTES // BYTES_PER_READING_VOXEL


class BeamModel(NamedTuple):
    """Each sensor's beam shape and the model's parameters, as the kernels take them.

    Attributes:
        cone: (s,) bool, sensor ``s`` is a cone (else a line).
        half_angle_rad: (s,) float64 beta, radians (0 for a line).
        max_range_m: (s,) float64 R, metres.
        reach_m: (s,) float64 the farthest Region I reaches, metres: R + E(R) of the sensor's own curve, plus half
            a voxel for a cone (0 with ``binary``); a wider own error is clipped there.
        angular: (s,) int64 angular-term mode (``ANGULAR_*``).
        model_code: (s,) int64 each sensor's inverse model (``code`` of :mod:`rescuemap.mapping.models`).
        model_params: (s, PARAMS) float64 each sensor's model parameters (:meth:`SensorModel.row`).
        binary: the dumb method's values, 1 in Region I and 0 in Region II (and the error taken as zero).
        resolution_m: voxel edge, metres.
        cone_error_scale: the share of a cone reading's error E that bounds its regions (the fusion's,
            :attr:`~rescuemap.mapping.fusion.Fusion.cone_error_scale`: 1 but for a carve map's); a line keeps E.
    """

    cone: NDArray[np.bool_]
    half_angle_rad: NDArray[np.float64]
    max_range_m: NDArray[np.float64]
    reach_m: NDArray[np.float64]
    angular: NDArray[np.int64]
    model_code: NDArray[np.int64]
    model_params: NDArray[np.float64]
    binary: bool
    resolution_m: float
    cone_error_scale: float = 1.0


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
    cone_error_scale: float = 1.0,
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
    scale = 0.0 if binary else check_range("cone_error_scale", cone_error_scale, 0.0, 1.0)
    return _beam_model(tuple(specs), check_resolution(resolution_m), tuple(models), bool(binary), scale)


# A map builds the model of its sensors on every call, most often the same one: kept, it costs a dictionary look-up.
@functools.lru_cache(maxsize=64)
def _beam_model(
    specs: tuple[SensorSpec, ...], resolution_m: float, models: tuple[SensorModel, ...], binary: bool, scale: float
) -> BeamModel:
    cone = np.array([s.kind == "cone" for s in specs], np.bool_)
    # A cone always uses its angular term; a line takes it as 1 or 0 (SensorSpec.angular_term).
    angular = np.array([angular_mode(s.kind == "cone", s.kind == "cone" or s.angular_term) for s in specs], np.int64)
    half_angle = np.array([s.half_angle_rad for s in specs], np.float64)
    max_range = np.array([s.max_range_m for s in specs], np.float64)
    # The farthest a reading of the sensor's own curve reaches (d < R, so d + E(d) + res/2 < R + E(R) + res/2).
    own_error = np.array([0.0 if binary else (scale if s.kind == "cone" else 1.0) * s.max_error_m for s in specs],
                         np.float64)  # fmt: skip
    reach = max_range + region_band(own_error, resolution_m, cone)
    code = np.array([m.code for m in models], np.int64)
    params = np.array([m.row() for m in models], np.float64).reshape(len(models), PARAMS)
    for arr in (cone, half_angle, max_range, reach, angular, code, params):
        arr.flags.writeable = False  # shared by every caller of the cache
    return BeamModel(cone, half_angle, max_range, reach, angular, code, params, binary, resolution_m, scale)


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


@kernel(inline="always")
def _voxel_bound(cone: bool, beta: float, reach: float, res: float) -> float:
    """The bound of :func:`beam_voxel_bound` for one beam."""
    if not cone:
        return 3.0 * (math.floor(reach / res) + 2.0)
    h = 0.8660254037844386 * res  # half a voxel's diagonal, sqrt(3) / 2 res
    s = math.sin(0.5 * beta)
    one_minus_cos = 2.0 * s * s  # 1 - cos(beta) without cancellation
    L2 = reach * reach
    volume = (2.0 * math.pi / 3.0) * L2 * reach * one_minus_cos
    surface = math.pi * L2 * (math.sin(beta) + 2.0 * one_minus_cos)
    grown = volume + surface * h + 4.0 * math.pi * h * h * reach + (4.0 * math.pi / 3.0) * h * h * h
    return math.ceil(grown / (res * res * res))


@kernel
def _voxel_bounds(
    cone: NDArray[np.bool_], beta: NDArray[np.float64], reach: NDArray[np.float64], res: float
) -> NDArray[np.float64]:
    out = np.empty(reach.size)
    for b in range(reach.size):
        out[b] = _voxel_bound(cone[b], beta[b], reach[b], res)
    return out


@kernel
def _first_over(
    cone: NDArray[np.bool_], beta: NDArray[np.float64], max_range: NDArray[np.float64], reach_m: NDArray[np.float64],
    res: float, which: NDArray[np.int64], reading: NDArray[np.float64], band: NDArray[np.float64], limit: float,
    bound: NDArray[np.float64],
) -> int:  # fmt: skip
    """Each beam's bound into ``bound``; the first beam over ``limit``, or -1. How far a beam reaches: the
    kernels clip Region I at the sensor's reach and carve a no-return to R. (The model's arrays one by one: a
    NamedTuple costs numba's dispatch 10 microseconds more, a tenth of preparing one reading.)"""
    first = -1
    for b in range(reading.size):
        s = which[b]
        d = reading[b]
        reach = max_range[s] if math.isinf(d) else min(d + band[b], reach_m[s])
        bound[b] = _voxel_bound(cone[s], beta[s], reach, res)
        if first < 0 and bound[b] > limit:
            first = b
    return first


def beam_voxel_bound(
    cone: ArrayLike, half_angle_rad: ArrayLike, reach_m: ArrayLike, resolution_m: float
) -> NDArray[np.float64]:
    """An upper bound (n,) of the voxels each beam's kernel lists, from its geometry alone (nothing allocated).

    Args:
        cone: (n,) bool, the beam is a cone (else a line).
        half_angle_rad: (n,) beta of each cone, radians (ignored for a line).
        reach_m: (n,) how far each beam reaches, metres (``min(A + band, reach)``, or R for a no-return).
        resolution_m: voxel edge, metres.

    A cone holds the voxels whose centres lie in the spherical sector ``r <= L, alpha <= beta``; each such voxel
    lies inside the sector grown by half a voxel's diagonal ``h``, a convex body (beta <= 60 degrees) whose volume
    Steiner's formula gives, ``V + S h + M h^2 + 4/3 pi h^3``, with the sector's volume ``V = 2/3 pi L^3 (1 -
    cos beta)``, its surface ``S = pi L^2 sin beta + 2 pi L^2 (1 - cos beta)`` and ``M <= 4 pi L`` (its mean width
    is at most its diameter, 2L). A line crosses at most ``3 (L / res + 2)`` voxels (the line kernel's own bound).
    The same compiled formula bounds every reading in :func:`prepare_beams`.
    """
    reach = np.ascontiguousarray(reach_m, dtype=np.float64).reshape(-1)
    n = reach.size
    cones = np.ascontiguousarray(np.broadcast_to(np.asarray(cone, np.bool_).reshape(-1), (n,)))
    beta = np.ascontiguousarray(np.broadcast_to(np.asarray(half_angle_rad, np.float64).reshape(-1), (n,)))
    return _voxel_bounds(cones, beta, reach, float(resolution_m))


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
    max_reading_voxels: int = MAX_READING_VOXELS,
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
        strict: raise on a reading that is not valid or a no-return, or over the limit, instead of only
            classifying it.
        max_reading_voxels: the per-reading limit: a reading whose voxels (:func:`beam_voxel_bound`) would exceed
            it becomes no beam, with status :data:`TOO_LARGE`.

    Returns:
        ``(beams, status)``: the :class:`Beams` of the valid and no-return readings within the limit, in order,
        and the (n,) int8 :class:`~rescuemap.mapping.sensors.ReadingStatus` of every reading (or
        :data:`TOO_LARGE`).

    Raises:
        ConfigError: ``model`` is of another number of sensors than ``specs``, or ``max_reading_voxels`` is not an
            integer >= 1.
        ArrayError: the arrays' shapes disagree, a sensor index is not an integer in range, or an ``error_m``
            is negative or infinite.
        PoseError: a pose is not a finite rigid transform, or a beam's origin lies outside the addressable grid.
        ReadingError: with ``strict``, a reading is NaN, -Inf or out of range, or over the limit (the first is
            named).
    """
    limit = check_int("max_reading_voxels", max_reading_voxels, 1, 2**62)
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
        if model.cone_error_scale != 1.0:
            err = np.where(model.cone[which], err * model.cone_error_scale, err)
    res = model.resolution_m
    # A no-return has no Region I: no band (its error is 0 already).
    band = region_band(err, res, model.cone[which] & np.isfinite(reading))
    # Compiled: a few numpy calls on one reading would cost more than the rest of its preparation.
    voxels = np.empty(reading.size)
    b = _first_over(
        model.cone, model.half_angle_rad, model.max_range_m, model.reach_m, res, which, reading, band, float(limit),
        voxels,
    )  # fmt: skip
    if b >= 0:
        small = voxels <= limit
        i = int(np.flatnonzero(use)[b])
        if strict:
            raise ReadingError(
                f"{specs[int(which[b])].name} reading {i} = {float(dist[i])} m would touch up to {voxels[b]:.3g} "
                f"voxels at {res} m, over the limit of {limit} per reading (max_reading_voxels)"
            )
        status[np.flatnonzero(use)[~small]] = TOO_LARGE
        use[use] = small
        which, reading, band = which[small], reading[small], band[small]
    origin = np.ascontiguousarray(poses[use, :3, 3])
    axes = poses[use, :3, 0]
    axis = np.ascontiguousarray(axes / np.linalg.norm(axes, axis=1, keepdims=True))
    # Every voxel within the sensor's range must have a key: the origin keeps R inside the grid's edge.
    edge = (INDEX_LIMIT - 1) * res
    room = edge - model.max_range_m[which]
    off = ~np.all(np.abs(origin) < room[:, None], axis=1)
    if np.any(off):
        b = int(np.argmax(off))
        i = int(np.flatnonzero(use)[b])
        r_b = float(model.max_range_m[which[b]])
        if room[b] <= 0.0:  # no origin at all leaves room for such a range: say so, not a negative bound
            raise PoseError(
                f"sensor pose {i}: a {r_b} m range does not fit the addressable grid at {res} m (it spans "
                f"+-{edge:.0f} m: the range must be below {edge:.0f} m)"
            )
        raise PoseError(
            f"sensor pose {i}: origin {origin[b].tolist()} lies outside the addressable grid at {res} m "
            f"(|x|, |y|, |z| < {room[b]:.0f} m for a {r_b} m range)"
        )
    return Beams(which, origin, axis, np.ascontiguousarray(reading), band), status
