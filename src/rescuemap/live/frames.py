"""The robot's transform tree at one stamp and the beam it is reading, as the live streams show them.

Frames follow REP 103 (x forward, y left, z up) and the tree the bags carry (SPEC §1):
``world -> base_link -> ptz_pan -> ptz_tilt -> <sensor>``, each edge the pose of the child frame in its parent,
a (4, 4) rigid transform. The simulator gives the base pose and the measured PTZ angles (:func:`ptz_frames`); a
real robot's tf buffer gives the edges directly (:class:`FrameTree` takes any tree).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_finite
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry, check_transform, translation

__all__ = ["Beam", "FrameTree", "ptz_frames"]

_F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FrameTree:
    """Transforms at ``stamp_s`` (seconds of the robot's clock): ``edges`` is ``(parent, child, child2parent)``
    with ``child2parent`` (4, 4) rigid.

    Raises:
        ConfigError: the stamp is not finite, a frame name is empty, or a child has two parents.
        PoseError: a transform is not a finite rigid transform (the message names the edge).
    """

    stamp_s: float
    edges: tuple[tuple[str, str, _F64], ...]

    def __post_init__(self) -> None:
        check_finite("frame tree stamp_s", self.stamp_s)
        children: set[str] = set()
        for parent, child, T in self.edges:
            if not parent or not child:
                raise ConfigError(f"a frame tree edge needs two frame names, got {parent!r} -> {child!r}")
            if child in children:
                raise ConfigError(f"frame {child!r} has two parents in the frame tree")
            children.add(child)
            check_transform(T, name=f"transform {parent} -> {child}")

    @property
    def frames(self) -> tuple[str, ...]:
        """Every frame named, parents first as the edges list them."""
        seen: dict[str, None] = {}
        for parent, child, _ in self.edges:
            seen.setdefault(parent)
            seen.setdefault(child)
        return tuple(seen)


def ptz_frames(
    stamp_s: float,
    base2world: _F64,
    pan_rad: float,
    tilt_rad: float,
    mounts_m: Mapping[str, tuple[float, float, float]],
    ptz: PtzGeometry | None = None,
    *,
    fixed_frame: str = "world",
) -> FrameTree:
    """The Mapper's tree: ``base2world`` (4, 4) the pose of ``base_link`` in ``fixed_frame``, the pan and tilt
    joints at the measured angles (radians), and each sensor of ``mounts_m`` (name -> origin in ``ptz_tilt``,
    metres) on the tilt link, as :func:`~rescuemap.geometry.frames.sensor2world` chains them.

    Raises:
        PoseError: ``base2world`` is not a rigid transform.
        ArrayError: an angle is not finite.
    """
    g = ptz if ptz is not None else PtzGeometry()
    edges = [
        (fixed_frame, "base_link", np.asarray(base2world, dtype=np.float64)),
        ("base_link", "ptz_pan", g.pan2base(pan_rad)),
        ("ptz_pan", "ptz_tilt", g.tilt2pan(tilt_rad)),
    ]
    edges += [("ptz_tilt", name, translation(xyz)) for name, xyz in mounts_m.items()]
    return FrameTree(float(stamp_s), tuple(edges))


@dataclass(frozen=True)
class Beam:
    """The reading being shown: ``sensor`` (its frame's name), ``distance_m`` (REP 117: +inf no return), the
    sensor's ``max_range_m`` and the beam's ``half_angle_rad`` (0 for a line)."""

    sensor: str
    distance_m: float
    max_range_m: float
    half_angle_rad: float

    @property
    def shown_m(self) -> float:
        """How far the beam is drawn: the reading, or the max range for a no-return or an invalid reading."""
        d = self.distance_m
        return d if 0.0 <= d <= self.max_range_m else self.max_range_m

    @property
    def returned(self) -> bool:
        """Whether the reading is a hit within range (``min <= v <= max`` so that NaN is not)."""
        return 0.0 <= self.distance_m < self.max_range_m
