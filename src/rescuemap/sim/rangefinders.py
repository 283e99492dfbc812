"""Range sensors read from the simulated world by ray casting, and their noise (SPEC §2).

- IR: one ray along the sensor's +x.
- Sonar: USARSim's pattern, a central ray plus ``rings`` concentric rings of ``rays_per_ring`` rays at the
  angles ``k * beta / rings`` (k = 1..rings) from the axis, the outermost on the cone's edge; the reading is
  the shortest hit. Odd rings are turned by half an azimuth step (project default) so that thin objects slip
  through less often; ``stagger=False`` gives the aligned pattern.
- No hit within the maximum range R (``mj_multiRay``'s cutoff is only a hint, so hits beyond R are dropped
  here) gives R, as USARSim's sensors do.
- Optional realism, off by default: a sonar ray whose angle of incidence on the surface it hits exceeds
  ``max_incidence_rad`` returns no echo (specular reflection, as USARSim's sonar models it); a hit closer than
  the sensor's ``min_range_m`` gives ``-inf`` (REP 117: too close to measure).

Noise (project default): reading = true + U(-E(true), +E(true)) with E the sensor's error curve times
``error_scale``, from an explicit ``numpy.random.Generator``; ``gaussian`` draws N(0, E/3) clipped to +-E
instead. The result is clipped to [min_range, R) so that an echo stays an echo (a reading of exactly R means
no return, SPEC §2). ``error_scale=0`` or a spec with ``max_error_m=0`` gives the ideal sensor and draws
nothing from the generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_array, check_choice, check_int, check_positive, check_range
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.mapping.sensors import SensorSpec

__all__ = ["RangeNoise", "Rangefinder", "SonarPattern", "cone_directions", "ray_geomgroup"]

_F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SonarPattern:
    """How the sonar's cone is sampled by rays (USARSim: 10 rings of 16 rays around a central ray).

    Raises:
        ConfigError: ``rings`` outside [0, 100] or ``rays_per_ring`` outside [1, 360].
    """

    rings: int = 10
    rays_per_ring: int = 16
    stagger: bool = True

    def __post_init__(self) -> None:
        check_int("sonar rings", self.rings, 0, 100)
        check_int("sonar rays_per_ring", self.rays_per_ring, 1, 360)

    @property
    def n_rays(self) -> int:
        return 1 + self.rings * self.rays_per_ring


def cone_directions(half_angle_rad: float, pattern: SonarPattern) -> _F64:
    """Unit ray directions (n, 3) in the sensor frame (axis +x): the axis first, then ring by ring."""
    dirs = [np.array([[1.0, 0.0, 0.0]])]
    for k in range(1, pattern.rings + 1):
        theta = half_angle_rad * k / pattern.rings
        offset = (math.pi / pattern.rays_per_ring) if (pattern.stagger and k % 2 == 1) else 0.0
        phi = offset + 2 * math.pi * np.arange(pattern.rays_per_ring) / pattern.rays_per_ring
        dirs.append(
            np.column_stack(
                (
                    np.full(phi.shape, math.cos(theta)),
                    math.sin(theta) * np.cos(phi),
                    math.sin(theta) * np.sin(phi),
                )
            )
        )
    return np.vstack(dirs)


def ray_geomgroup(excluded_groups: tuple[int, ...]) -> NDArray[np.uint8]:
    """The 6-entry geom-group mask of MuJoCo's ray functions that sees every group but ``excluded_groups``."""
    mask = np.ones(6, dtype=np.uint8)
    for g in excluded_groups:
        mask[g] = 0
    return mask


class RangeNoise:
    """Noise of one range sensor: reading = true + e, e ~ U(-E, E) (or N(0, E/3) clipped to +-E).

    Raises:
        ConfigError: an ``error_scale`` that is not a finite number >= 0, or an unknown ``kind``.
    """

    def __init__(
        self,
        spec: SensorSpec,
        rng: np.random.Generator,
        *,
        error_scale: float = 1.0,
        kind: Literal["uniform", "gaussian"] = "uniform",
    ) -> None:
        self.spec = spec
        self.rng = rng
        self.error_scale = check_positive("error_scale", error_scale, allow_zero=True)
        self.kind = check_choice("noise", kind, ("uniform", "gaussian"))
        self.ideal = self.error_scale == 0.0 or spec.max_error_m == 0.0
        self._below_max = math.nextafter(spec.max_range_m, 0.0)

    def bound(self, true_m: float) -> float:
        """E(true) in metres: the largest error a reading of ``true_m`` may carry."""
        return float(self.spec.error_at(true_m)) * self.error_scale

    def apply(self, true_m: float) -> float:
        """A noisy reading of the true range ``true_m`` (R and -inf pass through unchanged)."""
        spec = self.spec
        if self.ideal or not (spec.min_range_m <= true_m < spec.max_range_m):
            return true_m
        e = self.bound(true_m)
        if self.kind == "uniform":
            noise = self.rng.uniform(-e, e)
        else:
            noise = min(e, max(-e, self.rng.normal(0.0, e / 3.0)))
        return min(self._below_max, max(spec.min_range_m, true_m + noise))


class Rangefinder:
    """One range sensor at a MuJoCo site, casting its rays into the static world.

    ``directions`` (n, 3) are unit vectors in the site's frame. :meth:`true_range` is the ideal reading of the
    current state (kinematics must be up to date), :meth:`read` adds noise.

    Raises:
        ArrayError: ``directions`` are not a finite (n, 3) array with at least one ray.
        ConfigError: the model has no site ``site``, or ``max_incidence_rad`` is outside [0, pi/2].
    """

    def __init__(
        self,
        model: Any,
        data: Any,
        site: str,
        spec: SensorSpec,
        directions: _F64,
        geomgroup: NDArray[np.uint8],
        noise: RangeNoise,
        *,
        max_incidence_rad: float | None = None,
    ) -> None:
        self.model = model
        self.data = data
        self.spec = spec
        self.noise = noise
        self.site_id = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site))
        if self.site_id < 0:
            raise ConfigError(f"the model has no site {site!r}")
        self.directions = check_array("directions", directions, (None, 3))
        self.n_rays = len(self.directions)
        if self.n_rays == 0:
            raise ArrayError("a rangefinder needs at least one ray direction, got (0, 3)")
        self.geomgroup = geomgroup
        if max_incidence_rad is not None:
            check_range("max_incidence_rad", max_incidence_rad, 0.0, math.pi / 2)
        self.max_incidence_rad = max_incidence_rad
        self._cos_max = math.cos(max_incidence_rad) if max_incidence_rad is not None else -1.0
        self._vec = np.zeros(3 * self.n_rays)
        self._dist = np.zeros(self.n_rays)
        self._geomid = np.zeros(self.n_rays, dtype=np.int32)
        self._normal = np.zeros(3 * self.n_rays)
        self._one_geom = np.zeros(1, dtype=np.int32)
        self._one_normal = np.zeros(3)
        #: Rays cast so far (for the benchmark's rays-per-second figure).
        self.rays_cast = 0

    def origin_and_axes(self) -> tuple[_F64, _F64]:
        """The site's origin (3,) and rotation (3, 3) in ``world`` (columns: its x, y, z axes)."""
        return self.data.site_xpos[self.site_id], self.data.site_xmat[self.site_id].reshape(3, 3)

    def cast(self) -> tuple[_F64, NDArray[np.int32], _F64]:
        """Cast every ray: distances (n,) metres (``inf`` where nothing is hit within R), geom ids (n,)
        (-1 for none) and world directions (n, 3)."""
        pnt, R = self.origin_and_axes()
        world_dirs = self.directions @ R.T
        R_max = self.spec.max_range_m
        want_normals = self.max_incidence_rad is not None
        if self.n_rays == 1:
            d = mujoco.mj_ray(
                self.model,
                self.data,
                pnt,
                world_dirs[0],
                self.geomgroup,
                1,
                -1,
                self._one_geom,
                self._one_normal if want_normals else None,
            )
            self._dist[0] = d
            self._geomid[0] = self._one_geom[0]
            self._normal[:3] = self._one_normal
        else:
            self._vec[:] = world_dirs.ravel()
            mujoco.mj_multiRay(
                self.model,
                self.data,
                pnt,
                self._vec,
                self.geomgroup,
                1,
                -1,
                self._geomid,
                self._dist,
                self._normal if want_normals else None,
                self.n_rays,
                R_max,
            )
        self.rays_cast += self.n_rays
        dist = self._dist.copy()
        hit = (dist >= 0.0) & (dist <= R_max)
        if want_normals:
            normals = self._normal.reshape(-1, 3)
            cos_inc = -np.einsum("ij,ij->i", world_dirs, normals)
            hit &= cos_inc >= self._cos_max
        dist[~hit] = np.inf
        return dist, np.where(hit, self._geomid, -1).astype(np.int32), world_dirs

    def true_range(self) -> float:
        """The ideal reading: the shortest hit, R if there is none, -inf if it is closer than min range."""
        dist, _, _ = self.cast()
        d = float(np.min(dist))
        if not math.isfinite(d):
            return self.spec.max_range_m
        if d < self.spec.min_range_m:
            return -math.inf
        return d

    def read(self) -> float:
        """A reading with noise (see :class:`RangeNoise`)."""
        return self.noise.apply(self.true_range())
