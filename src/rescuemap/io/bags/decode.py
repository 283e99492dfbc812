"""Fast decoding of the two message types a mapping bag is made of: ``sensor_msgs/Range`` and tf.

rosbags' generic deserialiser costs a Python call per field; a bag of 100,000 readings spends most of its time
there. Messages whose type has the standard layout (checked against the definitions stored in the bag, see
:func:`_range_layout` and :func:`_tf_layout`) are decoded here instead: Range messages in one vectorised numpy
pass (:func:`_decode_ranges`), TFMessages by a compiled kernel (:func:`_tf_kernel`). Whatever these refuse (an
unusual layout, a big-endian or cut message) goes to rosbags (:class:`_Decoder`), so they only need to be right
where they say yes; the tests check them against rosbags on random messages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap._jitcache import kernel

from .tf import normalize_frame

#: ``sensor_msgs/Range.radiation_type`` values.
ULTRASOUND, INFRARED = 0, 1
RANGE_TYPE = "sensor_msgs/msg/Range"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]


@dataclass(frozen=True)
class _Decoder:
    """rosbags' generic decoder for one bag: its message types, and whether it is a ROS 1 bag."""

    typestore: Any
    ros1: bool

    def __call__(self, raw: bytes | memoryview, msgtype: str) -> Any:
        if self.ros1:
            return self.typestore.deserialize_ros1(bytes(raw), msgtype)
        return self.typestore.deserialize_cdr(bytes(raw), msgtype)


def _header_fields(ros1: bool) -> list[str]:
    return ["seq", "stamp", "frame_id"] if ros1 else ["stamp", "frame_id"]


def _concat(raws: list[bytes | memoryview]) -> tuple[bytes, NDArray[np.uint8], _I64, _I64]:
    """All messages in one buffer: (bytes, the same as uint8 (total,), start (n,) and length (n,) of each)."""
    lens = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
    starts = np.zeros(lens.size, np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    blob = b"".join(raws)
    return blob, np.frombuffer(blob, dtype=np.uint8), starts, lens


def _gather_u32(buf: NDArray[np.uint8], pos: _I64) -> NDArray[np.uint32]:
    """The little-endian uint32 at each ``pos`` (n,); positions past the buffer read clamped bytes (the caller
    masks them out)."""
    if buf.size < 4:
        return np.zeros(pos.size, np.uint32)
    idx = np.clip(pos, 0, buf.size - 4)[:, None] + np.arange(4)
    return np.ascontiguousarray(buf[idx]).view("<u4")[:, 0].astype(np.uint32)


@dataclass(frozen=True)
class RangeLayout:
    """A Range type :func:`_decode_ranges` can read: ROS 1 or CDR, and whether a float32 ``variance`` (Jazzy and
    later; 0 means unknown) follows ``range``."""

    ros1: bool
    variance: bool

    @property
    def floats(self) -> int:
        """How many float32 fields follow ``radiation_type``."""
        return 5 if self.variance else 4


def _range_layout(typestore: Any, ros1: bool) -> RangeLayout | None:
    """The layout of the bag's Range type when it is the standard one :func:`_decode_ranges` reads, else None."""
    try:
        fd = typestore.fielddefs
        rng = [(name, t[1]) for name, t in fd[RANGE_TYPE][1]]
        hdr = [name for name, _ in fd["std_msgs/msg/Header"][1]]
        time = [(name, t[1][0]) for name, t in fd["builtin_interfaces/msg/Time"][1]]
    except (KeyError, IndexError, TypeError):
        return None
    want = [("header", "std_msgs/msg/Header"), ("radiation_type", ("uint8", 0))]
    want += [(name, ("float32", 0)) for name in ("field_of_view", "min_range", "max_range", "range")]
    if rng[: len(want)] != want or hdr != _header_fields(ros1):
        return None
    if [name for name, _ in time] != ["sec", "nanosec"]:
        return None
    return RangeLayout(ros1, rng[len(want) :][:1] == [("variance", ("float32", 0))])


def _decode_ranges(
    raws: list[bytes | memoryview], *, ros1: bool, floats: int = 4
) -> tuple[NDArray[np.bool_], _I64, _I64, _F64, list[str]]:
    """Decode Range messages without a Python call per field: (ok, stamp ns, radiation_type, (fov, min, max,
    range[, variance]) (n, ``floats``), frame ids). ``ok`` is False where a message is not little-endian CDR or
    is shorter than its own string length says; those are left to the generic decoder.

    CDR (ROS 2): 4-byte encapsulation header, then int32 sec, uint32 nanosec, uint32 length L (with the NUL) and
    L bytes of frame_id, uint8 radiation_type, then four float32 aligned to 4 (alignment counts from after the
    encapsulation header), five with Jazzy's ``variance``. ROS 1: uint32 seq, sec, nsec, uint32 L (no NUL),
    L bytes, uint8, four packed float32.
    """
    raw, buf, starts, lens = _concat(raws)
    end = starts + lens

    def u32(pos: _I64, good: NDArray[np.bool_]) -> NDArray[np.uint32]:
        return np.where(good, _gather_u32(buf, pos), 0).astype(np.uint32)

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
    ok &= (lens > L) & (f_at + 4 * floats <= end) & (rad_at < end)
    rad = np.where(ok, buf[np.clip(rad_at, 0, max(buf.size - 1, 0))], 0).astype(np.int64)
    vals = np.stack([u32(f_at + 4 * k, ok).view(np.float32) for k in range(floats)], axis=1).astype(np.float64)
    frames = [raw[a : a + n].decode("utf-8", "replace") if good else "" for a, n, good in
              zip(s0.tolist(), slen.tolist(), ok.tolist(), strict=True)]  # fmt: skip
    return ok, sec * 1_000_000_000 + nsec, rad, vals, frames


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
            and [n for n, _ in fd["std_msgs/msg/Header"][1]] == _header_fields(ros1)
        )
    except (KeyError, IndexError, TypeError):
        return False
    return bool(ok)


@kernel(inline="always")
def _rd32(buf: NDArray[np.uint8], p: int) -> np.int64:
    """The little-endian uint32 at ``buf[p:p + 4]``, as int64 (so that numba never unifies it to float)."""
    i64 = np.int64
    return i64(buf[p]) | (i64(buf[p + 1]) << i64(8)) | (i64(buf[p + 2]) << i64(16)) | (i64(buf[p + 3]) << i64(24))


@kernel(inline="always")
def _string(buf: NDArray[np.uint8], p: int, e: int, cdr: bool) -> tuple[int, int, int]:
    """The string whose uint32 length is at ``p`` (a message ending at ``e``): (start, length without the CDR
    NUL, end), or start -1 when it does not fit (or, in CDR, lacks its NUL)."""
    if p + 4 > e:
        return -1, 0, p
    n = int(_rd32(buf, p))
    p += 4
    if p + n > e or (cdr and n < 1):
        return -1, 0, p
    return p, n - 1 if cdr else n, p + n


@kernel(inline="always")
def _align(p: int, base: int, k: int) -> int:
    """``p`` rounded up to a multiple of ``k`` counted from ``base`` (CDR aligns from after its header)."""
    return base + ((p - base + k - 1) // k) * k


@kernel
def _tf_kernel(
    buf: NDArray[np.uint8],
    starts: _I64,
    lens: _I64,
    first: _I64,
    counts: _I64,
    ros1: bool,
    stamp: _I64,
    strs: _I64,
    vals: NDArray[np.uint8],
) -> NDArray[np.bool_]:
    """Parse TFMessages: per transform its stamp (ns), (offset, length) of parent and child names and the 56
    bytes of translation + rotation; False for a message that ends early or is not little-endian CDR.

    Per transform, CDR: int32 sec, uint32 nanosec (aligned to 4), two strings (uint32 length with the NUL,
    aligned to 4), then seven float64 aligned to 8. ROS 1: uint32 seq, sec, nsec, two strings (no NUL), seven
    packed float64. The message starts with the uint32 count of transforms (after the CDR header).
    """
    ok = np.ones(starts.size, dtype=np.bool_)
    cdr = not ros1
    for i in range(starts.size):
        s = starts[i]
        e = s + lens[i]
        if cdr and (lens[i] < 8 or buf[s] != 0 or buf[s + 1] != 1):
            ok[i] = False
            continue
        base = s + 4 if cdr else s
        p = base + 4
        for t in range(counts[i]):
            k = first[i] + t
            if cdr:
                p = _align(p, base, 4)
            else:
                p += 4  # seq
            if p + 8 > e:
                ok[i] = False
                break
            sec: np.int64 = _rd32(buf, p)
            if cdr and sec >= np.int64(1 << 31):
                sec -= np.int64(1 << 32)
            nsec = _rd32(buf, p + 4)
            a, n, p = _string(buf, p + 8, e, cdr)
            if a < 0:
                ok[i] = False
                break
            strs[k, 0] = a
            strs[k, 1] = n
            a, n, p = _string(buf, _align(p, base, 4) if cdr else p, e, cdr)
            if a < 0:
                ok[i] = False
                break
            strs[k, 2] = a
            strs[k, 3] = n
            if cdr:
                p = _align(p, base, 8)
            if p + 56 > e:
                ok[i] = False
                break
            stamp[k] = sec * 1_000_000_000 + nsec
            vals[k, :] = buf[p : p + 56]
            p += 56
    return ok


def _decode_tf_messages(
    raws: list[bytes | memoryview], static: list[bool], types: list[str], decode: _Decoder
) -> tuple[dict[tuple[str, str, bool], tuple[_I64, _F64]], int]:
    """Transforms of the tf messages grouped by (parent, child, static): (stamps ns (m,), values (m, 7)).

    Standard TFMessages are parsed by :func:`_tf_kernel`; others (old ``tf/tfMessage``, unusual layouts,
    messages the kernel refuses) by rosbags. Returns the groups and the number of messages that could not be
    decoded at all.
    """
    n = len(raws)
    if n == 0:
        return {}, 0
    ros1 = decode.ros1
    blob, buf, starts, lens = _concat(raws)
    fast = np.asarray([t == TF_TYPES[0] for t in types]) & _tf_layout(decode.typestore, ros1)
    counts = _gather_u32(buf, starts + (0 if ros1 else 4)).astype(np.int64)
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
    rest = np.flatnonzero(~ok).tolist()
    bad = _decode_tf_generic([raws[i] for i in rest], [static[i] for i in rest], [types[i] for i in rest], decode, out)
    return out, bad


def _decode_tf_generic(
    raws: list[bytes | memoryview],
    static: list[bool],
    types: list[str],
    decode: _Decoder,
    out: dict[tuple[str, str, bool], tuple[_I64, _F64]],
) -> int:
    """Decode tf messages with rosbags, adding their transforms to ``out``; returns how many could not be."""
    rows: dict[tuple[str, str, bool], tuple[list[int], list[_F64]]] = {}
    bad = 0
    for raw, st, ty in zip(raws, static, types, strict=True):
        try:
            msg: Any = decode(raw, ty)
        except Exception:  # a damaged tf message: counted, the others are kept
            bad += 1
            continue
        for ts in msg.transforms:
            key = (normalize_frame(ts.header.frame_id), normalize_frame(ts.child_frame_id), st)
            tr, rot = ts.transform.translation, ts.transform.rotation
            rows.setdefault(key, ([], []))
            rows[key][0].append(ts.header.stamp.sec * 1_000_000_000 + ts.header.stamp.nanosec)
            rows[key][1].append(np.array([tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]))
    for key, (stamps, vs) in rows.items():
        extra = (np.asarray(stamps, dtype=np.int64), np.stack(vs))
        if key in out:
            out[key] = (np.concatenate([out[key][0], extra[0]]), np.concatenate([out[key][1], extra[1]]))
        else:
            out[key] = extra
    return bad
