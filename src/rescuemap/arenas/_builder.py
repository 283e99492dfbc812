"""Building blocks of NIST-style arenas: plywood walls with doorways and windows, tables, pipes, ramps,
step fields, debris, rubble and victim mannequins, laid out in ``world`` (metres, z up, floor top at z = 0).

Solids overlap on purpose where they touch (a wall's foot 1 cm into the floor, a leg 1 mm into a table top)
so that no two faces coincide: the true surface is then the boundary of the union, with no hidden slivers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.errors import ConfigError

from .arena import ROBOT_KEEPOUT_RADIUS_M, Arena, NamedPosition, Victim
from .shapes import Box, Capsule, ConvexMesh, Cylinder, Shape, Sphere, rotation_about_z

_F64 = NDArray[np.float64]

#: NIST arenas are built of plywood walls about 1.2 m high on a 1.2 m grid (project default dimensions).
WALL_HEIGHT_M = 1.2
WALL_THICKNESS_M = 0.02
_SINK_M = 0.01


def _rot_from_z(axis: ArrayLike) -> _F64:
    """A rotation whose third column is the unit vector ``axis``."""
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack((x, y, z))


def _rot_yaw_pitch(yaw: float, pitch: float) -> _F64:
    c, s = math.cos(pitch), math.sin(pitch)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.asarray(rotation_about_z(yaw) @ Ry, dtype=np.float64)


class ArenaBuilder:
    """Collects the shapes, positions, routes and victims of one arena; ``rng`` draws its seeded variation."""

    def __init__(self, name: str, seed: int, extent: tuple[float, float, float, float]) -> None:
        self.name = name
        self.seed = seed
        self.extent = extent
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, sum(map(ord, name))]))
        self.shapes: list[Shape] = []
        self.positions: list[NamedPosition] = []
        self.victims: list[Victim] = []
        self.routes: dict[tuple[str, str], Sequence[tuple[float, float]]] = {}
        self._counts: dict[str, int] = {}

    # ------------------------------------------------------------------------------------------- plumbing
    def _name(self, prefix: str) -> str:
        n = self._counts.get(prefix, 0)
        self._counts[prefix] = n + 1
        return f"{prefix}_{n}"

    def add(self, shape: Shape) -> Shape:
        self.shapes.append(shape)
        return shape

    def build(self, description: str) -> Arena:
        return Arena(
            self.name,
            self.seed,
            description,
            self.shapes,
            self.positions,
            self.victims,
            extent=self.extent,
            routes=self.routes,
        )

    # ------------------------------------------------------------------------------------------ structure
    def floor(self, margin: float = 0.3, thickness: float = 0.1) -> None:
        x0, y0, x1, y1 = self.extent
        self.add(
            Box(
                "floor",
                center=((x0 + x1) / 2, (y0 + y1) / 2, -thickness / 2),
                half_size=((x1 - x0) / 2 + margin, (y1 - y0) / 2 + margin, thickness / 2),
                material="floor",
                kind="floor",
            )
        )

    def box(
        self,
        prefix: str,
        center: Sequence[float],
        size: Sequence[float],
        *,
        yaw: float = 0.0,
        rotation: ArrayLike | None = None,
        material: str = "wood",
        kind: str = "structure",
    ) -> Shape:
        """A box of full ``size`` (3,) about ``center``, turned by ``yaw`` (or by ``rotation``)."""
        R = rotation if rotation is not None else rotation_about_z(yaw)
        half = np.asarray(size, dtype=np.float64) / 2
        return self.add(
            Box(self._name(prefix), center=center, half_size=half, rotation=R, material=material, kind=kind)
        )

    def wall(
        self,
        p0: Sequence[float],
        p1: Sequence[float],
        *,
        openings: Sequence[tuple[float, float, float, float]] = (),
        height: float = WALL_HEIGHT_M,
        thickness: float = WALL_THICKNESS_M,
        material: str = "plywood",
    ) -> None:
        """A straight wall from ``p0`` to ``p1`` (x, y), extended by half its thickness at each end.

        ``openings`` are (start, end, z_lo, z_hi) metres along the wall from ``p0``: a doorway (z_lo = 0)
        keeps a header above z_hi, a window keeps a sill below z_lo as well.

        Raises:
            ConfigError: an opening does not fit within the wall's length.
        """
        a, b = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        yaw = math.atan2(u[1], u[0])
        ext = thickness / 2
        cuts = sorted(openings)
        pieces: list[tuple[float, float, float, float]] = []  # along0, along1, z0, z1
        start = -ext
        for s, e, z_lo, z_hi in cuts:
            if not (start <= s < e <= length + ext):
                raise ConfigError(f"wall opening ({s}, {e}) does not fit a wall of length {length:.2f} m")
            pieces.append((start, s, -_SINK_M, height))
            if z_lo > 0:
                pieces.append((s, e, -_SINK_M, z_lo))
            if z_hi < height:
                pieces.append((s, e, z_hi, height))
            start = e
        pieces.append((start, length + ext, -_SINK_M, height))
        for s, e, z0, z1 in pieces:
            if e - s < 1e-6:
                continue
            mid = a + u * (s + e) / 2
            self.box(
                "wall",
                (mid[0], mid[1], (z0 + z1) / 2),
                (e - s, thickness, z1 - z0),
                yaw=yaw,
                material=material,
                kind="wall",
            )

    def table(
        self,
        center: Sequence[float],
        size: Sequence[float],
        height: float,
        *,
        yaw: float = 0.0,
        leg: float = 0.05,
    ) -> None:
        """A table of top ``size`` (lx, ly) at ``height`` on four square legs."""
        cx, cy = center
        lx, ly = size
        top = 0.03
        self.box("table_top", (cx, cy, height - top / 2), (lx, ly, top), yaw=yaw, material="wood", kind="table")
        R = rotation_about_z(yaw)
        leg_h = height - top + 0.001 + _SINK_M
        for sx in (-1, 1):
            for sy in (-1, 1):
                off = R[:2, :2] @ np.array([sx * (lx / 2 - leg), sy * (ly / 2 - leg)])
                self.box(
                    "table_leg",
                    (cx + off[0], cy + off[1], leg_h / 2 - _SINK_M),
                    (leg, leg, leg_h),
                    yaw=yaw,
                    material="wood",
                    kind="table",
                )

    def pipe(self, p0: Sequence[float], p1: Sequence[float], radius: float, *, material: str = "pipe") -> Shape:
        """A solid pipe (cylinder) from ``p0`` to ``p1`` (x, y, z)."""
        a, b = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
        axis = b - a
        return self.add(
            Cylinder(
                self._name("pipe"),
                center=(a + b) / 2,
                rotation=_rot_from_z(axis),
                radius=radius,
                half_length=float(np.linalg.norm(axis)) / 2,
                material=material,
                kind="pipe",
            )
        )

    def wedge(
        self,
        foot: Sequence[float],
        length: float,
        width: float,
        rise: float,
        *,
        yaw: float = 0.0,
        base_z: float = 0.0,
        prefix: str = "ramp",
        material: str = "plywood",
    ) -> Shape:
        """A solid ramp: low edge centred at ``foot`` (x, y), rising by ``rise`` over ``length`` along yaw."""
        R = rotation_about_z(yaw)
        local = np.array(
            [
                [0.0, -width / 2, -_SINK_M],
                [0.0, width / 2, -_SINK_M],
                [length, -width / 2, -_SINK_M],
                [length, width / 2, -_SINK_M],
                [length, -width / 2, rise],
                [length, width / 2, rise],
            ]
        )
        v = local @ R.T + (foot[0], foot[1], base_z)
        return self.add(ConvexMesh(self._name(prefix), vertices=v, material=material, kind="ramp"))

    def step_field(
        self, corner: Sequence[float], cells: tuple[int, int], cell: float, heights: NDArray[np.float64]
    ) -> None:
        """A NIST random step field: square wooden posts of ``cell`` metres, heights (nx, ny) given."""
        nx, ny = cells
        for i in range(nx):
            for j in range(ny):
                h = float(heights[i, j])
                cx, cy = corner[0] + (i + 0.5) * cell, corner[1] + (j + 0.5) * cell
                self.box(
                    "step",
                    (cx, cy, (h - _SINK_M) / 2),
                    (cell, cell, h + _SINK_M),
                    material="wood",
                    kind="step_field",
                )

    def rubble_chunk(self, center: Sequence[float], size: float, *, material: str = "rubble") -> Shape:
        """An irregular convex chunk about ``size`` metres across (hull of 12 points on an ellipsoid)."""
        d = self.rng.normal(size=(12, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        axes = size / 2 * self.rng.uniform(0.5, 1.0, 3)
        pts = d * axes * self.rng.uniform(0.8, 1.0, (12, 1))
        R = _rot_from_z(self.rng.normal(size=3))
        v = pts @ R.T + np.asarray(center, dtype=np.float64)
        return self.add(ConvexMesh(self._name("rubble"), vertices=v, material=material, kind="rubble"))

    def rubble_pile(self, center: Sequence[float], radius: float, height: float, count: int) -> None:
        """A pile of ``count`` chunks over a disc of ``radius`` at (x, y), built bottom-up so that each
        chunk rests on the floor or on the chunks below it (a coarse height map), at most ``height`` tall."""
        cell = 0.05
        n = math.ceil(2 * radius / cell) + 1
        gx = center[0] - radius + cell * np.arange(n)
        gy = center[1] - radius + cell * np.arange(n)
        X, Y = np.meshgrid(gx, gy, indexing="ij")
        top = np.zeros_like(X)
        for _ in range(count):
            r = radius * math.sqrt(self.rng.random())
            a = self.rng.uniform(0, 2 * math.pi)
            x, y = center[0] + r * math.cos(a), center[1] + r * math.sin(a)
            size = self.rng.uniform(0.25, 0.55)
            under = np.hypot(X - x, Y - y) <= size / 3
            base = float(top[under].max()) if under.any() else 0.0
            base = min(base, max(0.0, height * (1 - r / radius) - size / 2))
            z = base + size * 0.3
            chunk = self.rubble_chunk((x, y, z), size)
            lo, hi = chunk.aabb()
            foot = (lo[0] <= X) & (hi[0] >= X) & (lo[1] <= Y) & (hi[1] >= Y)
            top[foot] = np.maximum(top[foot], hi[2] - 0.25 * (hi[2] - lo[2]))

    # ---------------------------------------------------------------------------------- positions, victims
    def position(self, name: str, x: float, y: float, yaw: float, description: str) -> None:
        self.positions.append(NamedPosition(name, x, y, yaw, description))

    def route(self, start: str, goal: str, waypoints: Sequence[tuple[float, float]]) -> None:
        """The way from position ``start`` to ``goal`` (and back, reversed): the waypoints (x, y) between them."""
        self.routes[(start, goal)] = waypoints

    def victim(self, xy: Sequence[float], yaw: float, pose: str = "lying") -> None:
        """A mannequin of about 1.7 m: ``lying`` on its back with its head towards ``yaw``, or ``sitting``
        against something behind it, facing ``yaw``.

        Raises:
            ConfigError: ``pose`` is neither ``lying`` nor ``sitting``.
        """
        name = f"victim_{len(self.victims)}"
        R = rotation_about_z(yaw)
        names: list[str] = []

        def at(local: Sequence[float]) -> _F64:
            return np.array([xy[0], xy[1], 0.0]) + R @ np.asarray(local, dtype=np.float64)

        def limb(part: str, a: Sequence[float], b: Sequence[float], r: float, material: str = "cloth") -> None:
            pa, pb = at(a), at(b)
            n = f"{name}_{part}"
            self.add(
                Capsule(
                    n,
                    center=(pa + pb) / 2,
                    rotation=_rot_from_z(pb - pa),
                    radius=r,
                    half_length=float(np.linalg.norm(pb - pa)) / 2,
                    material=material,
                    kind="victim",
                )
            )
            names.append(n)

        def head(c: Sequence[float]) -> None:
            n = f"{name}_head"
            self.add(Sphere(n, center=at(c), radius=0.1, material="victim", kind="victim"))
            names.append(n)

        if pose == "lying":
            limb("torso", (-0.22, 0, 0.12), (0.22, 0, 0.12), 0.13)
            head((0.47, 0, 0.1))
            for s in (-1, 1):
                limb(f"arm_{'lr'[s > 0]}", (0.28, s * 0.2, 0.05), (-0.22, s * 0.24, 0.045), 0.045)
                limb(f"leg_{'lr'[s > 0]}", (-0.28, s * 0.09, 0.07), (-1.05, s * 0.14, 0.065), 0.065)
            torso_z = 0.12
        elif pose == "sitting":
            limb("torso", (-0.05, 0, 0.22), (-0.05, 0, 0.6), 0.13)
            head((-0.03, 0, 0.86))
            for s in (-1, 1):
                limb(f"arm_{'lr'[s > 0]}", (-0.05, s * 0.2, 0.66), (0.1, s * 0.24, 0.25), 0.045)
                limb(f"leg_{'lr'[s > 0]}", (0.0, s * 0.1, 0.08), (0.78, s * 0.14, 0.065), 0.065)
            torso_z = 0.41
        else:
            raise ConfigError(f"victim pose must be lying or sitting, got {pose!r}")
        c = at((0.0, 0.0, torso_z))
        self.victims.append(Victim(name, (float(c[0]), float(c[1]), float(c[2])), pose, tuple(names)))

    # ------------------------------------------------------------------------------------------- debris
    def _clear_of(self, shape: Shape, margin: float) -> bool:
        """Whether ``shape`` keeps ``margin`` from every solid but the floor and from the positions' discs."""
        lo, hi = shape.aabb()
        for p in self.positions:
            cx, cy = p.keepout_center
            gx = max(lo[0] - cx, 0.0, cx - hi[0])
            gy = max(lo[1] - cy, 0.0, cy - hi[1])
            if math.hypot(gx, gy) < ROBOT_KEEPOUT_RADIUS_M + margin:
                return False
        x0, y0, x1, y1 = self.extent
        if lo[0] < x0 + margin or lo[1] < y0 + margin or hi[0] > x1 - margin or hi[1] > y1 - margin:
            return False
        pts, _ = shape.sample_surface(0.05, np.random.default_rng(0))
        for other in self.shapes:
            if other.kind == "floor":
                continue
            olo, ohi = other.aabb()
            if np.any(lo > ohi + margin) or np.any(hi < olo - margin):
                continue
            if float(np.min(other.signed_distance(pts))) < margin:
                return False
        return True

    def scatter_debris(
        self, region: tuple[float, float, float, float], count: int, *, margin: float = 0.05, tries: int = 60
    ) -> int:
        """Scatter up to ``count`` pieces of debris over ``region`` (x0, y0, x1, y1), clear of everything.

        Bricks, cinder blocks, planks, buckets and pipe offcuts, lying on the floor at seeded places and
        headings. Returns how many were placed.
        """
        placed = 0
        x0, y0, x1, y1 = region
        kinds = ("brick", "block", "plank", "bucket", "offcut", "box")
        for _ in range(count):
            for _ in range(tries):
                kind = kinds[int(self.rng.integers(len(kinds)))]
                x, y = self.rng.uniform(x0, x1), self.rng.uniform(y0, y1)
                yaw = self.rng.uniform(-math.pi, math.pi)
                shape = self._debris_shape(kind, x, y, yaw)
                if self._clear_of(shape, margin):
                    self.add(shape)
                    placed += 1
                    break
                self._counts["debris"] -= 1
        return placed

    def _debris_shape(self, kind: str, x: float, y: float, yaw: float) -> Shape:
        name = self._name("debris")
        if kind in ("bucket", "offcut"):
            if kind == "bucket":
                r, h = self.rng.uniform(0.1, 0.15), self.rng.uniform(0.2, 0.35)
                return Cylinder(
                    name,
                    center=(x, y, h / 2 - _SINK_M / 2),
                    radius=r,
                    half_length=h / 2 + _SINK_M / 2,
                    material="metal",
                    kind="debris",
                )
            r, half = self.rng.uniform(0.03, 0.06), self.rng.uniform(0.2, 0.45)
            axis = rotation_about_z(yaw) @ np.array([1.0, 0.0, 0.0])
            return Cylinder(
                name,
                center=(x, y, r - 0.002),
                rotation=_rot_from_z(axis),
                radius=r,
                half_length=half,
                material="pipe",
                kind="debris",
            )
        size = {
            "brick": (0.22, 0.1, 0.07),
            "block": (0.4, 0.2, 0.2),
            "plank": (self.rng.uniform(0.6, 1.1), 0.1, 0.025),
            "box": tuple(self.rng.uniform(0.2, 0.45, 3)),
        }[kind]
        sx, sy, sz = size
        material = {"brick": "concrete", "block": "concrete", "plank": "wood", "box": "wood"}[kind]
        return Box(
            name,
            center=(x, y, (sz - _SINK_M) / 2),
            half_size=(sx / 2, sy / 2, (sz + _SINK_M) / 2),
            rotation=rotation_about_z(yaw),
            material=material,
            kind="debris",
        )

    def tilted_panel(
        self,
        center: Sequence[float],
        size: Sequence[float],
        *,
        yaw: float,
        pitch: float,
        kind: str = "panel",
        material: str = "plywood",
    ) -> Shape:
        """A flat panel (box of ``size``) turned by ``yaw`` then pitched by ``pitch`` about its own y axis."""
        half = np.asarray(size, dtype=np.float64) / 2
        return self.add(
            Box(
                self._name(kind),
                center=center,
                half_size=half,
                rotation=_rot_yaw_pitch(yaw, pitch),
                material=material,
                kind=kind,
            )
        )
