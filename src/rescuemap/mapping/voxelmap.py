"""The sparse voxel map: the thesis's ordered point store (3.6.3), made fast for whole readings at a time.

The voxels live in a :class:`~rescuemap.mapping.store.VoxelStore`: bricks of 8 x 8 x 8 voxels found by hashing,
each an ordered list of its voxels (the thesis's ordered store, 3.6.3, kept per brick) with a 512-bit
occupancy mask, and 4 bytes per voxel for the value (the layout, and why, is in that module and in the README's
benchmark section). Everything from the voxels of a reading to the fused value runs in one compiled loop over
the readings (:meth:`VoxelMap.insert_readings`; :meth:`VoxelMap.insert_mixed` for several sensors in one
call), reading after reading, so every voxel sees its updates in reading order: the map equals one-by-one
insertion. The readings are prepared and turned into voxels exactly as for
:func:`~rescuemap.mapping.sensor_model.reading_voxels` (:mod:`rescuemap.mapping.beams`, then
:func:`~rescuemap.mapping.sensor_model.beam_voxels`), so a map fuses the voxels and values that function
gives. :attr:`VoxelMap.keys` and :attr:`VoxelMap.values` list the voxels in key order, read out of the bricks
once and kept until the map changes. A map of ``threads`` = N inserts on N threads into N disjoint stores, with
the same result bit for bit (:mod:`rescuemap.mapping.insert`); :meth:`VoxelMap.cast_ray` finds the first occupied
voxel along rays (:mod:`rescuemap.mapping.raycast`).

A whole sweep of one sensor (a raster from a standing pose, or several) is fused by :meth:`VoxelMap.insert_sweep`:
a sonar's echoes as the virtual line readings of their local planes when the map deconvolves
(:attr:`VoxelMap.deconvolve`, :mod:`rescuemap.mapping.deconvolve`; by default the default preset's for a map of
its fusion and model, :func:`~rescuemap.mapping.presets.preset_deconvolution`), and the settings used are then
recorded in the map's file. One reading alone has no neighbours: :meth:`VoxelMap.insert_readings` fuses each
as its cone or line, whatever the map's deconvolution.

The value per voxel is defined by the fusion method (:mod:`rescuemap.mapping.fusion`): a probability for the dumb
method, a log-odds for Bayes and log-odds fusion, a number of readings for :class:`~rescuemap.mapping.fusion.Count`;
:meth:`VoxelMap.probabilities` converts.

Map files (``.npz``, :meth:`VoxelMap.save` / :meth:`VoxelMap.load`) are the map's native format, versioned, in
:mod:`rescuemap.mapping.mapfile`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_positive, check_range
from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.geometry.grid import INDEX_LIMIT, centers_of, check_resolution, indices_of, unique_keys, unpack_keys
from rescuemap.mapping.beams import (
    MAX_READING_VOXELS,
    TOO_LARGE,
    beam_model,
    check_max_occupied,
    prepare_beams,
)
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import Fusion, make_fusion
from rescuemap.mapping.insert import default_threads, insert_beams
from rescuemap.mapping.mapfile import FORMAT_NAME, FORMAT_VERSION, READABLE_VERSIONS, MapContents, read_map, write_map
from rescuemap.mapping.models import (
    Bounded,
    ModelChoice,
    ModelSpec,
    Murphy,
    SensorModel,
    model_for,
    models_from_json,
    models_to_json,
    resolve_models,
)
from rescuemap.mapping.planecone import insert_deconvolved
from rescuemap.mapping.presets import preset_deconvolution
from rescuemap.mapping.raycast import RayHits, cast_rays
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec
from rescuemap.mapping.store import ShardedStore

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "READABLE_VERSIONS", "InsertStats", "RayHits", "VoxelMap"]


#: Names of the reading statuses, by code, as InsertStats counts them; then ``too_large``, the readings over the
#: per-reading limit of voxels (:data:`~rescuemap.mapping.beams.TOO_LARGE`), skipped before anything is allocated.
_STATUS_NAMES = (*(s.name.lower() for s in sorted(ReadingStatus)), "too_large")
assert len(_STATUS_NAMES) == TOO_LARGE + 1


@dataclass
class InsertStats:
    """Counts of one insertion call (or, in :attr:`VoxelMap.stats`, of the map's whole life).

    ``readings`` counts every reading offered; ``by_status`` splits them by :class:`ReadingStatus` name, and
    ``too_large`` for the valid or no-return readings skipped over the per-reading limit of voxels;
    ``voxel_updates`` counts voxel writes and ``new_voxels`` those that created a voxel.
    """

    readings: int = 0
    voxel_updates: int = 0
    new_voxels: int = 0
    by_status: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_STATUS_NAMES, 0))

    def add(self, other: InsertStats) -> None:
        """Accumulate ``other`` into this one."""
        self.readings += other.readings
        self.voxel_updates += other.voxel_updates
        self.new_voxels += other.new_voxels
        for k, v in other.by_status.items():
            self.by_status[k] = self.by_status.get(k, 0) + v

    @property
    def skipped(self) -> int:
        """Readings that changed nothing (invalid, too close, out of range, too large)."""
        return self.readings - self.by_status["valid"] - self.by_status["no_return"]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON output."""
        return {
            "readings": self.readings,
            "voxel_updates": self.voxel_updates,
            "new_voxels": self.new_voxels,
            "skipped": self.skipped,
            **{f"readings_{k}": v for k, v in self.by_status.items()},
        }


class VoxelMap:
    """A sparse 3D occupancy map on a cubic grid.

    Args:
        resolution_m: voxel edge in metres (project default 0.02; 1 mm to 1 m accepted).
        fusion: the method (``"dumb"``, ``"bayes"``, ``"logodds"``, a dict with ``name`` and parameters, or a
            :class:`~rescuemap.mapping.fusion.Fusion`); by default the ``default`` preset's, log-odds
            (:mod:`rescuemap.mapping.presets`; the thesis's is ``"bayes"`` with ``model="murphy"``).
        max_occupied: cap of Region I of the sensor model (0.98), for a model given by name (Murphy's or bounded).
        bounded_model: use the bounded form of the sensor model (the same as ``model="bounded"``, kept as an alias;
            with ``model`` left at ``default`` it picks the bounded model whatever the default names).
        model: the inverse sensor model (:mod:`rescuemap.mapping.models`): a name, a model, or a table of them keyed
            by sensor name or kind (``cone``, ``line``), one per sensor of a map that fuses several; by default
            ``default``, the model chosen by measurement (the ``default`` preset's); None: ``murphy`` (or
            ``bounded`` with ``bounded_model``).
        bounds_m: optional ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` in world metres: only voxels whose centres
            lie inside are stored (a ray that leaves the bounds keeps its in-bounds part).
        metadata: free JSON-serialisable information saved with the map (robot positions, sensor, ...).
        threads: threads that insert a batch of readings (:mod:`rescuemap.mapping.insert`); None: the cores this
            process may run on. The map is the same, bit for bit, for any number.
        deconvolve: how :meth:`insert_sweep` deconvolves a sonar's sweep (a
            :class:`~rescuemap.mapping.deconvolve.Deconvolution`), None for cones; by default (``"default"``) the
            preset's whose fusion and model the map has (:func:`~rescuemap.mapping.presets.preset_deconvolution`:
            the default preset's for ``VoxelMap()``, None for the thesis's method or the ``spread`` preset).

    Raises:
        ConfigError: the resolution is outside 1 mm to 1 m, the fusion method is unknown or its parameters out of
            range, ``max_occupied`` is outside (0, 1], the model is unknown (or contradicts ``bounded_model``), or
            ``bounds_m`` is not two finite corners with min < max inside the addressable grid, or ``threads`` is
            not a whole number >= 1, or ``deconvolve`` is neither a ``Deconvolution``, None nor ``"default"``.
    """

    def __init__(
        self,
        resolution_m: float = 0.02,
        fusion: str | dict[str, object] | Fusion = "logodds",
        *,
        max_occupied: float = 0.98,
        bounded_model: bool = False,
        model: ModelSpec | None = "default",
        bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
        metadata: dict[str, Any] | None = None,
        threads: int | None = None,
        deconvolve: Deconvolution | Literal["default"] | None = "default",
    ) -> None:
        if threads is None:
            threads = default_threads()
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise ConfigError(f"threads must be a whole number >= 1, got {threads!r}")
        self.threads = int(threads)
        self.resolution_m = check_resolution(resolution_m)
        self.fusion = make_fusion(fusion)
        self.max_occupied = check_max_occupied(max_occupied)
        if model is None or (bounded_model and model == "default"):
            # The alias asks for the bounded model; a model left at its default asks for nothing else.
            model = "bounded" if bounded_model else "murphy"
        chosen = resolve_models(model, max_occupied=self.max_occupied)
        if bounded_model and not isinstance(chosen, Bounded):
            raise ConfigError(f"bounded_model=True asks for the bounded model, but model={model!r} was given")
        self.model: ModelChoice = chosen
        if deconvolve == "default":
            deconvolve = preset_deconvolution(self.fusion.name, chosen, max_occupied=self.max_occupied)
        if not (deconvolve is None or isinstance(deconvolve, Deconvolution)):
            raise ConfigError(f"deconvolve must be a Deconvolution, None or 'default', got {deconvolve!r}")
        #: The settings :meth:`insert_sweep` deconvolves a sonar's sweep with (None: as cones).
        self.deconvolve: Deconvolution | None = deconvolve
        #: The settings a sonar sweep of this map was deconvolved with (its file's header records them), None if
        #: none was: set by :meth:`insert_sweep`, or by whoever fuses a sweep's virtual rays itself.
        self.deconvolved: Deconvolution | None = None
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.bounds_m = bounds_m
        self._ib = np.array([-INDEX_LIMIT] * 3 + [INDEX_LIMIT - 1] * 3, dtype=np.int64)
        if bounds_m is not None:
            lo = np.asarray(bounds_m[0], dtype=np.float64)
            hi = np.asarray(bounds_m[1], dtype=np.float64)
            if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(lo < hi)):
                raise ConfigError(f"bounds_m must be two finite corners with min < max, got {bounds_m!r}")
            # Voxels whose centres lie inside the box.
            r = self.resolution_m
            indices_of(np.stack([lo, hi]), r)  # range check
            self._ib = np.concatenate([np.ceil(lo / r - 0.5), np.floor(hi / r - 0.5)]).astype(np.int64)
        self._store = ShardedStore(self.threads)
        self.stats = InsertStats()

    @property
    def bounded_model(self) -> bool:
        """Whether every sensor uses the bounded model (the keyword's alias)."""
        return isinstance(self.model, Bounded)

    def _legacy_model(self) -> SensorModel:
        """The model that ``max_occupied`` and ``bounded_model`` alone describe (as map files before models did)."""
        return (Bounded if self.bounded_model else Murphy)(max_occupied=self.max_occupied)

    def sensor_models(self, specs: Sequence[SensorSpec]) -> tuple[SensorModel, ...]:
        """The model of each of ``specs`` in this map.

        Raises:
            ConfigError: the map's models are per sensor and one of ``specs`` has none.
        """
        return tuple(model_for(self.model, s.name, s.kind) for s in specs)

    # -- insertion ---------------------------------------------------------------------------------------

    def insert_reading(
        self,
        spec: SensorSpec,
        sensor2world: ArrayLike,
        distance_m: float,
        *,
        strict: bool = False,
        max_reading_voxels: int = MAX_READING_VOXELS,
    ) -> InsertStats:
        """Fuse one reading of ``spec`` taken from pose ``sensor2world`` (4, 4), distance in metres.

        Raises:
            ArrayError, ConfigError, PoseError, ReadingError: as :meth:`insert_readings`.
        """
        return self.insert_readings(
            spec, np.asarray(sensor2world)[None], [distance_m], strict=strict, max_reading_voxels=max_reading_voxels
        )

    def insert_readings(
        self,
        spec: SensorSpec,
        sensor2world: ArrayLike,
        distances_m: ArrayLike,
        *,
        strict: bool = False,
        error_m: ArrayLike | None = None,
        max_reading_voxels: int = MAX_READING_VOXELS,
    ) -> InsertStats:
        """Fuse readings in order: ``sensor2world`` (n, 4, 4) poses in world, ``distances_m`` (n,) metres.

        Readings are classified by REP 117 (:func:`~rescuemap.mapping.sensors.classify_readings`): NaN, -Inf and
        out-of-range values change nothing and are counted; +Inf and the max range carve free space only. With
        ``strict`` any such reading raises :class:`ReadingError` instead. Whatever is raised, is raised before the
        map is touched.

        ``error_m`` (n,) metres, optional: each reading's own error E, the half width of the model's Region I
        (e.g. from a message's variance), instead of the sensor's error curve E(d); NaN keeps E(d) for that
        reading. The dumb method takes the error as zero either way. Region I is clipped at the sensor's range,
        so a large error widens a beam only up to R.

        Memory per reading is bounded: each reading's voxels are estimated from its geometry before anything is
        allocated (:func:`~rescuemap.mapping.beams.beam_voxel_bound`), and a reading over ``max_reading_voxels``
        (default :data:`~rescuemap.mapping.beams.MAX_READING_VOXELS`, 512 MiB at
        :data:`~rescuemap.mapping.beams.BYTES_PER_READING_VOXEL`) is skipped and counted as ``too_large``, as
        REP 117's unusable readings are; with ``strict`` it raises :class:`ReadingError`.

        Raises:
            ArrayError: the poses are not (n, 4, 4) for n readings, or ``error_m`` is not (n,) of finite errors
                >= 0 or NaN.
            ConfigError: ``max_reading_voxels`` is not an integer >= 1.
            PoseError: a pose is not a finite rigid transform, or a sensor origin lies outside the addressable
                grid.
            ReadingError: with ``strict``, a reading is NaN, -Inf, out of range or over ``max_reading_voxels``.
        """
        n = np.size(distances_m)
        return self.insert_mixed(
            [spec], np.zeros(n, np.int64), sensor2world, distances_m, strict=strict, error_m=error_m,
            max_reading_voxels=max_reading_voxels,
        )  # fmt: skip

    def insert_sweep(
        self,
        spec: SensorSpec,
        sensor2world: ArrayLike,
        distances_m: ArrayLike,
        *,
        strict: bool = False,
        max_reading_voxels: int = MAX_READING_VOXELS,
    ) -> InsertStats:
        """Fuse a sweep of one sensor's readings at once (a raster from a standing pose, or several), in order:
        ``sensor2world`` (n, 4, 4) poses in world, ``distances_m`` (n,) metres.

        A cone sensor's sweep, with the map's :attr:`deconvolve` set, is deconvolved
        (:func:`~rescuemap.mapping.planecone.insert_deconvolved`): each valid echo with a fitted local plane is
        fused in its place as the virtual line readings of its plane within its cone (the sensor's model on a
        line, :func:`~rescuemap.mapping.deconvolve.line_spec`, with the settings' errors) or, in the settings'
        ``plane_cone`` form, as one reading over its cone's voxels; its other readings (no-returns above all) as
        cones; the settings are recorded (:attr:`deconvolved`). The same map as
        :func:`~rescuemap.agent.build.build_map` of the sweep with those settings. A line sensor's sweep, or any
        sweep of a map that does not deconvolve, is :meth:`insert_readings`'s. The stats count the readings
        fused (virtual rays included, a plane cone one reading).

        Raises:
            ArrayError, ConfigError, PoseError, ReadingError: as :meth:`insert_readings`; ArrayError for a pose
                whose axis is not a unit vector.
        """
        settings = self.deconvolve
        if settings is None or spec.kind != "cone":
            return self.insert_readings(spec, sensor2world, distances_m, strict=strict,
                                        max_reading_voxels=max_reading_voxels)  # fmt: skip
        dist = np.ravel(np.asarray(distances_m, np.float64))
        done = insert_deconvolved(self, [spec], np.zeros(dist.size, np.int64), sensor2world, dist, settings,
                                  strict=strict, max_reading_voxels=max_reading_voxels)  # fmt: skip
        stats = done.stats
        self.deconvolved = settings
        return stats

    def insert_mixed(
        self,
        specs: Sequence[SensorSpec],
        sensor: ArrayLike,
        sensor2world: ArrayLike,
        distances_m: ArrayLike,
        *,
        strict: bool = False,
        error_m: ArrayLike | None = None,
        max_reading_voxels: int = MAX_READING_VOXELS,
    ) -> InsertStats:
        """Fuse the readings of several sensors in the order given, in one call.

        Reading ``i`` is of ``specs[sensor[i]]`` (``sensor`` (n,) int), taken from pose ``sensor2world[i]``
        (n, 4, 4) with distance ``distances_m[i]`` (n,) metres: the thesis's loop, a sonar and an IR reading at
        every stop, is one call. Everything else is as :meth:`insert_readings`; the readings become beams as
        for :func:`~rescuemap.mapping.sensor_model.reading_voxels` (:func:`~rescuemap.mapping.beams.prepare_beams`).

        Raises:
            ArrayError: ``sensor`` is not one integer index in ``[0, len(specs))`` per reading, or as
                :meth:`insert_readings`.
            PoseError, ReadingError: as :meth:`insert_readings`.
            ConfigError: the map's models are per sensor and a sensor of ``specs`` has none, or as
                :meth:`insert_readings`.
        """
        model = beam_model(specs, self.resolution_m, models=self.sensor_models(specs), binary=self.fusion.binary,
                           cone_error_scale=self.fusion.cone_error_scale)  # fmt: skip
        dist = np.ravel(distances_m)  # any shape, as it always was: one reading per element
        beams, status = prepare_beams(
            specs, model, sensor, sensor2world, dist, error_m=error_m, strict=strict,
            max_reading_voxels=max_reading_voxels,
        )  # fmt: skip
        stats = InsertStats(readings=int(status.size))
        stats.by_status = dict(
            zip(_STATUS_NAMES, np.bincount(status, minlength=len(_STATUS_NAMES)).tolist(), strict=True)
        )
        updates, new = insert_beams(
            self._store, model, beams, (self.fusion.code, *self.fusion.params),
            self._ib if self.bounds_m is not None else None,
        )  # fmt: skip
        stats.voxel_updates = updates
        stats.new_voxels = new
        self.stats.add(stats)
        return stats

    def _fuse_stream(self, keys: NDArray[np.int64], p_occupied: NDArray[np.float64]) -> tuple[int, int]:
        """Fuse ``p_occupied`` (n,) into voxels ``keys`` (n,) in list order, a voxel as often as it comes (the
        updates of several readings one after the other: :func:`~rescuemap.mapping.planecone.insert_deconvolved`);
        returns (updates, new voxels). The caller checked them and counts them in :attr:`stats`."""
        return self._store.apply(
            keys, p_occupied, (self.fusion.code, *self.fusion.params), self._ib if self.bounds_m is not None else None
        )

    def update_voxels(self, keys: ArrayLike, p_occupied: ArrayLike) -> InsertStats:
        """Fuse P(occupied) ``p_occupied`` (n,) into voxels ``keys`` (n,) int64, each key at most once.

        Raises:
            ArrayError: the arrays differ in length, a probability lies outside [0, 1], or a key comes twice.
        """
        k = np.ascontiguousarray(keys, dtype=np.int64).reshape(-1)
        p = check_array("p_occupied", np.ravel(p_occupied), (k.size,), finite=False)
        if not (np.all(p >= 0.0) and np.all(p <= 1.0)):
            raise ArrayError("probabilities must lie in [0, 1]")
        if unique_keys(k).size != k.size:
            raise ArrayError("a voxel may be updated at most once per call")
        updates, new = self._store.apply(
            k, p, (self.fusion.code, *self.fusion.params), self._ib if self.bounds_m is not None else None
        )
        stats = InsertStats(voxel_updates=updates, new_voxels=new)
        self.stats.add(stats)
        return stats

    def decay_toward_prior(self, factor: float) -> None:
        """Pull every voxel's log-odds towards the prior's: ``L <- a + (L - a) * factor``, ``factor`` in [0, 1]
        (``0.5 ** (dt / half_life)`` forgets half of the evidence in ``half_life``). One compiled pass over the
        stored values; within the clamps, as both ends are.

        Raises:
            ConfigError: ``factor`` is outside [0, 1], or the map does not hold log-odds (dumb mean, counts).
        """
        if not 0.0 <= factor <= 1.0:
            raise ConfigError(f"a decay factor must lie in [0, 1], got {factor!r}")
        if self.fusion.name not in ("bayes", "logodds"):
            raise ConfigError(f"decay pulls log-odds toward the prior; a {self.fusion.name} map holds none")
        self._store.relax(self.fusion.params[0], factor)

    def probability_of_keys(self, keys: ArrayLike) -> NDArray[np.float64]:
        """P(occupied) (n,) of the voxels ``keys`` (n,) int64 (packed, :mod:`rescuemap.geometry.grid`); NaN where
        the map holds none.

        Raises:
            ConfigError: the map counts readings.
        """
        out = self._store.lookup(np.ascontiguousarray(keys, dtype=np.int64).reshape(-1))
        found = ~np.isnan(out)
        out[found] = self.fusion.to_probability(out[found])
        return out

    # -- queries -----------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._store)

    @property
    def method(self) -> str:
        """Name of the fusion method."""
        return self.fusion.name

    @property
    def keys(self) -> NDArray[np.int64]:
        """Packed voxel keys (n,), ascending (read-only; listed once and kept until the map changes)."""
        return self._store.sorted_items()[0]

    @property
    def values(self) -> NDArray[np.float32]:
        """Stored values (n,) float32 beside :attr:`keys` (probability or log-odds, by method; read-only)."""
        return self._store.sorted_items()[1]

    def indices(self) -> NDArray[np.int64]:
        """Voxel indices (n, 3) of every voxel, in key order."""
        return unpack_keys(self.keys)

    def centers(self) -> NDArray[np.float64]:
        """Voxel centres (n, 3), metres in ``world``, in key order."""
        return centers_of(self.indices(), self.resolution_m)

    def probabilities(self) -> NDArray[np.float64]:
        """P(occupied) (n,) of every voxel, in key order.

        Raises:
            ConfigError: the map counts readings (:class:`~rescuemap.mapping.fusion.Count`): it has no probability.
        """
        return self.fusion.to_probability(self.values)

    def probability_at(self, points: ArrayLike) -> NDArray[np.float64]:
        """P(occupied) (n,) at points (n, 3) metres in ``world``; NaN where the map knows nothing.

        Raises:
            ArrayError: the points are not a finite (n, 3) array, or one lies outside the addressable grid.
            ConfigError: the map counts readings.
        """
        p = check_array("points", np.atleast_2d(points) if np.ndim(points) == 1 else points, (None, 3))
        # NaN (unknown) stays NaN through the conversion; the store checks that every point lies in the grid.
        return self.fusion.to_probability(self._store.values_at(p, self.resolution_m))

    def cast_ray(
        self, origins: ArrayLike, directions: ArrayLike, max_range_m: float, threshold: float = 0.5
    ) -> RayHits:
        """The first voxel with P(occupied) above ``threshold`` along each ray, as OctoMap's ``castRay``.

        Rays start at ``origins`` ((n, 3) or one (3,) for all, metres in ``world``) and go along ``directions``
        ((n, 3), any length but 0); each walks the grid voxel by voxel from its origin's voxel on
        (:mod:`rescuemap.mapping.raycast`), through unknown voxels, until a voxel above ``threshold`` or past
        ``max_range_m`` metres. Returns a :class:`~rescuemap.mapping.raycast.RayHits` (hit, voxel centre,
        distance).

        Raises:
            ArrayError: ``directions`` is not a finite (n, 3) array without a zero row, or ``origins`` is neither
                (3,) nor (n, 3) finite; a ray would leave the addressable grid.
            ConfigError: ``max_range_m`` is not a finite number > 0, ``threshold`` is outside [0, 1), or the map
                counts readings.
        """
        d = check_array("directions", directions, (None, 3))
        n = d.shape[0]
        o = check_array(
            "origins",
            np.broadcast_to(np.asarray(origins, np.float64), (n, 3)) if np.shape(origins) == (3,) else origins,
            (n, 3),
        )
        rng = check_positive("max_range_m", max_range_m)
        if not math.isfinite(rng):
            raise ConfigError(f"max_range_m must be finite, got {max_range_m!r}")
        t = check_range("threshold", threshold, 0.0, 1.0)
        if t >= 1.0:
            raise ConfigError("threshold must lie in [0, 1): no voxel is above P = 1")
        self.fusion.to_probability(np.zeros(0))  # a count map has no probability: its error
        norm = np.linalg.norm(d, axis=1)
        if n and not np.all(norm > 0.0):
            raise ArrayError(f"directions must not be zero; row {int(np.argmin(norm > 0.0))} is")
        unit = np.ascontiguousarray(d / norm[:, None]) if n else np.zeros((0, 3))
        indices_of(o - rng, self.resolution_m)  # the walk stays inside the grid
        indices_of(o + rng, self.resolution_m)
        above = (float(np.log(t / (1.0 - t))) if t > 0.0 else -math.inf) if self.fusion.log_odds else t
        ijk = np.zeros((n, 3), np.int64)
        dist = np.empty(n, np.float64)
        cast_rays(
            self._store.read_arrays(), self._store.brick_max(), np.ascontiguousarray(o), unit, rng, above,
            self.resolution_m, ijk, dist,
        )  # fmt: skip
        hit = ~np.isnan(dist)
        centers = np.where(hit[:, None], centers_of(ijk, self.resolution_m), np.nan)
        return RayHits(hit, centers, dist)

    def query_box(self, lo_m: ArrayLike, hi_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (m, 3) and P(occupied) (m,) of the voxels whose centres lie in the box [lo_m, hi_m] (world).

        Raises:
            ArrayError: a corner is not (3,) or not finite, or ``lo_m`` lies above ``hi_m`` on an axis.
            ConfigError: the map counts readings.
        """
        lo = check_array("lo_m", lo_m, (3,))
        hi = check_array("hi_m", hi_m, (3,))
        if not np.all(lo <= hi):
            raise ArrayError(f"box corners must have lo <= hi, got {lo.tolist()} and {hi.tolist()}")
        c = self.centers()
        inside = np.all((c >= lo) & (c <= hi), axis=1)
        return c[inside], self.probabilities()[inside]

    def query_probability(
        self, p_min: float = 0.5, p_max: float = 1.0, *, exclusive_min: bool = True
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (m, 3) and P (m,) of voxels with ``p_min < P <= p_max`` (``p_min <= P`` if not exclusive).

        Raises:
            ConfigError: the map counts readings.
        """
        p = self.probabilities()
        sel = ((p > p_min) if exclusive_min else (p >= p_min)) & (p <= p_max)
        return self.centers()[sel], p[sel]

    def occupied(self, threshold: float = 0.5) -> NDArray[np.float64]:
        """Centres (m, 3) of the voxels with P(occupied) above ``threshold``.

        Raises:
            ConfigError: the map counts readings.
        """
        return self.query_probability(threshold, 1.0)[0]

    @property
    def nbytes(self) -> int:
        """Bytes the store uses (:attr:`.store.VoxelStore.nbytes`; benchmarks measure resident memory)."""
        return self._store.nbytes

    def copy(self) -> VoxelMap:
        """A deep copy."""
        other = VoxelMap(
            self.resolution_m, self.fusion, max_occupied=self.max_occupied, model=self.model, bounds_m=self.bounds_m,
            metadata=json.loads(json.dumps(self.metadata)), threads=self.threads, deconvolve=self.deconvolve,
        )  # fmt: skip
        other.deconvolved = self.deconvolved
        other._store = self._store.copy()
        other.stats.add(self.stats)
        return other

    def __eq__(self, other: object) -> bool:
        # The settings that make the values, and the voxels; the metadata and the record of a deconvolution (what
        # made the readings fused, as the metadata says where they came from) are not compared.
        if not isinstance(other, VoxelMap):
            return NotImplemented
        return (
            self.resolution_m == other.resolution_m
            and self.fusion == other.fusion
            and self.max_occupied == other.max_occupied
            and self.model == other.model
            and np.array_equal(self.keys, other.keys)
            and np.array_equal(self.values, other.values)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"VoxelMap({len(self)} voxels, {self.resolution_m} m, {self.method})"

    # -- files -------------------------------------------------------------------------------------------

    def contents(self) -> MapContents:
        """The map's settings and voxels, as its file holds them (:class:`~rescuemap.mapping.mapfile.MapContents`)."""
        return MapContents(
            resolution_m=self.resolution_m,
            fusion=self.fusion.to_dict(),
            max_occupied=self.max_occupied,
            bounded_model=self.bounded_model,
            bounds_m=self.bounds_m,
            metadata=self.metadata,
            keys=self.keys,
            values=self.values,
            sensor_model=None if self.model == self._legacy_model() else models_to_json(self.model),
            deconvolve=None if self.deconvolved is None else self.deconvolved.to_dict(),
        )

    def header(self) -> dict[str, Any]:
        """The JSON header written in map files (without the checksum)."""
        return self.contents().header()

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the map to ``path`` (``.npz``, :mod:`~rescuemap.mapping.mapfile`) atomically; the map in memory is
        unchanged. Returns the path."""
        return write_map(path, self.contents())

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, threads: int | None = None) -> VoxelMap:
        """Read a map file of any readable version (:func:`~rescuemap.mapping.mapfile.read_map`), into a map of
        ``threads`` (as the constructor's).

        Raises:
            MapFormatError: naming the file, if it is not a valid map file or its settings are out of range.
        """
        c = read_map(path)
        try:
            # Files written before models could be chosen say only whether theirs was the bounded one.
            model = None if c.sensor_model is None else models_from_json(c.sensor_model)
            # A map that was deconvolved goes on with its own settings; any other takes its preset's.
            used = None if c.deconvolve is None else _deconvolution_of(c.deconvolve)
            m = cls(
                c.resolution_m, c.fusion, max_occupied=c.max_occupied, model=model,
                bounded_model=c.bounded_model if model is None else False, bounds_m=c.bounds_m, metadata=c.metadata,
                threads=threads, deconvolve="default" if used is None else used,
            )  # fmt: skip
            m.deconvolved = used
        except ConfigError as err:
            raise MapFormatError(f"{Path(path)}: bad header ({err})") from err
        m._store = ShardedStore.from_sorted(c.keys, c.values, m.threads)
        return m


def _deconvolution_of(table: object) -> Deconvolution:
    """The settings of a header's ``deconvolve`` table.

    Raises:
        ConfigError: the table is not a table of settings, or a setting is unknown or out of range.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"deconvolve must be a table of settings, got {table!r}")
    return Deconvolution.from_dict(table)


def bytes_per_voxel(m: VoxelMap) -> float:
    """The store's array bytes per voxel (an accounting figure; benchmarks measure resident memory)."""
    return m.nbytes / max(len(m), 1) if len(m) else math.nan
