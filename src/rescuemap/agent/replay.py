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

Order of fusion (it matters for the dumb and log-odds methods): the sonar topics first, then the IR topics,
each group by topic name, each topic in the order of its header stamps. A reading stamped earlier than one
already taken from its topic is skipped as ``out_of_order`` (or, with ``reorder=True``, the topic is sorted by
stamp first).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_int, check_positive
from rescuemap.errors import BagError, ConfigError
from rescuemap.io.bags.decode import INFRARED, ULTRASOUND
from rescuemap.io.bags.read import BagContents, RangeStream
from rescuemap.io.bags.tf import TfBuffer, normalize_frame
from rescuemap.mapping.beams import MAX_READING_VOXELS
from rescuemap.mapping.sensors import SONAR, ReadingStatus, SensorSpec, classify_readings
from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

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

#: Why a reading was not offered to the map (REP 117 values are counted by the map itself).
SKIP_REASONS = {
    "corrupt_message": "the message bytes could not be decoded",
    "nonfinite_field": "field_of_view, min_range or max_range is NaN or infinite",
    "bad_range_limits": "min_range < 0 or min_range >= max_range",
    "bad_field_of_view": "an ultrasound field_of_view outside (0, 2*pi/3] rad",
    "unknown_radiation_type": "radiation_type is neither ULTRASOUND (0) nor INFRARED (1)",
    "out_of_order": "stamped earlier than a reading already taken from its topic",
    "no_transform_at_stamp": "the tf chain has no data at or around the stamp (tf2 would extrapolate)",
    "bad_variance": "variance is negative, NaN or infinite (0 means unknown; not checked with variance_sigmas 0)",
    "implausible_error": "the error from the variance, variance_sigmas x sqrt(variance), exceeds max_error_m",
    "implausible_range": "max_range exceeds max_range_m",
    "too_large": "its voxels, estimated from its geometry, exceed max_reading_voxels (nothing was allocated)",
}
#: Error at max range as a fraction of it (thesis Table 10: 0.05 m at 5 m), for sensors read from bags.
ERROR_FRACTION = SONAR.max_error_m / SONAR.max_range_m
#: Project default: a message's variance (m^2) gives Region I the half width E = 2 sqrt(variance), the ~95 %
#: band of a Gaussian error (the thesis's sensors gave no variance; its E(d) is a bound, not a deviation).
VARIANCE_SIGMAS = 2.0
#: Project default: a Range message whose max_range exceeds 50 m is skipped (sonars and IR rangers reach 10 m or
#: so, single-beam lidars 40 m); a larger one would be a cone of more voxels than any reading should take.
MAX_RANGE_M = 50.0
#: Project default: a reading whose error from its variance exceeds 1 m (sigma 0.5 m at 2 sigmas) is skipped: a
#: sensor that unsure says nothing a map can use.
MAX_ERROR_M = 1.0


@dataclass
class TopicReport:
    """What became of one Range topic."""

    topic: str
    kind: str
    frames: list[str]
    messages: int
    offered: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    #: Per reason of :data:`SKIP_REASONS`, the first message skipped for it (its position in the topic).
    first_skipped: dict[str, int] = field(default_factory=dict)
    #: Readings fused with their own error from the message's variance (valid ones: a no-return has no Region I).
    variance_used: int = 0
    stats: InsertStats = field(default_factory=InsertStats)

    def to_dict(self) -> dict[str, Any]:
        rep117 = {k: v for k, v in self.stats.by_status.items() if k not in ("valid", "no_return") and v}
        return {
            "topic": self.topic,
            "kind": self.kind,
            "frames": self.frames,
            "messages": self.messages,
            "fused": self.stats.by_status["valid"] + self.stats.by_status["no_return"],
            "skipped": {k: v for k, v in self.skipped.items() if v} | rep117,
            "first_skipped": dict(sorted(self.first_skipped.items())),
            "no_return": self.stats.by_status["no_return"],
            "variance_used": self.variance_used,
        }


@dataclass
class MapBagReport:
    """Summary of :func:`map_bag`: per topic, and the transforms refused."""

    bag: str
    storage: str
    fixed_frame: str
    topics: list[TopicReport]
    tf_rejected: dict[str, int]
    tf_repeated: int
    tf_renormalized: int
    variance_sigmas: float = 0.0
    #: The limits a reading was held to (``max_range_m``, ``max_error_m``, ``max_reading_voxels``).
    limits: dict[str, float] = field(default_factory=dict)

    @property
    def fused(self) -> int:
        return sum(t.to_dict()["fused"] for t in self.topics)

    @property
    def skipped(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for t in self.topics:
            total.update(t.to_dict()["skipped"])
        return dict(sorted(total.items()))

    @property
    def messages(self) -> int:
        return sum(t.messages for t in self.topics)

    @property
    def variance_used(self) -> int:
        """Readings fused with E = variance_sigmas x sqrt(variance) instead of the error curve."""
        return sum(t.variance_used for t in self.topics)

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag": self.bag,
            "storage": self.storage,
            "fixed_frame": self.fixed_frame,
            "messages": self.messages,
            "fused": self.fused,
            "skipped": self.skipped,
            "topics": [t.to_dict() for t in self.topics],
            "tf_rejected": {k: v for k, v in self.tf_rejected.items() if v},
            "tf_repeated": self.tf_repeated,
            "tf_renormalized": self.tf_renormalized,
            "variance_sigmas": self.variance_sigmas,
            "variance_used": self.variance_used,
            "limits": dict(self.limits),
        }


def bag_sensor_spec(
    kind: Literal["cone", "line"],
    field_of_view: float,
    min_range: float,
    max_range: float,
    *,
    name: str,
    error_fraction: float = ERROR_FRACTION,
) -> SensorSpec:
    """The sensor a Range message describes (all values as float32 in the bag, given here as floats)."""
    return SensorSpec(
        name=name or "range",
        kind=kind,
        max_range_m=float(max_range),
        max_error_m=error_fraction * float(max_range),
        half_angle_rad=float(field_of_view) / 2 if kind == "cone" else 0.0,
        min_range_m=float(min_range),
        mount_xyz_m=(0.0, 0.0, 0.0),
    )


def _pick_fixed_frame(tf: TfBuffer, frames: list[str], fixed_frame: str | None) -> str:
    if fixed_frame:
        return normalize_frame(fixed_frame)
    if not tf.frames:
        refused = "; ".join(filter(None, (tf.refusals_above(f) for f in frames)))
        refused = f"; refused: {refused}" if refused else ""
        raise BagError("the bag has no transforms on /tf or /tf_static: the sensor poses are unknown "
                       f"(sensor frames: {', '.join(frames)}){refused}")  # fmt: skip
    roots = {tf.root_of(f, " (the sensor frame)") for f in frames}
    if len(roots) > 1:
        raise BagError(f"the sensor frames lie in different tf trees (roots {', '.join(sorted(roots))}); "
                       "choose one with --fixed-frame")  # fmt: skip
    root = roots.pop()
    # A root that is only a root because its transforms to the fixed frame were refused would map every reading
    # in the robot's frame, as if it stood still: refuse instead, naming what was refused.
    refused = tf.refusals_above(root)
    if refused:
        raise BagError(f"every transform above {root!r} was refused, so the readings lost their chain to the fixed "
                       f"frame: {refused}; give --fixed-frame {root} to map in {root!r} deliberately")  # fmt: skip
    return root


def _topic_order(contents: BagContents, kinds: dict[str, str | None]) -> list[tuple[str, str | None]]:
    def kind_of(topic: str) -> str:
        forced = kinds.get(topic)
        if forced:
            return forced
        rad = contents.ranges[topic].radiation_type
        return "line" if rad.size and np.all(rad == INFRARED) else "cone"

    return sorted(((t, kinds.get(t)) for t in contents.ranges), key=lambda x: (kind_of(x[0]) != "cone", x[0]))


def _kind_label(forced: str | None, rad: NDArray[np.int64]) -> str:
    if forced:
        return f"{'sonar cone' if forced == 'cone' else 'IR line'} (as asked)"
    kinds = {ULTRASOUND: "sonar cone (ULTRASOUND)", INFRARED: "IR line (INFRARED)"}
    seen = sorted({kinds.get(int(r), "unknown radiation_type") for r in np.unique(rad)})
    return " + ".join(seen) or "no messages"


def _runs(*cols: NDArray[Any]) -> Iterator[tuple[int, int]]:
    """(start, stop) of the runs of equal rows over the given (n,) columns."""
    n = cols[0].size
    if n == 0:
        return
    change = np.zeros(n, dtype=bool)
    change[0] = True
    for c in cols:
        change[1:] |= c[1:] != c[:-1]
    starts = np.flatnonzero(change)
    stops = np.append(starts[1:], n)
    yield from zip(starts.tolist(), stops.tolist(), strict=True)


def map_bag(
    contents: BagContents,
    vmap: VoxelMap,
    *,
    kinds: dict[str, str | None] | None = None,
    fixed_frame: str | None = None,
    error_fraction: float = ERROR_FRACTION,
    variance_sigmas: float = VARIANCE_SIGMAS,
    reorder: bool = False,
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
    the field.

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
        ConfigError: a ``variance_sigmas`` that is not a finite number >= 0, a ``max_range_m`` or ``max_error_m``
            that is not a finite number > 0, or a ``max_reading_voxels`` that is not an integer >= 1.
    """
    if not (math.isfinite(variance_sigmas) and variance_sigmas >= 0):
        raise ConfigError(
            f"variance_sigmas must be a finite number >= 0 (0 ignores the variance), got {variance_sigmas}"
        )
    limits = {
        "max_range_m": check_positive("max_range_m", max_range_m),
        "max_error_m": check_positive("max_error_m", max_error_m),
        "max_reading_voxels": check_int("max_reading_voxels", max_reading_voxels, 1, 2**62),
    }
    kinds = dict(kinds or {})
    frames = sorted({f for s in contents.ranges.values() for f in s.frame_ids})
    tf = contents.tf
    target = _pick_fixed_frame(tf, frames, fixed_frame) if frames else normalize_frame(fixed_frame or "world")
    ordered = _topic_order(contents, kinds)
    # Check every chain first: nothing is fused from a bag that cannot be mapped whole.
    for topic, _ in ordered:
        for fid in contents.ranges[topic].frame_ids:
            tf.lookup(target, fid, np.zeros(0, dtype=np.int64))
    opts = _Options(tf, target, error_fraction, variance_sigmas, reorder, progress, limits)
    reports = [_map_topic(contents.ranges[topic], forced, vmap, opts) for topic, forced in ordered]
    return MapBagReport(
        contents.path.name,
        contents.storage,
        target,
        reports,
        {k: v for k, v in tf.rejected.items() if v},
        tf.repeated,
        tf.renormalized,
        variance_sigmas,
        limits,
    )


@dataclass(frozen=True)
class _Options:
    """What :func:`map_bag` was asked, for each topic."""

    tf: TfBuffer
    target: str
    error_fraction: float
    variance_sigmas: float
    reorder: bool
    progress: Callable[[int], None] | None
    limits: dict[str, Any]


def _map_topic(s: RangeStream, forced: str | None, vmap: VoxelMap, opts: _Options) -> TopicReport:
    """Fuse one topic's usable readings, in stamp order, one call per run of the same sensor description."""
    rep = TopicReport(s.topic, _kind_label(forced, s.radiation_type), list(s.frame_ids), len(s) + s.corrupt)
    rep.skipped["corrupt_message"] += s.corrupt
    if s.corrupt:  # the first position that ``index`` skips is the first corrupt message
        gaps = np.flatnonzero(s.index != np.arange(s.index.size))
        rep.first_skipped["corrupt_message"] = int(gaps[0]) if gaps.size else int(s.index.size)
    n = len(s)
    if n == 0:
        return rep
    order = np.argsort(s.stamp_ns, kind="stable") if opts.reorder else np.arange(n)
    stamp = s.stamp_ns[order]
    index = s.index[order]
    use = np.ones(n, dtype=bool)

    def skip(reason: str, bad: NDArray[np.bool_]) -> None:
        hit = use & bad
        if hit.any():
            rep.skipped[reason] += int(np.count_nonzero(hit))
            rep.first_skipped.setdefault(reason, int(index[hit].min()))
        use[hit] = False

    if not opts.reorder:
        late = np.zeros(n, dtype=bool)
        late[1:] = stamp[1:] < np.maximum.accumulate(stamp)[:-1]
        skip("out_of_order", late)
    fov, rmin, rmax = s.field_of_view[order], s.min_range[order], s.max_range[order]
    rad = s.radiation_type[order]
    finite = np.isfinite(fov) & np.isfinite(rmin) & np.isfinite(rmax)
    kind_code = np.where(rad == INFRARED, 1, np.where(rad == ULTRASOUND, 0, -1))
    if forced:
        kind_code = np.full(n, 0 if forced == "cone" else 1)
    limits = (rmin >= 0) & (rmin < rmax)
    cone_ok = (fov / 2 >= 1e-6) & (fov / 2 <= math.pi / 3)
    skip("nonfinite_field", ~finite)
    skip("unknown_radiation_type", finite & (kind_code < 0))
    skip("bad_range_limits", finite & (kind_code >= 0) & ~limits)
    skip("bad_field_of_view", finite & (kind_code == 0) & limits & ~cone_ok)
    skip("implausible_range", ~(rmax <= opts.limits["max_range_m"]))
    variance = s.variance[order]
    own_error = None
    if opts.variance_sigmas > 0:
        skip("bad_variance", ~(np.isfinite(variance) & (variance >= 0)))
        if np.any(use & (variance > 0)):
            own_error = opts.variance_sigmas * np.sqrt(np.where(use & (variance > 0), variance, np.nan))
            skip("implausible_error", own_error > opts.limits["max_error_m"])
    fidx = s.frame_index[order]
    poses = np.empty((n, 4, 4))
    for k, fid in enumerate(s.frame_ids):
        sel = np.flatnonzero(use & (fidx == k))
        T, ok = opts.tf.lookup(opts.target, fid, stamp[sel])
        poses[sel] = T
        missing = np.zeros(n, dtype=bool)
        missing[sel[~ok]] = True
        skip("no_transform_at_stamp", missing)
    idx = np.flatnonzero(use)
    dist = s.range[order]
    fov_cone = np.where(kind_code == 0, fov, 0.0)
    for a, b in _runs(kind_code[idx], fov_cone[idx], rmin[idx], rmax[idx], fidx[idx]):
        sel = idx[a:b]
        i0 = sel[0]
        spec = bag_sensor_spec("cone" if kind_code[i0] == 0 else "line", fov[i0], rmin[i0], rmax[i0],
                               name=s.frame_ids[fidx[i0]], error_fraction=opts.error_fraction)  # fmt: skip
        err = None if own_error is None else own_error[sel]
        if err is not None and np.all(np.isnan(err)):
            err = None  # the sensor's curve for every reading: the map's plain path
        rep.stats.add(vmap.insert_readings(spec, poses[sel], dist[sel], error_m=err,
                                           max_reading_voxels=opts.limits["max_reading_voxels"]))  # fmt: skip
        if err is not None:  # a no-return reading has no Region I: its variance was not used
            valid = classify_readings(dist[sel], spec) == ReadingStatus.VALID
            rep.variance_used += int(np.count_nonzero(valid & ~np.isnan(err)))
        rep.offered += sel.size
        if opts.progress is not None:
            opts.progress(int(sel.size))
    if opts.progress is not None:
        opts.progress(n - rep.offered)
    return rep


def recorded_spec(spec: SensorSpec, error_fraction: float = ERROR_FRACTION) -> SensorSpec:
    """The sensor as :func:`map_bag` rebuilds it from the Range messages
    :func:`~rescuemap.io.bags.write.write_readings_bag` writes."""
    f32 = np.float32
    return bag_sensor_spec(spec.kind, float(f32(2 * spec.half_angle_rad)), float(f32(spec.min_range_m)),
                           float(f32(spec.max_range_m)), name=spec.name, error_fraction=error_fraction)  # fmt: skip
