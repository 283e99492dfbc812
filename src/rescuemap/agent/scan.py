"""The robotic agent of the thesis (3.6.1, SPEC §6): scan patterns, the main loop, moving the robot, fusing.

The main loop, for each stop of a PTZ raster: command the PTZ, wait until it has settled, read both sensors,
take the ground-truth pose and the measured PTZ angles, transform each reading into ``world``
(``world <- base_link <- ptz_pan <- ptz_tilt <- sensor``, REP 103) and record it. The agent talks to the
:class:`~rescuemap.sim.SimBackend` interface only, never to MuJoCo.

One scan feeds every map of a position: a backend that also gives the ideal reading of the same rays
(:class:`~rescuemap.sim.GroundTruthRanges`, as the MuJoCo backend does) lets one scan record the noisy
readings and the ideal ones from the same ray hits, so the reference maps and the test maps see exactly the
same scene from exactly the same poses. A backend without them (a robot, a bag replay) gives a scan whose
ideal readings are NaN (``Scan.has_ideal`` is false): only noisy maps can be built from it. :func:`build_map`
then fuses a scan into one map (cone or line per reading, SPEC §3).

Raster order (project choice): tilt rows from ``tilt_min`` to ``tilt_max``; pan sweeps alternate direction
from row to row (a serpentine), so that the PTZ never swings back across the whole pan range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.atomic import atomic_path
from rescuemap.checks import check_positive, check_range
from rescuemap.errors import ConfigError, MapFormatError, SimulationError
from rescuemap.geometry.frames import sensor2world
from rescuemap.geometry.raster import raster_axis, raster_stops
from rescuemap.mapping.fusion import Fusion
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import SONAR, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import GroundTruthRanges, SimBackend

__all__ = [
    "GroundTruthRanges",
    "Scan",
    "ScanConfig",
    "build_map",
    "drive_route",
    "drive_to",
    "raster",
    "raster_axis",
    "run_scan",
    "turn_to",
]

_F64 = NDArray[np.float64]
#: Readings inserted per call when a map is built from one sensor (large batches keep the kernel busy).
_BATCH = 512


_HALF_PI = math.pi / 2


@dataclass(frozen=True)
class ScanConfig:
    """The PTZ raster (SPEC §6): pan and tilt from their minimum to their maximum, ``step_rad`` apart at most.

    The agent enforces the limits (thesis 3.3.1: +-90 degrees on each axis). ``settle_timeout_s`` bounds the
    wait for the PTZ at each stop.
    """

    pan_min_rad: float = -_HALF_PI
    pan_max_rad: float = _HALF_PI
    tilt_min_rad: float = -_HALF_PI
    tilt_max_rad: float = _HALF_PI
    step_rad: float = SONAR.half_angle_rad
    settle_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("pan_min_rad", "pan_max_rad", "tilt_min_rad", "tilt_max_rad"):
            check_range(f"[scan] {name}", getattr(self, name), -_HALF_PI - 1e-9, _HALF_PI + 1e-9)
        if not self.pan_min_rad <= self.pan_max_rad:
            raise ConfigError(f"[scan] pan_min_rad {self.pan_min_rad} is above pan_max_rad {self.pan_max_rad}")
        if not self.tilt_min_rad <= self.tilt_max_rad:
            raise ConfigError(f"[scan] tilt_min_rad {self.tilt_min_rad} is above tilt_max_rad {self.tilt_max_rad}")
        check_range("[scan] step_rad", self.step_rad, 1e-3, math.pi)
        check_positive("[scan] settle_timeout_s", self.settle_timeout_s)


def raster(scan: ScanConfig) -> tuple[_F64, _F64]:
    """The stops of the agent's raster: pan (n,) and tilt (n,) radians, both limits of each axis included
    (:func:`rescuemap.geometry.raster.raster_stops` with ``spacing="fit"``), tilt row by row, pan serpentine."""
    return raster_stops(
        (scan.pan_min_rad, scan.pan_max_rad), (scan.tilt_min_rad, scan.tilt_max_rad), scan.step_rad, spacing="fit"
    )


@dataclass(frozen=True, eq=False)
class Scan:
    """One raster from one position: the noisy readings of both sensors and, when the backend gives them,
    the ideal readings of the same rays (``*_ideal_m``, (n,) metres, NaN where not known).

    ``settle_s`` is the simulated time the PTZ took to settle, summed over the stops.
    """

    position: str
    sonar: ReadingBatch
    ir: ReadingBatch
    sonar_ideal_m: _F64
    ir_ideal_m: _F64
    settle_s: float

    def __post_init__(self) -> None:
        n = len(self.sonar)
        if len(self.ir) != n or self.sonar_ideal_m.shape != (n,) or self.ir_ideal_m.shape != (n,):
            raise ConfigError(f"scan of position {self.position!r}: sonar, IR and ideal readings differ in length")

    def __len__(self) -> int:
        return len(self.sonar)

    @property
    def has_ideal(self) -> bool:
        """Whether the ideal readings were recorded (NaN marks one not known; -inf, too close, is a reading)."""
        return not bool(np.isnan(self.sonar_ideal_m).any() or np.isnan(self.ir_ideal_m).any())

    def batch(self, sensor: str, *, ideal: bool) -> ReadingBatch:
        """The readings of ``sensor`` (``sonar`` or ``ir``), ideal or noisy, as a :class:`ReadingBatch`."""
        b = {"sonar": self.sonar, "ir": self.ir}[sensor]
        if not ideal:
            return b
        d = self.sonar_ideal_m if sensor == "sonar" else self.ir_ideal_m
        return ReadingBatch(b.sensor, b.stamp_s, d, b.sensor2world, b.base2world, b.pan_rad, b.tilt_rad)

    def save(self, path: str | Path) -> Path:
        """Write the scan to ``path`` (``.npz``) atomically."""
        arrays: dict[str, Any] = {"position": np.array(self.position), "settle_s": np.array(self.settle_s)}
        for name, b in (("sonar", self.sonar), ("ir", self.ir)):
            for f in ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad"):
                arrays[f"{name}.{f}"] = getattr(b, f)
        arrays["sonar_ideal_m"] = self.sonar_ideal_m
        arrays["ir_ideal_m"] = self.ir_ideal_m
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(tmp, **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> Scan:
        """Read a scan written by :meth:`save`; raises :class:`MapFormatError` naming the file."""
        try:
            with np.load(path, allow_pickle=False) as z:

                def batch(name: str) -> ReadingBatch:
                    f = ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad")
                    return ReadingBatch(name, *(z[f"{name}.{k}"] for k in f))

                return cls(
                    str(z["position"]),
                    batch("sonar"),
                    batch("ir"),
                    np.asarray(z["sonar_ideal_m"], dtype=np.float64),
                    np.asarray(z["ir_ideal_m"], dtype=np.float64),
                    float(z["settle_s"]),
                )
        except (OSError, KeyError, ValueError, ConfigError) as err:
            raise MapFormatError(f"{path}: not a readable scan file ({err})") from err


def run_scan(
    backend: SimBackend,
    pans: _F64,
    tilts: _F64,
    *,
    position: str = "",
    settle_timeout_s: float | None = None,
    on_stop: Callable[[int], None] | None = None,
) -> Scan:
    """The thesis's main loop over the raster stops ``pans`` (n,), ``tilts`` (n,) radians, from where the
    robot stands: command, settle, read both sensors, record the pose and the measured PTZ angles.

    ``on_stop(k)`` is called after each stop with the number of stops done. Raises :class:`ConfigError` for a
    stop beyond the PTZ's limits (before the robot moves) and the backend's :class:`SimulationError` if the
    PTZ does not settle.
    """
    pans = np.asarray(pans, dtype=np.float64).reshape(-1)
    tilts = np.asarray(tilts, dtype=np.float64).reshape(-1)
    if pans.shape != tilts.shape:
        raise ConfigError(f"need as many pan as tilt angles, got {pans.size} and {tilts.size}")
    geometry = backend.ptz
    for p, t in zip(pans, tilts, strict=True):
        geometry.check_angles(float(p), float(t))
    n = pans.size
    stamp, sonar, ir = np.empty(n), np.empty(n), np.empty(n)
    sonar_true, ir_true = np.full(n, np.nan), np.full(n, np.nan)
    pan_m, tilt_m = np.empty(n), np.empty(n)
    base = np.empty((n, 4, 4))
    # Narrowed once, so that a backend without ground truth (a robot, a bag replay) still scans.
    truth = backend if isinstance(backend, GroundTruthRanges) else None
    settle_s = 0.0
    for k in range(n):
        backend.set_ptz(float(pans[k]), float(tilts[k]))
        settle_s += backend.settle(settle_timeout_s)
        pan_m[k], tilt_m[k], settled = backend.ptz_state()
        if not settled:  # pragma: no cover - settle() returns only once settled
            raise SimulationError(f"the PTZ reported unsettled after settle() at stop {k}")
        base[k] = backend.pose()
        stamp[k] = backend.time()
        sonar[k] = backend.read_sonar()
        ir[k] = backend.read_ir()
        if truth is not None:
            sonar_true[k] = truth.true_sonar()
            ir_true[k] = truth.true_ir()
        if on_stop is not None:
            on_stop(k + 1)
    batches = []
    for spec, d in ((backend.sonar, sonar), (backend.ir, ir)):
        poses = sensor2world(base, pan_m, tilt_m, spec.mount_xyz_m, geometry)
        batches.append(ReadingBatch(spec.name, stamp, d, poses, base, pan_m, tilt_m))
    return Scan(position, batches[0], batches[1], sonar_true, ir_true, settle_s)


def build_map(
    scan: Scan,
    sensor: str,
    *,
    ideal: bool,
    fusion: Fusion,
    specs: dict[str, SensorSpec],
    resolution_m: float,
    max_occupied: float = 0.98,
    bounded_model: bool = False,
    bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
    metadata: dict[str, Any] | None = None,
    on_readings: Callable[[int], None] | None = None,
) -> VoxelMap:
    """Fuse a scan into a new map: ``sensor`` is ``sonar``, ``ir`` or ``both``; ``ideal`` picks the ideal
    readings and the ideal sensor model (E = 0, ``spec.ideal()``) for a reference map.

    ``specs`` maps ``sonar``/``ir`` to the noisy sensors' specifications. For ``both`` each stop's sonar
    reading is fused, then its IR reading, as the thesis's loop does (the order matters for the dumb mean).
    ``on_readings(k)`` is called with the number of readings fused since the last call.
    """
    if sensor not in ("sonar", "ir", "both"):
        raise ConfigError(f"sensor must be sonar, ir or both, got {sensor!r}")
    if ideal and not scan.has_ideal:
        raise ConfigError(f"the scan of position {scan.position!r} holds no ideal readings")
    m = VoxelMap(
        resolution_m, fusion, max_occupied=max_occupied, bounded_model=bounded_model, bounds_m=bounds_m,
        metadata=metadata,
    )  # fmt: skip
    names = ("sonar", "ir") if sensor == "both" else (sensor,)
    parts = []
    for name in names:
        spec = specs[name].ideal() if ideal else specs[name]
        b = scan.batch(name, ideal=ideal)
        parts.append((spec, b.sensor2world, b.distance_m))
    n = len(scan)
    if len(parts) == 1:
        spec, poses, dist = parts[0]
        for i in range(0, n, _BATCH):
            m.insert_readings(spec, poses[i : i + _BATCH], dist[i : i + _BATCH])
            if on_readings is not None:
                on_readings(min(_BATCH, n - i))
        return m
    # Interleaved: stop i's sonar reading, then its IR reading.
    both_specs = [part[0] for part in parts]
    both_poses = np.stack([part[1] for part in parts], axis=1).reshape(-1, 4, 4)
    both_dist = np.stack([part[2] for part in parts], axis=1).reshape(-1)
    which = np.tile(np.arange(len(parts)), n)
    step = len(parts) * _BATCH
    for i in range(0, both_dist.size, step):
        m.insert_mixed(both_specs, which[i : i + step], both_poses[i : i + step], both_dist[i : i + step])
        if on_readings is not None:
            on_readings(min(step, both_dist.size - i))
    return m


def drive_to(
    backend: SimBackend,
    x: float,
    y: float,
    *,
    speed_mps: float = 0.3,
    tolerance_m: float = 0.05,
    timeout_s: float = 60.0,
    control_dt_s: float = 0.05,
) -> float:
    """Drive the robot to (x, y) metres in ``world`` by wheel commands (teleoperation, skid steer).

    A pose-feedback controller: turn on the spot until facing the goal within 0.2 rad, then drive forward
    with a heading correction; stop within ``tolerance_m``. Returns the simulated seconds it took; raises
    :class:`SimulationError` if the goal is not reached within ``timeout_s`` (blocked by a wall, stuck).
    """
    start = backend.time()
    while backend.time() - start < timeout_s:
        T = backend.pose()
        dx, dy = x - T[0, 3], y - T[1, 3]
        dist = math.hypot(dx, dy)
        if dist <= tolerance_m:
            backend.drive(0.0, 0.0)
            backend.step(0.3)
            return backend.time() - start
        err = math.atan2(dy, dx) - _heading(T)
        err = math.atan2(math.sin(err), math.cos(err))
        if abs(err) > 0.2:
            turn = math.copysign(min(speed_mps, 0.2 + abs(err) * 0.3), err)
            backend.drive(-turn, turn)
        else:
            v = min(speed_mps, 0.1 + dist)
            w = 1.5 * err * 0.408 / 2
            backend.drive(v - w, v + w)
        backend.step(control_dt_s)
    backend.drive(0.0, 0.0)
    T = backend.pose()
    raise SimulationError(
        f"drive_to: did not reach ({x:.3f}, {y:.3f}) within {timeout_s} s; stopped at ({T[0, 3]:.3f}, {T[1, 3]:.3f})"
    )


def _heading(T: _F64) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def turn_to(
    backend: SimBackend,
    yaw_rad: float,
    *,
    tolerance_rad: float = 0.03,
    timeout_s: float = 30.0,
    control_dt_s: float = 0.05,
) -> float:
    """Turn the robot on the spot to heading ``yaw_rad`` (``world``, radians) by wheel commands.

    Returns the simulated seconds it took; raises :class:`SimulationError` after ``timeout_s``.
    """
    start = backend.time()
    while backend.time() - start < timeout_s:
        err = yaw_rad - _heading(backend.pose())
        err = math.atan2(math.sin(err), math.cos(err))
        if abs(err) <= tolerance_rad:
            backend.drive(0.0, 0.0)
            backend.step(0.3)
            return backend.time() - start
        v = math.copysign(min(0.3, 0.05 + abs(err) * 0.3), err)
        backend.drive(-v, v)
        backend.step(control_dt_s)
    backend.drive(0.0, 0.0)
    raise SimulationError(f"turn_to: did not reach heading {yaw_rad:.3f} rad within {timeout_s} s")


def drive_route(
    backend: SimBackend, waypoints: Sequence[tuple[float, float]], yaw_rad: float | None = None, **kw: Any
) -> float:
    """Drive through ``waypoints`` ((x, y) metres in ``world``) in order with :func:`drive_to`, then turn to
    ``yaw_rad`` if given; returns the simulated seconds. ``kw`` goes to :func:`drive_to`."""
    seconds = 0.0
    for x, y in waypoints:
        seconds += drive_to(backend, x, y, **kw)
    if yaw_rad is not None:
        seconds += turn_to(backend, yaw_rad)
    return seconds
