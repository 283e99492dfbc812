"""Reading a ROS bag (ROS 1 ``.bag`` file, ROS 2 folder of sqlite3 or MCAP storage) into columns: every
``sensor_msgs/Range`` topic as a :class:`RangeStream`, ``/tf`` and ``/tf_static`` as a :class:`TfBuffer`.

``rosbags.highlevel.AnyReader`` opens the bag and rebuilds the message types from the definitions stored in it
(so a Humble ``sensor_msgs/Range`` and a Jazzy one with ``variance`` both read). The raw bytes are collected
while the bag is open and decoded after it is closed (:mod:`.decode`), so that only reading errors become
"cannot read the bag"; a message that cannot be decoded is counted, not raised.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import BagError

from .decode import (
    RANGE_TYPE,
    TF_TYPES,
    RangeLayout,
    _decode_ranges,
    _decode_tf_messages,
    _Decoder,
    _range_layout,
)
from .tf import TfBuffer, normalize_frame

__all__ = ["BagContents", "RangeStream", "read_bag", "unreadable_bag"]

_F64 = NDArray[np.float64]


@dataclass
class RangeStream:
    """The Range messages of one topic, as columns in bag order (n,).

    ``frame_index`` points into ``frame_ids``; angles in radians, distances in metres (float32 in the bag).
    ``variance`` (m^2) is 0 where the message has none (ROS 1, Humble) or says 0 (unknown). ``index`` is each
    message's position among its topic's messages in the bag (the ``corrupt`` ones, dropped, leave gaps): what
    a report names to point at a message.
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
    variance: _F64
    index: NDArray[np.int64]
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

    def freeze(
        self, topic: str, layout: RangeLayout | None, deserialize: Callable[[bytes | memoryview], Any]
    ) -> RangeStream:
        n = len(self.raws)
        stamp = np.zeros(n, np.int64)
        rad = np.zeros(n, np.int64)
        vals = np.zeros((n, 5))  # field_of_view, min_range, max_range, range, variance
        frames = [""] * n
        ok = np.zeros(n, dtype=bool)
        if layout is not None and n:
            ok, stamp, rad, fast, frames = _decode_ranges(self.raws, ros1=layout.ros1, floats=layout.floats)
            vals[:, : layout.floats] = fast
        for i in np.flatnonzero(~ok).tolist():
            try:
                msg = deserialize(self.raws[i])
                h = msg.header
                stamp[i] = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
                rad[i] = msg.radiation_type
                vals[i] = (msg.field_of_view, msg.min_range, msg.max_range, msg.range, getattr(msg, "variance", 0.0))
                frames[i] = h.frame_id
                ok[i] = True
            except Exception:  # a damaged message: counted, the rest of the topic is kept
                continue
        names = [normalize_frame(f) for f in frames]
        ids = {name: k for k, name in enumerate(dict.fromkeys(np.asarray(names, dtype=object)[ok].tolist()))}
        fidx = np.asarray([ids.get(name, -1) for name in names], dtype=np.int64)
        v = vals[ok].T.copy()
        return RangeStream(topic, stamp[ok], fidx[ok], list(ids), rad[ok], v[0], v[1], v[2], v[3], v[4],
                           np.flatnonzero(ok), int(n - np.count_nonzero(ok)))  # fmt: skip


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


def unreadable_bag(path: Path, err: Exception) -> str:
    """The one line that says why the bag at ``path`` could not be read.

    The readers' own errors say what they found (their messages may span lines: a YAML parser's points at the
    column); Python's built-in ones from inside a reader (an ``AssertionError`` with no text, a ``KeyError`` of a
    connection id read from flipped bytes) only say that the bytes are not what the format promised.
    """
    detail = " ".join(str(err).split())
    name = type(err).__name__
    if type(err).__module__ in ("builtins", "struct") and not isinstance(err, OSError):
        return f"{path}: cannot read the bag (truncated or corrupt: {name}{': ' + detail if detail else ''})"
    return f"{path}: cannot read the bag ({name}: {detail})"


def read_bag(
    path: str | os.PathLike[str],
    *,
    topics: Sequence[str] | None = None,
    progress: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
) -> BagContents:
    """Read the Range topics (all, or ``topics``) and ``/tf`` + ``/tf_static`` of a ROS 1 or ROS 2 bag.

    ``on_total(n)`` is told how many messages will be read, ``progress(k)`` is called as they are. A message
    that cannot be decoded is counted (``corrupt_message``), not raised.

    Raises:
        BagError: the bag cannot be opened or read (missing, truncated, corrupt index or chunk, no type
            definitions), naming the file; or a requested topic is absent or not a Range topic, listing the
            Range topics present.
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
                    found = ", ".join(f"{t} ({all_topics.get(t, 'absent')})" for t in missing)
                    raise BagError(
                        f"{p}: topic(s) {found} not in the bag as sensor_msgs/Range; Range topics "
                        f"present: {', '.join(range_topics) or 'none'}"
                    )
                wanted = set(topics)
            tf_topics = {"/tf": False, "/tf_static": True}
            conns = [c for c in reader.connections if c.topic in wanted or (c.topic in tf_topics and c.msgtype
                                                                            in TF_TYPES)]  # fmt: skip
            wrong_tf = [(c.topic, c.msgtype, c.msgcount) for c in reader.connections
                        if c.topic in tf_topics and c.msgtype not in TF_TYPES]  # fmt: skip
            if on_total is not None:
                on_total(sum(c.msgcount for c in conns))
            for t in wanted:
                cols[t] = _Columns()
            done = 0
            # rosbags reads every connection when given none: a bag without Range or tf topics reads nothing.
            for conn, _, raw in reader.messages(connections=conns) if conns else ():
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
        raise BagError(unreadable_bag(p, err)) from err
    # Decoding happens outside that net: a bad message is counted, anything else is a bug and says so.
    tf_rows, tf_bad = _decode_tf_messages(tf_raws, tf_static, tf_types, decode)
    layout = _range_layout(decode.typestore, ros1=decode.ros1)
    streams = {t: c.freeze(t, layout, lambda raw: decode(raw, RANGE_TYPE)) for t, c in cols.items()}
    tf = TfBuffer()
    tf.rejected["corrupt_message"] += tf_bad
    for topic, msgtype, count in wrong_tf:
        tf.refuse_topic(topic, msgtype, count)
    for (parent, child, static), (stamps, vals) in tf_rows.items():
        tf.add(parent, child, stamps, vals[:, :3], vals[:, 3:], static=static)
    return BagContents(p, _storage_of(paths[0]), streams, tf, len(tf_raws) - tf_bad, all_topics)
