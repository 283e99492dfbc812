"""A live mapping session: readings fused as they arrive, what they changed streamed at once, the whole map at a
steady rate, and the map saved as it grows.

:meth:`LiveSession.fuse` inserts a batch of readings (a stop's sonar and IR, or the messages a bridge delivered)
with the map's own insertion, so the map after the last reading is the batch map of the same readings, each
reading a cone or a line (no deconvolution, even for the default preset: :mod:`rescuemap.live`). Two
cadences of wall time, checked after each batch and by :meth:`LiveSession.poll` (which a stream that may fall
quiet calls on a timer):

* every ``changes_every_s`` (0: after every batch) a :class:`LiveFrame` goes to every sink with what the
  readings fused since the last frame changed (:mod:`.changes`: found from their own voxels, not the whole map),
  the robot's frames and the beams. It is small, so a reading's voxels leave soon after it arrives;
* every ``1 / rate_hz`` the frame is a *snapshot*: the sinks also send the whole occupied set (Foxglove's 3D panel
  replaces a topic's cloud with each message) and our viewer its layer. The 2D map, a projection of the whole
  map (O(voxels)), follows a snapshot every ``grid_every_s`` (or four times what the last one took, if longer)
  and at the end.

Every ``save_every_s`` the map is written atomically to ``out`` (once a reading has been fused: an empty map is
not a map of the run), and :meth:`LiveSession.close` publishes and saves the final map, so a run stopped at any
moment leaves the last complete save.

Latency, per reading: from its arrival in :meth:`~LiveSession.fuse` to the moment the first frame carrying what
it changed has been handed to every sink (:attr:`LiveSession.latencies_s`), whichever kind of frame that is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.analysis.projection import Grid2D, project
from rescuemap.checks import check_positive
from rescuemap.errors import AnalysisError, ArrayError, ConfigError
from rescuemap.mapping.beams import MAX_READING_VOXELS, beam_model, prepare_beams
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec
from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

from .changes import Changes, OccupiedSet, beam_keys
from .decay import Decay, DecayClock
from .frames import Beam, FrameTree

__all__ = ["CHANGES_EVERY_S", "LiveConfig", "LiveFrame", "LiveSession", "Sink"]

#: Project default: what changed goes out at most 50 times a second (``benchmarks/bench_live.py`` measured a
#: frame after every stop too: see the README's "Live" section).
CHANGES_EVERY_S = 0.02

#: Names of the statuses of :func:`~rescuemap.mapping.beams.prepare_beams`, by code (the map's own counting).
_STATUS_NAMES = tuple(InsertStats().by_status)
_FUSED = ("valid", "no_return")
_NO_KEYS = np.empty(0, np.int64)
_NO_XYZ = np.empty((0, 3), np.float32)


@dataclass(frozen=True)
class LiveConfig:
    """How a session publishes and saves.

    Attributes:
        rate_hz: most snapshots (the whole occupied set) per second of wall time (2).
        changes_every_s: least wall time between two frames of what changed, seconds (:data:`CHANGES_EVERY_S`;
            0: a frame after every batch of readings).
        grid_every_s: least wall time between two 2D maps (a projection of the whole map), seconds (2); at
            least four times what the last one took.
        save_every_s: wall time between two saves of the map to the session's ``out`` (None: only at the end).
        decay_half_life_s: half-life of the evidence in stamp time (:mod:`.decay`; None: no decay).

    Raises:
        ConfigError: a value that is not a finite number > 0 (``changes_every_s``: >= 0).
    """

    rate_hz: float = 2.0
    changes_every_s: float = CHANGES_EVERY_S
    grid_every_s: float = 2.0
    save_every_s: float | None = None
    decay_half_life_s: float | None = None

    def __post_init__(self) -> None:
        check_positive("--rate", self.rate_hz)
        if not (np.isfinite(self.changes_every_s) and self.changes_every_s >= 0):
            raise ConfigError(f"changes_every_s must be a finite number of seconds >= 0, got {self.changes_every_s}")
        check_positive("grid_every_s", self.grid_every_s)
        if self.save_every_s is not None:
            check_positive("--save-every", self.save_every_s)
        if self.decay_half_life_s is not None:
            Decay(self.decay_half_life_s)


@dataclass(frozen=True, eq=False)
class LiveFrame:
    """One frame: what changed since the last frame (``changes``), the robot's frames and beams (if known), the
    stamp of the latest reading (seconds, robot clock) and the count of frames before this one. A ``snapshot``
    (every ``1 / rate_hz``, and the last frame) also holds the occupied voxels now, for the sinks to send whole
    (``occupied_keys`` ascending and their float32 centres ``occupied_xyz``, in ``map_frame``); the other frames
    hold none there."""

    seq: int
    stamp_s: float
    occupied_keys: NDArray[np.int64]
    occupied_xyz: NDArray[np.float32]
    changes: Changes
    frames: FrameTree | None
    beams: tuple[Beam, ...]
    final: bool = False
    snapshot: bool = True
    map_frame: str = "world"


class Sink(Protocol):
    """Where frames go (the Foxglove server, an MCAP file, our viewer)."""

    def publish(self, frame: LiveFrame) -> None:
        """Send one frame (the whole occupied set only when ``frame.snapshot``)."""

    def publish_grid(self, grid: Grid2D, frame: LiveFrame) -> None:
        """Send the 2D map, after the snapshot ``frame`` of the same moment."""

    def close(self) -> None:
        """Finish (write what makes a file valid, stop a server)."""


@dataclass(frozen=True, eq=False)
class _Batch:
    """Readings fused and not yet in a frame: their sensors, poses, distances, own errors (NaN: the curve's),
    the per-reading limit they were fused with, and their arrival (wall seconds)."""

    specs: tuple[SensorSpec, ...]
    sensor: NDArray[np.int64]
    poses: NDArray[np.float64]
    dist: NDArray[np.float64]
    error: NDArray[np.float64]
    limit: int
    arrival: float


@dataclass
class _Skips:
    """Readings the map refused (REP 117 statuses other than valid and no return, too_large) by reason, and the
    first of each (its position among the readings offered to the session, from 0)."""

    counts: dict[str, int] = field(default_factory=dict)
    first: dict[str, int] = field(default_factory=dict)


class LiveSession:
    """Fuses readings into ``vmap`` and publishes it to ``sinks`` (see the module docstring).

    ``specs`` are the sensors the readings' indices refer to (a call to :meth:`fuse` may bring its own);
    ``out``, if given, where the map is saved (already checked by the caller's output policy); ``clock`` gives
    wall seconds (monotonic). :attr:`map_frame` names the frame of the map in what is streamed (``world``; a
    robot's stream sets its fixed frame).

    Raises:
        ConfigError: decay asked of a map that does not hold log-odds.
    """

    def __init__(
        self,
        vmap: VoxelMap,
        specs: Sequence[SensorSpec] = (),
        sinks: Sequence[Sink] = (),
        config: LiveConfig | None = None,
        *,
        out: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.map = vmap
        self.specs = tuple(specs)
        self.sinks = tuple(sinks)
        self.config = config if config is not None else LiveConfig()
        self.out = None if out is None else Path(out)
        self.clock = clock
        hl = self.config.decay_half_life_s
        self.decay = None if hl is None else DecayClock(Decay(hl), vmap)
        self.occupied = OccupiedSet(vmap)
        self.stats = InsertStats()
        self.skips = _Skips()
        self.map_frame = "world"
        self.frames: FrameTree | None = None
        self.beams: tuple[Beam, ...] = ()
        self.stamp_s = 0.0
        self.published = 0
        self.snapshots = 0
        self.saves = 0
        self.grids = 0
        self.grid_skipped = 0
        self.latencies_s: list[float] = []
        self._pending: list[_Batch] = []
        self._decayed = False
        self._unsent = False  # changes published since the last snapshot
        now = clock()
        self.started = now
        self._last_frame = now
        self._last_snapshot = now
        self._last_grid = now
        self._grid_cost_s = 0.0
        self._last_save = now
        self._closed = False

    def fuse(
        self,
        sensor: ArrayLike,
        sensor2world: ArrayLike,
        distances_m: ArrayLike,
        *,
        stamp_s: float,
        error_m: ArrayLike | None = None,
        frames: FrameTree | None = None,
        beams: Sequence[Beam] = (),
        specs: Sequence[SensorSpec] | None = None,
        max_reading_voxels: int = MAX_READING_VOXELS,
    ) -> InsertStats:
        """Fuse readings taken at ``stamp_s`` (``sensor`` (n,) indices into ``specs``, or the session's,
        ``sensor2world`` (n, 4, 4), ``distances_m`` (n,), ``error_m`` (n,) or None, ``max_reading_voxels``: as
        :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`), then publish and save if due; returns the
        map's counts of the call.

        Raises:
            ArrayError, PoseError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed` (nothing fused).
            ConfigError: ``stamp_s`` is not finite.
        """
        arrival = self.clock()
        use = self.specs if specs is None else tuple(specs)
        idx = np.asarray(sensor, dtype=np.int64).reshape(-1)
        poses = np.asarray(sensor2world, dtype=np.float64)
        dist = np.asarray(distances_m, dtype=np.float64).reshape(-1)
        err = np.full(dist.size, np.nan) if error_m is None else np.asarray(error_m, dtype=np.float64).reshape(-1)
        if self.decay is not None:
            self._decayed |= self.decay.advance(stamp_s)
        stats = self.map.insert_mixed(use, idx, poses, dist, error_m=None if error_m is None else err,
                                      max_reading_voxels=max_reading_voxels)  # fmt: skip
        self._count_skips(stats, use, idx, poses, dist, err, max_reading_voxels)
        self.stats.add(stats)
        self._pending.append(_Batch(use, idx, poses.reshape(-1, 4, 4), dist, err, max_reading_voxels, arrival))
        self.stamp_s = float(stamp_s)
        if frames is not None:
            self.frames = frames
        if beams:
            self.beams = tuple(beams)
        self.poll()
        return stats

    def _count_skips(
        self,
        stats: InsertStats,
        specs: tuple[SensorSpec, ...],
        idx: NDArray[np.int64],
        poses: NDArray[np.float64],
        dist: NDArray[np.float64],
        err: NDArray[np.float64],
        limit: int,
    ) -> None:
        base = self.stats.readings
        new = False
        for reason, n in stats.by_status.items():
            if n and reason not in _FUSED:
                self.skips.counts[reason] = self.skips.counts.get(reason, 0) + n
                new |= reason not in self.skips.first
        if not new:
            return
        # Rare (a reason seen for the first time): which reading it was is asked of the map's own preparation.
        fusion = self.map.fusion
        model = beam_model(specs, self.map.resolution_m, models=self.map.sensor_models(specs), binary=fusion.binary,
                           cone_error_scale=fusion.cone_error_scale)  # fmt: skip
        _, status = prepare_beams(specs, model, idx, poses, dist, error_m=None if np.isnan(err).all() else err,
                                  max_reading_voxels=limit)  # fmt: skip
        for code in np.unique(status).tolist():
            reason = _STATUS_NAMES[code]
            if reason not in _FUSED:
                self.skips.first.setdefault(reason, base + int(np.argmax(status == code)))

    def poll(self) -> None:
        """Publish a frame if one is due (what changed, every ``changes_every_s``; a snapshot, every
        ``1 / rate_hz`` while the occupied set differs from the last one sent) and save if due."""
        now = self.clock()
        snapshot_due = now - self._last_snapshot >= 1.0 / self.config.rate_hz
        if self._pending and now - self._last_frame >= self.config.changes_every_s:
            self.publish(snapshot=snapshot_due)
        elif snapshot_due and self._unsent:
            self.publish()
        if self.config.save_every_s is not None and now - self._last_save >= self.config.save_every_s:
            self.save()

    def _changes(self) -> Changes:
        if self._decayed:  # decay touched every voxel
            self._decayed = False
            return self.occupied.reset()
        touched = [np.empty(0, np.int64)]
        batches = self._pending
        while batches:
            # Batches fused under one limit go to one call, their sensors indexed in one list.
            limit = batches[0].limit
            group = [b for b in batches if b.limit == limit]
            batches = [b for b in batches if b.limit != limit]
            specs: dict[SensorSpec, int] = {}
            sensor = [np.asarray([specs.setdefault(s, len(specs)) for s in b.specs], np.int64)[b.sensor]
                      for b in group]  # fmt: skip
            err = np.concatenate([b.error for b in group])
            touched.append(beam_keys(
                self.map, list(specs), np.concatenate(sensor), np.concatenate([b.poses for b in group]),
                np.concatenate([b.dist for b in group]), error_m=None if np.isnan(err).all() else err,
                max_reading_voxels=limit,
            ))  # fmt: skip
        return self.occupied.update(np.concatenate(touched))

    def _grid_now(self, now: float, force: bool) -> Grid2D | None:
        # The projection reads the whole map: on a large map it is spaced out so that it takes at most a fifth
        # of the loop (4 times its own cost between two), however short grid_every_s is.
        if not force and now - self._last_grid < max(self.config.grid_every_s, 4.0 * self._grid_cost_s):
            return None
        try:
            return project(self.map)
        except (AnalysisError, ArrayError):  # no voxel yet, or no floor seen yet: no 2D map to show
            self.grid_skipped += 1
            return None
        finally:
            self._last_grid = self.clock()
            self._grid_cost_s = self._last_grid - now

    def publish(self, *, final: bool = False, snapshot: bool = True) -> LiveFrame:
        """List what changed since the last frame and hand one frame to every sink (a snapshot: with the whole
        occupied set, then the 2D map if it is due, after the voxels have left: it reads the whole map); returns
        the frame. The last frame (``final``) is a snapshot."""
        snapshot = snapshot or final
        changes = self._changes()
        # The whole set only for a snapshot: reading it merges what changed into it, a pass over the set.
        keys, xyz = (self.occupied.keys, self.occupied.xyz) if snapshot else (_NO_KEYS, _NO_XYZ)
        frame = LiveFrame(self.published, self.stamp_s, keys, xyz, changes, self.frames, self.beams, final, snapshot,
                          self.map_frame)  # fmt: skip
        for sink in self.sinks:
            sink.publish(frame)
        sent = self.clock()
        for b in self._pending:
            self.latencies_s.extend([sent - b.arrival] * b.dist.size)
        self._pending = []
        self.published += 1
        self._last_frame = sent
        self._unsent = not snapshot and (self._unsent or len(changes) > 0)
        if not snapshot:
            return frame
        self.snapshots += 1
        self._last_snapshot = sent
        grid = self._grid_now(sent, final) if self.sinks else None
        if grid is not None:
            for sink in self.sinks:
                sink.publish_grid(grid, frame)
            self.grids += 1
        return frame

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel this session's stream runs, before the stream starts:
        a throwaway session on a map like this one's (resolution, fusion, models, threads) fuses one reading of
        each of its sensors (the default sonar and IR while the robot's are not known yet) and publishes a
        snapshot and a change frame. On a cold cache the first readings would otherwise wait seconds for the
        JIT while the robot goes on. A model table that names other sensors than these warms nothing."""
        m = self.map
        like = VoxelMap(m.resolution_m, m.fusion, max_occupied=m.max_occupied, model=m.model, threads=m.threads)
        specs = self.specs or (SONAR, IR)
        twin = LiveSession(like, specs, (), self.config, clock=self.clock)
        pose = np.eye(4)[None].repeat(len(specs), axis=0)
        try:
            twin.fuse(np.arange(len(specs)), pose, np.ones(len(specs)), stamp_s=0.0)
        except ConfigError:  # no model for these sensors: the robot's own come later
            return
        twin.publish(snapshot=False)
        twin.publish(final=True)

    def save(self) -> Path | None:
        """Write the map to ``out`` atomically (nothing without ``out``, or before a reading was fused); returns
        the path written."""
        self._last_save = self.clock()
        if self.out is None or self.fused == 0:
            return None
        self.map.save(self.out)
        self.saves += 1
        return self.out

    def close(self) -> None:
        """Publish the final map, save it, and close every sink (once; later calls do nothing)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.publish(final=True)
            self.save()
        finally:
            for sink in self.sinks:
                sink.close()

    @property
    def fused(self) -> int:
        """Readings that went into the map (valid ones and no-returns)."""
        return sum(self.stats.by_status[k] for k in _FUSED)

    @property
    def rate_hz(self) -> float:
        """Snapshots per second of wall time since the session started (the measured rate)."""
        elapsed = self._last_snapshot - self.started
        return self.snapshots / elapsed if elapsed > 0 else float("nan")

    def latency_p95_s(self) -> float:
        """The 95th percentile of the readings' latencies (NaN before any was published)."""
        return float(np.percentile(self.latencies_s, 95)) if self.latencies_s else float("nan")

    def readings_summary(self) -> dict[str, Any]:
        """What the map took, under map-bag's keys: ``fused``, ``no_return``, ``skipped`` by reason,
        ``first_skipped`` (the position of the first reading of each reason among those offered, from 0)."""
        return {
            "fused": self.fused,
            "no_return": self.stats.by_status["no_return"],
            "skipped": dict(sorted(self.skips.counts.items())),
            "first_skipped": dict(sorted(self.skips.first.items())),
        }

    def stream_summary(self) -> dict[str, Any]:
        """What went out: frames, snapshots, 2D maps, saves, the measured snapshot rate and the p95 latency."""

        def r(v: float, nd: int) -> float | None:
            return round(v, nd) if np.isfinite(v) else None

        return {
            "frames": self.published,
            "snapshots": self.snapshots,
            "grids": self.grids,
            "saves": self.saves,
            "rate_hz": r(self.rate_hz, 3),
            "rate_hz_asked": self.config.rate_hz,
            "changes_every_s": self.config.changes_every_s,
            "latency_p95_s": r(self.latency_p95_s(), 4),
        }
