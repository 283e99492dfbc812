"""Mapping a bag (:func:`map_bag`): the Range readings of a :class:`~rescuemap.io.bags.read.BagContents` fused
into a map at the poses its tf gives, and the report (:class:`MapBagReport`) of what was fused and what was
skipped, and why.

Each Range reading becomes a reading of a :class:`~rescuemap.mapping.sensors.SensorSpec` built from the message itself
(:func:`bag_sensor_spec`): ``ULTRASOUND`` a cone of half angle ``field_of_view / 2``, ``INFRARED`` a line, min
and max range from the message, the error curve the thesis's (1 % of the distance: 0.05 m at 5 m, project
default for sensors whose messages carry no error). The sensor pose is the tf chain from the message's
``frame_id`` (the sensor looks along its +x) to the fixed frame, interpolated at the message's header stamp.
REP 117 values (NaN invalid, +Inf no return, -Inf too close, outside [min, max] discarded) are classified and
counted by :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_readings`. Readings that cannot be used are counted by
reason (see :data:`SKIP_REASONS`).

Order of fusion (it matters for the dumb and log-odds methods): by default (``order="topics"``) the sonar
topics first, then the IR topics, each group by topic name, each topic in the order of its header stamps;
``order="stamp"`` merges every topic by header stamp (ties in that topic order), the order a live stream of the
same robot is fused in. A reading stamped earlier than one already taken from its topic with its frame_id is
skipped as ``out_of_order`` (or, with ``reorder=True``, the topic is sorted by stamp first).

The checks, the pose lookup and the fusion are :class:`~rescuemap.agent.stream.StreamMapper`'s, the same code
as a live stream's; this module adds what only a whole bag allows: every chain checked before anything is
fused, and the order above.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal

import numpy as np

from rescuemap.io.bags.decode import INFRARED
from rescuemap.io.bags.read import BagContents, RangeStream
from rescuemap.io.bags.tf import normalize_frame
from rescuemap.mapping.beams import MAX_READING_VOXELS
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

from .stream import (
    ERROR_FRACTION,
    MAX_ERROR_M,
    MAX_RANGE_M,
    SKIP_REASONS,
    VARIANCE_SIGMAS,
    MapBagReport,
    StreamMapper,
    StreamOptions,
    TopicReport,
    bag_sensor_spec,
    pick_fixed_frame,
)

__all__ = [
    "ERROR_FRACTION",
    "MAX_ERROR_M",
    "MAX_RANGE_M",
    "SKIP_REASONS",
    "VARIANCE_SIGMAS",
    "MapBagReport",
    "TopicReport",
    "bag_sensor_spec",
    "map_bag",
    "recorded_spec",
]


def _topic_order(contents: BagContents, kinds: dict[str, str | None]) -> list[str]:
    def kind_of(topic: str) -> str:
        forced = kinds.get(topic)
        if forced:
            return forced
        rad = contents.ranges[topic].radiation_type
        return "line" if rad.size and np.all(rad == INFRARED) else "cone"

    return sorted(contents.ranges, key=lambda t: (kind_of(t) != "cone", t))


def _by_stamp(s: RangeStream) -> RangeStream:
    """The topic sorted by stamp (stable), its messages keeping their positions in the bag."""
    order = np.argsort(s.stamp_ns, kind="stable")
    cols = ("stamp_ns", "frame_index", "radiation_type", "field_of_view", "min_range", "max_range", "range",
            "variance", "index")  # fmt: skip
    return replace(s, **{c: getattr(s, c)[order] for c in cols})


def map_bag(
    contents: BagContents,
    vmap: VoxelMap,
    *,
    kinds: dict[str, str | None] | None = None,
    fixed_frame: str | None = None,
    error_fraction: float = ERROR_FRACTION,
    variance_sigmas: float = VARIANCE_SIGMAS,
    reorder: bool = False,
    order: Literal["topics", "stamp"] = "topics",
    progress: Callable[[int], None] | None = None,
    max_range_m: float = MAX_RANGE_M,
    max_error_m: float = MAX_ERROR_M,
    max_reading_voxels: int = MAX_READING_VOXELS,
) -> MapBagReport:
    """Fuse the Range readings of ``contents`` into ``vmap``; returns the report of what was used and skipped.

    ``kinds`` maps a topic to ``"cone"`` / ``"line"`` (forcing the sensor model whatever radiation_type says) or
    None (by radiation_type); topics not in ``contents`` were not read. ``fixed_frame`` defaults to the root of
    the tf tree holding the sensor frames. A message with ``variance`` > 0 (Jazzy and later) has its own error
    E = ``variance_sigmas`` x sqrt(variance) metres, the half width of the model's Region I; variance 0 (unknown,
    and every ROS 1 or Humble message) keeps the error curve of ``error_fraction``; ``variance_sigmas`` 0 ignores
    the field. ``order``: see the module's docstring.

    Every reading's memory is bounded: a message whose ``max_range`` exceeds ``max_range_m`` is skipped as
    ``implausible_range``, one whose error from its variance exceeds ``max_error_m`` as ``implausible_error``,
    and one whose voxels (estimated from its geometry before anything is allocated) exceed
    ``max_reading_voxels`` as ``too_large`` (:meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_readings`);
    the report names the limits.

    Raises:
        BagError: a sensor frame has no transform chain to the fixed frame (naming the missing frames, listing
            those present and the transforms refused), the bag has no transforms, the sensor frames lie in
            different tf trees and no ``fixed_frame`` is given, or (with no ``fixed_frame``) the root of their tree
            is a root only because every transform to its parent was refused (naming them by reason).
        ConfigError: a ``variance_sigmas`` that is not a finite number >= 0, an unknown ``order``, a
            ``max_range_m`` or ``max_error_m`` that is not a finite number > 0, or a ``max_reading_voxels`` that is
            not an integer >= 1.
    """
    kinds = dict(kinds or {})
    options = StreamOptions(kinds=kinds, fixed_frame=fixed_frame, error_fraction=error_fraction,
                            variance_sigmas=variance_sigmas, max_range_m=max_range_m, max_error_m=max_error_m,
                            max_reading_voxels=max_reading_voxels)  # fmt: skip
    frames = sorted({f for s in contents.ranges.values() for f in s.frame_ids})
    tf = contents.tf
    ordered = _topic_order(contents, kinds)
    if tf.frames:
        # A frame missing from the tree is named with the messages that carry it: one wrong frame_id among
        # thousands is found by its topic and position, not by searching the bag.
        for topic in ordered:
            s = contents.ranges[topic]
            for k, fid in enumerate(s.frame_ids):
                mine = np.flatnonzero(s.frame_index == k)
                tf.root_of(fid, f" (the sensor frame of {mine.size} of {len(s)} messages on {topic}, the first "
                                f"message {int(s.index[mine[0]])})")  # fmt: skip
    target = pick_fixed_frame(tf, frames, fixed_frame) if frames else normalize_frame(fixed_frame or "world")
    # Check every chain first: nothing is fused from a bag that cannot be mapped whole.
    for topic in ordered:
        for fid in contents.ranges[topic].frame_ids:
            tf.lookup(target, fid, np.zeros(0, dtype=np.int64))
    mapper = StreamMapper(vmap, replace(options, fixed_frame=target), tf=tf, live=False, order=order)
    for topic in ordered:
        s = contents.ranges[topic]
        mapper.add_ranges(_by_stamp(s) if reorder else s)
    report = mapper.finish()
    if progress is not None:
        progress(sum(len(s) for s in contents.ranges.values()))
    return replace(report, bag=contents.path.name, storage=contents.storage)


def recorded_spec(spec: SensorSpec, error_fraction: float = ERROR_FRACTION) -> SensorSpec:
    """The sensor as :func:`map_bag` rebuilds it from the Range messages
    :func:`~rescuemap.io.bags.write.write_readings_bag` writes."""
    f32 = np.float32
    return bag_sensor_spec(spec.kind, float(f32(2 * spec.half_angle_rad)), float(f32(spec.min_range_m)),
                           float(f32(spec.max_range_m)), name=spec.name, error_fraction=error_fraction)  # fmt: skip
