"""Mapping a stream of Range readings and tf, message by message, by ``map-bag``'s rules (:class:`StreamMapper`).

One mapper serves both paths, so that they cannot drift apart: :func:`rescuemap.agent.replay.map_bag` offers each
topic of a bag whole with the whole tf known (``live=False``), a live client (``rescuemap live --connect``, over
:mod:`rescuemap.io.bridge`) offers messages and transforms as they arrive (``live=True``).

The rules, the same on both paths:

* a Range message is checked when it is offered: ``corrupt_message``, ``out_of_order`` (stamped earlier than a
  message already offered on its topic with its frame_id), ``nonfinite_field``, ``unknown_radiation_type``,
  ``bad_range_limits``, ``bad_field_of_view``, ``bad_variance`` (see :data:`SKIP_REASONS`); ULTRASOUND is a cone,
  INFRARED a line, or as the topic's forced kind says;
* its pose is the tf chain from its ``frame_id`` to the fixed frame, interpolated at its header stamp and never
  extrapolated (:class:`~rescuemap.io.bags.tf.TfBuffer`); where the chain has no data it is skipped as
  ``no_transform_at_stamp``;
* it is fused with :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed` (REP 117 values are classified and
  counted there), in the order the mapper releases it.

**Order.** Fusion is order-dependent (log-odds clamping, the dumb mean's rounding). A batch mapper fuses at
:meth:`StreamMapper.finish`, in the order asked: ``"topics"`` (what it was offered, topic after topic: map-bag's
sonar topics first, then IR) or ``"stamp"`` (every topic merged by header stamp, ties in the order offered). A
live mapper fuses in **arrival order**: each sensor in stamp order (a message stamped earlier than one before it
on its topic with its frame_id is ``out_of_order``), topics interleaved as they arrive. A reading waiting for tf
holds back those behind it, so the order never depends on when the transforms come; for a robot whose topics
arrive in stamp order, the live map is map-bag's with ``order="stamp"`` (the tests check it).

**Waiting for tf (live).** A reading is looked up once tf covers its stamp: every dynamic link of its chain has
a sample at or after it (:meth:`~rescuemap.io.bags.tf.TfBuffer.latest_common_time`); later transforms cannot
change that lookup. The wait is bounded: a reading stamped more than ``tf_wait_s`` before the newest reading
offered, or beyond ``max_pending`` readings waiting, is skipped as ``tf_timeout``. When the stream ends
(:meth:`StreamMapper.finish`), a waiting reading whose frame joined the fixed frame's tree is looked up once (so a
reading after the last transform is ``no_transform_at_stamp``, as in map-bag), the others are ``tf_timeout``.
Without a fixed frame, the live mapper takes the root of the first reading's tree once that reading's chain
holds a dynamic link (a chain of static mounts only does not know the robot's pose yet): give one
(``--fixed-frame map``) when the tree may grow upwards later. Transforms older than the oldest waiting reading by
more than ``tf_wait_s`` are forgotten, as tf2's cache forgets (:meth:`~rescuemap.io.bags.tf.TfBuffer.forget_before`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_int, check_positive
from rescuemap.errors import BagError, ConfigError
from rescuemap.io.bags.decode import INFRARED, ULTRASOUND
from rescuemap.io.bags.read import RangeStream
from rescuemap.io.bags.tf import TfBuffer, normalize_frame
from rescuemap.mapping.beams import MAX_READING_VOXELS, TOO_LARGE, beam_model, prepare_beams
from rescuemap.mapping.sensors import SONAR, ReadingStatus, SensorSpec, classify_readings
from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

__all__ = [
    "ERROR_FRACTION",
    "MAX_ERROR_M",
    "MAX_RANGE_M",
    "SKIP_REASONS",
    "VARIANCE_SIGMAS",
    "Insert",
    "MapBagReport",
    "StreamMapper",
    "StreamOptions",
    "TopicReport",
    "bag_sensor_spec",
    "pick_fixed_frame",
]

#: Why a reading was not offered to the map (REP 117 values are counted by the map itself).
SKIP_REASONS = {
    "corrupt_message": "the message bytes could not be decoded",
    "nonfinite_field": "field_of_view, min_range or max_range is NaN or infinite",
    "bad_range_limits": "min_range < 0 or min_range >= max_range",
    "bad_field_of_view": "an ultrasound field_of_view outside (0, 2*pi/3] rad",
    "unknown_radiation_type": "radiation_type is neither ULTRASOUND (0) nor INFRARED (1)",
    "out_of_order": "stamped earlier than a reading already taken from its topic with its frame_id",
    "no_transform_at_stamp": "the tf chain has no data at or around the stamp (tf2 would extrapolate)",
    "bad_variance": "variance is negative, NaN or infinite (0 means unknown; not checked with variance_sigmas 0)",
    "tf_timeout": "live: tf did not cover the stamp within the wait (tf_wait_s, max_pending) or before the end",
    "implausible_error": "the error from the variance, variance_sigmas x sqrt(variance), exceeds max_error_m",
    "implausible_range": "max_range exceeds max_range_m",
    "too_large": "its voxels, estimated from its geometry, exceed max_reading_voxels (nothing was allocated)",
}
#: Error at max range as a fraction of it (thesis Table 10: 0.05 m at 5 m), for sensors read from messages.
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
_STATUS = {int(s): s.name.lower() for s in ReadingStatus} | {TOO_LARGE: "too_large"}
_ALWAYS = int(np.iinfo(np.int64).max)


@dataclass
class TopicReport:
    """What became of one Range topic."""

    topic: str
    kind: str
    frames: list[str]
    messages: int
    offered: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    #: Per reason of :data:`SKIP_REASONS` (and REP 117 status not fused), the first message skipped for it (its
    #: position in the topic).
    first_skipped: dict[str, int] = field(default_factory=dict)
    #: Readings fused with their own error from the message's variance (valid ones: a no-return has no Region I).
    variance_used: int = 0
    #: The readings offered to the map, by REP 117 status (``valid``, ``no_return``, ``invalid``, ...).
    by_status: Counter[str] = field(default_factory=Counter)

    def to_dict(self) -> dict[str, Any]:
        rep117 = {k: v for k, v in self.by_status.items() if k not in ("valid", "no_return") and v}
        return {
            "topic": self.topic,
            "kind": self.kind,
            "frames": self.frames,
            "messages": self.messages,
            "fused": self.by_status["valid"] + self.by_status["no_return"],
            "skipped": {k: v for k, v in self.skipped.items() if v} | rep117,
            "first_skipped": dict(sorted(self.first_skipped.items())),
            "no_return": self.by_status["no_return"],
            "variance_used": self.variance_used,
        }


@dataclass
class MapBagReport:
    """Summary of a mapping (:func:`~rescuemap.agent.replay.map_bag` or a live stream): per topic, and the
    transforms refused. ``bag`` names the source (a bag's file name, a live stream's URL)."""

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
    """The sensor a Range message describes (all values as float32 in the message, given here as floats)."""
    return SensorSpec(
        name=name or "range",
        kind=kind,
        max_range_m=float(max_range),
        max_error_m=error_fraction * float(max_range),
        half_angle_rad=float(field_of_view) / 2 if kind == "cone" else 0.0,
        min_range_m=float(min_range),
        mount_xyz_m=(0.0, 0.0, 0.0),
    )


def pick_fixed_frame(tf: TfBuffer, frames: list[str], fixed_frame: str | None) -> str:
    """The frame of the map: ``fixed_frame`` when given, else the root of the tree holding the sensor ``frames``.

    Raises:
        BagError: no transforms at all, the frames in different trees, or a root that is one only because every
            transform to its parent was refused (naming them by reason).
    """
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


@dataclass(frozen=True)
class StreamOptions:
    """How a :class:`StreamMapper` maps.

    ``kinds`` maps a topic to ``"cone"`` / ``"line"`` (forcing the sensor model whatever radiation_type says) or
    None (by radiation_type). ``error_fraction``: the error at max range as a fraction of it, for readings
    without a variance. ``variance_sigmas``: a message's variance > 0 gives its reading E = K sqrt(variance)
    metres (0 ignores the field). Every reading's memory is bounded: a message whose ``max_range`` exceeds
    ``max_range_m`` is skipped as ``implausible_range``, one whose error from its variance exceeds
    ``max_error_m`` as ``implausible_error``, and one whose voxels (estimated from its geometry before anything
    is allocated) exceed ``max_reading_voxels`` as ``too_large``. Live only: ``tf_wait_s`` seconds of stamp
    time and ``max_pending`` readings bound the wait for tf (see the module's docstring).

    Raises:
        ConfigError: a kind other than cone, line or None; ``error_fraction`` not in [0, 1); ``variance_sigmas``
            not a finite number >= 0; ``tf_wait_s`` not finite and > 0; ``max_pending`` < 1; ``max_range_m`` or
            ``max_error_m`` not a finite number > 0; ``max_reading_voxels`` not an integer >= 1.
    """

    kinds: Mapping[str, str | None] = field(default_factory=dict)
    fixed_frame: str | None = None
    error_fraction: float = ERROR_FRACTION
    variance_sigmas: float = VARIANCE_SIGMAS
    tf_wait_s: float = 2.0
    max_pending: int = 100_000
    max_range_m: float = MAX_RANGE_M
    max_error_m: float = MAX_ERROR_M
    max_reading_voxels: int = MAX_READING_VOXELS

    def __post_init__(self) -> None:
        check_positive("max_range_m", self.max_range_m)
        check_positive("max_error_m", self.max_error_m)
        check_int("max_reading_voxels", self.max_reading_voxels, 1, 2**62)
        bad = {t: k for t, k in self.kinds.items() if k not in ("cone", "line", None)}
        if bad:
            raise ConfigError(f"a topic's kind must be cone, line or None, got {bad}")
        if not (math.isfinite(self.variance_sigmas) and self.variance_sigmas >= 0):
            raise ConfigError(
                f"variance_sigmas must be a finite number >= 0 (0 ignores the variance), got {self.variance_sigmas}"
            )
        if not (0 <= self.error_fraction < 1):
            raise ConfigError(f"error_fraction must lie in [0, 1), got {self.error_fraction}")
        if not (math.isfinite(self.tf_wait_s) and self.tf_wait_s > 0):
            raise ConfigError(f"tf_wait_s must be a finite number of seconds > 0, got {self.tf_wait_s}")
        if self.max_pending < 1:
            raise ConfigError(f"max_pending must be >= 1 reading, got {self.max_pending}")


#: The columns of a reading waiting to be fused: topic and frame (indices into the mapper's lists), stamp (ns),
#: kind (0 cone, 1 line), field of view, min and max range, range, own error (m, NaN: the curve's) and the
#: message's position in its topic.
_COLUMNS: dict[str, type] = {"topic": np.int64, "frame": np.int64, "stamp": np.int64, "kind": np.int64,
                             "fov": np.float64, "rmin": np.float64, "rmax": np.float64, "dist": np.float64,
                             "err": np.float64, "pos": np.int64}  # fmt: skip
_Rows = dict[str, NDArray[Any]]


def _take(rows: _Rows, sel: NDArray[Any]) -> _Rows:
    return {k: v[sel] for k, v in rows.items()}


@dataclass
class _Topic:
    report: TopicReport
    forced: str | None
    radiation: set[int] = field(default_factory=set)
    #: The latest stamp taken from each sensor frame of the topic (a ring driver may publish all its sonars on one).
    max_stamp: dict[str, int] = field(default_factory=dict)


def _kind_label(forced: str | None, radiation: set[int]) -> str:
    if forced:
        return f"{'sonar cone' if forced == 'cone' else 'IR line'} (as asked)"
    kinds = {ULTRASOUND: "sonar cone (ULTRASOUND)", INFRARED: "IR line (INFRARED)"}
    seen = sorted({kinds.get(r, "unknown radiation_type") for r in radiation})
    return " + ".join(seen) or "no messages"


class Insert(Protocol):
    """How a mapper's readings reach the map: :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`'s
    arguments, and each reading's header stamp ``stamps_ns`` (n,) int ns (a live session stamps what it streams
    with them). The default is the map's own ``insert_mixed``."""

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
    ) -> InsertStats: ...


class StreamMapper:
    """Fuses Range readings into ``vmap`` as they are offered (:meth:`add_ranges`), at the poses of ``tf`` (a
    batch's whole buffer, or one that :meth:`add_transforms` fills live); :meth:`finish` ends the stream and
    :meth:`report` says what was fused and skipped, and why. See the module's docstring for the rules.
    ``insert``, if given, fuses instead of ``vmap.insert_mixed`` (into ``vmap``: a live session's, which streams
    what changed).

    Raises:
        ConfigError: ``order`` other than ``"topics"`` or ``"stamp"``, or ``order="stamp"`` live (arrival order).
    """

    def __init__(
        self,
        vmap: VoxelMap,
        options: StreamOptions | None = None,
        *,
        tf: TfBuffer | None = None,
        live: bool = True,
        order: Literal["topics", "stamp"] = "topics",
        insert: Insert | None = None,
    ) -> None:
        if order not in ("topics", "stamp"):
            raise ConfigError(f"order must be 'topics' or 'stamp', got {order!r}")
        if live and order != "topics":
            raise ConfigError("a live stream is fused in arrival order: order='stamp' is for a whole bag")
        self.vmap = vmap
        self.insert = insert
        self.options = options or StreamOptions()
        self.tf = tf if tf is not None else TfBuffer()
        self.live = live
        self.order = order
        self.fixed_frame = normalize_frame(self.options.fixed_frame) if self.options.fixed_frame else None
        self._topics: dict[str, _Topic] = {}
        self._frames: dict[str, int] = {}
        self._frame_names: list[str] = []
        self._forget_at = 4096
        self._rows: _Rows = {k: np.zeros(0, dtype=t) for k, t in _COLUMNS.items()}
        self._chunks: list[_Rows] = []  # offered since the last release: joined once, not on every offer
        self._newest: int | None = None
        self._finished = False

    # -- input ----------------------------------------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Readings waiting for tf (live) or for :meth:`finish` (batch)."""
        return int(self._rows["stamp"].size) + sum(int(c["stamp"].size) for c in self._chunks)

    def add_transforms(
        self,
        parent: str,
        child: str,
        stamps_ns: NDArray[np.int64],
        values: NDArray[np.float64],
        *,
        static: bool,
    ) -> int:
        """Add samples of ``child -> parent`` (stamps (n,) ns, values (n, 7): translation m, quaternion xyzw) to
        the tf buffer (its rules: :meth:`TfBuffer.add`); returns how many were accepted. Live, :meth:`flush`
        then fuses the readings they release.

        Raises:
            ArrayError: the arrays have other shapes, or their lengths differ.
        """
        return self.tf.add(parent, child, stamps_ns, values[:, :3], values[:, 3:], static=static)

    def add_ranges(self, s: RangeStream) -> None:
        """Offer Range messages of one topic (columns, in arrival order): checked now, fused when released
        (live by :meth:`flush`, batch by :meth:`finish`).

        Raises:
            ConfigError: the stream has finished.
        """
        if self._finished:
            raise ConfigError("the stream has finished: no more readings can be offered")
        st = self._topics.get(s.topic)
        if st is None:
            forced = self.options.kinds.get(s.topic)
            st = self._topics[s.topic] = _Topic(TopicReport(s.topic, "", [], 0), forced)
        rep = st.report
        base = rep.messages
        rep.messages += len(s) + s.corrupt
        rep.frames.extend(f for f in s.frame_ids if f not in rep.frames)
        st.radiation.update(np.unique(s.radiation_type).tolist())
        rep.kind = _kind_label(st.forced, st.radiation)
        if s.corrupt:
            rep.skipped["corrupt_message"] += s.corrupt
            # The first position that ``index`` skips is the first corrupt message.
            gaps = np.flatnonzero(s.index != np.arange(s.index.size))
            rep.first_skipped.setdefault("corrupt_message", base + (int(gaps[0]) if gaps.size else s.index.size))
        n = len(s)
        if n == 0:
            return
        rows = self._check(st, s, base)
        self._chunks.append(rows)
        newest = int(s.stamp_ns.max())
        self._newest = newest if self._newest is None else max(self._newest, newest)

    def _check(self, st: _Topic, s: RangeStream, base: int) -> _Rows:
        """The usable readings of ``s`` as rows to queue; the others counted by reason."""
        rep, opts, n = st.report, self.options, len(s)
        stamp = s.stamp_ns
        index = s.index + base
        use = np.ones(n, dtype=bool)

        def skip(reason: str, bad: NDArray[np.bool_]) -> None:
            hit = use & bad
            if hit.any():
                rep.skipped[reason] += int(np.count_nonzero(hit))
                rep.first_skipped.setdefault(reason, int(index[hit].min()))
            use[hit] = False

        # In order per sensor, not per topic: a ring driver that fires its sonars interleaved and publishes each
        # cycle on one topic in the sonars' order is in order sensor by sensor (3 readings in 8 were lost).
        late = np.zeros(n, dtype=bool)
        for k, fid in enumerate(s.frame_ids):
            mine = np.flatnonzero(s.frame_index == k)
            if mine.size == 0:
                continue
            at = stamp[mine]
            before = np.maximum.accumulate(np.concatenate([[st.max_stamp.get(fid, at[0])], at]))[:-1]
            late[mine] = at < before
            st.max_stamp[fid] = int(max(before[-1], at[-1]))
        skip("out_of_order", late)
        fov, rmin, rmax, rad = s.field_of_view, s.min_range, s.max_range, s.radiation_type
        finite = np.isfinite(fov) & np.isfinite(rmin) & np.isfinite(rmax)
        kind = np.where(rad == INFRARED, 1, np.where(rad == ULTRASOUND, 0, -1))
        if st.forced:
            kind = np.full(n, 0 if st.forced == "cone" else 1)
        limits = (rmin >= 0) & (rmin < rmax)
        cone_ok = (fov / 2 >= 1e-6) & (fov / 2 <= math.pi / 3)
        skip("nonfinite_field", ~finite)
        skip("unknown_radiation_type", finite & (kind < 0))
        skip("bad_range_limits", finite & (kind >= 0) & ~limits)
        skip("bad_field_of_view", finite & (kind == 0) & limits & ~cone_ok)
        skip("implausible_range", ~(rmax <= opts.max_range_m))
        err = np.full(n, np.nan)
        if opts.variance_sigmas > 0:
            v = s.variance
            skip("bad_variance", ~(np.isfinite(v) & (v >= 0)))
            own = use & (v > 0)
            err[own] = opts.variance_sigmas * np.sqrt(v[own])
            skip("implausible_error", err > opts.max_error_m)
        for f in s.frame_ids:
            if f not in self._frames:
                self._frames[f] = len(self._frame_names)
                self._frame_names.append(f)
        frame_ids = np.asarray([self._frames[f] for f in s.frame_ids], dtype=np.int64)
        topic = list(self._topics).index(s.topic)
        rows = {"topic": np.full(n, topic), "frame": frame_ids[s.frame_index] if n else s.frame_index,
                "stamp": stamp, "kind": kind, "fov": fov, "rmin": rmin, "rmax": rmax, "dist": s.range,
                "err": err, "pos": index}  # fmt: skip
        return _take(rows, use)

    # -- release ------------------------------------------------------------------------------------------

    def flush(self) -> None:
        """Live: fuse the waiting readings that tf now covers (or that waited too long), in arrival order, up to
        the first that must still wait. A client calls this after each burst of messages.

        Raises:
            BagError: a malformed tf tree, or (no fixed frame given) as :func:`pick_fixed_frame`.
        """
        if self.live:
            self._release(final=False)

    def finish(self) -> MapBagReport:
        """End the stream: fuse (batch) or resolve (live) every reading still waiting; returns :meth:`report`.

        Raises:
            BagError: a malformed tf tree, or (live, no fixed frame given) as :func:`pick_fixed_frame`.
        """
        if self.live:
            self._release(final=True)
        elif self.pending:
            rows = self._pop(self.pending)
            if self.order == "stamp":
                rows = _take(rows, np.argsort(rows["stamp"], kind="stable"))
            self._fuse(rows)
        self._finished = True
        return self.report()

    def _pop(self, k: int) -> _Rows:
        q = self._queue
        head = {key: v[:k] for key, v in q.items()}
        self._rows = {key: v[k:] for key, v in q.items()}
        return head

    @property
    def _queue(self) -> _Rows:
        """The waiting readings, in the order offered."""
        if self._chunks:
            self._rows = {k: np.concatenate([self._rows[k]] + [c[k] for c in self._chunks]) for k in _COLUMNS}
            self._chunks = []
        return self._rows

    def _frame_name(self, idx: int) -> str:
        return self._frame_names[idx]

    def _choose_fixed_frame(self, frame: str) -> None:
        """Live, no fixed frame given: the root of ``frame``'s tree, once its chain holds a dynamic link."""
        if frame not in self.tf:
            return
        root = self.tf.root_of(frame)
        if self.tf.latest_common_time(root, frame) != _ALWAYS:
            self.fixed_frame = pick_fixed_frame(self.tf, [frame], None)

    def _release(self, *, final: bool) -> None:
        """Live: fuse the waiting readings, in arrival order, up to the first one that must still wait."""
        q = self._queue
        n = q["stamp"].size
        if n == 0:
            return
        if self.fixed_frame is None:
            self._choose_fixed_frame(self._frame_name(int(q["frame"][0])))
        covered = np.zeros(n, dtype=bool)
        joined = np.zeros(n, dtype=bool)
        if self.fixed_frame is not None:
            for f in np.unique(q["frame"]).tolist():
                latest = self.tf.latest_common_time(self.fixed_frame, self._frame_name(f))
                if latest is not None:
                    sel = q["frame"] == f
                    joined |= sel
                    covered[sel] = q["stamp"][sel] <= latest
        if final:
            resolved = np.ones(n, dtype=bool)
        else:
            assert self._newest is not None  # readings are queued with their stamps
            old = q["stamp"] < self._newest - round(self.options.tf_wait_s * 1e9)
            resolved = covered | old | (np.arange(n) < n - self.options.max_pending)
        k = n if resolved.all() else int(np.argmin(resolved))
        if k == 0:
            return
        rows = self._pop(k)
        look = covered[:k] | (joined[:k] if final else False)
        self._skip(_take(rows, ~look), "tf_timeout")
        self._fuse(_take(rows, look))
        if self.tf.samples > self._forget_at:  # now and then: each forgetting makes the next lookup rebuild
            oldest = int(self._queue["stamp"].min()) if self.pending else int(rows["stamp"].max())
            self.tf.forget_before(oldest - round(self.options.tf_wait_s * 1e9))
            self._forget_at = max(4096, 2 * self.tf.samples)

    def _skip(self, rows: _Rows, reason: str) -> None:
        topics = list(self._topics.values())
        for t in np.unique(rows["topic"]).tolist():
            sel = rows["topic"] == t
            rep = topics[t].report
            rep.skipped[reason] += int(np.count_nonzero(sel))
            rep.first_skipped.setdefault(reason, int(rows["pos"][sel].min()))

    def _fuse(self, rows: _Rows) -> None:
        """Look the poses of ``rows`` up and fuse those found, in order, in one call."""
        n = rows["stamp"].size
        if n == 0:
            return
        if self.fixed_frame is None:  # batch mappers are given theirs; live ones choose before the first lookup
            raise BagError("no fixed frame: the readings' poses are unknown")
        poses = np.empty((n, 4, 4))
        found = np.zeros(n, dtype=bool)
        for f in np.unique(rows["frame"]).tolist():
            sel = np.flatnonzero(rows["frame"] == f)
            poses[sel], found[sel] = self.tf.lookup(self.fixed_frame, self._frame_name(f), rows["stamp"][sel])
        self._skip(_take(rows, ~found), "no_transform_at_stamp")
        rows = _take(rows, found)
        poses = poses[found]
        if rows["stamp"].size == 0:
            return
        # One sensor per distinct description (kind, cone angle, limits, frame), as the message gives it.
        fov_cone = np.where(rows["kind"] == 0, rows["fov"], 0.0)
        described = np.stack([rows["kind"], fov_cone, rows["rmin"], rows["rmax"], rows["frame"]], axis=1)
        _, first, which = np.unique(described, axis=0, return_index=True, return_inverse=True)
        which = which.reshape(-1)
        specs = [bag_sensor_spec("cone" if rows["kind"][i] == 0 else "line", rows["fov"][i], rows["rmin"][i],
                                 rows["rmax"][i], name=self._frame_name(int(rows["frame"][i])),
                                 error_fraction=self.options.error_fraction) for i in first.tolist()]  # fmt: skip
        err = rows["err"]
        own = ~np.isnan(err)
        own_err = err if own.any() else None
        limit = self.options.max_reading_voxels
        if self.insert is None:
            stats = self.vmap.insert_mixed(specs, which, poses, rows["dist"], error_m=own_err,
                                           max_reading_voxels=limit)  # fmt: skip
        else:
            stats = self.insert(specs, which, poses, rows["dist"], error_m=own_err, max_reading_voxels=limit,
                                stamps_ns=rows["stamp"])  # fmt: skip
        if stats.by_status.get("too_large", 0):
            # Rare: which readings the map refused is asked again of the one preparation the map used.
            vm = self.vmap
            model = beam_model(specs, vm.resolution_m, models=vm.sensor_models(specs), binary=vm.fusion.binary,
                               cone_error_scale=vm.fusion.cone_error_scale)  # fmt: skip
            _, status = prepare_beams(specs, model, which, poses, rows["dist"], error_m=own_err,
                                      max_reading_voxels=limit)  # fmt: skip
        else:
            status = np.empty(which.size, np.int8)
            for k, spec in enumerate(specs):
                sel = which == k
                status[sel] = classify_readings(rows["dist"][sel], spec)
        valid = status == ReadingStatus.VALID
        fused = valid | (status == ReadingStatus.NO_RETURN)
        topics = list(self._topics.values())
        for t in np.unique(rows["topic"]).tolist():
            sel = rows["topic"] == t
            rep = topics[t].report
            counts = np.bincount(status[sel], minlength=len(_STATUS))
            rep.by_status.update({_STATUS[c]: int(v) for c, v in enumerate(counts.tolist()) if v})
            rep.offered += int(np.count_nonzero(sel))
            # Only a fused reading used its variance: one skipped here (too_large, REP 117) used nothing.
            rep.variance_used += int(np.count_nonzero(sel & valid & own))
            for c in np.unique(status[sel & ~fused]).tolist():  # named as every other skip: its first message
                rep.first_skipped.setdefault(_STATUS[c], int(rows["pos"][sel & (status == c)].min()))

    # -- output -------------------------------------------------------------------------------------------

    def report(self, source: str = "", storage: str = "") -> MapBagReport:
        """What was fused and skipped so far, per topic in the order first offered, and the transforms refused."""
        tf = self.tf
        return MapBagReport(
            source,
            storage,
            self.fixed_frame or "",
            [t.report for t in self._topics.values()],
            {k: v for k, v in tf.rejected.items() if v},
            tf.repeated,
            tf.renormalized,
            self.options.variance_sigmas,
            {
                "max_range_m": self.options.max_range_m,
                "max_error_m": self.options.max_error_m,
                "max_reading_voxels": self.options.max_reading_voxels,
            },
        )
