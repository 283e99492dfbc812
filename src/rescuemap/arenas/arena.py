"""An arena: the solids of a rescue site, its named robot positions, the routes between them, its victims, and
its true geometry.

The true geometry is the union of the arena's solids (``shapes``), the very shapes the simulator turns into
MuJoCo geoms. Its *surface* is the boundary of that union: a face buried in another solid (a wall's foot in
the floor) or pressed against another solid's face (a shelf on the floor, a door header against the wall
beside it) is not part of it and is never sampled.

Distances (``signed_distance``, ``surface_distance``) are exact outside the solids: the distance to a union
is the smallest distance to its members. Inside, the depth returned is that of the deepest solid containing
the point, a lower bound of the distance to the union's boundary that is exact wherever the nearest face of
that solid is not buried in another one. A k-d tree over surface samples (``spacing`` 5 cm) only prunes the
solids that need evaluating; it never approximates a distance.

Which points lie near which solid (``_near``) is found by a bounding-box test; for many points (the
millions of surface samples of a truth grid) the points are first bucketed into coarse cells, so that each
solid tests only the points of the cells its box touches instead of all of them (the same points come out:
the buckets only narrow what the exact test sees).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from rescuemap.checks import check_array, check_finite, check_positive
from rescuemap.errors import ConfigError

from .shapes import Shape, check_points

__all__ = ["ROBOT_KEEPOUT_RADIUS_M", "Arena", "NamedPosition", "Victim", "Waypoints"]

_F64 = NDArray[np.float64]
#: A route: the waypoints (x, y) metres in ``world`` a robot drives through, in order.
Waypoints = tuple[tuple[float, float], ...]

#: Radius of the disc around a named position (centred 5 cm ahead of ``base_link``) that the arena keeps free
#: of any solid but the floor, so that the Mapper (0.53 m x 0.50 m, PTZ reaching 0.40 m ahead) fits there and
#: can pan its head round (project default).
ROBOT_KEEPOUT_RADIUS_M = 0.55
_KEEPOUT_AHEAD_M = 0.05
#: A sample closer than this to another solid (or inside it) is on a hidden face.
_TOUCH_M = 1e-7
#: Slack of the bounding-box prefilter (rotated boxes' bounds carry rounding errors).
_AABB_SLACK_M = 1e-6
#: Spacing of the surface samples behind the k-d tree that prunes distance queries.
_INDEX_SPACING_M = 0.05
#: From this many points on, ``_near`` buckets them first (below it, testing every point is as quick).
_BUCKET_MIN_POINTS = 20_000
#: Edge of the buckets: about a small solid's size, so that one touches a few buckets and a wall a row.
_BUCKET_M = 0.1


@dataclass(frozen=True)
class NamedPosition:
    """A robot position on the floor: ``base_link`` at (x, y) metres, heading ``yaw`` radians (REP 103).

    Raises:
        ConfigError: x, y or yaw is not a finite number.
    """

    name: str
    x: float
    y: float
    yaw: float
    description: str = ""

    def __post_init__(self) -> None:
        for field_name in ("x", "y", "yaw"):
            check_finite(f"position {self.name!r}.{field_name}", getattr(self, field_name))

    @property
    def keepout_center(self) -> tuple[float, float]:
        """Centre (x, y) of the disc kept free for the robot."""
        return (
            self.x + _KEEPOUT_AHEAD_M * math.cos(self.yaw),
            self.y + _KEEPOUT_AHEAD_M * math.sin(self.yaw),
        )

    def as_tuple(self) -> tuple[float, float, float]:
        """(x, y, yaw)."""
        return (self.x, self.y, self.yaw)


@dataclass(frozen=True)
class Victim:
    """A victim mannequin: its name, where it lies (x, y, z of its torso) and the shapes it is made of."""

    name: str
    center: tuple[float, float, float]
    pose: str
    shape_names: tuple[str, ...]


class Arena:
    """A rescue arena built from code and a seed (see :mod:`rescuemap.arenas.library`).

    Attributes:
        name: the arena's name (``yellow``, ``orange``, ``red``).
        seed: the seed its variable parts (debris, rubble) were drawn with.
        description: one line.
        shapes: the solids, each with a unique name; the first is the floor.
        positions: named robot positions, in order; at least ``"1"``, ``"2"``, ``"3"``.
        routes: (start, goal) position names -> the waypoints between them (see :meth:`route`).
        victims: the victim mannequins.
        extent: (xmin, ymin, xmax, ymax) metres of the floor.
        floor_z: height of the floor's top surface (0).

    Raises:
        ConfigError: two shapes or two positions share a name, or a route names a position the arena lacks.
        ArrayError: a route's waypoints are not finite (x, y) pairs.
    """

    def __init__(
        self,
        name: str,
        seed: int,
        description: str,
        shapes: Sequence[Shape],
        positions: Sequence[NamedPosition],
        victims: Sequence[Victim] = (),
        *,
        extent: tuple[float, float, float, float],
        floor_z: float = 0.0,
        routes: Mapping[tuple[str, str], Sequence[tuple[float, float]]] | None = None,
    ) -> None:
        self.name = name
        self.seed = seed
        self.description = description
        self.shapes: tuple[Shape, ...] = tuple(shapes)
        self.victims: tuple[Victim, ...] = tuple(victims)
        self.extent = extent
        self.floor_z = floor_z
        names = [s.name for s in self.shapes]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"arena {name!r}: shape names must be unique, repeated: {', '.join(dup)}")
        self._by_name = {s.name: i for i, s in enumerate(self.shapes)}
        self.positions: Mapping[str, NamedPosition] = {p.name: p for p in positions}
        if len(self.positions) != len(positions):
            raise ConfigError(f"arena {name!r}: position names must be unique")
        self.routes: Mapping[tuple[str, str], Waypoints] = {
            ends: self._check_route(ends, waypoints) for ends, waypoints in (routes or {}).items()
        }
        bounds = [s.aabb() for s in self.shapes]
        self._lo = np.array([b[0] for b in bounds]).reshape(-1, 3)
        self._hi = np.array([b[1] for b in bounds]).reshape(-1, 3)
        self._index: cKDTree | None = None

    # ----------------------------------------------------------------------------------------------- lookup
    def position(self, name: str) -> NamedPosition:
        """The named position ``name``.

        Raises:
            ConfigError: the arena has no position ``name`` (the message lists the known ones).
        """
        try:
            return self.positions[str(name)]
        except KeyError:
            known = ", ".join(self.positions)
            raise ConfigError(f"arena {self.name!r} has no position {name!r}; known positions: {known}") from None

    def route(self, start: str, goal: str) -> Waypoints | None:
        """The waypoints from position ``start`` to position ``goal``, the goal itself left out (the robot drives
        through them, then to the goal): the route the arena gives between the two, or the reverse of the one it
        gives from ``goal`` to ``start``; None if it gives neither."""
        if (start, goal) in self.routes:
            return self.routes[(start, goal)]
        back = self.routes.get((goal, start))
        return None if back is None else back[::-1]

    def _check_route(self, ends: tuple[str, str], waypoints: Sequence[tuple[float, float]]) -> Waypoints:
        missing = [p for p in ends if p not in self.positions]
        if missing:
            raise ConfigError(f"arena {self.name!r}: the route {ends[0]} -> {ends[1]} names no position {missing[0]!r}")
        if len(waypoints) == 0:
            return ()
        xy = check_array(f"arena {self.name!r} route {ends[0]} -> {ends[1]}", waypoints, (None, 2))
        return tuple((float(x), float(y)) for x, y in xy)

    def shape(self, name: str) -> Shape:
        """The shape called ``name``.

        Raises:
            ConfigError: the arena has no shape ``name``.
        """
        try:
            return self.shapes[self._by_name[name]]
        except KeyError:
            raise ConfigError(f"arena {self.name!r} has no shape {name!r}") from None

    def bounds(self) -> tuple[_F64, _F64]:
        """Axis-aligned bounds (lo (3,), hi (3,)) of all the solids."""
        return self._lo.min(axis=0), self._hi.max(axis=0)

    def summary(self) -> dict[str, Any]:
        """Counts and sizes, for listings and reports."""
        kinds: dict[str, int] = {}
        for s in self.shapes:
            kinds[s.kind] = kinds.get(s.kind, 0) + 1
        return {
            "name": self.name,
            "seed": self.seed,
            "description": self.description,
            "extent_m": list(self.extent),
            "shapes": len(self.shapes),
            "kinds": kinds,
            "positions": {p.name: [round(v, 4) for v in p.as_tuple()] for p in self.positions.values()},
            "victims": [v.name for v in self.victims],
        }

    # ----------------------------------------------------------------------------------------- true geometry
    def _near(
        self, p: _F64, reach: _F64 | float, *, owner: NDArray[np.int64] | None = None
    ) -> list[tuple[int, NDArray[np.intp]]]:
        """For each shape, the sorted indices of the points whose distance to its AABB is at most ``reach``
        (a number, or (n,) one per point); with ``owner`` (n,) shape indices (-1: none), leaving out the
        shape's own points."""
        r: _F64 | float = float(reach) if np.ndim(reach) == 0 else np.asarray(reach, dtype=np.float64)
        if len(p) >= _BUCKET_MIN_POINTS:
            return self._near_bucketed(p, r, owner)
        out = []
        for i in range(len(self.shapes)):
            idx = np.flatnonzero(self._within_aabb(i, p, r))
            if owner is not None:
                idx = idx[owner[idx] != i]
            if idx.size:
                out.append((i, idx))
        return out

    def _within_aabb(self, i: int, p: _F64, r: _F64 | float) -> NDArray[np.bool_]:
        """Whether each point (n, 3) is within ``r`` of shape ``i``'s AABB: the exact test of ``_near``."""
        gap = np.maximum(np.maximum(self._lo[i] - p, p - self._hi[i]), 0.0)
        return np.asarray(np.einsum("ij,ij->i", gap, gap) <= np.square(r))

    def _near_bucketed(
        self, p: _F64, r: _F64 | float, owner: NDArray[np.int64] | None
    ) -> list[tuple[int, NDArray[np.intp]]]:
        """``_near`` for many points: bucket them by a coarse grid, test each shape on its buckets' points.

        The points are sorted by (bucket, owner), so that a shape's own points, which ``owner`` leaves out, are
        one stretch of each bucket that is never gathered (the floor's buckets hold millions of its samples).
        """
        n_shapes = len(self.shapes)
        # Column by column: reductions over axis 0 of an (n, 3) array are several times slower.
        cols = [np.floor(p[:, a] / _BUCKET_M).astype(np.int64) for a in range(3)]
        c0 = np.array([c.min() for c in cols])
        dims = tuple(int(c.max() - lo + 1) for c, lo in zip(cols, c0, strict=True))
        lin = np.ravel_multi_index(tuple(c - lo for c, lo in zip(cols, c0, strict=True)), dims)
        # Owners shifted by one: -1, a point of no shape, sorts first within its bucket.
        span = n_shapes + 1 if owner is not None else 1
        key = lin * span + (owner + 1 if owner is not None else 0)
        order = np.argsort(key, kind="stable")
        key = key[order]
        # The slack keeps a point whose rounded gap passes the exact test inside the buckets looked at.
        grow = float(np.max(r)) + _AABB_SLACK_M
        out = []
        for i in range(n_shapes):
            a = np.maximum(np.floor((self._lo[i] - grow) / _BUCKET_M).astype(np.int64) - c0, 0)
            b = np.minimum(np.floor((self._hi[i] + grow) / _BUCKET_M).astype(np.int64) - c0, np.array(dims) - 1)
            if np.any(a > b):
                continue
            ranges = np.meshgrid(*(np.arange(lo, hi + 1) for lo, hi in zip(a, b, strict=True)), indexing="ij")
            cells = np.ravel_multi_index(tuple(g.ravel() for g in ranges), dims) * span
            if owner is None:
                first, last = np.searchsorted(key, cells), np.searchsorted(key, cells + span)
            else:
                first = np.concatenate((np.searchsorted(key, cells), np.searchsorted(key, cells + i + 2)))
                last = np.concatenate((np.searchsorted(key, cells + i + 1), np.searchsorted(key, cells + span)))
            count = last - first
            total = int(count.sum())
            if total == 0:
                continue
            # The positions first[c] .. last[c] - 1 of every stretch, concatenated.
            offsets = np.repeat(first - (np.cumsum(count) - count), count)
            cand = order[offsets + np.arange(total)]
            ri = r if isinstance(r, float) else r[cand]
            idx = np.sort(cand[self._within_aabb(i, p[cand], ri)])
            if idx.size:
                out.append((i, idx))
        return out

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (n, 3) of ``world`` lies in a solid (surfaces included).

        Raises:
            ArrayError: ``points`` is not (n, 3) (or one (3,) point) or not finite.
        """
        p = check_points(points)
        inside = np.zeros(len(p), dtype=bool)
        for i, idx in self._near(p, _AABB_SLACK_M):
            inside[idx] |= self.shapes[i].contains(p[idx])
        return inside

    def signed_distance(self, points: ArrayLike) -> _F64:
        """Signed distance (n,) metres from points (n, 3) to the true surface: > 0 outside, < 0 inside.

        Exact outside the solids; inside, the depth in the deepest solid that contains the point (a lower
        bound of the distance to the union's surface, exact unless that solid's nearest face is buried in
        another).

        Raises:
            ArrayError: ``points`` is not (n, 3) (or one (3,) point) or not finite.
        """
        p = check_points(points)
        upper, _ = self._surface_index().query(p)
        upper = np.asarray(upper, dtype=np.float64) + 1e-9
        best_out = np.full(len(p), np.inf)
        depth = np.zeros(len(p))
        inside = np.zeros(len(p), dtype=bool)
        for i, idx in self._near(p, upper):
            d = self.shapes[i].signed_distance(p[idx])
            neg = d <= 0.0
            inside[idx[neg]] = True
            depth[idx[neg]] = np.maximum(depth[idx[neg]], -d[neg])
            pos = ~neg
            best_out[idx[pos]] = np.minimum(best_out[idx[pos]], d[pos])
        return np.where(inside, -depth, best_out)

    def surface_distance(self, points: ArrayLike) -> _F64:
        """Distance (n,) metres from points (n, 3) to the nearest true surface (see ``signed_distance``).

        Raises:
            ArrayError: ``points`` is not (n, 3) (or one (3,) point) or not finite.
        """
        return np.abs(self.signed_distance(points))

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> _F64:
        """Points (n, 3) of ``world`` on the true surface, about one per ``spacing_m**2`` of visible area.

        Raises:
            ConfigError: ``spacing_m`` is not a finite number > 0.
        """
        points, _, _ = self.sample_surface_with_normals(spacing_m, rng)
        return points

    def sample_surface_with_normals(
        self, spacing_m: float, rng: np.random.Generator
    ) -> tuple[_F64, _F64, NDArray[np.int64]]:
        """Surface points (n, 3), their outward unit normals (n, 3) and the index of the shape of each (n,).

        Samples of a face buried in another solid, or lying on another solid's face (two solids touching face
        to face, like a shelf standing on the floor), are dropped: neither face can be seen.

        Raises:
            ConfigError: ``spacing_m`` is not a finite number > 0.
        """
        check_positive("spacing_m", spacing_m)
        pts, nrm, owner = [], [], []
        for i, s in enumerate(self.shapes):
            p, n = s.sample_surface(spacing_m, rng)
            pts.append(p)
            nrm.append(n)
            owner.append(np.full(len(p), i, dtype=np.int64))
        P, N, own = np.vstack(pts), np.vstack(nrm), np.concatenate(owner)
        buried = np.zeros(len(P), dtype=bool)
        for i, others in self._near(P, _AABB_SLACK_M, owner=own):
            buried[others] |= self.shapes[i].signed_distance(P[others]) <= _TOUCH_M
        keep = ~buried
        return P[keep], N[keep], own[keep]

    def _surface_index(self) -> cKDTree:
        if self._index is None:
            rng = np.random.default_rng(0)
            pts = self.sample_surface(_INDEX_SPACING_M, rng)
            self._index = cKDTree(pts)
        return self._index

    def clearance(self, x: float, y: float, radius: float, *, z_lo: float = 0.005, z_hi: float = 0.6) -> float:
        """Smallest distance from the vertical disc stack at (x, y) of ``radius`` to any solid but the floor.

        Probes a cylinder of points between heights ``z_lo`` and ``z_hi``; > 0 means the space is free.
        """
        ang = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        rings = [np.column_stack((x + r * np.cos(ang), y + r * np.sin(ang))) for r in np.linspace(0, radius, 5)]
        xy = np.vstack(rings)
        zs = np.linspace(z_lo, z_hi, 8)
        pts = np.column_stack((np.repeat(xy, len(zs), axis=0), np.tile(zs, len(xy))))
        best = np.inf
        for i, idx in self._near(pts, 0.5):
            if self.shapes[i].kind == "floor":
                continue
            best = min(best, float(np.min(self.shapes[i].signed_distance(pts[idx]))))
        return best
