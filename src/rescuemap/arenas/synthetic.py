"""A synthetic box room with analytic ray casting: scenes for tests, benchmarks and the quick demo.

The room is an axis-aligned box (floor at z = 0) with axis-aligned box obstacles inside; distances are exact
ray/box intersections, so the true surface of every reading is known in closed form. Real arenas and the
MuJoCo simulator live in :mod:`rescuemap.arenas` and :mod:`rescuemap.sim`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_positive
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry, check_transform, pose_to_transform, sensor2world
from rescuemap.geometry.raster import raster_stops
from rescuemap.mapping.sensors import SensorSpec

__all__ = ["BoxRoom", "raster_angles", "raster_poses"]


@dataclass(frozen=True)
class BoxRoom:
    """A room ``[0, size_x] x [0, size_y] x [0, size_z]`` metres with box obstacles ``(lo, hi)`` corners.

    Raises:
        ConfigError: a size that is not a finite number > 0, or an obstacle without lo < hi on every axis.
    """

    size_m: tuple[float, float, float] = (4.0, 3.0, 1.2)
    obstacles: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
        ((2.6, 0.4, 0.0), (3.2, 1.0, 0.5)),
        ((1.0, 2.2, 0.0), (1.3, 2.5, 0.9)),
    )

    def __post_init__(self) -> None:
        for i, v in enumerate(self.size_m):
            check_positive(f"size_m[{i}]", v)
        for n, (lo, hi) in enumerate(self.obstacles):
            if not all(a < b for a, b in zip(lo, hi, strict=True)):
                raise ConfigError(f"obstacle {n} must have lo < hi on every axis, got {lo} / {hi}")

    def cast(self, origins: ArrayLike, dirs: ArrayLike) -> NDArray[np.float64]:
        """Distance (n,) metres from ``origins`` (n, 3) along unit ``dirs`` (n, 3) to the first surface.

        Raises:
            ArrayError: ``origins`` or ``dirs`` are not finite (n, 3) or (3,) arrays of the same length.
        """
        o = check_array("origins", np.atleast_2d(origins), (None, 3))
        d = check_array("dirs", np.atleast_2d(dirs), (o.shape[0], 3))
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            # Leaving the room: the exit distance of the slab intersection.
            size = np.asarray(self.size_m)
            t_exit = np.min(np.maximum((0.0 - o) * inv, (size - o) * inv), axis=1)
            best = t_exit
            for lo, hi in self.obstacles:
                t1 = (np.asarray(lo) - o) * inv
                t2 = (np.asarray(hi) - o) * inv
                t_near = np.max(np.minimum(t1, t2), axis=1)
                t_far = np.min(np.maximum(t1, t2), axis=1)
                hit = (t_near <= t_far) & (t_far > 0.0) & (t_near >= 0.0)
                best = np.where(hit & (t_near < best), t_near, best)
        return np.asarray(best, dtype=np.float64)

    def read(
        self,
        spec: SensorSpec,
        poses: ArrayLike,
        rng: np.random.Generator | None = None,
        *,
        rings: int = 3,
        rays_per_ring: int = 8,
    ) -> NDArray[np.float64]:
        """Readings (n,) of ``spec`` from sensor poses (n, 4, 4): the min over the beam's rays, then noise.

        A cone is sampled by its axis and ``rings`` rings of ``rays_per_ring`` rays; noise is U(-E(d), E(d))
        from ``rng`` (none when ``rng`` is None); readings saturate at the max range.

        Raises:
            PoseError: ``poses`` are not rigid transforms (4, 4) or (n, 4, 4).
        """
        P = check_transform(poses, name="poses").reshape(-1, 4, 4)
        if spec.kind == "cone":
            local = [np.array([1.0, 0.0, 0.0])]
            for ring in range(1, rings + 1):
                a = spec.half_angle_rad * ring / rings
                for k in range(rays_per_ring):
                    phi = 2 * np.pi * k / rays_per_ring
                    local.append(np.array([np.cos(a), np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi)]))
            dirs_local = np.stack(local)
        else:
            dirs_local = np.array([[1.0, 0.0, 0.0]])
        dirs = np.einsum("nij,rj->nri", P[:, :3, :3], dirs_local)
        origins = np.repeat(P[:, None, :3, 3], len(dirs_local), axis=1)
        dist = self.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3)).reshape(len(P), -1).min(axis=1)
        if rng is not None:
            e = spec.error_at(np.minimum(dist, spec.max_range_m))
            dist = dist + rng.uniform(-1.0, 1.0, dist.shape) * e
        return np.asarray(np.minimum(np.maximum(dist, 0.0), spec.max_range_m), dtype=np.float64)


def raster_angles(step_rad: float, ptz: PtzGeometry | None = None) -> NDArray[np.float64]:
    """(n, 2) pan, tilt pairs of a raster over the PTZ limits with ``step_rad`` (serpentine order).

    The stops are exactly ``step_rad`` apart from the lower limits (:mod:`rescuemap.geometry.raster`'s
    ``spacing="step"``), so the upper limits are stops only when the step divides the range: the scenes of the
    tests and benchmarks were made so.

    Raises:
        ConfigError: ``step_rad`` is not a finite number > 0.
    """
    g = ptz or PtzGeometry()
    check_positive("step_rad", step_rad)
    pans, tilts = raster_stops(g.pan_limits_rad, g.tilt_limits_rad, step_rad, spacing="step")
    return np.column_stack([pans, tilts])


def raster_poses(
    spec: SensorSpec, base_xy_yaw: tuple[float, float, float], step_rad: float, ptz: PtzGeometry | None = None
) -> NDArray[np.float64]:
    """Sensor poses (n, 4, 4) in world for a raster scan (:func:`raster_angles`) from a robot at (x, y, yaw)
    on the floor.

    Raises:
        ConfigError: ``step_rad`` is not a finite number > 0.
        PoseError: the robot's pose is not finite.
    """
    x, y, yaw = base_xy_yaw
    base = pose_to_transform(x, y, 0.0, yaw=yaw)
    angles = raster_angles(step_rad, ptz)
    return sensor2world(base, angles[:, 0], angles[:, 1], spec.mount_xyz_m, ptz)
