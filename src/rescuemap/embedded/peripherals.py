"""Memory-mapped peripherals of the emulated robot (thesis 3.5.1, Figure 25; SPEC §7).

Every peripheral is one 32-bit data word at a fixed address at the bottom of data memory; assembly names them
like variables (``mov sonar a``). Inputs are written by the host before the program runs (the thesis's
hardware abstraction layer), outputs are read after. Lengths are **Q16.16 metres**, angles **Q16.16 radians**
(see :mod:`rescuemap.embedded.fixedpoint`); speeds Q16.16 m/s; light words are plain integers.
The pose is the robot's ground-truth pose (``base_link`` in ``world``, REP 103: x forward, y left, z up) with
fixed-axis roll/pitch/yaw; ``pan``/``tilt`` are the PTZ's measured angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rescuemap.embedded.fixedpoint import to_fixed
from rescuemap.errors import ConfigError

__all__ = ["PERIPHERALS", "Peripheral", "address_of", "pose_words"]


@dataclass(frozen=True)
class Peripheral:
    """One memory-mapped word: its name in assembly, address, direction (``in``/``out``), unit and meaning."""

    name: str
    address: int
    direction: str
    unit: str
    doc: str


_TABLE = (
    ("sonar", "in", "Q16.16 m", "last sonar reading (>= max range: no echo)"),
    ("ir", "in", "Q16.16 m", "last IR reading (>= max range: no echo)"),
    ("pose_x", "in", "Q16.16 m", "robot position x in world"),
    ("pose_y", "in", "Q16.16 m", "robot position y in world"),
    ("pose_z", "in", "Q16.16 m", "robot position z in world"),
    ("pose_roll", "in", "Q16.16 rad", "robot roll (about x)"),
    ("pose_pitch", "in", "Q16.16 rad", "robot pitch (about y)"),
    ("pose_yaw", "in", "Q16.16 rad", "robot yaw (about z)"),
    ("pan", "in", "Q16.16 rad", "PTZ pan angle, measured"),
    ("tilt", "in", "Q16.16 rad", "PTZ tilt angle, measured"),
    ("light_in", "in", "integer", "light intensity"),
    ("light_toggle_in", "in", "0/1", "light switch state"),
    ("light_out", "out", "integer", "light intensity command"),
    ("light_toggle_out", "out", "0/1", "light switch command"),
    ("wheel_left", "out", "Q16.16 m/s", "left wheels speed command"),
    ("wheel_right", "out", "Q16.16 m/s", "right wheels speed command"),
    ("pan_cmd", "out", "Q16.16 rad", "PTZ pan command"),
    ("tilt_cmd", "out", "Q16.16 rad", "PTZ tilt command"),
)

#: The peripherals, at addresses 0 .. len-1.
PERIPHERALS: tuple[Peripheral, ...] = tuple(
    Peripheral(name, addr, direction, unit, doc) for addr, (name, direction, unit, doc) in enumerate(_TABLE)
)
_ADDRESS = {p.name: p.address for p in PERIPHERALS}


def address_of(name: str) -> int:
    """Data address of peripheral ``name``.

    Raises:
        ConfigError: ``name`` is not a peripheral.
    """
    try:
        return _ADDRESS[name]
    except KeyError:
        raise ConfigError(f"unknown peripheral {name!r}; known: {', '.join(_ADDRESS)}") from None


def pose_words(
    xyz_m: tuple[float, float, float], rpy_rad: tuple[float, float, float], pan_rad: float, tilt_rad: float
) -> dict[str, int]:
    """Peripheral words (Q16.16) of a robot pose and PTZ angles, ready for :meth:`Machine.poke`.

    Raises:
        ArrayError: a coordinate or an angle is NaN (:func:`~rescuemap.embedded.fixedpoint.to_fixed`).
    """
    vals: NDArray[np.int64] = to_fixed([*xyz_m, *rpy_rad, pan_rad, tilt_rad])
    names = ("pose_x", "pose_y", "pose_z", "pose_roll", "pose_pitch", "pose_yaw", "pan", "tilt")
    return {n: int(v) for n, v in zip(names, vals, strict=True)}
