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

**Deconvolution** (by default the map's, :attr:`~rescuemap.mapping.voxelmap.VoxelMap.deconvolve`: the default
preset's for a log-odds map of the default model, none for any other; ``deconvolve=True`` asks for it whatever
the map): a sonar's echoes, all of a sensor's at once with their poses
from tf, go through :func:`~rescuemap.mapping.deconvolve.virtual_rays` (the local planes of a raster of cone
readings), and each echo with a fitted plane is fused as its virtual line readings (the sonar's model on a line,
its error curve), in the echo's place in the order of fusion: with ``order="stamp"`` every ray takes its echo's
stamp. An echo without a fitted plane (too few consistent neighbours: a ring on a moving base has few) and every
no-return stay cone readings, as without the option; :class:`DeconvolveCounts` (in the report) says how many of
each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import ConfigError
from rescuemap.io.bags.decode import INFRARED
from rescuemap.io.bags.read import BagContents, RangeStream
from rescuemap.io.bags.tf import normalize_frame
from rescuemap.mapping.beams import MAX_READING_VOXELS
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.planecone import insert_deconvolved
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec
from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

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
    "BagReport",
    "DeconvolveCounts",
    "MapBagReport",
    "TopicReport",
    "bag_sensor_spec",
    "map_bag",
    "recorded_spec",
]


def _kind_of(contents: BagContents, kinds: dict[str, str | None], topic: str) -> str:
    forced = kinds.get(topic)
    if forced:
        return forced
    rad = contents.ranges[topic].radiation_type
    return "line" if rad.size and np.all(rad == INFRARED) else "cone"


def _topic_order(contents: BagContents, kinds: dict[str, str | None]) -> list[str]:
    return sorted(contents.ranges, key=lambda t: (_kind_of(contents, kinds, t) != "cone", t))


@dataclass
class DeconvolveCounts:
    """What :func:`map_bag`'s deconvolution did with one sonar (a sensor frame): of its ``echoes`` (valid
    readings fused), ``deconvolved`` were fused as ``rays`` virtual line readings (the rays form) or as plane
    cones of ``voxel_updates`` voxel updates in all (the plane-cone form), ``cones`` (no fitted local plane) as
    cone readings; its ``no_return`` readings were fused as cones too."""

    sensor: str
    echoes: int = 0
    deconvolved: int = 0
    cones: int = 0
    no_return: int = 0
    rays: int = 0
    voxel_updates: int = 0


@dataclass
class BagReport(MapBagReport):
    """:class:`MapBagReport` and, when :func:`map_bag` deconvolved, what it did per sonar (``deconvolve``) and with
    which settings (``deconvolution``)."""

    deconvolve: list[DeconvolveCounts] | None = None
    deconvolution: Deconvolution | None = None

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        if self.deconvolve is not None:
            # The plane cones' voxel updates only where there are plane cones: a rays report stays as it was.
            cones = self.deconvolution is not None and self.deconvolution.form == "plane_cone"
            keys = ("echoes", "deconvolved", "cones", "no_return", "rays", *(("voxel_updates",) if cones else ()))
            total = {k: sum(getattr(c, k) for c in self.deconvolve) for k in keys}
            sensors = [{k: v for k, v in asdict(c).items() if k in keys or k == "sensor"} for c in self.deconvolve]
            out["deconvolve"] = total | {"sensors": sensors}
            if self.deconvolution is not None:
                out["deconvolve"]["settings"] = self.deconvolution.to_dict()
        return out


class _Deconvolving:
    """The :class:`~rescuemap.agent.stream.Insert` of a deconvolving :func:`map_bag`: each cone sensor's echoes
    with a fitted local plane become their virtual rays or their plane cone, in the echo's place (module doc,
    :func:`~rescuemap.mapping.planecone.insert_deconvolved`); the rest is fused as given. The stats it returns
    are of the readings offered (the mapper's accounting is per message)."""

    def __init__(self, vmap: VoxelMap, settings: Deconvolution) -> None:
        self.vmap = vmap
        self.settings = settings
        self.counts: dict[str, DeconvolveCounts] = {}

    def __call__(
        self,
        specs: Sequence[SensorSpec],
        sensor: NDArray[np.int64],
        sensor2world: NDArray[np.float64],
        distances_m: NDArray[np.float64],
        *,
        error_m: NDArray[np.float64] | None,
        max_reading_voxels: int,
        stamps_ns: NDArray[np.int64],
    ) -> InsertStats:
        done = insert_deconvolved(self.vmap, specs, sensor, sensor2world, distances_m, self.settings,
                                  error_m=error_m, max_reading_voxels=max_reading_voxels)  # fmt: skip
        for k, spec in enumerate(specs):
            if spec.kind != "cone":
                continue
            sel = sensor == k
            if not sel.any():
                continue
            valid = done.status[sel] == ReadingStatus.VALID
            mine = done.deconvolved[sel]
            c = self.counts.setdefault(spec.name, DeconvolveCounts(spec.name))
            c.echoes += int(valid.sum())
            c.deconvolved += int(mine.sum())
            c.cones += int((valid & ~mine).sum())
            c.no_return += int((done.status[sel] == ReadingStatus.NO_RETURN).sum())
            if self.settings.form == "rays":
                c.rays += int(done.fused[sel][mine].sum())
            c.voxel_updates += int(done.echo_voxels[sel].sum())
        # The stats of the readings offered (the mapper's accounting is per message), the updates of all fused.
        names = tuple(InsertStats().by_status)  # the map's status names, in code order
        tally = np.bincount(done.status, minlength=len(names)).tolist()
        return InsertStats(
            readings=int(distances_m.size),
            voxel_updates=done.stats.voxel_updates,
            new_voxels=done.stats.new_voxels,
            by_status=dict(zip(names, tally, strict=True)),
        )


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
    deconvolve: bool | Deconvolution | Literal["default"] = "default",
) -> BagReport:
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

    ``deconvolve`` (``"default"``: ``vmap``'s :attr:`~rescuemap.mapping.voxelmap.VoxelMap.deconvolve`, for the
    bag's cone topics if it has any; True: the map's or, if it has none, the whole line band's
    ``Deconvolution()``; False: none; or a
    :class:`~rescuemap.mapping.deconvolve.Deconvolution`, as :func:`~rescuemap.agent.build.build_map`'s): the
    sonars' echoes with a fitted local plane are fused as their virtual line readings with the settings' errors
    (module doc); the report's ``deconvolve`` counts them per sonar, and ``vmap`` records the settings
    (:attr:`~rescuemap.mapping.voxelmap.VoxelMap.deconvolved`).

    Raises:
        BagError: a sensor frame has no transform chain to the fixed frame (naming the missing frames, listing
            those present and the transforms refused), the bag has no transforms, the sensor frames lie in
            different tf trees and no ``fixed_frame`` is given, or (with no ``fixed_frame``) the root of their tree
            is a root only because every transform to its parent was refused (naming them by reason).
        ConfigError: a ``variance_sigmas`` that is not a finite number >= 0, an unknown ``order``, a
            ``max_range_m`` or ``max_error_m`` that is not a finite number > 0, or a ``max_reading_voxels`` that is
            not an integer >= 1; ``deconvolve`` asked for (True or settings) with no cone topic.
    """
    kinds = dict(kinds or {})
    has_cone = any(_kind_of(contents, kinds, t) == "cone" for t in contents.ranges)
    if deconvolve == "default":
        # The map's own: an IR-only bag has no sweep to deconvolve, and is mapped as it always was.
        settings = vmap.deconvolve if has_cone else None
    elif deconvolve is True:
        settings = vmap.deconvolve or Deconvolution()  # the whole band's, for a map of no deconvolving preset
    else:
        settings = deconvolve if isinstance(deconvolve, Deconvolution) else None
    deconvolving = _Deconvolving(vmap, settings) if settings is not None else None
    if deconvolving is not None and not has_cone:
        listed = ", ".join(sorted(contents.ranges)) or "none"
        raise ConfigError(f"deconvolve needs a sonar (cone) topic, and every Range topic of the bag is an IR line "
                          f"({listed}); map it without deconvolving, or name a sonar topic")  # fmt: skip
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
    mapper = StreamMapper(vmap, replace(options, fixed_frame=target), tf=tf, live=False, order=order,
                          insert=deconvolving)  # fmt: skip
    for topic in ordered:
        s = contents.ranges[topic]
        mapper.add_ranges(_by_stamp(s) if reorder else s)
    report = mapper.finish()
    if progress is not None:
        progress(sum(len(s) for s in contents.ranges.values()))
    done = {f.name: getattr(report, f.name) for f in fields(report)} | {"bag": contents.path.name,
                                                                         "storage": contents.storage}  # fmt: skip
    counts = None if deconvolving is None else [deconvolving.counts[k] for k in sorted(deconvolving.counts)]
    if settings is not None:
        vmap.deconvolved = settings
    return BagReport(**done, deconvolve=counts, deconvolution=settings)


def recorded_spec(spec: SensorSpec, error_fraction: float = ERROR_FRACTION) -> SensorSpec:
    """The sensor as :func:`map_bag` rebuilds it from the Range messages
    :func:`~rescuemap.io.bags.write.write_readings_bag` writes."""
    f32 = np.float32
    return bag_sensor_spec(spec.kind, float(f32(2 * spec.half_angle_rad)), float(f32(spec.min_range_m)),
                           float(f32(spec.max_range_m)), name=spec.name, error_fraction=error_fraction)  # fmt: skip
