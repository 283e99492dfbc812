"""Which occupied voxels of a map are evidence of a surface, by the sensors' error band and each voxel's
support (:func:`error_band_m`, :func:`one_reading_support`, :func:`line_hits`, :func:`surface_states`).

A range reading locates its hit only within its error band: Region I covers ``|r - A| <= E(A)`` along the beam
(E = ``max_error_m * d / max_range_m``, 0.02 m at 2 m for the thesis's sensors), so a hit on a face marks voxels
up to 2E in front of it, and a hit on a top up to 2E beyond its far edge. At 0.05 m that stays inside one voxel;
at 0.02 m it reaches two columns at 2 m. A cone (the sonar) marks its whole cross-section at the range of its
nearest hit, so its Region I hangs in the air beside and above the surface it hit, up to ``d tan(beta)`` away
(0.087 m at 2 m). This module says which occupied voxels the terrain may trust as a surface:

* **support** (:func:`one_reading_support`): a voxel's P(occupied) must be at least what one reading on the
  beam's axis gives a voxel at its distance from the sensor (through the map's own model and fusion, from its
  prior: a probe map built the same way takes that reading). A voxel only grazed by cones off their axes, or
  struck by one reading and crossed by others as free space, is below it: its surface is nowhere near as
  certain as one line reading's hit. Without a sensor position the distance is the sensors' range (the weakest
  support, so nothing is dropped for want of it). Fusions of 0/1 readings (the dumb mean, a count) have no
  support to judge: one reading gives 1, and a voxel below it is no weaker a surface for that.
* **seen through** (:func:`surface_states`): a voxel with observed free space on both sides along x or along y
  within the error band (2E at its distance, at least one voxel) is a band hanging in the air, not the face or
  top of a solid: rays passed behind it. (A solid thinner than the band cannot be told from one, and goes too.)
  Only when the sensor's position is known: without the distances there is no band to judge by.

* **placed by a line** (:func:`line_hits`, only when the readings are at hand: ``rescuemap analyze --scan``): a
  cone's Region I spans its cross-section, so a voxel that only cones made occupied places its surface to
  within the cone's width (``2 d tan(beta)``, 0.17 m at 2 m: eight voxels at 0.02 m), not to one voxel; the
  arcs of several cones over a step's top edge lie at the same range and reinforce each other (P up to 0.97),
  which no threshold on the fused P undoes. With the line sensor's readings, an occupied voxel is evidence
  only where one of them put it in its Region I (the voxels its ray crosses within E of the reading).

Voxels that fail any are taken as unknown (not free: nothing says the space is empty). The error band
itself (:func:`error_band_m`, 2E at the distance, the width over which the map cannot place a step's edge) is
what the checks of the terrain against the truth allow for (``tests/analysis/test_arena_checks.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import pose_to_transform
from rescuemap.mapping.sensors import IR, ReadingStatus, SensorSpec, classify_readings
from rescuemap.mapping.voxelmap import VoxelMap

from .voxelstates import FREE, OCCUPIED, UNKNOWN, VoxelStates

__all__ = ["error_band_m", "line_hits", "one_reading_support", "surface_states"]

_F64 = NDArray[np.float64]
#: Distances at which one reading's support is probed (metres); values in between are interpolated (the support
#: of the models is linear or smooth in the distance).
_PROBE_STEP_M = 0.1


def error_band_m(distance_m: ArrayLike, specs: Sequence[SensorSpec] = (IR,)) -> _F64:
    """The width (any shape, metres) along a beam over which a hit at ``distance_m`` may mark voxels: 2E(d), the
    largest of ``specs`` (Region I is ``A +- E`` and A itself is ``d +- E``)."""
    d = np.asarray(distance_m, dtype=np.float64)
    return np.asarray(2.0 * np.max([s.error_at(d) for s in specs], axis=0), np.float64)


def one_reading_support(m: VoxelMap, distance_m: ArrayLike, spec: SensorSpec = IR) -> _F64:
    """P(occupied) (shape of ``distance_m``) that one reading of ``spec`` on its axis gives the voxel it hit at
    each distance, in a map of ``m``'s resolution, model and fusion, from the prior: what a voxel hit by one such
    reading holds. Probed every 0.1 m with a real insertion (the highest value along the reading: the nearest
    voxel of its Region I) and interpolated; beyond the probes, the value at the last one."""
    d = np.asarray(distance_m, dtype=np.float64)
    top = spec.max_range_m - _PROBE_STEP_M / 2
    probes = np.arange(_PROBE_STEP_M, top, _PROBE_STEP_M)
    probe = VoxelMap(m.resolution_m, m.fusion, max_occupied=m.max_occupied, model=m.model, threads=1)
    # One reading per probe, each along +x from its own row (y) so that no two touch the same voxels.
    poses = np.stack([pose_to_transform(0.0, 4.0 * k * m.resolution_m, 0.0) for k in range(probes.size)])
    probe.insert_readings(spec, poses, probes)
    # The voxel it hit holds the reading's highest value (its Region I); rows are 4 voxels apart.
    row = np.round(probe.indices()[:, 1] / 4).astype(np.int64)
    best = np.zeros(probes.size)
    np.maximum.at(best, row, probe.probabilities())
    return np.asarray(np.interp(d, probes, best), np.float64)


def line_hits(
    states: VoxelStates, spec: SensorSpec, sensor2world: ArrayLike, distance_m: ArrayLike
) -> NDArray[np.bool_]:
    """The voxels (nx, ny, nz) of ``states``' box that a line sensor's valid readings put in their Region I:
    those its ray crosses between ``A - E(A)`` and ``A + E(A)`` (``sensor2world`` (n, 4, 4), the sensor looking
    along its +x; ``distance_m`` (n,) the readings A; no-returns and invalid readings mark nothing).

    Raises:
        ConfigError: ``spec`` is not a line sensor.
        ArrayError: the poses or the readings are not of their shapes, or a pose is not finite.
    """
    if spec.kind != "line":
        raise ConfigError(f"line_hits takes a line sensor's readings; {spec.name!r} is a {spec.kind}")
    T = check_array("sensor2world", sensor2world, (None, 4, 4))
    d = check_array("distance_m", distance_m, (T.shape[0],), finite=False)
    ok = classify_readings(d, spec) == int(ReadingStatus.VALID)
    out: NDArray[np.bool_] = np.zeros(states.state.shape, dtype=bool)
    if not ok.any():
        return out
    a, e = d[ok], spec.error_at(d[ok])
    r = states.resolution_m
    # Samples at most a quarter voxel apart along the band, one at the reading itself (its voxel is always
    # marked): a ray crossing a voxel's corner for less than that between two samples may miss it.
    k = 2 * max(1, math.ceil(float(e.max()) / (r / 4.0))) + 1
    t = a[:, None] + e[:, None] * np.linspace(-1.0, 1.0, k)[None, :]
    pts = T[ok, None, :3, 3] + T[ok, None, :3, 0] * t[..., None]
    ijk = np.floor(pts.reshape(-1, 3) / r).astype(np.int64) - np.asarray(states.origin_ijk, np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.asarray(states.state.shape)), axis=1)
    ijk = ijk[inside]
    out[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    return out


def _seen_through(state: NDArray[np.int8], reach: NDArray[np.int32]) -> NDArray[np.bool_]:
    """Occupied voxels with an observed free voxel within ``reach`` (nx, ny, nz, voxels) of them on both sides
    along x, or along y."""
    occ = np.asarray(state == OCCUPIED)
    free = np.asarray(state == FREE)
    top = int(reach.max(initial=0))
    # The reach is a few voxels (2E / r, at most 5 m * 0.02 / r): small integers keep the box's arrays small.
    small = np.int16 if top < np.iinfo(np.int16).max else np.int32
    out: NDArray[np.bool_] = np.zeros(state.shape, dtype=bool)
    for axis in (0, 1):
        n = state.shape[axis]
        # Distance (voxels) to the nearest free voxel after and before each voxel along the axis, up to ``top``.
        after = np.full(state.shape, top + 1, dtype=small)
        before = np.full(state.shape, top + 1, dtype=small)
        for k in range(min(top, n - 1), 0, -1):
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[axis], hi[axis] = slice(0, n - k), slice(k, n)
            a = after[tuple(lo)]
            a[free[tuple(hi)]] = k
            b = before[tuple(hi)]
            b[free[tuple(lo)]] = k
        out |= occ & (after <= reach) & (before <= reach)
    return out


def surface_states(
    states: VoxelStates,
    m: VoxelMap,
    *,
    sensor_xyz_m: Sequence[float] | None = None,
    specs: Sequence[SensorSpec] = (IR,),
    placed: NDArray[np.bool_] | None = None,
) -> tuple[VoxelStates, NDArray[np.bool_]]:
    """``states`` with the occupied voxels that are no evidence of a surface (module docstring) made unknown, and
    the mask (nx, ny, nz) of those voxels. ``sensor_xyz_m`` (3,): where the readings were taken from (the
    sensors' origin, :meth:`~rescuemap.analysis.robot.RobotSpec.sensor_origin`; metres, ``world``); None: the
    distance is taken as the range of ``specs[0]`` and only the support is judged.

    ``placed`` (nx, ny, nz), when given: the voxels a line sensor's readings placed (:func:`line_hits`); an
    occupied voxel outside it is no evidence.

    ``states`` must be :func:`~rescuemap.analysis.voxelstates.voxel_states` of ``m``.

    Raises:
        ArrayError: ``sensor_xyz_m`` is not three finite numbers, or ``placed`` is not of the box's shape.
    """
    r = states.resolution_m
    state = states.state
    occ = np.argwhere(state == OCCUPIED)
    centres = states.centers(occ)
    if sensor_xyz_m is None:
        d = np.full(occ.shape[0], specs[0].max_range_m)
    else:
        origin = check_array("sensor_xyz_m", sensor_xyz_m, (3,))
        d = np.linalg.norm(centres - origin, axis=1)
    drop = np.zeros(state.shape, dtype=bool)
    if placed is not None:
        p = check_array("placed", placed, state.shape, dtype=np.bool_)
        drop[occ[:, 0], occ[:, 1], occ[:, 2]] = ~p[occ[:, 0], occ[:, 1], occ[:, 2]]
    if not m.fusion.binary:
        # The support of one reading, less a hair for the float32 the map stores.
        low = m.probability_at(centres) < one_reading_support(m, d, specs[0]) - 1e-6
        drop[occ[low, 0], occ[low, 1], occ[low, 2]] = True
    if sensor_xyz_m is not None:
        # Without the distances there is no band to judge by: a solid thinner than the band would go too.
        reach = np.zeros(state.shape, dtype=np.int32)
        reach[occ[:, 0], occ[:, 1], occ[:, 2]] = np.maximum(1, np.ceil(error_band_m(d, specs) / r - 1e-9))
        drop |= _seen_through(state, reach)
    out = state.copy()
    out[drop] = UNKNOWN
    return VoxelStates(out, states.origin_ijk, r, states.floor_m, states.threshold), drop
