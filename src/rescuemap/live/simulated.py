"""The simulator's scan fused into a live session stop by stop (``rescuemap live --arena``).

Each stop of :func:`~rescuemap.agent.scan.scan_stops` (the loop :func:`~rescuemap.agent.scan.run_scan` collects)
gives its sonar reading, then its IR reading, as one batch, at the sensors' poses chained as the batch scan
chains them (:func:`~rescuemap.geometry.frames.sensor2world`): the map at the end is the one
:func:`~rescuemap.agent.build.build_map` builds from the same scan with ``sensor="both"``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from rescuemap.agent.scan import scan_stops
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import sensor2world
from rescuemap.sim.protocol import SimBackend

from .frames import Beam, ptz_frames
from .session import LiveSession

__all__ = ["stream_scan"]

_ORDER = np.array([0, 1], np.int64)


def stream_scan(
    backend: SimBackend,
    pans: ArrayLike,
    tilts: ArrayLike,
    session: LiveSession,
    *,
    settle_timeout_s: float | None = None,
    on_stop: Callable[[int], None] | None = None,
) -> int:
    """Run the raster ``pans`` (n,), ``tilts`` (n,) radians on ``backend`` and fuse each stop into ``session``
    (whose specs must be the backend's sonar and IR, in that order); returns the stops done. ``on_stop(k)`` is
    called after each stop with the count so far. The session is not closed here.

    Raises:
        ConfigError: the session's sensors are not the backend's ``(sonar, ir)``; or as
            :func:`~rescuemap.agent.scan.scan_stops`.
        SimulationError: as :func:`~rescuemap.agent.scan.scan_stops`.
    """
    sonar, ir = backend.sonar, backend.ir
    if session.specs != (sonar, ir):
        raise ConfigError(f"the session fuses {[s.name for s in session.specs]}, the simulator gives sonar and ir")
    mounts = {sonar.name: sonar.mount_xyz_m, ir.name: ir.mount_xyz_m}
    ptz = backend.ptz
    done = 0
    for s in scan_stops(backend, pans, tilts, settle_timeout_s=settle_timeout_s):
        base = s.base2world[None]
        poses = np.concatenate([
            sensor2world(base, [s.pan_rad], [s.tilt_rad], spec.mount_xyz_m, ptz) for spec in (sonar, ir)
        ])  # fmt: skip
        frames = ptz_frames(s.stamp_s, s.base2world, s.pan_rad, s.tilt_rad, mounts, ptz)
        beams = (
            Beam(sonar.name, s.sonar_m, sonar.max_range_m, sonar.half_angle_rad),
            Beam(ir.name, s.ir_m, ir.max_range_m, ir.half_angle_rad),
        )
        session.fuse(_ORDER, poses, [s.sonar_m, s.ir_m], stamp_s=s.stamp_s, frames=frames, beams=beams)
        done += 1
        if on_stop is not None:
            on_stop(done)
    return done
