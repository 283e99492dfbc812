"""Solid primitives of the arenas, each with its exact true geometry.

Every shape is a closed solid in frame ``world`` (metres) and answers, in batches:

- ``signed_distance(points (n, 3)) -> (n,)``: exact Euclidean signed distance to its surface, negative inside;
- ``contains(points (n, 3)) -> bool (n,)``: ``signed_distance <= 0`` (a closed solid: the surface is inside);
- ``sample_surface(spacing_m, rng) -> (points (k, 3), normals (k, 3))``: points on the surface with about one
  sample per ``spacing_m**2`` of area (stratified where the surface unrolls to rectangles), with unit outward
  normals;
- ``aabb() -> (lo (3,), hi (3,))``: an axis-aligned box that contains the solid.

The simulator turns the same shapes into MuJoCo geoms (``rescuemap.sim.mjcf``); this module knows nothing of
MuJoCo. A rotation is a (3, 3) matrix whose columns are the shape's local axes in ``world``; a cylinder and a
capsule lie along their local z axis, as MuJoCo's do. Convex meshes are given by their vertices in ``world``
and are the convex hull of them (MuJoCo collides meshes by their convex hull, so a convex mesh behaves the
same for rays and for contacts).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from rescuemap.checks import check_array, check_positive
from rescuemap.errors import ArrayError, ConfigError, PoseError
from rescuemap.geometry.frames import rotation_z as rotation_about_z  # the arenas' name for it

__all__ = [
    "MATERIALS",
    "Box",
    "Capsule",
    "ConvexMesh",
    "Cylinder",
    "Shape",
    "Sphere",
    "check_points",
    "rotation_about_z",
]

#: Materials a shape may be made of; the simulator maps each to a colour (and could map it to acoustics).
MATERIALS = ("floor", "plywood", "wood", "pipe", "metal", "concrete", "rubble", "victim", "cloth", "foam")

_F64 = NDArray[np.float64]
#: Rows per matrix product when rotating many points: OpenBLAS threads a tall (n, 3) @ (3, 3) product, and on a
#: busy 2-core machine its threads wait more than they compute (5 M points: 0.4-2 s in one product, 0.07 s in
#: pieces of this many rows, with bit-identical results, pinned in the tests).
_MATMUL_ROWS = 8192


def check_points(points: ArrayLike, name: str = "points") -> _F64:
    """``points`` as a float64 array (n, 3); one point (3,) becomes (1, 3).

    Raises:
        ArrayError: ``points`` is not numeric, not (n, 3) or (3,), or not finite.
    """
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ArrayError(f"{name} must be an array of float64: {err}") from err
    return check_array(name, p.reshape(1, 3) if p.shape == (3,) else p, (None, 3))


def _check_vec3(name: str, value: ArrayLike) -> _F64:
    return check_array(name, value, (3,))


def _check_rotation(name: str, value: ArrayLike | None) -> _F64:
    if value is None:
        return np.eye(3)
    R = check_array(name, value, (3, 3))
    if not (np.max(np.abs(R.T @ R - np.eye(3))) <= 1e-9 and np.linalg.det(R) > 0):
        raise PoseError(f"{name} is not a rotation (orthonormal, det +1)")
    return R


def _times(v: _F64, m: _F64) -> _F64:
    """``v @ m`` for points or vectors ``v`` (n, 3) and a (3, 3) ``m``, in pieces of ``_MATMUL_ROWS`` rows."""
    out = np.empty((len(v), 3))
    for start in range(0, len(v), _MATMUL_ROWS):
        stop = start + _MATMUL_ROWS
        np.matmul(v[start:stop], m, out=out[start:stop])
    return out


def _unit_sphere(n: int, rng: np.random.Generator, *, upper: bool = False) -> _F64:
    """``n`` uniform directions on the unit sphere (the upper half, z >= 0, if ``upper``); Archimedes' way."""
    z = rng.uniform(0.0 if upper else -1.0, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.column_stack((r * np.cos(phi), r * np.sin(phi), z))


def _jittered_grid(a: float, b: float, spacing: float, rng: np.random.Generator) -> _F64:
    """Stratified samples (k, 2) on the rectangle [-a/2, a/2] x [-b/2, b/2]: one jittered point per cell."""
    na = max(1, math.ceil(a / spacing))
    nb = max(1, math.ceil(b / spacing))
    i, j = np.meshgrid(np.arange(na), np.arange(nb), indexing="ij")
    u = (i.ravel() + rng.random(i.size)) / na - 0.5
    v = (j.ravel() + rng.random(j.size)) / nb - 0.5
    return np.column_stack((u * a, v * b))


def _check_spacing(spacing_m: float) -> float:
    return check_positive("spacing_m", spacing_m)


@dataclass(frozen=True, eq=False)
class Shape(ABC):
    """A closed solid with a name (unique in its arena), a material and a kind (wall, ramp, victim, ...).

    The batch methods trust their ``points`` (n, 3) float64: the arena (:class:`~rescuemap.arenas.Arena`) checks
    them once before asking each of its shapes.

    Raises:
        ConfigError: the name is empty, the material unknown, or a size not > 0 (and, for a mesh, its vertices
            span no volume).
        ArrayError: a centre, size, rotation or the vertices have the wrong shape or are not finite.
        PoseError: the rotation is not one (orthonormal, determinant +1).
    """

    name: str
    material: str = field(default="plywood", kw_only=True)
    kind: str = field(default="structure", kw_only=True)

    type_name: ClassVar[str] = "shape"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"shape name must be a non-empty string, got {self.name!r}")
        if self.material not in MATERIALS:
            raise ConfigError(f"shape {self.name!r}: material must be one of {', '.join(MATERIALS)}")

    @abstractmethod
    def signed_distance(self, points: ArrayLike) -> _F64:
        """Exact signed distance (n,) metres from ``points`` (n, 3) to the surface; negative inside."""

    @abstractmethod
    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        """Points (k, 3) on the surface, about one per ``spacing_m**2``, with outward unit normals (k, 3).

        Raises:
            ConfigError: ``spacing_m`` is not a finite number > 0.
        """

    @abstractmethod
    def aabb(self) -> tuple[_F64, _F64]:
        """Axis-aligned bounds (lo (3,), hi (3,)) in ``world`` that contain the solid."""

    @abstractmethod
    def area(self) -> float:
        """Surface area in square metres."""

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (n, 3) is in the closed solid."""
        return self.signed_distance(points) <= 0.0


@dataclass(frozen=True, eq=False)
class _Oriented(Shape):
    """A shape with a centre and a rotation (local axes as columns)."""

    center: ArrayLike = (0.0, 0.0, 0.0)
    rotation: ArrayLike | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "center", _check_vec3(f"{self.name}.center", self.center))
        object.__setattr__(self, "rotation", _check_rotation(f"{self.name}.rotation", self.rotation))

    @property
    def rot(self) -> _F64:
        """The rotation (3, 3), local -> world."""
        return self.rotation  # type: ignore[return-value]

    @property
    def c(self) -> _F64:
        """The centre (3,) in ``world``."""
        return self.center  # type: ignore[return-value]

    def to_local(self, points: ArrayLike) -> _F64:
        """Coordinates (n, 3) of ``points`` in the shape's local frame."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return _times(p - self.c, self.rot)

    def to_world(self, local: _F64, normals: _F64) -> tuple[_F64, _F64]:
        return _times(local, self.rot.T) + self.c, _times(normals, self.rot.T)

    def _aabb_of_half_extents(self, half: _F64) -> tuple[_F64, _F64]:
        ext = np.abs(self.rot) @ half
        return self.c - ext, self.c + ext


@dataclass(frozen=True, eq=False)
class Box(_Oriented):
    """A box of half sizes ``half_size`` (3,) about ``center``, axes given by ``rotation``."""

    half_size: ArrayLike = (0.5, 0.5, 0.5)
    type_name: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        super().__post_init__()
        h = _check_vec3(f"{self.name}.half_size", self.half_size)
        if not np.all(h > 0):
            raise ConfigError(f"{self.name}.half_size must be > 0, got {h.tolist()}")
        object.__setattr__(self, "half_size", h)

    @property
    def h(self) -> _F64:
        return self.half_size  # type: ignore[return-value]

    def signed_distance(self, points: ArrayLike) -> _F64:
        d = np.abs(self.to_local(points)) - self.h
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
        inside = np.minimum(np.max(d, axis=1), 0.0)
        return np.asarray(outside + inside, dtype=np.float64)

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        s = _check_spacing(spacing_m)
        pts, nrm = [], []
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            for sign in (-1.0, 1.0):
                uv = _jittered_grid(2 * self.h[u], 2 * self.h[v], s, rng)
                p = np.zeros((len(uv), 3))
                p[:, axis] = sign * self.h[axis]
                p[:, u], p[:, v] = uv[:, 0], uv[:, 1]
                n = np.zeros_like(p)
                n[:, axis] = sign
                pts.append(p)
                nrm.append(n)
        return self.to_world(np.vstack(pts), np.vstack(nrm))

    def aabb(self) -> tuple[_F64, _F64]:
        return self._aabb_of_half_extents(self.h)

    def area(self) -> float:
        hx, hy, hz = self.h
        return float(8 * (hx * hy + hy * hz + hz * hx))

    def corners(self) -> _F64:
        """The 8 corners (8, 3) in ``world``."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return (signs * self.h) @ self.rot.T + self.c


@dataclass(frozen=True, eq=False)
class _Round(_Oriented):
    """A shape round about its local z axis: a ``radius`` and a half length ``half_length`` along z."""

    radius: float = 0.05
    half_length: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive(f"{self.name}.radius", self.radius)
        check_positive(f"{self.name}.half_length", self.half_length)


@dataclass(frozen=True, eq=False)
class Cylinder(_Round):
    """A solid cylinder of ``radius`` and half length ``half_length`` along its local z axis."""

    type_name: ClassVar[str] = "cylinder"

    def signed_distance(self, points: ArrayLike) -> _F64:
        q = self.to_local(points)
        dr = np.hypot(q[:, 0], q[:, 1]) - self.radius
        dz = np.abs(q[:, 2]) - self.half_length
        outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
        return outside + np.minimum(np.maximum(dr, dz), 0.0)

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        s = _check_spacing(spacing_m)
        r, h = self.radius, self.half_length
        circ = 2 * np.pi * r
        uv = _jittered_grid(circ, 2 * h, s, rng)
        phi = uv[:, 0] / r
        side = np.column_stack((r * np.cos(phi), r * np.sin(phi), uv[:, 1]))
        side_n = np.column_stack((np.cos(phi), np.sin(phi), np.zeros(len(phi))))
        pts, nrm = [side], [side_n]
        for sign in (-1.0, 1.0):
            disc = _jittered_grid(2 * r, 2 * r, s, rng)
            disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= r]
            if len(disc) == 0:
                disc = np.zeros((1, 2))
            cap = np.column_stack((disc, np.full(len(disc), sign * h)))
            pts.append(cap)
            nrm.append(np.tile((0.0, 0.0, sign), (len(cap), 1)))
        return self.to_world(np.vstack(pts), np.vstack(nrm))

    def aabb(self) -> tuple[_F64, _F64]:
        axis = self.rot[:, 2]
        ext = self.half_length * np.abs(axis) + self.radius * np.sqrt(np.maximum(0.0, 1.0 - axis**2))
        return self.c - ext, self.c + ext

    def area(self) -> float:
        return float(2 * np.pi * self.radius * (2 * self.half_length + self.radius))


@dataclass(frozen=True, eq=False)
class Capsule(_Round):
    """A capsule: the points within ``radius`` of a segment of half length ``half_length`` on local z."""

    type_name: ClassVar[str] = "capsule"

    def signed_distance(self, points: ArrayLike) -> _F64:
        q = self.to_local(points)
        q[:, 2] -= np.clip(q[:, 2], -self.half_length, self.half_length)
        return np.asarray(np.linalg.norm(q, axis=1) - self.radius, dtype=np.float64)

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        s = _check_spacing(spacing_m)
        r, h = self.radius, self.half_length
        uv = _jittered_grid(2 * np.pi * r, 2 * h, s, rng)
        phi = uv[:, 0] / r
        side_n = np.column_stack((np.cos(phi), np.sin(phi), np.zeros(len(phi))))
        side = side_n * r
        side[:, 2] = uv[:, 1]
        pts, nrm = [side], [side_n]
        n_cap = max(1, math.ceil(2 * np.pi * r * r / (s * s)))
        for sign in (-1.0, 1.0):
            d = _unit_sphere(n_cap, rng, upper=True)
            d[:, 2] *= sign
            pts.append(d * r + (0.0, 0.0, sign * h))
            nrm.append(d)
        return self.to_world(np.vstack(pts), np.vstack(nrm))

    def aabb(self) -> tuple[_F64, _F64]:
        ext = self.half_length * np.abs(self.rot[:, 2]) + self.radius
        return self.c - ext, self.c + ext

    def area(self) -> float:
        return float(2 * np.pi * self.radius * 2 * self.half_length + 4 * np.pi * self.radius**2)


@dataclass(frozen=True, eq=False)
class Sphere(_Oriented):
    """A ball of ``radius`` about ``center``."""

    radius: float = 0.1
    type_name: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive(f"{self.name}.radius", self.radius)

    def signed_distance(self, points: ArrayLike) -> _F64:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.asarray(np.linalg.norm(p - self.c, axis=1) - self.radius, dtype=np.float64)

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        s = _check_spacing(spacing_m)
        n = max(1, math.ceil(self.area() / (s * s)))
        d = _unit_sphere(n, rng)
        return d * self.radius + self.c, d

    def aabb(self) -> tuple[_F64, _F64]:
        return self.c - self.radius, self.c + self.radius

    def area(self) -> float:
        return float(4 * np.pi * self.radius**2)


@dataclass(frozen=True, eq=False)
class ConvexMesh(Shape):
    """The convex hull of ``vertices`` (n, 3) in ``world``: irregular rubble, wedges (ramps), slabs.

    After construction ``vertices`` holds only the hull's vertices, ``faces`` (m, 3) their outward
    counter-clockwise triangles and ``planes`` (m, 4) the face planes ``a x + b y + c z + d = 0`` with unit
    outward normals (``a x + b y + c z + d <= 0`` inside).
    """

    vertices: ArrayLike = ()
    faces: NDArray[np.int64] = field(init=False, repr=False)
    planes: _F64 = field(init=False, repr=False)
    type_name: ClassVar[str] = "mesh"

    def __post_init__(self) -> None:
        super().__post_init__()
        v = check_array(f"{self.name}.vertices", self.vertices, (None, 3))
        if len(v) < 4:
            raise ArrayError(f"{self.name}.vertices must be at least 4 points (n, 3), got {len(v)}")
        try:
            hull = ConvexHull(v)
        except QhullError as err:
            raise ConfigError(f"{self.name}: vertices span no volume (flat or repeated points)") from err
        if not (hull.volume > 1e-9):
            raise ConfigError(f"{self.name}: the convex hull has no volume ({hull.volume:.3g} m^3)")
        keep = hull.vertices
        remap = np.full(len(v), -1, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        faces = remap[hull.simplices]
        verts = v[keep]
        planes = hull.equations.copy()
        # Orient every triangle counter-clockwise seen from outside (qhull does not promise an order).
        a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
        flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), planes[:, :3]) < 0
        faces[flip] = faces[flip][:, [0, 2, 1]]
        object.__setattr__(self, "vertices", verts)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "planes", planes)

    @property
    def verts(self) -> _F64:
        return self.vertices  # type: ignore[return-value]

    def signed_distance(self, points: ArrayLike) -> _F64:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        plane_d = p @ self.planes[:, :3].T + self.planes[:, 3]
        out = np.max(plane_d, axis=1)  # exact inside a convex polytope (distance to the nearest face plane)
        outside = np.flatnonzero(out > 0.0)
        if outside.size:
            out[outside] = self._distance_to_triangles(p[outside])
        return np.asarray(out, dtype=np.float64)

    def _distance_to_triangles(self, p: _F64, chunk: int = 4096) -> _F64:
        a = self.verts[self.faces[:, 0]]
        b = self.verts[self.faces[:, 1]]
        c = self.verts[self.faces[:, 2]]
        res = np.empty(len(p))
        for start in range(0, len(p), chunk):
            q = p[start : start + chunk, None, :]
            res[start : start + chunk] = np.sqrt(np.min(_point_triangle_sq(q, a, b, c), axis=1))
        return res

    def sample_surface(self, spacing_m: float, rng: np.random.Generator) -> tuple[_F64, _F64]:
        s = _check_spacing(spacing_m)
        a = self.verts[self.faces[:, 0]]
        b = self.verts[self.faces[:, 1]]
        c = self.verts[self.faces[:, 2]]
        areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        counts = np.floor(areas / (s * s) + rng.random(len(areas))).astype(np.int64)
        if counts.sum() == 0:
            counts[np.argmax(areas)] = 1
        idx = np.repeat(np.arange(len(areas)), counts)
        r1, r2 = rng.random(len(idx)), rng.random(len(idx))
        fold = r1 + r2 > 1.0
        r1[fold], r2[fold] = 1.0 - r1[fold], 1.0 - r2[fold]
        pts = a[idx] + r1[:, None] * (b[idx] - a[idx]) + r2[:, None] * (c[idx] - a[idx])
        return pts, self.planes[idx, :3].copy()

    def aabb(self) -> tuple[_F64, _F64]:
        return self.verts.min(axis=0), self.verts.max(axis=0)

    def area(self) -> float:
        a = self.verts[self.faces[:, 0]]
        b = self.verts[self.faces[:, 1]]
        c = self.verts[self.faces[:, 2]]
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())

    def volume(self) -> float:
        """Volume in cubic metres."""
        a = self.verts[self.faces[:, 0]]
        b = self.verts[self.faces[:, 1]]
        c = self.verts[self.faces[:, 2]]
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _point_triangle_sq(p: _F64, a: _F64, b: _F64, c: _F64) -> _F64:
    """Squared distance (n, m) from points ``p`` (n, 1, 3) to triangles ``a, b, c`` (m, 3) (Ericson 5.1.5)."""

    def dot(x: _F64, y: _F64) -> _F64:
        return np.asarray(np.einsum("...k,...k->...", x, y), dtype=np.float64)

    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v = vb * denom
        w = vc * denom
        # Interior of the face by default; the Voronoi regions of vertices and edges override it.
        closest = a + v[..., None] * ab + w[..., None] * ac
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        ((d1 <= 0) & (d2 <= 0), np.broadcast_to(a, closest.shape)),
        ((d3 >= 0) & (d4 <= d3), np.broadcast_to(b, closest.shape)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[..., None] * ab),
        ((d6 >= 0) & (d5 <= d6), np.broadcast_to(c, closest.shape)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[..., None] * ac),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + t_bc[..., None] * (c - b)),
    ]
    # Applied in reverse so that the first matching case wins, in Ericson's order: a, b, ab, c, ac, bc.
    for mask, point in reversed(cases):
        closest = np.where(mask[..., None], point, closest)
    diff = p - closest
    return dot(diff, diff)
