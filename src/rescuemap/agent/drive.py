"""Driving the robot between scan positions by wheel commands (teleoperation, skid steer), from its pose.

The controllers talk to the :class:`~rescuemap.sim.protocol.SimBackend` interface only: they read the
ground-truth pose and command the wheel speeds, so they drive a simulated robot and a real one alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import SimulationError
from rescuemap.sim.protocol import SimBackend

__all__ = ["drive_route", "drive_to", "turn_to"]


def _heading(T: NDArray[np.float64]) -> float:
    return math.atan2(T[1, 0], T[0, 0])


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
    """Drive the robot to (x, y) metres in ``world``; returns the simulated seconds it took.

    A pose-feedback controller: turn on the spot until facing the goal within 0.2 rad, then drive forward
    with a heading correction; stop within ``tolerance_m``.

    Raises:
        SimulationError: the goal is not reached within ``timeout_s`` (blocked by a wall, stuck).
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


def turn_to(
    backend: SimBackend,
    yaw_rad: float,
    *,
    tolerance_rad: float = 0.03,
    timeout_s: float = 30.0,
    control_dt_s: float = 0.05,
) -> float:
    """Turn the robot on the spot to heading ``yaw_rad`` (``world``, radians); returns the simulated seconds.

    Raises:
        SimulationError: the heading is not reached within ``timeout_s``.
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
    ``yaw_rad`` if given; returns the simulated seconds. ``kw`` goes to :func:`drive_to`.

    Raises:
        SimulationError: a waypoint or the heading is not reached in time.
    """
    seconds = 0.0
    for x, y in waypoints:
        seconds += drive_to(backend, x, y, **kw)
    if yaw_rad is not None:
        seconds += turn_to(backend, yaw_rad)
    return seconds
