"""The robotic agent's scan (thesis 3.6.1, SPEC §6): the PTZ raster it runs and the main loop that runs it.

The main loop, for each stop of a PTZ raster: command the PTZ, wait until it has settled, read both sensors,
take the ground-truth pose and the measured PTZ angles, transform each reading into ``world``
(``world <- base_link <- ptz_pan <- ptz_tilt <- sensor``, REP 103, :func:`rescuemap.geometry.frames.sensor2world`)
and record it. The agent talks to the :class:`~rescuemap.sim.protocol.SimBackend` interface only, never to
MuJoCo: this module imports without MuJoCo installed.

One scan feeds every map of a position: a backend that also gives the ideal reading of the same rays
(:class:`~rescuemap.sim.protocol.GroundTruthRanges`, as the MuJoCo backend does) lets one scan record the noisy
readings and the ideal ones from the same ray hits, so the reference maps and the test maps see exactly the
same scene from exactly the same poses. A backend without them (a robot, a bag replay) gives a scan whose
ideal readings are NaN (``Scan.has_ideal`` is false): only noisy maps can be built from it.

The raster's stops and their order (both limits included, tilt rows, pan serpentine) are
:mod:`rescuemap.geometry.raster`'s. The rest of the agent: :mod:`.build` (maps from a scan), :mod:`.drive`
(between positions), :mod:`.scanfile` (the scan's file format); :func:`build_map`, :func:`drive_to`,
:func:`turn_to`, :func:`drive_route` and :func:`raster_axis` are importable from here too, as they were before
the agent was split.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_positive, check_range
from rescuemap.errors import ArrayError, ConfigError, SimulationError
from rescuemap.geometry.frames import sensor2world
from rescuemap.geometry.raster import raster_axis, raster_stops
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import SONAR
from rescuemap.sim.protocol import GroundTruthRanges, SimBackend

from .build import build_map
from .drive import drive_route, drive_to, turn_to

__all__ = [
    "GroundTruthRanges",
    "Scan",
    "ScanConfig",
    "Stop",
    "build_map",
    "drive_route",
    "drive_to",
    "raster",
    "raster_axis",
    "run_scan",
    "scan_stops",
    "turn_to",
]

_F64 = NDArray[np.float64]
_HALF_PI = math.pi / 2


@dataclass(frozen=True)
class ScanConfig:
    """The PTZ raster (SPEC §6): pan and tilt from their minimum to their maximum, ``step_rad`` apart at most.

    The agent enforces the limits (thesis 3.3.1: +-90 degrees on each axis). ``settle_timeout_s`` bounds the
    wait for the PTZ at each stop.

    Raises:
        ConfigError: a limit beyond +-90 degrees or not finite, a minimum above its maximum, a step outside
            [1e-3, pi] rad, or a timeout that is not > 0.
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

    ``settle_s`` is the simulated time the PTZ took to settle, summed over the stops. Files: :meth:`save` and
    :meth:`load` (the format is :mod:`rescuemap.agent.scanfile`'s).

    Raises:
        ArrayError: the sonar, IR and ideal readings differ in length.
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
            raise ArrayError(
                f"scan of position {self.position!r}: sonar, IR and ideal readings differ in length ({n} sonar, "
                f"{len(self.ir)} IR, ideal {self.sonar_ideal_m.shape} and {self.ir_ideal_m.shape})"
            )

    def __len__(self) -> int:
        return len(self.sonar)

    @property
    def has_ideal(self) -> bool:
        """Whether the ideal readings were recorded (NaN marks one not known; -inf, too close, is a reading)."""
        return not bool(np.isnan(self.sonar_ideal_m).any() or np.isnan(self.ir_ideal_m).any())

    def batch(self, sensor: str, *, ideal: bool) -> ReadingBatch:
        """The readings of ``sensor`` (``sonar`` or ``ir``), ideal or noisy, as a :class:`ReadingBatch`.

        Raises:
            ConfigError: ``sensor`` is neither ``sonar`` nor ``ir``.
        """
        if sensor not in ("sonar", "ir"):
            raise ConfigError(f"a scan holds sonar and ir readings, not {sensor!r}")
        b = self.sonar if sensor == "sonar" else self.ir
        if not ideal:
            return b
        d = self.sonar_ideal_m if sensor == "sonar" else self.ir_ideal_m
        return ReadingBatch(b.sensor, b.stamp_s, d, b.sensor2world, b.base2world, b.pan_rad, b.tilt_rad)

    def save(self, path: str | Path) -> Path:
        """Write the scan to ``path`` (``.npz``) atomically, in the current version of the scan format."""
        from .scanfile import save_scan  # the file format's module imports this one

        return save_scan(self, path)

    @classmethod
    def load(cls, path: str | Path) -> Scan:
        """Read a scan file of any readable version (:func:`rescuemap.agent.scanfile.load_scan`).

        Raises:
            MapFormatError: the file is missing, truncated, corrupt, of an unknown version or not a scan file;
                the message names it.
        """
        from .scanfile import load_scan

        return load_scan(path)


@dataclass(frozen=True)
class Stop:
    """What the robot recorded at one stop of the raster (as :func:`scan_stops` yields it).

    ``index`` is the stop's place in the raster (0-based); ``stamp_s`` the simulated time; ``base2world``
    (4, 4) the ground-truth pose of ``base_link`` in ``world``; ``pan_rad``/``tilt_rad`` the measured PTZ angles;
    ``sonar_m``/``ir_m`` the readings (REP 117) and ``*_ideal_m`` the ideal ones (NaN when the backend has none).
    """

    index: int
    stamp_s: float
    base2world: _F64
    pan_rad: float
    tilt_rad: float
    sonar_m: float
    ir_m: float
    sonar_ideal_m: float
    ir_ideal_m: float
    settle_s: float


def scan_stops(
    backend: SimBackend, pans: ArrayLike, tilts: ArrayLike, *, settle_timeout_s: float | None = None
) -> Iterator[Stop]:
    """The thesis's main loop over the raster stops ``pans`` (n,), ``tilts`` (n,) radians, one :class:`Stop` at
    a time as the robot takes it: command, settle, read both sensors, record the pose and the measured angles.

    The stops are checked before the robot moves (the first ``next()`` raises). :func:`run_scan` collects them
    into a :class:`Scan`; ``rescuemap live`` fuses each as it comes.

    Raises:
        ArrayError: ``pans`` and ``tilts`` differ in length.
        ConfigError: a stop beyond the PTZ's limits or not finite.
        SimulationError: the backend's, if the PTZ does not settle
            (:class:`~rescuemap.sim.protocol.SettleTimeoutError`).
    """
    pans = np.asarray(pans, dtype=np.float64).reshape(-1)
    tilts = np.asarray(tilts, dtype=np.float64).reshape(-1)
    if pans.shape != tilts.shape:
        raise ArrayError(f"need as many pan as tilt angles, got {pans.size} and {tilts.size}")
    geometry = backend.ptz
    for p, t in zip(pans, tilts, strict=True):
        geometry.check_angles(float(p), float(t))
    # Narrowed once, so that a backend without ground truth (a robot, a bag replay) still scans.
    truth = backend if isinstance(backend, GroundTruthRanges) else None
    for k in range(pans.size):
        backend.set_ptz(float(pans[k]), float(tilts[k]))
        settle_s = backend.settle(settle_timeout_s)
        pan_m, tilt_m, settled = backend.ptz_state()
        if not settled:  # pragma: no cover - settle() returns only once settled
            raise SimulationError(f"the PTZ reported unsettled after settle() at stop {k}")
        base = backend.pose()
        stamp = backend.time()
        sonar = backend.read_sonar()
        ir = backend.read_ir()
        sonar_true = truth.true_sonar() if truth is not None else math.nan
        ir_true = truth.true_ir() if truth is not None else math.nan
        yield Stop(k, stamp, base, pan_m, tilt_m, sonar, ir, sonar_true, ir_true, settle_s)


def run_scan(
    backend: SimBackend,
    pans: ArrayLike,
    tilts: ArrayLike,
    *,
    position: str = "",
    settle_timeout_s: float | None = None,
    on_stop: Callable[[int], None] | None = None,
) -> Scan:
    """The thesis's main loop (:func:`scan_stops`) over the raster stops ``pans`` (n,), ``tilts`` (n,) radians,
    from where the robot stands, collected into a :class:`Scan`.

    ``on_stop(k)`` is called after each stop with the number of stops done.

    Raises:
        ArrayError: ``pans`` and ``tilts`` differ in length (before the robot moves).
        ConfigError: a stop beyond the PTZ's limits or not finite (before the robot moves).
        SimulationError: the backend's, if the PTZ does not settle
            (:class:`~rescuemap.sim.protocol.SettleTimeoutError`).
        PoseError: the backend reports a pose that is not a rigid transform.
    """
    n = np.size(pans)
    stamp, sonar, ir = np.empty(n), np.empty(n), np.empty(n)
    sonar_true, ir_true = np.full(n, np.nan), np.full(n, np.nan)
    pan_m, tilt_m = np.empty(n), np.empty(n)
    base = np.empty((n, 4, 4))
    settle_s = 0.0
    for s in scan_stops(backend, pans, tilts, settle_timeout_s=settle_timeout_s):
        k = s.index
        stamp[k], base[k], pan_m[k], tilt_m[k] = s.stamp_s, s.base2world, s.pan_rad, s.tilt_rad
        sonar[k], ir[k], sonar_true[k], ir_true[k] = s.sonar_m, s.ir_m, s.sonar_ideal_m, s.ir_ideal_m
        settle_s += s.settle_s
        if on_stop is not None:
            on_stop(k + 1)
    batches = []
    for spec, d in ((backend.sonar, sonar), (backend.ir, ir)):
        poses = sensor2world(base, pan_m, tilt_m, spec.mount_xyz_m, backend.ptz)
        batches.append(ReadingBatch(spec.name, stamp, d, poses, base, pan_m, tilt_m))
    return Scan(position, batches[0], batches[1], sonar_true, ir_true, settle_s)
