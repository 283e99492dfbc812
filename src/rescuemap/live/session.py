"""A live mapping session: readings fused as they arrive, the map published at a steady rate, saved as it grows.

:meth:`LiveSession.fuse` inserts a batch of readings (a stop's sonar and IR, or the messages a bridge delivered)
with the map's own insertion, so the map after the last reading is the batch map of the same readings. Every
``1 / rate_hz`` seconds of wall time (at most; checked after each batch) the session lists what the readings
fused since the last message changed (:mod:`.changes`) and hands a :class:`LiveFrame` to each sink; the 2D map,
a projection of the whole map (O(voxels)), goes after it, every ``grid_every_s`` (or four times its own cost,
if longer) and at the end. Every
``save_every_s`` the map is written atomically to ``out``, and :meth:`LiveSession.close` publishes and saves the
final map, so a run stopped at any moment leaves the last complete save.

Latency, per reading: from its arrival in :meth:`~LiveSession.fuse` to the moment the message holding its
voxels has been handed to every sink (:attr:`LiveSession.latencies_s`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.analysis.projection import Grid2D, project
from rescuemap.checks import check_positive
from rescuemap.errors import AnalysisError, ArrayError
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

from .changes import Changes, OccupiedSet, beam_keys
from .decay import Decay, DecayClock
from .frames import Beam, FrameTree

__all__ = ["LiveConfig", "LiveFrame", "LiveSession", "Sink"]


@dataclass(frozen=True)
class LiveConfig:
    """How a session publishes and saves.

    Attributes:
        rate_hz: most messages per second of wall time (2).
        grid_every_s: least wall time between two 2D maps (a projection of the whole map), seconds (2); at
            least four times what the last one took.
        save_every_s: wall time between two saves of the map to the session's ``out`` (None: only at the end).
        decay_half_life_s: half-life of the evidence in stamp time (:mod:`.decay`; None: no decay).

    Raises:
        ConfigError: a value that is not a finite number > 0.
    """

    rate_hz: float = 2.0
    grid_every_s: float = 2.0
    save_every_s: float | None = None
    decay_half_life_s: float | None = None

    def __post_init__(self) -> None:
        check_positive("--rate", self.rate_hz)
        check_positive("grid_every_s", self.grid_every_s)
        if self.save_every_s is not None:
            check_positive("--save-every", self.save_every_s)
        if self.decay_half_life_s is not None:
            Decay(self.decay_half_life_s)


@dataclass(frozen=True, eq=False)
class LiveFrame:
    """One message's worth: the occupied voxels now (``occupied``: keys ascending and float32 centres, world), what
    changed since the last frame, the robot's frames and beams (if known), the stamp of the latest reading
    (seconds, robot clock) and the count of frames before this one."""

    seq: int
    stamp_s: float
    occupied_keys: NDArray[np.int64]
    occupied_xyz: NDArray[np.float32]
    changes: Changes
    frames: FrameTree | None
    beams: tuple[Beam, ...]
    final: bool = False


class Sink(Protocol):
    """Where frames go (the Foxglove server, an MCAP file, our viewer)."""

    def publish(self, frame: LiveFrame) -> None:
        """Send one frame."""

    def publish_grid(self, grid: Grid2D, stamp_s: float) -> None:
        """Send the 2D map (after the frame of the same moment)."""

    def close(self) -> None:
        """Finish (write what makes a file valid, stop a server)."""


@dataclass
class _Pending:
    sensor: list[NDArray[np.int64]] = field(default_factory=list)
    poses: list[NDArray[np.float64]] = field(default_factory=list)
    dist: list[NDArray[np.float64]] = field(default_factory=list)
    error: list[NDArray[np.float64]] = field(default_factory=list)
    arrival: list[float] = field(default_factory=list)
    count: list[int] = field(default_factory=list)

    def clear(self) -> None:
        for v in vars(self).values():
            v.clear()


class LiveSession:
    """Fuses readings into ``vmap`` and publishes it to ``sinks`` (see the module docstring).

    ``specs`` are the sensors the readings' indices refer to; ``out``, if given, where the map is saved (already
    checked by the caller's output policy); ``clock`` gives wall seconds (monotonic).

    Raises:
        ConfigError: decay asked of a map that does not hold log-odds.
    """

    def __init__(
        self,
        vmap: VoxelMap,
        specs: Sequence[SensorSpec],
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
        self.frames: FrameTree | None = None
        self.beams: tuple[Beam, ...] = ()
        self.stamp_s = 0.0
        self.published = 0
        self.saves = 0
        self.grids = 0
        self.grid_skipped = 0
        self.latencies_s: list[float] = []
        self._pending = _Pending()
        self._decayed = False
        now = clock()
        self.started = now
        self._last_publish = now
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
    ) -> InsertStats:
        """Fuse readings taken at ``stamp_s`` (``sensor`` (n,) indices into the specs, ``sensor2world`` (n, 4, 4),
        ``distances_m`` (n,), ``error_m`` (n,) or None: as
        :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`), then publish and save if due.

        Raises:
            ArrayError, PoseError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed` (nothing fused).
            ConfigError: ``stamp_s`` is not finite.
        """
        arrival = self.clock()
        idx = np.asarray(sensor, dtype=np.int64).reshape(-1)
        poses = np.asarray(sensor2world, dtype=np.float64)
        dist = np.asarray(distances_m, dtype=np.float64).reshape(-1)
        err = np.full(dist.size, np.nan) if error_m is None else np.asarray(error_m, dtype=np.float64).reshape(-1)
        if self.decay is not None:
            self._decayed |= self.decay.advance(stamp_s)
        stats = self.map.insert_mixed(self.specs, idx, poses, dist, error_m=None if error_m is None else err)
        self.stats.add(stats)
        p = self._pending
        p.sensor.append(idx)
        p.poses.append(poses.reshape(-1, 4, 4))
        p.dist.append(dist)
        p.error.append(err)
        p.arrival.append(arrival)
        p.count.append(dist.size)
        self.stamp_s = float(stamp_s)
        if frames is not None:
            self.frames = frames
        if beams:
            self.beams = tuple(beams)
        now = self.clock()
        if now - self._last_publish >= 1.0 / self.config.rate_hz:
            self.publish()
        if self.config.save_every_s is not None and now - self._last_save >= self.config.save_every_s:
            self.save()
        return stats

    def _changes(self) -> Changes:
        p = self._pending
        if self._decayed:  # decay touched every voxel
            self._decayed = False
            return self.occupied.reset()
        if not p.dist:
            return self.occupied.update(np.empty(0, np.int64))
        dist = np.concatenate(p.dist)
        err = np.concatenate(p.error)
        touched = beam_keys(
            self.map, self.specs, np.concatenate(p.sensor), np.concatenate(p.poses), dist,
            error_m=None if np.isnan(err).all() else err,
        )  # fmt: skip
        return self.occupied.update(touched)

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

    def publish(self, *, final: bool = False) -> LiveFrame:
        """List what changed since the last frame, hand one frame to every sink, then the 2D map if it is due
        (after the voxels have left: it reads the whole map); returns the frame."""
        changes = self._changes()
        frame = LiveFrame(
            self.published, self.stamp_s, self.occupied.keys, self.occupied.xyz, changes, self.frames, self.beams,
            final,
        )  # fmt: skip
        for sink in self.sinks:
            sink.publish(frame)
        sent = self.clock()
        p = self._pending
        for t, n in zip(p.arrival, p.count, strict=True):
            self.latencies_s.extend([sent - t] * n)
        p.clear()
        self.published += 1
        self._last_publish = sent
        grid = self._grid_now(sent, final) if self.sinks else None
        if grid is not None:
            for sink in self.sinks:
                sink.publish_grid(grid, self.stamp_s)
            self.grids += 1
        return frame

    def save(self) -> Path | None:
        """Write the map to ``out`` atomically (nothing without ``out``); returns the path."""
        self._last_save = self.clock()
        if self.out is None:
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
    def rate_hz(self) -> float:
        """Frames per second of wall time since the session started (the measured rate)."""
        elapsed = self._last_publish - self.started
        return self.published / elapsed if elapsed > 0 else float("nan")

    def latency_p95_s(self) -> float:
        """The 95th percentile of the readings' latencies (NaN before any was published)."""
        return float(np.percentile(self.latencies_s, 95)) if self.latencies_s else float("nan")
