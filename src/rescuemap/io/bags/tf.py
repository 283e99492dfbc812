"""A tf buffer for whole bags: the transforms of ``/tf`` and ``/tf_static``, looked up at many stamps at once.

It follows tf2's ``BufferCore`` where it matters for mapping:

* a transform ``parent -> child`` is stored on the child, with its stamp (int64 nanoseconds);
* frame names lose a leading ``/`` (ROS 1 habit), as tf2's ``stripSlash`` does;
* a transform with a NaN (or infinite) value is refused, and so is one whose quaternion has
  ``|x^2 + y^2 + z^2 + w^2 - 1| >= 10e-3`` (tf2's ``QUATERNION_NORMALIZATION_TOLERANCE``, on the *squared*
  norm); within it the quaternion is renormalised. A self transform (child = parent) or an empty name is refused;
* a static transform holds at every time; a dynamic one is interpolated between the two samples around the
  stamp (linear in translation, slerp in rotation), exact at a sample, and never extrapolated: before the first
  or after the last sample the lookup fails (tf2's ExtrapolationException);
* a frame with two parents, or published both static and dynamic, is an error (tf2 would let the last writer
  win silently; a map made from such a bag would be wrong without a word).

Transforms are 4x4 float64 ``A2B`` matrices (:mod:`rescuemap.geometry.frames`): ``child2parent`` maps points given in
the child frame into the parent frame. Lookups never fall back to the identity: a frame that is missing or not
connected raises :class:`~rescuemap.errors.BagError` naming it and listing the frames present.

This module keeps the tree over time; the maths (quaternions to matrices, slerp, inverses) is the geometry's
(:mod:`rescuemap.geometry.quaternions`, :mod:`rescuemap.geometry.frames`), called unchecked on the lookup path
because :meth:`TfBuffer.add` has validated and renormalised every quaternion already.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, BagError
from rescuemap.geometry.frames import invert_transform
from rescuemap.geometry.quaternions import TF2_QUATERNION_TOLERANCE, quaternion_to_matrix, slerp

__all__ = ["TF2_QUATERNION_TOLERANCE", "TfBuffer", "normalize_frame"]

_F64 = NDArray[np.float64]


def normalize_frame(name: str) -> str:
    """A frame name as tf2 stores it: without a leading ``/``."""
    return name[1:] if name.startswith("/") else name


@dataclass(frozen=True)
class _Edge:
    """All samples of one ``child -> parent`` transform, sorted by stamp."""

    parent: str
    child: str
    static: bool
    stamps_ns: NDArray[np.int64]
    translations: _F64
    quaternions: _F64

    def at(self, stamps_ns: NDArray[np.int64]) -> tuple[_F64, NDArray[np.bool_]]:
        """``child2parent`` (n, 4, 4) at ``stamps_ns`` (n,) and whether each could be found without extrapolating."""
        n = stamps_ns.size
        T = np.zeros((n, 4, 4))
        T[:, 3, 3] = 1.0
        if self.static:
            # A static frame keeps its latest value at every time (tf2's StaticCache holds one).
            T[:, :3, :3] = quaternion_to_matrix(self.quaternions[-1], check=False)
            T[:, :3, 3] = self.translations[-1]
            return T, np.ones(n, dtype=bool)
        t = self.stamps_ns
        i = np.searchsorted(t, stamps_ns, side="right") - 1
        ic = np.clip(i, 0, t.size - 1)
        exact = (i >= 0) & (t[ic] == stamps_ns)
        inside = (i >= 0) & (i < t.size - 1)
        ok = exact | inside
        j = np.minimum(ic + 1, t.size - 1)
        span = (t[j] - t[ic]).astype(np.float64)
        frac = np.where(exact | ~inside, 0.0, (stamps_ns - t[ic]).astype(np.float64) / np.where(span > 0, span, 1.0))
        q = slerp(self.quaternions[ic], self.quaternions[j], frac, check=False)
        p = self.translations[ic] + frac[:, None] * (self.translations[j] - self.translations[ic])
        T[:, :3, :3] = quaternion_to_matrix(q, check=False)
        T[:, :3, 3] = p
        return T, ok


class TfBuffer:
    """Transforms of a whole recording; fill with :meth:`add`, then query with :meth:`lookup`.

    ``rejected`` counts refused transforms by reason (``nan``, ``denormalized_quaternion``, ``self_transform``,
    ``empty_frame_id``), ``repeated`` the samples dropped because their edge already had one at that stamp
    (tf2 keeps the first and warns TF_REPEATED_DATA), ``renormalized`` the quaternions renormalised
    (those off unit norm by more than 1e-9 in the square; rounding below that is not counted).
    ``refused_edges`` holds the same counts per ``(parent, child)`` and ``refused_topics`` the tf topics that
    could not be read at all (a wrong message type): a frame whose every transform to its parent was refused
    must not silently become a root (:meth:`refusals_above`).
    """

    def __init__(self) -> None:
        self._parts: dict[str, list[tuple[str, bool, NDArray[np.int64], _F64, _F64]]] = {}
        self._edges: dict[str, _Edge] | None = None
        self.rejected: Counter[str] = Counter()
        self.refused_edges: dict[tuple[str, str], Counter[str]] = {}
        self.refused_topics: dict[str, tuple[str, int]] = {}
        self.repeated = 0
        self.renormalized = 0

    def add(
        self,
        parent: str,
        child: str,
        stamps_ns: ArrayLike,
        translations: ArrayLike,
        quaternions_xyzw: ArrayLike,
        *,
        static: bool,
    ) -> int:
        """Add samples of ``child -> parent``: stamps (n,) int ns, translations (n, 3) m, quaternions (n, 4)
        (a single sample may be given as (3,) and (4,)).

        Returns how many were accepted; the rest (NaN, a quaternion off unit norm, an empty or self frame) are
        counted in :attr:`rejected`, as tf2 drops them with a warning.

        Raises:
            ArrayError: the arrays have other shapes, or their lengths differ.
        """
        parent, child = normalize_frame(parent), normalize_frame(child)
        s = check_array("stamps_ns", np.reshape(stamps_ns, -1), (None,), dtype=np.int64)
        # Non-finite values are data to count, not errors: they are checked row by row below.
        p = check_array("translations", np.atleast_2d(translations), (None, 3), finite=False)
        q = check_array("quaternions_xyzw", np.atleast_2d(quaternions_xyzw), (None, 4), finite=False)
        if not (s.size == p.shape[0] == q.shape[0]):
            raise ArrayError(f"transform {parent} -> {child}: {s.size} stamps, {p.shape[0]} translations, "
                             f"{q.shape[0]} rotations")  # fmt: skip
        if not parent or not child:
            self._refuse(parent, child, "empty_frame_id", s.size)
            return 0
        if parent == child:
            self._refuse(parent, child, "self_transform", s.size)
            return 0
        finite = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
        with np.errstate(over="ignore"):  # a huge component squares to inf: off unit norm, refused below
            norm2 = np.sum(np.where(np.isfinite(q), q, 0.0) ** 2, axis=1)
        unit = np.abs(norm2 - 1.0) < TF2_QUATERNION_TOLERANCE
        self._refuse(parent, child, "nan", int(np.count_nonzero(~finite)))
        self._refuse(parent, child, "denormalized_quaternion", int(np.count_nonzero(finite & ~unit)))
        keep = finite & unit
        if not np.any(keep):
            return 0
        q = q[keep] / np.sqrt(norm2[keep])[:, None]
        self.renormalized += int(np.count_nonzero(np.abs(norm2[keep] - 1.0) > 1e-9))
        self._parts.setdefault(child, []).append((parent, bool(static), s[keep], p[keep], q))
        self._edges = None
        return int(np.count_nonzero(keep))

    def _refuse(self, parent: str, child: str, reason: str, n: int) -> None:
        self.rejected[reason] += n
        if n:
            self.refused_edges.setdefault((parent, child), Counter())[reason] += n

    def refuse_topic(self, topic: str, msgtype: str, messages: int) -> None:
        """Record that ``topic`` (``/tf`` or ``/tf_static``) has type ``msgtype``, so none of its ``messages``
        could be read as transforms (counted as ``wrong_type``)."""
        self.refused_topics[topic] = (msgtype, messages)
        self.rejected["wrong_type"] += messages

    def refusals_above(self, frame: str) -> str:
        """What was refused that could have given ``frame`` a parent: the edges ``parent -> frame`` whose every
        sample was refused and the unreadable tf topics, by reason; ``""`` when nothing was.

        Raises:
            BagError: the tree is malformed (a loop, two parents, static and dynamic at once).
        """
        frame = normalize_frame(frame)
        if frame in self._build():
            return ""  # the frame has a parent: whatever was refused left some samples
        # A self transform could not have been a parent.
        return self._describe_refused(lambda parent, child: child == frame and parent != child)

    def _describe_refused(self, keep: Callable[[str, str], bool]) -> str:
        parts = [
            f"{parent or '(empty)'} -> {child or '(empty)'} ({', '.join(f'{k} {v}' for k, v in sorted(c.items()))})"
            for (parent, child), c in sorted(self.refused_edges.items())
            if keep(parent, child)
        ]
        parts += [f"{t} has type {ty} ({n} messages)" for t, (ty, n) in sorted(self.refused_topics.items())]
        return "; ".join(parts)

    # -- structure -----------------------------------------------------------------------------------------

    def _build(self) -> dict[str, _Edge]:
        if self._edges is not None:
            return self._edges
        edges: dict[str, _Edge] = {}
        for child, parts in self._parts.items():
            parents = sorted({part[0] for part in parts})
            if len(parents) > 1:
                raise BagError(f"frame {child!r} has more than one parent in the tf tree: {', '.join(parents)}")
            kinds = {part[1] for part in parts}
            if len(kinds) > 1:
                raise BagError(f"frame {child!r} is published both on /tf and /tf_static")
            s = np.concatenate([part[2] for part in parts])
            p = np.concatenate([part[3] for part in parts])
            q = np.concatenate([part[4] for part in parts])
            order = np.argsort(s, kind="stable")
            s, p, q = s[order], p[order], q[order]
            first = np.ones(s.size, dtype=bool)
            first[1:] = s[1:] != s[:-1]
            self.repeated += int(np.count_nonzero(~first))
            static = kinds.pop()
            edges[child] = _Edge(parents[0], child, static, s[first], p[first], q[first])
            # Kept as one part: a buffer that grows while it is read (a live stream) builds again and again, and
            # must neither count a repeated stamp twice nor sort its whole past each time.
            self._parts[child] = [(parents[0], static, s[first], p[first], q[first])]
        self._edges = edges
        return edges

    def forget_before(self, stamp_ns: int) -> None:
        """Drop the dynamic samples older than ``stamp_ns`` that no lookup at or after it needs (each edge keeps
        the last sample before it), as tf2's cache forgets what is older than its cache time; static transforms
        are kept. A live stream calls this so that the buffer holds a window, not the whole run.

        Raises:
            BagError: the tree is malformed (a loop, two parents, static and dynamic at once).
        """
        for child, e in self._build().items():
            if e.static:
                continue
            keep = max(int(np.searchsorted(e.stamps_ns, stamp_ns, side="right")) - 1, 0)
            if keep:
                self._parts[child] = [(e.parent, False, e.stamps_ns[keep:], e.translations[keep:],
                                       e.quaternions[keep:])]  # fmt: skip
                self._edges = None

    @property
    def samples(self) -> int:
        """How many transform samples the buffer holds (after :meth:`forget_before`)."""
        return sum(part[2].size for parts in self._parts.values() for part in parts)

    @property
    def frames(self) -> list[str]:
        """Every frame named by a transform (parents and children), sorted.

        Raises:
            BagError: a frame has two parents, or is published both on /tf and /tf_static.
        """
        edges = self._build()
        return sorted(set(edges) | {e.parent for e in edges.values()})

    def __contains__(self, frame: str) -> bool:
        return normalize_frame(frame) in set(self.frames)

    def _path_to_root(self, frame: str) -> list[_Edge]:
        edges = self._build()
        path: list[_Edge] = []
        seen = {frame}
        while frame in edges:
            e = edges[frame]
            path.append(e)
            frame = e.parent
            if frame in seen:
                raise BagError(f"the tf tree has a loop through frame {frame!r}")
            seen.add(frame)
        return path

    def root_of(self, frame: str, what: str = "") -> str:
        """The root of the tree that holds ``frame``; ``what`` says what the frame is, in the error's message.

        Raises:
            BagError: ``frame`` is not in the tf tree (listing the frames present), or the tree is malformed (a
                loop, two parents, static and dynamic at once).
        """
        frame = normalize_frame(frame)
        self._require(frame, what)
        path = self._path_to_root(frame)
        return path[-1].parent if path else frame

    def roots(self) -> list[str]:
        """The roots of the tf forest, sorted.

        Raises:
            BagError: the tree is malformed (a loop, two parents, static and dynamic at once).
        """
        return sorted({self.root_of(f) for f in self.frames})

    def _require(self, frame: str, what: str) -> None:
        if frame not in set(self.frames):
            present = ", ".join(self.frames) or "none"
            refused = self._describe_refused(lambda parent, child: frame in (parent, child))
            refused = f"; refused: {refused}" if refused else ""
            raise BagError(f"frame {frame!r}{what} is not in the tf tree (frames present in /tf and /tf_static: "
                           f"{present}){refused}")  # fmt: skip

    # -- lookup -------------------------------------------------------------------------------------------

    def latest_common_time(self, target: str, source: str) -> int | None:
        """The latest stamp (int ns) at which every dynamic link of the chain ``source -> target`` has data, as
        tf2's ``getLatestCommonTime``: a lookup at a stamp up to it is final (later samples of the links cannot
        change it). ``INT64_MAX`` when every link is static, None when a frame is missing or the two lie in
        different trees (a live stream may still bring the missing links).

        Raises:
            BagError: the tree is malformed (a loop, two parents, static and dynamic at once).
        """
        target, source = normalize_frame(target), normalize_frame(source)
        if target == source:
            return int(np.iinfo(np.int64).max)
        frames = set(self.frames)
        if source not in frames or target not in frames:
            return None
        up_s, up_t = self._path_to_root(source), self._path_to_root(target)
        if (up_s[-1].parent if up_s else source) != (up_t[-1].parent if up_t else target):
            return None
        while up_s and up_t and up_s[-1] is up_t[-1]:  # the links above the common ancestor are not used
            up_s.pop()
            up_t.pop()
        latest = [int(e.stamps_ns[-1]) for e in up_s + up_t if not e.static]
        return min(latest, default=int(np.iinfo(np.int64).max))

    def lookup(self, target: str, source: str, stamps_ns: ArrayLike) -> tuple[_F64, NDArray[np.bool_]]:
        """``source2target`` (n, 4, 4) at ``stamps_ns`` (n,) and a mask (n,) of the stamps where it exists.

        A stamp fails (mask False, matrix undefined) when a dynamic link of the chain has no sample at or around
        it: that is data, not an error.

        Raises:
            BagError: a frame missing from the tree, or the two frames in different trees (naming them and listing
                the frames present), or a malformed tree.
        """
        target, source = normalize_frame(target), normalize_frame(source)
        s = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n = s.size
        if target == source:
            return np.broadcast_to(np.eye(4), (n, 4, 4)).copy(), np.ones(n, dtype=bool)
        self._require(source, " (the sensor frame)")
        self._require(target, " (the fixed frame)")
        up_s = self._path_to_root(source)
        up_t = self._path_to_root(target)
        root_s = up_s[-1].parent if up_s else source
        root_t = up_t[-1].parent if up_t else target
        if root_s != root_t:
            raise BagError(
                f"no transform from {source!r} to {target!r}: they are in different tf trees (roots {root_s!r} "
                f"and {root_t!r}); frames present: {', '.join(self.frames)}"
            )
        # Drop the common part of the two paths: both end at the root.
        while up_s and up_t and up_s[-1] is up_t[-1]:
            up_s.pop()
            up_t.pop()
        ok = np.ones(n, dtype=bool)
        src2anc = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        for e in up_s:  # source -> ... -> common ancestor
            T, good = e.at(s)
            src2anc = T @ src2anc
            ok &= good
        tgt2anc = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        for e in up_t:
            T, good = e.at(s)
            tgt2anc = T @ tgt2anc
            ok &= good
        if not up_t:
            return src2anc, ok
        # Products of the validated samples: rigid up to rounding, so not checked again.
        return invert_transform(tgt2anc, check=False) @ src2anc, ok
