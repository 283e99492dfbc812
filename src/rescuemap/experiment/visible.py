"""What the robot could have seen from a position: the ideal rays of its PTZ sweep, cast in the simulator.

The metrics of :mod:`.metrics` judge a map against what its scan could see, not against what the map happens to
hold. This module casts, in MuJoCo, every ray of both sensors at every stop of a scan (the sonar's whole ray
bundle, :func:`~rescuemap.sim.rangefinders.cone_directions`, and the IR ray), as the ideal sensors would, and
turns the hits into voxel keys on the map's grid:

* :func:`visible_surface`: the *visible-surface mask*, the true surface voxels the rays of the mapped stops (all
  but the held-out ones) hit within the sensors' range (a hit point is moved ``res / 20`` on along its ray, into
  the solid, as the truth's surface samples are moved into theirs, so that a face on a voxel boundary belongs to
  the solid's voxel);
* :func:`first_echoes`: of a sensor's rays, those whose hits its reading's first echo could have come from. A
  reading is the nearest hit of its sensor's rays at a stop (:meth:`~rescuemap.sim.rangefinders.Rangefinder.
  true_range`), so a surface one ray of the sonar's bundle reaches beyond that echo lies in the reading's Region
  III: the reading says nothing of it, and no map can have learnt it from that reading. Each sensor's *own mask*
  is the surface its mapped stops' first echoes could have come from; the mask of both is the union of the two;
* :func:`heldout_voxels`: for the rays of the held-out stops, the voxels they cross before their hits (truly
  free) and the voxels they hit (truly occupied), the voxels within one voxel of a hit left out of the free ones.

The same rays serve every method and sensor of a position: a map of the IR alone is judged on the surface the
sonar could also have seen, which is what makes its narrow coverage visible; beside that, against its own mask,
it is judged on what its own rays could see, which is what a per-sensor target asks of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan
from rescuemap.checks import check_int
from rescuemap.experiment.metrics import in_sorted
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.geometry.grid import indices_of, pack_keys, union_keys, unique_keys, unpack_keys
from rescuemap.mapping.fusion import Dumb
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import SensorSpec, echo_band
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend
from rescuemap.sim.rangefinders import cone_directions, ray_geomgroup
from rescuemap.sim.robot import ROBOT_GEOM_GROUP

__all__ = [
    "HELDOUT_EVERY",
    "MAX_FREE",
    "SweepRays",
    "cast_sensors",
    "cast_sweep",
    "echo_band",
    "first_echoes",
    "heldout_stops",
    "heldout_voxels",
    "visibility",
    "visible_surface",
]

#: Every k-th PTZ stop is held out of mapping (project default, as OctoMap's eval_octree_accuracy leaves out
#: every k-th scan).
HELDOUT_EVERY = 5
#: Held-out free voxels judged per position: a seeded sample keeps the judging of 250 maps cheap (the hit
#: voxels, far fewer and the ones that matter for false free, are all kept).
MAX_FREE = 200_000
_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]


@dataclass(frozen=True)
class SweepRays:
    """The ideal rays of a scan: ``origins`` (n, 3) and unit ``directions`` (n, 3) metres/world, ``distance_m``
    (n,) to the first hit (``inf`` for none within range), ``stop`` (n,) the PTZ stop each ray belongs to, and
    ``max_range_m`` (n,) of its sensor."""

    origins: _F64
    directions: _F64
    distance_m: _F64
    stop: _I64
    max_range_m: _F64

    def __len__(self) -> int:
        return int(self.distance_m.size)

    def select(self, keep: NDArray[np.bool_]) -> SweepRays:
        return SweepRays(
            self.origins[keep], self.directions[keep], self.distance_m[keep], self.stop[keep], self.max_range_m[keep]
        )


def _cast(backend: MujocoBackend, batch: ReadingBatch, spec: SensorSpec, local_dirs: _F64) -> SweepRays:
    model, data = backend.model, backend.data
    backend.pose()  # kinematics current: the static world is what the rays hit
    group = ray_geomgroup((ROBOT_GEOM_GROUP, 4, 5))
    n, r = len(batch), len(local_dirs)
    origins = batch.sensor2world[:, :3, 3]
    dirs = np.einsum("nij,rj->nri", batch.sensor2world[:, :3, :3], local_dirs)  # (n, r, 3) world
    dist = np.empty((n, r))
    geom = np.empty(r, dtype=np.int32)
    out = np.empty(r)
    for i in range(n):  # one call per stop: MuJoCo batches the rays of one origin
        vec = np.ascontiguousarray(dirs[i]).ravel()
        mujoco.mj_multiRay(model, data, origins[i], vec, group, 1, -1, geom, out, None, r, spec.max_range_m)
        dist[i] = out
    dist[(dist < 0) | (dist > spec.max_range_m)] = np.inf
    return SweepRays(
        origins=np.repeat(origins, r, axis=0),
        directions=dirs.reshape(-1, 3),
        distance_m=dist.reshape(-1),
        stop=np.repeat(np.arange(n, dtype=np.int64), r),
        max_range_m=np.full(n * r, spec.max_range_m),
    )


def cast_sensors(backend: MujocoBackend, scan: Scan) -> dict[str, SweepRays]:
    """Every ideal ray of ``scan``'s stops cast in ``backend``'s world (the robot's own geoms are not hit), per
    sensor: ``sonar`` (its whole ray bundle) and ``ir``; ``stop`` numbers the scan's stops in order."""
    return {
        "sonar": _cast(backend, scan.sonar, backend.sonar,
                       cone_directions(backend.sonar.half_angle_rad, backend.config.sonar_pattern)),
        "ir": _cast(backend, scan.ir, backend.ir, np.array([[1.0, 0.0, 0.0]])),
    }  # fmt: skip


def _joined(sonar: SweepRays, ir: SweepRays) -> SweepRays:
    return SweepRays(*(np.concatenate((getattr(sonar, f), getattr(ir, f))) for f in (
        "origins", "directions", "distance_m", "stop", "max_range_m")))  # fmt: skip


def cast_sweep(backend: MujocoBackend, scan: Scan) -> SweepRays:
    """Every ideal ray of ``scan``'s stops, both sensors (:func:`cast_sensors`), sonar rays first, then IR rays."""
    rays = cast_sensors(backend, scan)
    return _joined(rays["sonar"], rays["ir"])


def _hit_keys(rays: SweepRays, resolution_m: float) -> _I64:
    hit = np.isfinite(rays.distance_m)
    d = rays.distance_m[hit, None] + resolution_m / 20
    pts = rays.origins[hit] + rays.directions[hit] * d
    return pack_keys(indices_of(pts, resolution_m))


def first_echoes(rays: SweepRays, spec: SensorSpec, resolution_m: float) -> SweepRays:
    """The rays of ``rays`` (one sensor's, of ``spec``) whose hits its ideal readings' first echoes could have
    come from: at each stop the reading is the nearest hit A of the stop's rays, and a ray is kept when it hits
    within :func:`echo_band` beyond A. A stop whose nearest hit is closer than the sensor's minimum range reads
    ``-inf`` (too close, REP 117: the map takes nothing from it) and keeps none; one with no hit keeps none. For
    one ray a stop (the IR) every hit is its own first echo."""
    if len(rays) == 0:
        return rays
    nearest = np.full(int(rays.stop.max()) + 1, np.inf)
    np.minimum.at(nearest, rays.stop, rays.distance_m)
    a = nearest[rays.stop]
    with np.errstate(invalid="ignore"):  # inf - inf where a stop hits nothing: not kept
        keep = np.isfinite(rays.distance_m) & (a >= spec.min_range_m)
        keep &= rays.distance_m - a <= echo_band(spec, np.where(np.isfinite(a), a, 0.0), resolution_m)
    return rays.select(keep)


def visible_surface(rays: SweepRays, truth: Truth) -> _I64:
    """The visible-surface mask (m,): sorted unique keys of the true surface voxels the rays hit.

    A hit whose voxel is not a true surface voxel (a grazing ray, the surface sampled a hair off) is not in the
    mask: the mask holds only what is both true and seen.
    """
    keys = unique_keys(_hit_keys(rays, truth.resolution_m))
    return keys[in_sorted(truth.surface_keys, keys)]


def heldout_stops(n_stops: int, every: int = HELDOUT_EVERY) -> NDArray[np.bool_]:
    """(n_stops,) bool: the stops held out of mapping, every ``every``-th one (stops every-1, 2*every-1, ...).

    Raises:
        ConfigError: ``every`` below 2 (nothing would be left to map, or nothing held out).
    """
    check_int("heldout_every", every, 2, 10_000)
    held: NDArray[np.bool_] = (np.arange(n_stops) % every) == every - 1
    return held


def heldout_voxels(rays: SweepRays, resolution_m: float) -> tuple[_I64, _I64]:
    """(free_keys, occupied_keys), sorted and unique, of the held-out rays ``rays``.

    The free voxels are those an ideal line reading along each ray marks free (the map's own line traversal,
    so that the truth and the maps discretise alike), minus every voxel within one voxel of a hit voxel; a ray
    with no hit within range carves free space to its sensor's range, as a no-return reading does.
    """
    occupied = unique_keys(_hit_keys(rays, resolution_m))
    if len(rays) == 0:
        return np.empty(0, np.int64), occupied
    # One pose per ray with its +x along the ray: a zero-error line sensor reads it as the ideal IR would.
    x = rays.directions
    helper = np.where(np.abs(x[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    y = np.cross(helper, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    T = np.zeros((len(rays), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, y, z, rays.origins, 1.0
    free_map = VoxelMap(resolution_m=resolution_m, fusion=Dumb())
    for r_max in np.unique(rays.max_range_m):
        sel = rays.max_range_m == r_max
        spec = SensorSpec("ideal_ray", "line", max_range_m=float(r_max), max_error_m=0.0, mount_xyz_m=(0.0, 0.0, 0.0))
        free_map.insert_readings(spec, T[sel], rays.distance_m[sel])
    keys = free_map.keys
    free = keys[free_map.probabilities() == 0.0]
    near_hit = unique_keys(pack_keys((unpack_keys(occupied)[:, None, :] + _NEIGHBOURS[None]).reshape(-1, 3)))
    return free[~in_sorted(near_hit, free)], occupied


_NEIGHBOURS: _I64 = np.stack(np.meshgrid(*([np.arange(-1, 2)] * 3), indexing="ij"), axis=-1).reshape(-1, 3)


def _inside(keys: _I64, truth: Truth) -> NDArray[np.bool_]:
    idx = unpack_keys(keys) - truth.lo_index
    inside: NDArray[np.bool_] = np.all((idx >= 0) & (idx < np.array(truth.distance_m.shape)), axis=1)
    return inside


def visibility(
    backend: MujocoBackend,
    scan: Scan,
    truth: Truth,
    *,
    heldout_every: int = HELDOUT_EVERY,
    max_free: int = MAX_FREE,
    seed: int = 0,
) -> Visibility:
    """What ``scan``'s maps could see, on ``truth``'s grid: the masks from the first echoes (:func:`first_echoes`)
    of the stops the maps are built from, every stop but the held-out ones (each sensor's own mask, from its rays
    alone, and the mask of both, their union), the held-out
    voxels from the rays of the held-out stops (:func:`heldout_stops`) inside the truth's grid (the maps' box),
    the free ones sampled down to ``max_free``, and both sensors' frames at every stop (what the ranges are
    measured from).

    Raises:
        ConfigError: ``heldout_every`` below 2 or ``max_free`` below 1.
    """
    check_int("max_free", max_free, 1, 1 << 40)
    per_sensor = cast_sensors(backend, scan)
    rays = _joined(per_sensor["sonar"], per_sensor["ir"])
    held = heldout_stops(len(scan), heldout_every)
    free, occupied = heldout_voxels(rays.select(held[rays.stop]), truth.resolution_m)
    # Only what the maps can hold: rays that leave the arena (up, where it has no ceiling) carve free space to
    # the sensors' range, outside the maps' box; judged there, every map would "not know" it.
    free, occupied = (k[_inside(k, truth)] for k in (free, occupied))
    if free.size > max_free:
        pick = np.random.default_rng(seed).choice(free.size, size=max_free, replace=False)
        free = np.sort(free[pick])
    # The masks are what the maps' own stops' first echoes could have come from: the maps are built without the
    # held-out stops, and a voxel only a held-out stop saw is one no map could hold (an ideal map would score it
    # as missed); a surface beyond a reading's echo is in its Region III, learnt by no map from it. The mask of
    # both is the union of the two own masks: a key's membership does not depend on the other rays.
    specs = {"sonar": backend.sonar, "ir": backend.ir}
    own = {
        name: visible_surface(first_echoes(r.select(~held[r.stop]), specs[name], truth.resolution_m), truth)
        for name, r in per_sensor.items()
    }
    return Visibility(
        resolution_m=truth.resolution_m,
        mask=union_keys(own["sonar"], own["ir"]),
        mask_sonar=own["sonar"],
        mask_ir=own["ir"],
        free=free,
        occupied=occupied,
        stop_origins_m=np.stack([b.sensor2world[:, :3, 3] for b in (scan.sonar, scan.ir)]),
        stop_axes=np.stack([b.sensor2world[:, :3, 0] for b in (scan.sonar, scan.ir)]),
        heldout_every=heldout_every,
    )
