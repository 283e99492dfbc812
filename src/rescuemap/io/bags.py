"""ROS bags in and out, with no ROS installation (PyPI ``rosbags``): Range readings and tf, mapped or recorded.

Reading (:func:`read_bag`): ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or MCAP storage) through
``rosbags.highlevel.AnyReader``, which rebuilds the message types from the definitions stored in the bag (so a
Humble ``sensor_msgs/Range`` and a Jazzy one with ``variance`` both read). Every ``sensor_msgs/Range`` topic is
collected as columns (:class:`RangeStream`), and ``/tf`` and ``/tf_static`` fill a :class:`TfBuffer`.

Mapping (:func:`map_bag`): each Range reading becomes a reading of a :class:`~rescuemap.sensors.SensorSpec`
built from the message itself: ``ULTRASOUND`` a cone of half angle ``field_of_view / 2``, ``INFRARED`` a line,
min and max range from the message, the error curve the thesis's (1 % of the distance: 0.05 m at 5 m, project
default for sensors whose messages carry no error). The sensor pose is the tf chain from the message's
``frame_id`` (the sensor looks along its +x) to the fixed frame, interpolated at the message's header stamp.
REP 117 values (NaN invalid, +Inf no return, -Inf too close, outside [min, max] discarded) are classified and
counted by :meth:`~rescuemap.voxelmap.VoxelMap.insert_readings`. Readings that cannot be used are counted by
reason in :class:`MapBagReport` (see :data:`SKIP_REASONS`).

Order of fusion (it matters for the dumb and log-odds methods): the sonar topics first, then the IR topics,
each group by topic name, each topic in the order of its header stamps. A reading stamped earlier than one
already taken from its topic is skipped as ``out_of_order`` (or, with ``reorder=True``, the topic is sorted by
stamp first).

Writing (:func:`write_readings_bag`): what the robot saw, as a ROS 2 bag (or ROS 1) of the same messages:
``sensor_msgs/Range`` on one topic per sensor, the base pose and the PTZ joints on ``/tf`` at each reading's
stamp, the sensor mounts on ``/tf_static``. Bags are written into a temporary name beside the target and renamed
when complete, so a failed write leaves nothing behind. Range values are float32 in ROS: a bag holds the
readings rounded to float32 (:func:`as_recorded` gives the same rounding for comparisons).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numba as nb
import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import BagError, ConfigError
from rescuemap.frames import PtzGeometry
from rescuemap.readings import ReadingBatch
from rescuemap.sensors import IR, SONAR, SensorSpec
from rescuemap.voxelmap import InsertStats, VoxelMap

from .tfbuffer import TfBuffer, matrices_to_quaternions, normalize_frame

__all__ = [
    "INFRARED",
    "SKIP_REASONS",
    "ULTRASOUND",
    "BagContents",
    "BagWriter",
    "MapBagReport",
    "RangeStream",
    "as_recorded",
    "bag_sensor_spec",
    "map_bag",
    "open_bag",
    "read_bag",
    "recorded_spec",
    "write_readings_bag",
]

#: ``sensor_msgs/Range.radiation_type`` values.
ULTRASOUND, INFRARED = 0, 1
RANGE_TYPE = "sensor_msgs/msg/Range"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
#: Why a reading was not offered to the map (REP 117 values are counted by the map itself).
SKIP_REASONS = {
    "corrupt_message": "the message bytes could not be decoded",
    "nonfinite_field": "field_of_view, min_range or max_range is NaN or infinite",
    "bad_range_limits": "min_range < 0 or min_range >= max_range",
    "bad_field_of_view": "an ultrasound field_of_view outside (0, 2*pi/3] rad",
    "unknown_radiation_type": "radiation_type is neither ULTRASOUND (0) nor INFRARED (1)",
    "out_of_order": "stamped earlier than a reading already taken from its topic",
    "no_transform_at_stamp": "the tf chain has no data at or around the stamp (tf2 would extrapolate)",
}
#: Error at max range as a fraction of it (thesis Table 10: 0.05 m at 5 m), for sensors read from bags.
ERROR_FRACTION = SONAR.max_error_m / SONAR.max_range_m
Storage = Literal["sqlite3", "mcap", "ros1"]
_F64 = NDArray[np.float64]


# ------------------------------------------------------------------------------------------------ reading


@dataclass
class RangeStream:
    """The Range messages of one topic, as columns in bag order (n,).

    ``frame_index`` points into ``frame_ids``; angles in radians, distances in metres (float32 in the bag).
    """

    topic: str
    stamp_ns: NDArray[np.int64]
    frame_index: NDArray[np.int64]
    frame_ids: list[str]
    radiation_type: NDArray[np.int64]
    field_of_view: _F64
    min_range: _F64
    max_range: _F64
    range: _F64
    corrupt: int = 0

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


@dataclass
class BagContents:
    """What :func:`read_bag` found: the Range topics, the tf buffer, and how the bag is stored."""

    path: Path
    storage: str
    ranges: dict[str, RangeStream]
    tf: TfBuffer
    tf_messages: int
    topics: dict[str, str]

    @property
    def range_topics(self) -> list[str]:
        return sorted(self.ranges)


class _Columns:
    """The raw Range messages of one topic, decoded at the end in one vectorised pass (:func:`_decode_ranges`)."""

    def __init__(self) -> None:
        self.raws: list[bytes | memoryview] = []

    def freeze(self, topic: str, layout: str | None, deserialize: Callable[[bytes | memoryview], Any]) -> RangeStream:
        n = len(self.raws)
        stamp = np.zeros(n, np.int64)
        rad = np.zeros(n, np.int64)
        vals = np.zeros((n, 4))
        frames = [""] * n
        ok = np.zeros(n, dtype=bool)
        if layout is not None and n:
            ok, stamp, rad, vals, frames = _decode_ranges(self.raws, ros1=layout == "ros1")
        for i in np.flatnonzero(~ok).tolist():
            try:
                msg = deserialize(self.raws[i])
                h = msg.header
                stamp[i] = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
                rad[i] = msg.radiation_type
                vals[i] = (msg.field_of_view, msg.min_range, msg.max_range, msg.range)
                frames[i] = h.frame_id
                ok[i] = True
            except Exception:  # a damaged message: counted, the rest of the topic is kept
                continue
        names = [normalize_frame(f) for f in frames]
        ids = {name: k for k, name in enumerate(dict.fromkeys(np.asarray(names, dtype=object)[ok].tolist()))}
        fidx = np.asarray([ids.get(name, -1) for name in names], dtype=np.int64)
        v = vals[ok]
        return RangeStream(topic, stamp[ok], fidx[ok], list(ids), rad[ok], v[:, 0].copy(), v[:, 1].copy(),
                           v[:, 2].copy(), v[:, 3].copy(), int(n - np.count_nonzero(ok)))  # fmt: skip


def _range_layout(typestore: Any, ros1: bool) -> str | None:
    """``"cdr"`` / ``"ros1"`` when the bag's Range type has the standard layout :func:`_decode_ranges` reads."""
    try:
        fd = typestore.fielddefs
        rng = [(name, t[1]) for name, t in fd[RANGE_TYPE][1]]
        hdr = [name for name, _ in fd["std_msgs/msg/Header"][1]]
        time = [(name, t[1][0]) for name, t in fd["builtin_interfaces/msg/Time"][1]]
    except (KeyError, IndexError, TypeError):
        return None
    want = [("header", "std_msgs/msg/Header"), ("radiation_type", ("uint8", 0))]
    want += [(name, ("float32", 0)) for name in ("field_of_view", "min_range", "max_range", "range")]
    if rng[: len(want)] != want or hdr != (["seq", "stamp", "frame_id"] if ros1 else ["stamp", "frame_id"]):
        return None
    if [name for name, _ in time] != ["sec", "nanosec"]:
        return None
    return "ros1" if ros1 else "cdr"


def _decode_ranges(
    raws: list[bytes | memoryview], *, ros1: bool
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64], _F64, list[str]]:
    """Decode Range messages without a Python call per field: (ok, stamp ns, radiation_type, (fov, min, max,
    range) (n, 4), frame ids). ``ok`` is False where a message is not little-endian CDR or is shorter than its
    own string length says; those are left to the generic decoder.

    CDR (ROS 2): 4-byte encapsulation header, then int32 sec, uint32 nanosec, uint32 length L (with the NUL) and
    L bytes of frame_id, uint8 radiation_type, then four float32 aligned to 4 (alignment counts from after the
    encapsulation header). ROS 1: uint32 seq, sec, nsec, uint32 L (no NUL), L bytes, uint8, four packed float32.
    """
    lens = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
    starts = np.zeros(lens.size, np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    raw = b"".join(raws)
    buf = np.frombuffer(raw, dtype=np.uint8)
    end = starts + lens

    def u32(pos: NDArray[np.int64], good: NDArray[np.bool_]) -> NDArray[np.uint32]:
        idx = np.clip(pos, 0, max(buf.size - 4, 0))[:, None] + np.arange(4)
        out = np.ascontiguousarray(buf[idx]).view("<u4")[:, 0] if buf.size >= 4 else np.zeros(pos.size, "<u4")
        return np.where(good, out, 0).astype(np.uint32)

    if ros1:
        base = starts
        ok = lens >= 16
        sec = u32(base + 4, ok).astype(np.int64)
        nsec = u32(base + 8, ok).astype(np.int64)
        L = u32(base + 12, ok).astype(np.int64)
        s0, slen = base + 16, L
        rad_at = base + 16 + L
        f_at = rad_at + 1
    else:
        base = starts + 4
        head_ok = lens >= 16
        hb = np.where(head_ok, buf[np.clip(starts + 1, 0, max(buf.size - 1, 0))], 0) if buf.size else lens * 0
        ok = head_ok & (hb == 1) & (buf[np.clip(starts, 0, max(buf.size - 1, 0))] == 0)
        sec = u32(base, ok).view(np.int32).astype(np.int64)
        nsec = u32(base + 4, ok).astype(np.int64)
        L = u32(base + 8, ok).astype(np.int64)
        ok &= L >= 1
        s0, slen = base + 12, np.maximum(L - 1, 0)
        rad_at = base + 12 + L
        f_at = base + ((12 + L + 1 + 3) & ~3)
    ok &= (lens > L) & (f_at + 16 <= end) & (rad_at < end)
    rad = np.where(ok, buf[np.clip(rad_at, 0, max(buf.size - 1, 0))], 0).astype(np.int64)
    vals = np.stack([u32(f_at + 4 * k, ok).view(np.float32) for k in range(4)], axis=1).astype(np.float64)
    frames = [raw[a : a + n].decode("utf-8", "replace") if good else "" for a, n, good in
              zip(s0.tolist(), slen.tolist(), ok.tolist(), strict=True)]  # fmt: skip
    return ok, sec * 1_000_000_000 + nsec, rad, vals, frames


@dataclass(frozen=True)
class _Decoder:
    """rosbags' generic decoder for one bag: its message types, and whether it is a ROS 1 bag."""

    typestore: Any
    ros1: bool

    def __call__(self, raw: bytes | memoryview, msgtype: str) -> Any:
        if self.ros1:
            return self.typestore.deserialize_ros1(bytes(raw), msgtype)
        return self.typestore.deserialize_cdr(bytes(raw), msgtype)


def _tf_layout(typestore: Any, ros1: bool) -> bool:
    """Whether the bag's tf2_msgs/TFMessage has the standard layout :func:`_tf_kernel` reads."""
    f64 = ("float64", 0)
    try:
        fd = typestore.fielddefs
        ok = (
            [n for n, _ in fd[TF_TYPES[0]][1]] == ["transforms"]
            and [n for n, _ in fd["geometry_msgs/msg/TransformStamped"][1]] == ["header", "child_frame_id", "transform"]
            and [n for n, _ in fd["geometry_msgs/msg/Transform"][1]] == ["translation", "rotation"]
            and [(n, t[1]) for n, t in fd["geometry_msgs/msg/Vector3"][1]] == [(c, f64) for c in "xyz"]
            and [(n, t[1]) for n, t in fd["geometry_msgs/msg/Quaternion"][1]] == [(c, f64) for c in "xyzw"]
            and [n for n, _ in fd["std_msgs/msg/Header"][1]] == (["seq", "stamp", "frame_id"] if ros1 else
                                                                 ["stamp", "frame_id"])
        )  # fmt: skip
    except (KeyError, IndexError, TypeError):
        return False
    return bool(ok)


@nb.njit(cache=True, inline="always")
def _rd32(buf: NDArray[np.uint8], p: int) -> np.int64:
    """The little-endian uint32 at ``buf[p:p + 4]``, as int64 (so that numba never unifies it to float)."""
    i64 = np.int64
    return i64(buf[p]) | (i64(buf[p + 1]) << i64(8)) | (i64(buf[p + 2]) << i64(16)) | (i64(buf[p + 3]) << i64(24))


@nb.njit(cache=True)
def _tf_kernel(
    buf: NDArray[np.uint8],
    starts: NDArray[np.int64],
    lens: NDArray[np.int64],
    first: NDArray[np.int64],
    counts: NDArray[np.int64],
    ros1: bool,
    stamp: NDArray[np.int64],
    strs: NDArray[np.int64],
    vals: NDArray[np.uint8],
) -> NDArray[np.bool_]:
    """Parse TFMessages: per transform its stamp (ns), (offset, length) of parent and child names and the 56
    bytes of translation + rotation; False for a message that ends early or is not little-endian CDR."""
    ok = np.ones(starts.size, dtype=np.bool_)
    for i in range(starts.size):
        s = starts[i]
        e = s + lens[i]
        if ros1:
            base = s
            p = s + 4
        else:
            if lens[i] < 8 or buf[s] != 0 or buf[s + 1] != 1:
                ok[i] = False
                continue
            base = s + 4
            p = base + 4
        for t in range(counts[i]):
            k = first[i] + t
            if not ros1:
                p = base + ((p - base + 3) // 4) * 4
                if p + 12 > e:
                    ok[i] = False
                    break
                sec: np.int64 = _rd32(buf, p)
                if sec >= np.int64(1 << 31):
                    sec -= np.int64(1 << 32)
                nsec = _rd32(buf, p + 4)
                n = _rd32(buf, p + 8)
                p += 12
                if n < 1 or p + n > e:
                    ok[i] = False
                    break
                strs[k, 0] = p
                strs[k, 1] = n - 1
                p = base + ((p + n - base + 3) // 4) * 4
                if p + 4 > e:
                    ok[i] = False
                    break
                n = _rd32(buf, p)
                p += 4
                if n < 1 or p + n > e:
                    ok[i] = False
                    break
                strs[k, 2] = p
                strs[k, 3] = n - 1
                p = base + ((p + n - base + 7) // 8) * 8
            else:
                if p + 16 > e:
                    ok[i] = False
                    break
                sec = _rd32(buf, p + 4)
                nsec = _rd32(buf, p + 8)
                n = _rd32(buf, p + 12)
                p += 16
                if p + n + 4 > e:
                    ok[i] = False
                    break
                strs[k, 0] = p
                strs[k, 1] = n
                p += n
                n = _rd32(buf, p)
                p += 4
                if p + n > e:
                    ok[i] = False
                    break
                strs[k, 2] = p
                strs[k, 3] = n
                p += n
            if p + 56 > e:
                ok[i] = False
                break
            stamp[k] = sec * 1_000_000_000 + nsec
            vals[k, :] = buf[p : p + 56]
            p += 56
    return ok


def _decode_tf_messages(
    raws: list[bytes | memoryview], static: list[bool], types: list[str], decode: _Decoder
) -> tuple[dict[tuple[str, str, bool], tuple[NDArray[np.int64], _F64]], int]:
    """Transforms of the tf messages grouped by (parent, child, static): (stamps ns (m,), values (m, 7)).

    Standard TFMessages are parsed by :func:`_tf_kernel`; others (old ``tf/tfMessage``, unusual layouts,
    messages the kernel refuses) by rosbags. Returns the groups and the number of messages that could not be
    decoded at all.
    """
    n = len(raws)
    rows: dict[tuple[str, str, bool], tuple[list[int], list[_F64]]] = {}
    if n == 0:
        return {}, 0
    ros1 = decode.ros1
    lens = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    starts = np.zeros(n, np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    blob = b"".join(raws)
    buf = np.frombuffer(blob, dtype=np.uint8)
    fast = np.asarray([t == TF_TYPES[0] for t in types]) & _tf_layout(decode.typestore, ros1)
    at = starts + (0 if ros1 else 4)
    idx = np.clip(at, 0, max(buf.size - 4, 0))[:, None] + np.arange(4)
    counts = np.ascontiguousarray(buf[idx]).view("<u4")[:, 0].astype(np.int64) if buf.size >= 4 else lens * 0
    fast &= (lens >= 8) & (counts * 60 <= lens)  # a transform takes at least 60 bytes
    counts = np.where(fast, counts, 0)
    first = np.zeros(n, np.int64)
    np.cumsum(counts[:-1], out=first[1:])
    m = int(counts.sum())
    stamp = np.zeros(m, np.int64)
    strs = np.zeros((m, 4), np.int64)
    vals = np.zeros((m, 56), np.uint8)
    ok = _tf_kernel(buf, starts, lens, first, counts, ros1, stamp, strs, vals) & fast
    values = vals.view("<f8").reshape(m, 7)
    keep = np.repeat(ok, counts)
    names: dict[bytes, str] = {}

    def name(a: int, k: int) -> str:
        b = blob[a : a + k]
        got = names.get(b)
        if got is None:
            got = names[b] = normalize_frame(b.decode("utf-8", "replace"))
        return got

    trans_static = np.repeat(np.asarray(static, dtype=bool), counts)
    groups: dict[tuple[str, str, bool], list[int]] = {}
    for k in np.flatnonzero(keep).tolist():
        s0, l0, s1, l1 = strs[k]
        groups.setdefault((name(s0, l0), name(s1, l1), bool(trans_static[k])), []).append(k)
    out = {key: (stamp[ix], values[ix]) for key, ix in ((key, np.asarray(v)) for key, v in groups.items())}
    bad = 0
    for i in np.flatnonzero(~ok).tolist():
        try:
            msg: Any = decode(raws[i], types[i])
        except Exception:  # a damaged tf message: counted, the others are kept
            bad += 1
            continue
        for ts in msg.transforms:
            key = (normalize_frame(ts.header.frame_id), normalize_frame(ts.child_frame_id), static[i])
            tr, rot = ts.transform.translation, ts.transform.rotation
            rows.setdefault(key, ([], []))
            rows[key][0].append(ts.header.stamp.sec * 1_000_000_000 + ts.header.stamp.nanosec)
            rows[key][1].append(np.array([tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]))
    for key, (st, vs) in rows.items():
        extra = (np.asarray(st, dtype=np.int64), np.stack(vs))
        if key in out:
            out[key] = (np.concatenate([out[key][0], extra[0]]), np.concatenate([out[key][1], extra[1]]))
        else:
            out[key] = extra
    return out, bad


def _bag_paths(path: Path) -> list[Path]:
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists():
        return [path.parent]
    return [path]


def _storage_of(path: Path) -> str:
    if path.is_file():
        return "ros1"
    if any(path.glob("*.mcap")):
        return "mcap"
    return "sqlite3"


def read_bag(
    path: str | os.PathLike[str],
    *,
    topics: Sequence[str] | None = None,
    progress: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
) -> BagContents:
    """Read the Range topics (all, or ``topics``) and ``/tf`` + ``/tf_static`` of a ROS 1 or ROS 2 bag.

    ``on_total(n)`` is told how many messages will be read, ``progress(k)`` is called as they are. A bag that
    cannot be opened or read (missing, truncated, corrupt index or chunk, no type definitions) raises
    :class:`BagError` naming the file; a message that cannot be decoded is counted (``corrupt_message``). A
    requested topic that is absent or not a Range topic raises, listing the Range topics present.
    """
    from rosbags.highlevel import AnyReader

    p = Path(path)
    paths = _bag_paths(p)
    cols: dict[str, _Columns] = {}
    tf_raws: list[bytes | memoryview] = []
    tf_static: list[bool] = []
    tf_types: list[str] = []
    try:
        with AnyReader(paths) as reader:
            all_topics = {c.topic: c.msgtype for c in reader.connections}
            range_topics = sorted(t for t, ty in all_topics.items() if ty == RANGE_TYPE)
            wanted = set(range_topics)
            if topics:
                missing = [t for t in topics if all_topics.get(t) != RANGE_TYPE]
                if missing:
                    raise BagError(
                        f"{p}: topic(s) {', '.join(missing)} not in the bag as sensor_msgs/Range; Range topics "
                        f"present: {', '.join(range_topics) or 'none'}"
                    )
                wanted = set(topics)
            tf_topics = {"/tf": False, "/tf_static": True}
            conns = [c for c in reader.connections if c.topic in wanted or (c.topic in tf_topics and c.msgtype
                                                                            in TF_TYPES)]  # fmt: skip
            if on_total is not None:
                on_total(sum(c.msgcount for c in conns))
            for t in wanted:
                cols[t] = _Columns()
            done = 0
            for conn, _, raw in reader.messages(connections=conns):
                done += 1
                if progress is not None and done % 2048 == 0:
                    progress(2048)
                if conn.topic in cols:
                    cols[conn.topic].raws.append(raw)
                    continue
                tf_raws.append(raw)
                tf_static.append(tf_topics[conn.topic])
                tf_types.append(conn.msgtype)
            if progress is not None:
                progress(done % 2048)
            decode = _Decoder(reader.typestore, not reader.is2)
    except BagError:
        raise
    except Exception as err:  # rosbags, sqlite/apsw, lz4, zstd raise many types for a damaged bag: one error here
        raise BagError(f"{p}: cannot read the bag ({type(err).__name__}: {err})") from err
    # Decoding happens outside that net: a bad message is counted, anything else is a bug and says so.
    tf_rows, tf_bad = _decode_tf_messages(tf_raws, tf_static, tf_types, decode)
    layout = _range_layout(decode.typestore, ros1=decode.ros1)
    streams = {t: c.freeze(t, layout, lambda raw: decode(raw, RANGE_TYPE)) for t, c in cols.items()}
    tf = TfBuffer()
    tf.rejected["corrupt_message"] += tf_bad
    for (parent, child, static), (stamps, vals) in tf_rows.items():
        tf.add(parent, child, stamps, vals[:, :3], vals[:, 3:], static=static)
    return BagContents(p, _storage_of(paths[0]), streams, tf, len(tf_raws) - tf_bad, all_topics)


# ------------------------------------------------------------------------------------------------ mapping


@dataclass
class TopicReport:
    """What became of one Range topic."""

    topic: str
    kind: str
    frames: list[str]
    messages: int
    offered: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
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
            "no_return": self.stats.by_status["no_return"],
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
        raise BagError("the bag has no transforms on /tf or /tf_static: the sensor poses are unknown "
                       f"(sensor frames: {', '.join(frames)})")  # fmt: skip
    roots = {tf.root_of(f, " (the sensor frame)") for f in frames}
    if len(roots) > 1:
        raise BagError(f"the sensor frames lie in different tf trees (roots {', '.join(sorted(roots))}); "
                       "choose one with --fixed-frame")  # fmt: skip
    return roots.pop()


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
    reorder: bool = False,
    progress: Callable[[int], None] | None = None,
) -> MapBagReport:
    """Fuse the Range readings of ``contents`` into ``vmap``; returns the report of what was used and skipped.

    ``kinds`` maps a topic to ``"cone"`` / ``"line"`` (forcing the sensor model whatever radiation_type says) or
    None (by radiation_type); topics not in ``contents`` were not read. ``fixed_frame`` defaults to the root of
    the tf tree holding the sensor frames. Raises :class:`BagError` when a sensor frame has no transform chain
    to the fixed frame (naming the missing frames, listing those present).
    """
    kinds = dict(kinds or {})
    frames = sorted({f for s in contents.ranges.values() for f in s.frame_ids})
    tf = contents.tf
    target = _pick_fixed_frame(tf, frames, fixed_frame) if frames else normalize_frame(fixed_frame or "world")
    reports: list[TopicReport] = []
    ordered = _topic_order(contents, kinds)
    # Check every chain first: nothing is fused from a bag that cannot be mapped whole.
    for topic, _ in ordered:
        for fid in contents.ranges[topic].frame_ids:
            tf.lookup(target, fid, np.zeros(0, dtype=np.int64))
    for topic, forced in ordered:
        s = contents.ranges[topic]
        rep = TopicReport(topic, _kind_label(forced, s.radiation_type), list(s.frame_ids), len(s) + s.corrupt)
        rep.skipped["corrupt_message"] += s.corrupt
        reports.append(rep)
        n = len(s)
        if n == 0:
            continue
        order = np.argsort(s.stamp_ns, kind="stable") if reorder else np.arange(n)
        stamp = s.stamp_ns[order]
        use = np.ones(n, dtype=bool)
        if not reorder:
            late = np.zeros(n, dtype=bool)
            late[1:] = stamp[1:] < np.maximum.accumulate(stamp)[:-1]
            rep.skipped["out_of_order"] += int(np.count_nonzero(late))
            use &= ~late
        fov, rmin, rmax = s.field_of_view[order], s.min_range[order], s.max_range[order]
        rad = s.radiation_type[order]
        finite = np.isfinite(fov) & np.isfinite(rmin) & np.isfinite(rmax)
        kind_code = np.where(rad == INFRARED, 1, np.where(rad == ULTRASOUND, 0, -1))
        if forced:
            kind_code = np.full(n, 0 if forced == "cone" else 1)
        limits = (rmin >= 0) & (rmin < rmax)
        cone_ok = (fov / 2 >= 1e-6) & (fov / 2 <= math.pi / 3)
        for reason, bad in (
            ("nonfinite_field", ~finite),
            ("unknown_radiation_type", finite & (kind_code < 0)),
            ("bad_range_limits", finite & (kind_code >= 0) & ~limits),
            ("bad_field_of_view", finite & (kind_code == 0) & limits & ~cone_ok),
        ):
            rep.skipped[reason] += int(np.count_nonzero(use & bad))
            use &= ~bad
        fidx = s.frame_index[order]
        poses = np.empty((n, 4, 4))
        for k, fid in enumerate(s.frame_ids):
            sel = np.flatnonzero(use & (fidx == k))
            T, ok = tf.lookup(target, fid, stamp[sel])
            poses[sel] = T
            rep.skipped["no_transform_at_stamp"] += int(np.count_nonzero(~ok))
            use[sel[~ok]] = False
        idx = np.flatnonzero(use)
        fov_cone = np.where(kind_code == 0, fov, 0.0)
        for a, b in _runs(kind_code[idx], fov_cone[idx], rmin[idx], rmax[idx], fidx[idx]):
            sel = idx[a:b]
            i0 = sel[0]
            spec = bag_sensor_spec("cone" if kind_code[i0] == 0 else "line", fov[i0], rmin[i0], rmax[i0],
                                   name=s.frame_ids[fidx[i0]], error_fraction=error_fraction)  # fmt: skip
            rep.stats.add(vmap.insert_readings(spec, poses[sel], s.range[order][sel]))
            rep.offered += sel.size
            if progress is not None:
                progress(int(sel.size))
        if progress is not None:
            progress(n - rep.offered)
    return MapBagReport(
        contents.path.name,
        contents.storage,
        target,
        reports,
        {k: v for k, v in tf.rejected.items() if v},
        tf.repeated,
        tf.renormalized,
    )


# ------------------------------------------------------------------------------------------------ writing


def _typestore(storage: Storage, distro: str) -> Any:
    from rosbags.typesys import Stores, get_typestore

    if storage == "ros1":
        from rosbags.typesys import get_types_from_msg

        store = get_typestore(Stores.ROS1_NOETIC)
        # The noetic store of rosbags lacks tf2_msgs; its one message is a list of TransformStamped.
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
        return store
    stores = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
    if distro not in stores:
        raise ConfigError(f"ROS 2 distribution must be one of {', '.join(stores)}, got {distro!r}")
    return get_typestore(stores[distro])


class BagWriter:
    """A bag being written to a temporary name; :meth:`commit` renames it into place (see :func:`open_bag`)."""

    def __init__(self, writer: Any, typestore: Any, storage: Storage) -> None:
        self.writer = writer
        self.typestore = typestore
        self.storage = storage
        self._conns: dict[str, Any] = {}

    def connection(self, topic: str, msgtype: str, *, latched: bool = False) -> Any:
        if topic not in self._conns:
            if self.storage == "ros1":
                self._conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                                latching=1 if latched else None)  # fmt: skip
            else:
                qos = [_latched_qos()] if latched else []
                self._conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                                offered_qos_profiles=qos)  # fmt: skip
        return self._conns[topic]

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        types = self.typestore.types
        stamp = types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                     nanosec=int(stamp_ns % 1_000_000_000))  # fmt: skip
        if self.storage == "ros1":
            return types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def write(self, topic: str, msgtype: str, msg: Any, log_ns: int, *, latched: bool = False) -> None:
        conn = self.connection(topic, msgtype, latched=latched)
        if self.storage == "ros1":
            data = self.typestore.serialize_ros1(msg, msgtype)
        else:
            data = self.typestore.serialize_cdr(msg, msgtype)
        self.writer.write(conn, int(log_ns), data)


def _latched_qos() -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)  # fmt: skip


@contextlib.contextmanager
def open_bag(
    path: str | os.PathLike[str], *, storage: Storage = "sqlite3", distro: str = "humble", overwrite: bool = False
) -> Iterator[BagWriter]:
    """Write a bag at ``path`` atomically: into a temporary folder beside it, renamed when the block succeeds.

    ROS 2 bags are folders (``storage`` sqlite3 or mcap), ROS 1 bags files (``ros1``). An existing ``path`` is
    refused unless ``overwrite``.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer

    target = Path(path)
    if storage not in ("sqlite3", "mcap", "ros1"):
        raise ConfigError(f"bag storage must be sqlite3, mcap or ros1, got {storage!r}")
    if target.exists() and not overwrite:
        raise ConfigError(f"{target} exists already (give --force to replace it)")
    typestore = _typestore(storage, distro)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    inner = tmpdir / target.name
    try:
        if storage == "ros1":
            writer: Any = Writer1(inner)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer(inner, version=9, storage_plugin=plugin)
        writer.open()
        try:
            yield BagWriter(writer, typestore, storage)
        finally:
            writer.close()
        if target.exists():
            old = tmpdir / ".old"
            os.replace(target, old)
        os.replace(inner, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _tf_msg(bw: BagWriter, stamp_ns: int, frames: list[tuple[str, str]], T: _F64) -> Any:
    """A TFMessage of transforms ``T`` (k, 4, 4) for (parent, child) pairs, all at ``stamp_ns``."""
    types = bw.typestore.types
    q = matrices_to_quaternions(T[:, :3, :3])
    out = []
    for (parent, child), Tk, qk in zip(frames, T, q, strict=True):
        tr = types["geometry_msgs/msg/Vector3"](x=float(Tk[0, 3]), y=float(Tk[1, 3]), z=float(Tk[2, 3]))
        rot = types["geometry_msgs/msg/Quaternion"](x=float(qk[0]), y=float(qk[1]), z=float(qk[2]), w=float(qk[3]))
        out.append(types["geometry_msgs/msg/TransformStamped"](
            header=bw.header(stamp_ns, parent), child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](translation=tr, rotation=rot)))  # fmt: skip
    return types["tf2_msgs/msg/TFMessage"](transforms=out)


def _range_msg(bw: BagWriter, stamp_ns: int, spec: SensorSpec, distance: float) -> Any:
    types = bw.typestore.types
    kw: dict[str, Any] = {
        "header": bw.header(stamp_ns, spec.name),
        "radiation_type": ULTRASOUND if spec.kind == "cone" else INFRARED,
        "field_of_view": 2 * spec.half_angle_rad,
        "min_range": spec.min_range_m,
        "max_range": spec.max_range_m,
        "range": float(distance),
    }
    if "variance" in types[RANGE_TYPE].__dataclass_fields__:
        kw["variance"] = 0.0  # Jazzy and later: 0 means "unknown"
    return types[RANGE_TYPE](**kw)


def _check_chain(batch: ReadingBatch, spec: SensorSpec, ptz: PtzGeometry, tol_m: float = 1e-6) -> None:
    """Raise unless each reading's sensor2world is base2world @ PTZ(pan, tilt) @ mount (what the bag will say)."""
    n = len(batch)
    if n == 0:
        return
    chain = batch.base2world @ _joint_transforms(batch.pan_rad, batch.tilt_rad, ptz, spec)
    err = np.max(np.abs(chain - batch.sensor2world), axis=(1, 2))
    if not np.all(err <= tol_m):
        i = int(np.argmax(~(err <= tol_m)))
        raise ConfigError(
            f"{batch.sensor} reading {i}: sensor2world differs from base2world x PTZ(pan, tilt) x mount by "
            f"{err[i]:.3g} (> {tol_m}); the bag's tf would not reproduce the readings' poses"
        )


def _rz(a: _F64) -> _F64:
    """Rotations (n, 3, 3) about +z by angles a (n,) radians."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((a.size, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _ry(a: _F64) -> _F64:
    """Rotations (n, 3, 3) about +y by angles a (n,) radians."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((a.size, 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 2, 0], R[:, 2, 2], R[:, 1, 1] = c, s, -s, c, 1.0
    return R


def _joint_transforms(pan: _F64, tilt: _F64, ptz: PtzGeometry, spec: SensorSpec | None) -> _F64:
    """sensor2base (n, 4, 4) (or tilt2base when ``spec`` is None) for pan, tilt (n,) radians."""
    T = np.zeros((pan.size, 4, 4))
    T[:, 3, 3] = 1.0
    T[:, :3, :3] = _rz(pan) @ _ry(tilt)
    T[:, :3, 3] = ptz.ptz_xyz_m
    if spec is not None:
        T[:, :3, 3] += T[:, :3, :3] @ np.asarray(spec.mount_xyz_m)
    return T


def as_recorded(batch: ReadingBatch) -> ReadingBatch:
    """The batch as a bag carries it: distances rounded to float32 (sensor_msgs/Range's type)."""
    return replace(batch, distance_m=batch.distance_m.astype(np.float32).astype(np.float64))


def recorded_spec(spec: SensorSpec, error_fraction: float = ERROR_FRACTION) -> SensorSpec:
    """The sensor as :func:`map_bag` rebuilds it from the Range messages :func:`write_readings_bag` writes."""
    f32 = np.float32
    return bag_sensor_spec(spec.kind, float(f32(2 * spec.half_angle_rad)), float(f32(spec.min_range_m)),
                           float(f32(spec.max_range_m)), name=spec.name, error_fraction=error_fraction)  # fmt: skip


def write_readings_bag(
    path: str | os.PathLike[str],
    batches: Sequence[ReadingBatch],
    *,
    specs: dict[str, SensorSpec] | None = None,
    ptz: PtzGeometry | None = None,
    fixed_frame: str = "world",
    topics: dict[str, str] | None = None,
    storage: Storage = "sqlite3",
    distro: str = "humble",
    overwrite: bool = False,
) -> Path:
    """Write ``batches`` (one per sensor) as a bag of Range + tf; returns the path.

    The tf tree is ``fixed_frame -> base_link -> ptz_pan -> ptz_tilt -> <sensor>`` (SPEC §1): the base pose, the
    pan and the tilt joints on ``/tf`` at every reading's stamp, the sensor mounts on ``/tf_static``. ``specs``
    maps a batch's sensor name to its spec (default: the thesis's ``sonar`` and ``ir``), ``topics`` to its topic
    (default ``/<sensor>``). Stamps must be >= 0 s. Raises :class:`ConfigError` when a batch's poses do not
    follow from its base pose and PTZ angles (the bag could not reproduce them), or when two batches disagree
    about the pose at a shared stamp.
    """
    specs = specs or {SONAR.name: SONAR, IR.name: IR}
    topics = topics or {}
    geometry = ptz or PtzGeometry()
    for b in batches:
        if b.sensor not in specs:
            raise ConfigError(f"no sensor spec for readings of {b.sensor!r} (known: {', '.join(specs)})")
        _check_chain(b, specs[b.sensor], geometry)
        if len(b) and not (np.min(b.stamp_s) >= 0):
            raise ConfigError(f"{b.sensor} stamps must be >= 0 s, got {float(np.min(b.stamp_s))}")
    stamp_ns = [np.round(b.stamp_s * 1e9).astype(np.int64) for b in batches]
    all_ns = np.concatenate(stamp_ns) if batches else np.zeros(0, np.int64)
    uniq, first = np.unique(all_ns, return_index=True)
    base = np.concatenate([b.base2world for b in batches]) if batches else np.zeros((0, 4, 4))
    pan = np.concatenate([b.pan_rad for b in batches]) if batches else np.zeros(0)
    tilt = np.concatenate([b.tilt_rad for b in batches]) if batches else np.zeros(0)
    where = np.searchsorted(uniq, all_ns)
    dev = np.max(np.abs(base - base[first][where]), axis=(1, 2), initial=0.0) if base.size else np.zeros(0)
    dev = np.maximum(dev, np.abs(pan - pan[first][where]))
    dev = np.maximum(dev, np.abs(tilt - tilt[first][where]))
    if dev.size and not np.all(dev <= 1e-9):
        raise ConfigError(f"readings at stamp {int(all_ns[int(np.argmax(dev))])} ns disagree about the robot's pose")
    pan2base = np.zeros((uniq.size, 4, 4))
    pan2base[:, 3, 3] = 1.0
    pan2base[:, :3, :3] = _rz(pan[first])
    pan2base[:, :3, 3] = geometry.ptz_xyz_m
    tilt2pan = np.zeros((uniq.size, 4, 4))
    tilt2pan[:, 3, 3] = 1.0
    tilt2pan[:, :3, :3] = _ry(tilt[first])
    # Messages in time order: the tf of a stamp, then the readings taken at it.
    events: list[tuple[int, int, int]] = [(int(t), -1, k) for k, t in enumerate(uniq)]
    for bi, ns in enumerate(stamp_ns):
        events.extend((int(t), bi, i) for i, t in enumerate(ns))
    events.sort()
    chain = [(fixed_frame, "base_link"), ("base_link", "ptz_pan"), ("ptz_pan", "ptz_tilt")]
    with open_bag(path, storage=storage, distro=distro, overwrite=overwrite) as bw:
        t0 = int(uniq[0]) if uniq.size else 0
        mounts = [b.sensor for b in batches]
        T_static = np.stack([np.eye(4) for _ in mounts]) if mounts else np.zeros((0, 4, 4))
        for k, name in enumerate(mounts):
            T_static[k, :3, 3] = specs[name].mount_xyz_m
        if mounts:
            bw.write("/tf_static", "tf2_msgs/msg/TFMessage",
                     _tf_msg(bw, t0, [("ptz_tilt", m) for m in mounts], T_static), t0, latched=True)  # fmt: skip
        for t, bi, i in events:
            if bi < 0:
                T = np.stack([base[first[i]], pan2base[i], tilt2pan[i]])
                bw.write("/tf", "tf2_msgs/msg/TFMessage", _tf_msg(bw, t, chain, T), t)
            else:
                b = batches[bi]
                msg = _range_msg(bw, t, specs[b.sensor], b.distance_m[i])
                bw.write(topics.get(b.sensor, f"/{b.sensor}"), RANGE_TYPE, msg, t)
    return Path(path)
