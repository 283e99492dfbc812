"""Deconvolving a sonar's beam with local planes: virtual line readings from a raster of cone readings.

A cone reading's first echo ``r_k`` is the nearest surface over its whole cone (the simulator returns the
shortest of a bundle of rays): over a raster from one place, ``r(u)`` is the *erosion* of the true surface
distance ``D(v)`` by the cone. A fusion that judges each voxel on its own can only carve that erosion (README
"What one viewpoint can show"), which leaves in front of an oblique surface a staircase of arc voxels no reading
removes. Surfaces are continuous, so the neighbouring readings tell where in the cone the echo came from:

1. :func:`local_planes`: for each reading, a least-squares fit of ``r_j - r_k = G . delta_j`` over its
   *consistent* neighbours (axes within ``radius_rad``, origins within ``origin_tol_m``, the range change within
   what a surface up to ``max_incidence_rad`` allows plus both errors: a neighbour across a depth jump is left
   out). ``delta_j`` is ``u_j`` in the tangent plane of ``u_k`` (the sphere's log map: exact angles, not a
   small-angle approximation). A plane seen at incidence ``psi`` at the touch point has ``dr/dtheta = r
   tan(psi)``, so ``psi = atan(|G| / r)``; the touch direction ``w`` is the axis turned by ``beta`` against the
   gradient, the normal ``n = cos(psi) w - sin(psi) t_w`` (``t_w`` the unit tangent at ``w`` along which the
   range grows) and the plane's distance from the origin ``d = r cos(psi)``. Then ``D(w) = d / (n . w) = r``
   and ``dD/dt = r tan(psi)`` exactly, for any half angle.
2. :func:`virtual_rays`: sub-directions ``v`` of each cone (rings about ``resolution / r`` apart, at most
   ``max_rays`` a cone) whose plane range ``D(v) = d / (n . v)`` lies within the reading's echo band
   (:func:`echo_band`, the band the sonar's own mask of the experiment is defined with), less those whose hit
   point a neighbour's Region II holds (nearer than that neighbour's echo less its error, inside its cone):
   across an edge, the near object's plane must not spill into the air.

The virtual rays are fused as line readings with the sonar's error curve (:func:`line_spec`, :func:`line_poses`;
:func:`~rescuemap.agent.build.build_map` with ``deconvolve=True``). Frames: every position and direction is in
``world`` (any fixed frame: the method is equivariant under rigid motions), metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_positive, check_range
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec, classify_readings, echo_band

__all__ = [
    "FIRST_ORDER",
    "FORMS",
    "FOUR_RINGS_RAYS",
    "THIN_BAND",
    "Deconvolution",
    "LocalPlanes",
    "VirtualRays",
    "echo_band",
    "line_poses",
    "line_spec",
    "local_planes",
    "min_spread",
    "neighbours",
    "tangent_basis",
    "virtual_rays",
]

_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]
_B = NDArray[np.bool_]

#: Neighbours within this many half angles of a reading's axis: the experiment steps its raster by a half angle,
#: so 2.5 steps (about 20 readings of a square raster).
RADIUS_HALF_ANGLES = 2.5
#: The steepest incidence a neighbour's range change may come from and still be on the same surface.
MAX_INCIDENCE_RAD = math.radians(70.0)
#: The most neighbours kept per reading (the nearest axes first).
MAX_NEIGHBOURS = 32
#: rad^2: the least spread of a fit's neighbours whatever their reach (a micro-radian's square).
MIN_SPREAD_RAD2 = 1e-12
#: Virtual rays fused per cone at most.
MAX_RAYS = 400
#: Four rings of virtual rays (1 + 3 * 4 * 5): the default preset's cap (session 13). A cone casts its rings about a
#: voxel apart at its range, so the cap binds beyond 4 voxels / half angle (1.8 m for the 5-degree sonar at 0.02 m),
#: where the rays spread wider than a voxel. It is what the embedded CPU casts within 16 MHz at 0.02 m and 5 Hz
#: (2.48 M instructions the worst echo, 397 rays cost 15.8 M), and over the 45 cells of the experiment's raster it
#: is the more accurate: sonar F1 own +0.009, fused +0.011 over 400 rays, paired intervals above zero, false-free
#: rate lower (the README's "Four rings of rays").
FOUR_RINGS_RAYS = 61
#: How a deconvolved echo is fused (:attr:`Deconvolution.form`): ``rays``, its virtual line readings
#: (:func:`virtual_rays`); ``plane_cone``, one reading over its cone's voxels, each classified against the echo's
#: plane (:func:`rescuemap.mapping.planecone.plane_cone_voxels`).
FORMS = ("rays", "plane_cone")
#: Virtual rays whose carving is checked in one vectorised block (bounds the (rays, neighbours, 3) temporaries).
_CHUNK = 32_768


def tangent_basis(axes: ArrayLike) -> tuple[_F64, _F64]:
    """Two unit vectors (n, 3) each, ``e1`` and ``e2``, with (``axes``, e1, e2) a right-handed orthonormal basis for
    each unit axis (n, 3); the azimuth of ``e1`` is arbitrary (from the world axis least aligned with the axis)."""
    u = np.asarray(axes, np.float64)
    helper = np.zeros_like(u)
    helper[np.arange(len(u)), np.argmin(np.abs(u), axis=1)] = 1.0
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(u, e1)


def line_poses(origins: ArrayLike, directions: ArrayLike) -> _F64:
    """(m, 4, 4) sensor-to-world poses of line readings from ``origins`` (m, 3) along unit ``directions`` (m, 3):
    the sensor's +x along the direction, as a line sensor looks (REP 103)."""
    o = np.asarray(origins, np.float64)
    x = np.asarray(directions, np.float64)
    y, z = tangent_basis(x)
    poses = np.zeros((len(x), 4, 4))
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2], poses[:, :3, 3], poses[:, 3, 3] = x, y, z, o, 1.0
    return poses


def line_spec(spec: SensorSpec) -> SensorSpec:
    """The line sensor a cone ``spec``'s virtual rays are fused as: the same name (a map's per-sensor model table
    applies), range, error curve and minimum range; a single ray."""
    return replace(spec, kind="line", half_angle_rad=0.0)


def _checked(origins: ArrayLike, axes: ArrayLike, ranges: ArrayLike, spec: SensorSpec) -> tuple[_F64, _F64, _F64]:
    if spec.kind != "cone":
        raise ConfigError(f"deconvolution needs a cone sensor; {spec.name!r} is a {spec.kind}")
    r = np.asarray(ranges, np.float64).reshape(-1)
    n = r.size
    o = check_array("origins", origins, (n, 3))
    u = check_array("axes", axes, (n, 3))
    norm = np.linalg.norm(u, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-6)
    if bad.size:
        raise ArrayError(f"axes must be unit vectors; row {int(bad[0])} has length {float(norm[bad[0]]):.6g}")
    return o, u / norm[:, None], r


def neighbours(
    origins: ArrayLike,
    axes: ArrayLike,
    *,
    radius_rad: float,
    origin_tol_m: float = 0.05,
    max_neighbours: int = MAX_NEIGHBOURS,
) -> _I64:
    """(n, K) indices of each reading's neighbours, nearest axis first, ``-1`` padding: the other readings whose
    unit axis (``axes`` (n, 3)) lies within ``radius_rad`` of its own and whose origin (``origins`` (n, 3),
    metres) within ``origin_tol_m`` of its own, at most ``max_neighbours`` of them (K <= that).

    A k-d tree over the axes and the origins scaled so that ``origin_tol_m`` is as far as ``radius_rad``'s chord
    finds the candidates for any set of readings (a raster, several standing poses); the two limits are then
    checked exactly.
    """
    o = np.asarray(origins, np.float64)
    u = np.asarray(axes, np.float64)
    n = len(u)
    if n == 0:
        return np.zeros((0, 0), np.int64)
    chord = 2.0 * math.sin(min(radius_rad, math.pi) / 2.0)
    pts = np.concatenate([u, o * (chord / origin_tol_m)], axis=1)
    k = min(max_neighbours + 1, n)
    from scipy.spatial import cKDTree  # here: every command imports presets, and with them this module

    _, idx = cKDTree(pts).query(pts, k=k, distance_upper_bound=chord * math.sqrt(2.0) * (1 + 1e-9))
    idx = np.asarray(idx, np.int64).reshape(n, k)
    ok = idx < n
    safe = np.where(ok, idx, 0)
    cos = np.einsum("nkj,nj->nk", u[safe], u)
    ok &= cos >= math.cos(radius_rad) - 1e-12
    ok &= np.linalg.norm(o[safe] - o[:, None, :], axis=2) <= origin_tol_m
    ok &= safe != np.arange(n)[:, None]
    # Nearest first: the tree orders by the combined distance; the kept ones keep its order, padding at the end.
    order = np.argsort(~ok, axis=1, kind="stable")
    idx = np.take_along_axis(np.where(ok, idx, -1), order, axis=1)
    width = int(ok.sum(axis=1).max()) if n else 0
    return np.ascontiguousarray(idx[:, :width])


@dataclass(frozen=True)
class LocalPlanes:
    """Each reading's local plane (:func:`local_planes`), world frame, metres and radians.

    Attributes:
        valid: (n,) whether the reading is a valid echo (finite, within the sensor's range): only those have a
            plane (the rest are NaN below).
        fitted: (n,) whether a gradient was fitted (enough consistent, non-collinear neighbours); a valid reading
            without one keeps ``G = 0``: the plane facing its axis.
        range_m: (n,) the reading's range at its axis (the reading, or the fit's offset added with ``fit_offset``).
        gradient: (n, 2) ``G``, metres per radian, in the reading's tangent basis (:func:`tangent_basis`).
        incidence_rad: (n,) ``psi``, the plane's incidence at the touch point.
        touch: (n, 3) unit direction ``w`` of the touch point (the echo's direction).
        tangent: (n, 3) unit ``t_w``, perpendicular to ``w``, along which the plane's range grows (for ``G = 0`` an
            arbitrary tangent).
        normal: (n, 3) the plane's unit normal, pointing away from the origin.
        distance_m: (n,) the plane's distance ``d`` from the reading's origin.
        neighbours: (n, K) the neighbours (:func:`neighbours`), ``-1`` padding; ``used`` (n, K) those the fit used.
    """

    valid: _B
    fitted: _B
    range_m: _F64
    gradient: _F64
    incidence_rad: _F64
    touch: _F64
    tangent: _F64
    normal: _F64
    distance_m: _F64
    neighbours: _I64
    used: _B


def _gradient(delta: _F64, dr: _F64, used: _B, valid: _B, fit_offset: bool, min_spread: _F64
              ) -> tuple[_F64, _F64, _B]:  # fmt: skip
    """The least-squares ``G`` (n, 2) of ``dr = c + G . delta`` over the ``used`` neighbours (``c`` (n,) fitted
    with the reading itself as a row when ``fit_offset``, else 0), and whether it was fitted: at least three
    neighbours whose offsets spread at least ``min_spread`` ((n,) rad^2) across their narrowest direction."""
    n = delta.shape[0]
    w = used.astype(np.float64)
    count = w.sum(axis=1)
    if fit_offset:  # rows [1, delta] for the neighbours and the reading itself (delta 0, dr 0)
        rows = np.concatenate([np.ones((*delta.shape[:2], 1)), delta], axis=2)
        a = np.einsum("nk,nki,nkj->nij", w, rows, rows)
        a[:, 0, 0] += 1.0
        b = np.einsum("nk,nki,nk->ni", w, rows, dr)
    else:
        a = np.einsum("nk,nki,nkj->nij", w, delta, delta)
        b = np.einsum("nk,nki,nk->ni", w, delta, dr)
    # Too few neighbours or all along one line: the gradient across it is unknown; G = 0.
    m = np.maximum(count, 1.0)
    mean = np.einsum("nk,nki->ni", w, delta) / m[:, None]
    cov = np.einsum("nk,nki,nkj->nij", w, delta, delta) / m[:, None, None] - np.einsum("ni,nj->nij", mean, mean)
    spread = np.linalg.eigvalsh(cov)[:, 0] if n else np.zeros(0)
    # A floor under the least spread: readings of one pose and axis (a sensor that does not move) have no spread
    # at all, and a zero bound would let their singular normal equations through.
    fitted = valid & (count >= 3) & (spread >= np.maximum(min_spread, MIN_SPREAD_RAD2))
    a[~fitted] = np.eye(a.shape[1])
    b[~fitted] = 0.0
    sol = np.linalg.solve(a, b[..., None])[..., 0] if n else np.zeros((0, a.shape[1]))
    if fit_offset:
        return sol[:, 1:], sol[:, 0], fitted
    return sol, np.zeros(n), fitted


def min_spread(delta: _F64, has: _B, radius_rad: float, max_neighbours: int) -> _F64:
    """(n,) rad^2: the least spread (the smallest variance of the neighbours' offsets ``delta`` (n, K, 2), those
    ``has`` marks) a reading's fit needs, an eighth of its neighbourhood's reach squared: the search radius, or,
    where ``max_neighbours`` were found (the cap cut the search short: a wide beam on a fine raster), the
    farthest of them. A fixed share of the search radius left 3,854 of the 8,273 echoes of a 15 degree beam on a
    2 degree raster without a plane (their 32 nearest readings span about 5 degrees of its 19): the test is of
    the neighbours' shape (all along one line, or not), so it scales with what was found."""
    reach = np.where(has, np.linalg.norm(delta, axis=2), 0.0).max(axis=1) if delta.shape[1] else np.zeros(len(has))
    capped = has.sum(axis=1) >= max_neighbours
    out: _F64 = (np.where(capped, np.minimum(reach, radius_rad), radius_rad) / 8.0) ** 2
    return out


def _log_map(u: _F64, e1: _F64, e2: _F64, uj: _F64) -> _F64:
    """(n, K, 2): the unit vectors ``uj`` (n, K, 3) in the tangent plane of ``u`` (n, 3), by the sphere's log map
    (their angle from ``u`` along the great circle's direction), in the basis (e1, e2)."""
    c = np.clip(np.einsum("nkj,nj->nk", uj, u), -1.0, 1.0)
    s = uj - c[..., None] * u[:, None, :]
    sn = np.linalg.norm(s, axis=2)
    scale = np.where(sn > 1e-15, np.arctan2(sn, c) / np.where(sn > 1e-15, sn, 1.0), 1.0)
    return np.stack([np.einsum("nkj,nj->nk", s, e1), np.einsum("nkj,nj->nk", s, e2)], axis=-1) * scale[..., None]


def local_planes(
    origins: ArrayLike,
    axes: ArrayLike,
    ranges: ArrayLike,
    spec: SensorSpec,
    *,
    radius_rad: float | None = None,
    origin_tol_m: float = 0.05,
    max_incidence_rad: float = MAX_INCIDENCE_RAD,
    max_neighbours: int = MAX_NEIGHBOURS,
    fit_offset: bool = False,
    refine: int = 0,
    anchor_tol_m: float = 0.005,
) -> LocalPlanes:
    """The local plane behind each cone reading (module doc, step 1).

    Args:
        origins: (n, 3) metres, each reading's sensor origin in ``world``.
        axes: (n, 3) unit beam axes (the sensor's +x, ``sensor2world[:3, 0]``).
        ranges: (n,) metres, the first echoes; REP 117 values (NaN, +-inf, the max range) are no planes and no
            neighbours for the fit.
        spec: the cone sensor (half angle ``beta``, error curve E).
        radius_rad: the neighbours' axes within this angle (default 2.5 ``beta``, 2.5 steps of the experiment's
            raster).
        origin_tol_m: and their origins within this distance.
        max_incidence_rad: a neighbour is consistent when ``|r_j - r_k| <= max(r_j, r_k) tan(this) |delta_j| + E_j +
            E_k``.
        fit_offset: also fit the range at the axis (``r_j - r_k = c + G . delta_j`` over the neighbours and the
            reading itself): the plane's distance then averages the neighbours' noise.
        refine: Gauss-Newton steps (damped) that fit the plane itself to the reading and its consistent
            neighbours by the exact erosion, ``r_j = (d - n . (o_j - o_k)) / cos(max(angle(u_j, n) - beta, 0))``,
            from the first-order plane: exact on ideal readings of a plane, whatever the half angle and the
            raster's step (the first-order gradient is off where the fit is one-sided, at a raster's border or
            beside the flat patch of a facing plane). 0: the first-order plane.
        anchor_tol_m: with ``refine``, a refined plane that misses the reading's own echo by more than its error
            and this keeps its normal but is moved to the echo (``D(w) = r_k``).

    Raises:
        ConfigError: ``spec`` is not a cone, or a limit is out of range.
        ArrayError: the arrays are not (n, 3), (n, 3), (n,), not finite (positions, axes) or an axis is not unit.
    """
    o, u, r = _checked(origins, axes, ranges, spec)
    beta = spec.half_angle_rad
    radius = RADIUS_HALF_ANGLES * beta if radius_rad is None else check_positive("radius_rad", radius_rad)
    check_positive("origin_tol_m", origin_tol_m)
    check_range("max_incidence_rad", max_incidence_rad, 0.0, math.pi / 2 - 1e-6)
    n = r.size
    valid = classify_readings(r, spec) == ReadingStatus.VALID
    nb = neighbours(o, u, radius_rad=radius, origin_tol_m=origin_tol_m, max_neighbours=max_neighbours)
    e1, e2 = tangent_basis(u) if n else (np.zeros((0, 3)), np.zeros((0, 3)))
    has = nb >= 0
    j = np.where(has, nb, 0)
    delta = _log_map(u, e1, e2, u[j])  # (n, K, 2) radians
    rv = np.where(valid, r, np.nan)
    with np.errstate(invalid="ignore"):
        dr = rv[j] - rv[:, None]
        err = spec.error_at(np.where(valid, r, 0.0))
        reach = np.maximum(rv[j], rv[:, None]) * math.tan(max_incidence_rad) * np.linalg.norm(delta, axis=2)
        used = has & valid[j] & valid[:, None] & (np.abs(dr) <= reach + err[j] + err[:, None])
    dr = np.where(used, dr, 0.0)
    g, offset, fitted = _gradient(delta, dr, used, valid, fit_offset, min_spread(delta, has, radius, max_neighbours))
    r_axis = np.where(valid, r + offset, np.nan)
    gn = np.linalg.norm(g, axis=1)
    flat = gn <= 1e-12
    t0 = np.where(flat[:, None], e1, (g[:, :1] * e1 + g[:, 1:] * e2) / np.where(flat, 1.0, gn)[:, None])
    psi = np.where(flat, 0.0, np.arctan2(gn, np.where(valid, r_axis, 1.0)))
    cb, sb = math.cos(beta), math.sin(beta)
    touch = np.where(flat[:, None], u, cb * u - sb * t0)
    tangent = np.where(flat[:, None], t0, sb * u + cb * t0)
    normal = np.cos(psi)[:, None] * touch - np.sin(psi)[:, None] * tangent
    d = r_axis * np.cos(psi)
    if refine:
        rv = np.where(valid, r, np.nan)
        normal, d = _refine(o, u, rv, beta, nb, used, fitted, normal, d, refine)
        # The touch point, incidence and gradient of the refined plane: w is the cone's direction nearest n.
        cos_g = np.clip(np.einsum("ni,ni->n", normal, u), -1.0, 1.0)
        gamma = np.arccos(cos_g)
        side = normal - cos_g[:, None] * u
        side_n = np.linalg.norm(side, axis=1)
        inside = gamma <= beta
        away = np.where((side_n > 1e-12)[:, None], -side / np.where(side_n > 1e-12, side_n, 1.0)[:, None], tangent)
        t0 = np.where(inside[:, None], t0, away)
        psi = np.where(inside, 0.0, gamma - beta)
        touch = np.where(inside[:, None], normal, cb * u - sb * t0)
        tangent = np.where(inside[:, None], t0, sb * u + cb * t0)
        # Where the refined plane misses the reading's own echo by more than its error (the neighbourhood is not
        # one plane: a curve, a corner), its distance is a compromise and the echo is not: the plane keeps its
        # orientation and is moved to the echo. Elsewhere it keeps the fitted distance, which averages the noise.
        with np.errstate(invalid="ignore"):
            misses = np.abs(d / np.cos(psi) - r) > err + anchor_tol_m
        d = np.where(misses, r * np.cos(psi), d)
        r_axis = np.where(valid, d / np.cos(psi), np.nan)
        gn = r_axis * np.tan(psi)
        g = np.stack([np.einsum("ni,ni->n", t0, e1), np.einsum("ni,ni->n", t0, e2)], axis=1) * gn[:, None]
    nan3 = np.where(valid[:, None], 0.0, np.nan)
    return LocalPlanes(
        valid=valid,
        fitted=fitted,
        range_m=r_axis,
        gradient=np.where(valid[:, None], g, np.nan),
        incidence_rad=np.where(valid, psi, np.nan),
        touch=touch + nan3,
        tangent=tangent + nan3,
        normal=normal + nan3,
        distance_m=np.where(valid, d, np.nan),
        neighbours=nb,
        used=used,
    )


def _predicted(o: _F64, u: _F64, idx: _I64, beta: float, normal: _F64, d: _F64) -> _F64:
    """(n, K) the first echoes the readings ``idx`` (n, K) would read of each plane (``normal`` (n, 3), distance
    ``d`` (n,) from the origin of reading ``i`` (row i)): the plane's distance from their origins over the cosine
    of the angle between the normal and their cone's nearest direction."""
    cos_g = np.clip(np.einsum("nkj,nj->nk", u[idx], normal), -1.0, 1.0)
    dj = d[:, None] - np.einsum("nkj,nj->nk", o[idx] - o[:, None, :], normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        out: _F64 = dj / np.cos(np.maximum(np.arccos(cos_g) - beta, 0.0))
    return out


def _refine(o: _F64, u: _F64, r: _F64, beta: float, nb: _I64, used: _B, fitted: _B, normal: _F64, d: _F64,
            steps: int) -> tuple[_F64, _F64]:  # fmt: skip
    """The planes (normal, d) fitted to each fitted reading and its used neighbours by damped Gauss-Newton on the
    exact erosion (:func:`local_planes`' ``refine``), a step kept only where it lowers the squared residual; the
    Jacobian by central differences in (two turns of the normal, d)."""
    n = len(u)
    idx = np.concatenate([np.arange(n)[:, None], np.where(used, nb, 0)], axis=1)
    w = np.concatenate([np.ones((n, 1)), used.astype(np.float64)], axis=1)
    rj = r[idx]
    normal, d = normal.copy(), d.copy()
    live = fitted & np.isfinite(d)
    h = 1e-6

    def residual(nv: _F64, dv: _F64) -> _F64:
        res = np.where(w > 0, _predicted(o, u, idx, beta, nv, dv) - rj, 0.0)
        return np.where(np.isfinite(res), res, 0.0)

    def turned(nv: _F64, p1: _F64, p2: _F64, a: _F64, b: _F64) -> _F64:
        m = nv + a[:, None] * p1 + b[:, None] * p2
        out: _F64 = m / np.linalg.norm(m, axis=1, keepdims=True)
        return out

    zero = np.zeros(n)
    for _ in range(steps):
        nv = np.where(live[:, None], normal, u)
        dv = np.where(live, d, 1.0)
        p1, p2 = tangent_basis(nv)
        res = residual(nv, dv)
        cost = np.einsum("nk,nk->n", res, res)
        cols = []
        for da, db, dd in ((h, 0, 0), (0, h, 0), (0, 0, h)):
            up = residual(turned(nv, p1, p2, zero + da, zero + db), dv + dd)
            dn = residual(turned(nv, p1, p2, zero - da, zero - db), dv - dd)
            cols.append((up - dn) / (2 * h))
        jac = np.stack(cols, axis=2)  # (n, K, 3)
        jtj = np.einsum("nki,nkj->nij", jac, jac)
        jtr = np.einsum("nki,nk->ni", jac, res)
        # Damped: a direction the readings do not constrain (the normal inside a flat patch) does not move.
        damp = 1e-3 * np.einsum("nii->ni", jtj) + 1e-12
        step = np.linalg.solve(jtj + damp[:, :, None] * np.eye(3), -jtr[..., None])[..., 0]
        n_new = turned(nv, p1, p2, step[:, 0], step[:, 1])
        d_new = dv + step[:, 2]
        res_new = residual(n_new, d_new)
        better = live & (np.einsum("nk,nk->n", res_new, res_new) < cost) & np.all(np.isfinite(step), axis=1)
        normal = np.where(better[:, None], n_new, normal)
        d = np.where(better, d_new, d)
    return normal, d


@dataclass(frozen=True)
class VirtualRays:
    """Line readings that deconvolve a set of cone readings (:func:`virtual_rays`), world frame, metres.

    Attributes:
        origins: (m, 3) each ray's origin (its cone's).
        directions: (m, 3) unit directions inside the cone.
        ranges_m: (m,) the local plane's range along each (at least the cone's reading).
        source: (m,) int, the index of the cone reading each ray comes from, ascending.
        planes: the readings' local planes the rays were cast on.
    """

    origins: _F64
    directions: _F64
    ranges_m: _F64
    source: _I64
    planes: LocalPlanes

    def __len__(self) -> int:
        return int(self.ranges_m.size)

    @property
    def cos_incidence(self) -> _F64:
        """(m,) the cosine of each ray's incidence on its plane (``n . v``, > 0)."""
        out: _F64 = np.einsum("mi,mi->m", self.directions, self.planes.normal[self.source])
        return out

    @property
    def hits(self) -> _F64:
        """(m, 3) the rays' hit points on their planes."""
        pts: _F64 = self.origins + self.ranges_m[:, None] * self.directions
        return pts


def _rings(rings: int) -> tuple[_F64, _F64]:
    """The sub-directions of a cone on ``rings`` rings: (fraction of the half angle, azimuth), the axis and then
    ring i of 6 i directions (1 + 3 rings (rings + 1) in all), each ring turned by half a spacing from the last."""
    frac = [0.0]
    az = [0.0]
    for i in range(1, rings + 1):
        k = 6 * i
        frac += [i / rings] * k
        az += list(2.0 * math.pi * (np.arange(k) + 0.5 * (i % 2)) / k)
    return np.array(frac), np.array(az)


def _rays_for(rings_total: int) -> int:
    return 1 + 3 * rings_total * (rings_total + 1)


def virtual_rays(
    origins: ArrayLike,
    axes: ArrayLike,
    ranges: ArrayLike,
    spec: SensorSpec,
    resolution_m: float,
    *,
    planes: LocalPlanes | None = None,
    max_rays: int = MAX_RAYS,
    carve_margin_m: float | None = None,
    **plane_options: float | bool | int,
) -> VirtualRays:
    """The virtual line readings of cone readings (module doc, step 2).

    Args:
        origins, axes, ranges, spec: as :func:`local_planes` (metres, world frame, unit axes).
        resolution_m: the map's voxel edge: the sub-directions of a cone lie about ``resolution_m / r`` apart.
        planes: the readings' planes, if already fitted (else fitted with ``plane_options``).
        max_rays: the most sub-directions per cone (rings are dropped to keep within it).
        carve_margin_m: a hit point is dropped when a neighbour's echo less its error lies more than this beyond
            it, inside that neighbour's cone (default half a voxel: the fitted plane's own error on ideal
            readings stays below it). A no-return neighbour carves its cone to the sensor's range.

    Returns:
        :class:`VirtualRays`, ``source`` ascending (a cone's rays together, cones in reading order).

    Raises:
        ConfigError: a sensor that is not a cone (as :func:`local_planes`), or ``resolution_m`` or ``max_rays``
            out of range.
        ArrayError: origins or axes of another shape than the ranges, axes that are not unit vectors, or
            ``planes`` of another number of readings.
    """
    o, u, r = _checked(origins, axes, ranges, spec)
    res = check_positive("resolution_m", resolution_m)
    if not isinstance(max_rays, int) or max_rays < 1:
        raise ConfigError(f"max_rays must be a whole number >= 1, got {max_rays!r}")
    margin = 0.5 * res if carve_margin_m is None else check_positive("carve_margin_m", carve_margin_m, allow_zero=True)
    pl = local_planes(o, u, r, spec, **plane_options) if planes is None else planes  # type: ignore[arg-type]
    if pl.valid.shape != r.shape:
        raise ArrayError(f"planes are of {pl.valid.size} readings, not {r.size}")
    beta = spec.half_angle_rad
    keep = np.flatnonzero(pl.valid)
    if keep.size == 0:
        z = np.zeros((0, 3))
        return VirtualRays(z, z.copy(), np.zeros(0), np.zeros(0, np.int64), pl)
    # Rings about a voxel apart at the range; capped so that a cone casts at most max_rays.
    cap = 0
    while _rays_for(cap + 1) <= max_rays:
        cap += 1
    rings = np.clip(np.ceil(beta * pl.range_m[keep] / res), 0, cap).astype(np.int64)
    src_parts, dir_parts = [], []
    # The azimuth starts at the range-growing tangent, so the rays turn with the scene.
    t0 = pl.tangent[keep].copy()
    t0 -= np.einsum("ni,ni->n", t0, u[keep])[:, None] * u[keep]
    t0 /= np.linalg.norm(t0, axis=1, keepdims=True)
    s0 = np.cross(u[keep], t0)
    for n_rings in np.unique(rings):  # one pattern per ring count (a few), every cone of that count at once
        sel = np.flatnonzero(rings == n_rings)
        frac, az = _rings(int(n_rings))
        alpha = frac * beta
        local = np.stack([np.cos(alpha), np.sin(alpha) * np.cos(az), np.sin(alpha) * np.sin(az)], axis=1)
        k = keep[sel]
        dirs = (local[None, :, 0:1] * u[k][:, None, :] + local[None, :, 1:2] * t0[sel][:, None, :]
                + local[None, :, 2:3] * s0[sel][:, None, :])  # fmt: skip
        dir_parts.append(dirs.reshape(-1, 3))
        src_parts.append(np.repeat(k, len(frac)))
    src = np.concatenate(src_parts)
    dirs = np.concatenate(dir_parts)
    order = np.argsort(src, kind="stable")
    src, dirs = src[order], dirs[order]
    cos_n = np.einsum("mi,mi->m", dirs, pl.normal[src])
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.maximum(pl.distance_m[src] / cos_n, pl.range_m[src])
    ok = (cos_n > 1e-9) & (dist - pl.range_m[src] <= echo_band(spec, pl.range_m[src], res)) & (dist < spec.max_range_m)
    src, dirs, dist = src[ok], dirs[ok], dist[ok]
    carved = _carved(o, u, r, spec, pl.neighbours, src, o[src] + dist[:, None] * dirs, margin)
    src, dirs, dist = src[~carved], dirs[~carved], dist[~carved]
    return VirtualRays(o[src], dirs, dist, src, pl)


def _carved(o: _F64, u: _F64, r: _F64, spec: SensorSpec, nb: _I64, src: _I64, pts: _F64, margin: float) -> _B:
    """(m,) whether each point ``pts`` (m, 3) of a ray of reading ``src`` lies in a neighbour's Region II: inside
    its cone and nearer than its echo less its error and ``margin`` (a no-return's: the sensor's range)."""
    status = classify_readings(r, spec)
    reach = np.where(status == ReadingStatus.VALID, r - spec.error_at(np.where(np.isfinite(r), r, 0.0)), -np.inf)
    reach = np.where(status == ReadingStatus.NO_RETURN, spec.max_range_m, reach) - margin
    cos_beta = math.cos(spec.half_angle_rad)
    out = np.zeros(len(src), bool)
    if nb.shape[1] == 0:
        return out
    for i in range(0, len(src), _CHUNK):  # blocks bound the (rays, neighbours, 3) temporaries
        s = slice(i, i + _CHUNK)
        j = nb[src[s]]
        has = j >= 0
        j = np.where(has, j, 0)
        q = pts[s, None, :] - o[j]
        d = np.linalg.norm(q, axis=2)
        inside = np.einsum("mki,mki->mk", q, u[j]) >= d * cos_beta
        out[s] = np.any(has & inside & (d < reach[j]), axis=1)
    return out


@dataclass(frozen=True)
class Deconvolution:
    """How a sonar map is deconvolved (:func:`~rescuemap.agent.build.build_map`'s ``deconvolve``): the planes' fit
    (:func:`local_planes`), the virtual rays (:func:`virtual_rays`) and the error each ray is fused with.

    A virtual ray is fused as a line reading whose Region I half width is ``max(error_scale * E(D),
    grazing_voxels * resolution / cos(incidence))``: the plane averages its neighbours' noise, so a fraction of the
    sonar's error E; but a ray grazing its plane crosses the surface's voxels some way before it reaches the
    surface, and its free part must end before them (else it calls the surface free). The defaults were chosen on
    yellow 2 and yellow 3, seed 0 (``tools/sonar_deconvolve.py``): refinement on, a refined plane that misses its
    own echo moved to it (``anchor_tol_m``; without, the compromise planes of curved or cornered neighbourhoods
    cost yellow 3 a tenth of its F1), the errors as above.

    The ray's Region II ends at ``A`` less that half width, so ``grazing_voxels`` ``k`` also stops the free part
    where the ray runs within ``k`` voxels of its plane (``(A - r) cos(psi) < k * resolution``). Under the whole
    line band (:class:`~rescuemap.mapping.models.Spread`'s ``line_band_share`` 1) a larger ``k`` widens Region I
    as much (a 0.05 m PTZ raster of a box room at ``k = 2``: 0.843 of the occupied voxels within 0.10 m of a face,
    0.993 at 1); under the thin band (share 0: Region I the end voxel alone) it changes nothing else, and
    :data:`THIN_BAND` takes ``k = 2`` (session 11).

    ``form`` says how a deconvolved echo is fused: ``"rays"`` (the default), as its virtual rays, each a line
    reading of the errors above; ``"plane_cone"``, as one reading over its cone's voxels
    (:func:`~rescuemap.mapping.planecone.plane_cone_voxels`): the voxels of the naive digital plane within the
    echo band are Region I (unless a neighbour carves their hit point), those at least a ray's Region II end
    above the plane (the half width above times ``cos(psi)``) Region II, each voxel once an echo.

    Raises:
        ConfigError: a setting is out of range (the message names it).
    """

    refine: int = 5
    max_incidence_deg: float = math.degrees(MAX_INCIDENCE_RAD)
    radius_half_angles: float = RADIUS_HALF_ANGLES
    origin_tol_m: float = 0.05
    max_neighbours: int = MAX_NEIGHBOURS
    fit_offset: bool = False
    max_rays: int = MAX_RAYS
    error_scale: float = 0.5
    grazing_voxels: float = 1.0
    anchor_tol_m: float = 0.005
    form: str = "rays"

    def __post_init__(self) -> None:
        for name in ("refine", "max_neighbours", "max_rays"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "refine" else 1):
                raise ConfigError(f"deconvolution {name} must be a whole number >= {0 if name == 'refine' else 1}, "
                                  f"got {v!r}")  # fmt: skip
        check_range("deconvolution max_incidence_deg", self.max_incidence_deg, 0.0, 89.0)
        check_positive("deconvolution radius_half_angles", self.radius_half_angles)
        check_positive("deconvolution origin_tol_m", self.origin_tol_m)
        check_range("deconvolution error_scale", self.error_scale, 0.0, 10.0)
        check_range("deconvolution grazing_voxels", self.grazing_voxels, 0.0, 10.0)
        check_positive("deconvolution anchor_tol_m", self.anchor_tol_m, allow_zero=True)
        if not isinstance(self.fit_offset, bool):
            raise ConfigError(f"deconvolution fit_offset must be true or false, got {self.fit_offset!r}")
        if not isinstance(self.form, str) or self.form not in FORMS:
            raise ConfigError(f"deconvolution form must be one of {', '.join(FORMS)}, got {self.form!r}")

    def to_dict(self) -> dict[str, Any]:
        """Every setting, by name (what a row of a measurement records, and a map file's header)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, table: dict[str, Any]) -> Deconvolution:
        """The settings of ``table`` (any subset of the fields; the rest default).

        Raises:
            ConfigError: a key is not a setting, or a value out of range.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(
                f"unknown deconvolution setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**table)

    def planes(self, origins: ArrayLike, axes: ArrayLike, ranges: ArrayLike, spec: SensorSpec) -> LocalPlanes:
        """The local planes of cone readings (:func:`local_planes`) with these settings."""
        return local_planes(
            origins, axes, ranges, spec, radius_rad=self.radius_half_angles * spec.half_angle_rad,
            origin_tol_m=self.origin_tol_m, max_incidence_rad=math.radians(self.max_incidence_deg),
            max_neighbours=self.max_neighbours, fit_offset=self.fit_offset, refine=self.refine,
            anchor_tol_m=self.anchor_tol_m,
        )  # fmt: skip

    def rays(self, origins: ArrayLike, axes: ArrayLike, ranges: ArrayLike, spec: SensorSpec,
             resolution_m: float) -> VirtualRays:  # fmt: skip
        """The virtual rays of cone readings (:func:`virtual_rays`) with these settings."""
        planes = self.planes(origins, axes, ranges, spec)
        return virtual_rays(origins, axes, ranges, spec, resolution_m, planes=planes, max_rays=self.max_rays)

    def split(self, rays: VirtualRays, usable: ArrayLike | None = None) -> tuple[_B, _B]:
        """Which readings are fused as their virtual rays, and which rays: ((n,) per reading, (m,) per ray).

        A reading is fused as its rays when it is a valid echo with a fitted plane (and ``usable``, (n,) bool,
        says so: a caller's own refusals, such as a reading over the voxel limit); every other reading (a
        no-return, an echo without enough consistent neighbours) is fused as its cone, and its rays (of the
        plane facing its axis, for an echo without a fit) are dropped. :func:`~rescuemap.agent.build.build_map`
        and :func:`~rescuemap.agent.replay.map_bag` both split their readings here.

        Raises:
            ArrayError: ``usable`` is not one bool per reading.
        """
        mine = rays.planes.valid & rays.planes.fitted
        if usable is not None:
            ok = np.asarray(usable)
            if ok.shape != mine.shape or ok.dtype != np.bool_:
                raise ArrayError(f"usable must be ({mine.size},) bool, got {ok.shape} {ok.dtype}")
            mine = mine & ok
        return mine, mine[rays.source]

    def line_errors(self, rays: VirtualRays, spec: SensorSpec, resolution_m: float) -> _F64:
        """(m,) metres: the Region I half width each virtual ray is fused with (class doc)."""
        grazing = self.grazing_voxels * resolution_m / np.maximum(rays.cos_incidence, 0.2)
        out: _F64 = np.maximum(self.error_scale * spec.error_at(rays.ranges_m), grazing)
        return out


#: The settings for a model with the thin line band (``line_band_share`` 0, the default model's from session 11):
#: a ray's free part stops two voxels above its plane. Chosen on yellow 1-3, seed 0, at share 0: the voxels a map
#: calls free among the held-out stops' true hits (``false_free_rate``) were the virtual rays' free parts 1-2.5
#: voxels above their planes near the rays' ends (99 % of a sonar map's; the IR lines' carve the rest of a fused
#: map's); ``grazing_voxels`` 1, 1.5, 2, 2.5, 3 gave a sonar false-free rate of 0.021, 0.008, 0.004, 0.002,
#: 0.001 on yellow 1 (yellow 3: 0.028, 0.011, 0.005, 0.003, 0.003) for 0.001 of F1 own a half step;
#: ``error_scale`` 1 and 1.5 trimmed less for the same F1. Over the 45 cells (README, "The false-free bound"):
#: sonar F1 own 0.909, false-free rate 0.0031; fused 0.917, 0.0072.
THIN_BAND = Deconvolution(grazing_voxels=2.0)

#: The lead's first-order method as derived (session 10's first run): no refinement, the sonar's whole error.
FIRST_ORDER = Deconvolution(refine=0, error_scale=1.0, grazing_voxels=0.0)
