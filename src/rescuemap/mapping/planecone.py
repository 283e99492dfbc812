"""The plane cone: a deconvolved sonar echo fused as ONE reading over its cone's own voxels.

:mod:`rescuemap.mapping.deconvolve` fits each echo's local plane from its neighbours; fused as virtual rays
(``Deconvolution.form == "rays"``) an echo becomes up to 397 line readings that each walk from the sensor to the
plane, so one echo updates the voxels near the sensor hundreds of times. The same evidence is written here as
one reading over the voxels of the echo's cone (``form == "plane_cone"``), each voxel classified once against
the plane (the shared definition, session 12; the embedded CPU's kernel implements the same):

Candidates are the voxel centres ``c`` with ``r = |c - o| > 0`` inside the cone (``(c - o) . u >= r cos(beta)``)
and the ball ``r <= A + echo_band(A) + 2.5 res``. For each, with ``v = (c - o) / r`` and ``cos_psi = n . v``:

1. the direction check of a virtual ray: ``cos_psi > 1e-9``, ``D = max(d / cos_psi, A)`` within the echo band
   (``D - A <= echo_band(A)``) and ``D < R``; otherwise the voxel is skipped;
2. its height above the plane ``h = d - n . (c - o)`` (metres, > 0 on the sensor's side);
3. Region I (occupied) when ``-w < h <= w``, ``w = res max(|n_x|, |n_y|, |n_z|) / 2`` (the naive digital plane:
   one voxel per column along the normal's dominant axis, the one the plane passes through), and the hit point
   ``o + D v`` lies in no neighbour's Region II (:func:`~rescuemap.mapping.deconvolve.virtual_rays`'s carving,
   margin half a voxel); P is the line model's Region I P of a line reading of range D (its end voxel's);
4. Region II (free) when ``h >= H``, ``H = max(s_e E(D), k res / max(cos_psi, 0.2)) cos_psi`` (a virtual ray's
   Region II end, ``D`` less its half width, as a height; no carving test: the air in front of a plane that
   spilled over an edge is still air); P is the line model's Region II P at distance ``r`` of a line reading of
   range D and that half width;
5. otherwise untouched.

The voxels are enumerated by runs along z (columns of the cone's bounding box, each column's interval in the
cone and the ball solved exactly, then each voxel tested exactly), so the keys come out ascending and each voxel
once; the height is carried along a run by one addition a step. :func:`plane_cone_voxels` gives one echo's
voxels; :func:`insert_deconvolved` fuses a whole sweep (the one insertion path of deconvolved readings, both
forms, for :func:`~rescuemap.agent.build.build_map`, :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_sweep`
and :func:`~rescuemap.agent.replay.map_bag`). Frames: ``world`` (any fixed frame), metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.checks import check_array, check_positive
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.grid import BITS, OFFSET, check_resolution
from rescuemap.mapping.beams import MAX_READING_VOXELS, BeamModel, Beams, beam_model, beam_voxel_bound, prepare_beams
from rescuemap.mapping.deconvolve import THIN_BAND, Deconvolution, LocalPlanes, line_poses, line_spec, virtual_rays
from rescuemap.mapping.models import SensorModel, resolve_model
from rescuemap.mapping.sensor_model import _column_interval, _row, _voxel_value, beam_voxels
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec, classify_readings, echo_band

if TYPE_CHECKING:  # the map imports this module
    from rescuemap.mapping.voxelmap import InsertStats, VoxelMap

__all__ = ["DeconvolvedInsert", "carve_reach", "insert_deconvolved", "plane_cone_voxels"]

_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]
_I8 = NDArray[np.int8]

#: The ball of an echo's candidates reaches this many voxels beyond its echo band (the definition's 2.5 res).
BALL_VOXELS = 2.5
#: A voxel's direction has no range on the plane unless ``n . v`` exceeds this (a virtual ray's test).
MIN_COS = 1e-9
#: The least ``cos_psi`` the grazing term divides by (:meth:`Deconvolution.line_errors`'s 0.2).
GRAZING_FLOOR = 0.2
#: Updates collected before they are fused into the store (bounds the stream's buffers: 17 bytes each).
STREAM_UPDATES = 1 << 22
#: Readings (rays and readings) handed to the map per call in the rays form: line readings are cheap.
RAY_CHUNK = 32_768


@kernel(inline="always")
def _pack(i: int, j: int, k: int) -> int:
    return ((i + OFFSET) << (2 * BITS)) | ((j + OFFSET) << BITS) | (k + OFFSET)


@kernel(inline="always")
def _z_span(wx: float, wy: float, ux: float, uy: float, uz: float, cos_b: float, rmax: float
            ) -> tuple[float, float]:  # fmt: skip
    """The interval (lo, hi) of ``z`` on the vertical line ``(wx, wy, z)`` (offsets from the apex) that lies in
    the front nappe of the cone ``v . u >= cos_b |v|`` and the ball ``|v| <= rmax``; lo > hi when it misses: the
    cone kernel's own column interval (widened against rounding: the exact per-voxel test decides)."""
    c2 = cos_b * cos_b
    qa = uz * uz - c2
    inv_2a = 0.5 / qa if abs(qa) >= 1e-12 else 0.0
    return _column_interval(wx, wy, ux, uy, uz, c2, qa, inv_2a, rmax * rmax)


@kernel(inline="always")
def _echo(
    o: NDArray[np.float64], u: NDArray[np.float64], A: float, nrm: NDArray[np.float64], d: float, own: float,
    cos_b: float, tan_b: float, band: float, max_range: float, err_per_m: float, es: float, kg: float, res: float,
    nb: NDArray[np.int64], nb_o: NDArray[np.float64], nb_u: NDArray[np.float64], nb_reach: NDArray[np.float64],
    code: int, prm: tuple[float, ...], mode: int, binary: bool,
    out_keys: NDArray[np.int64], out_p: NDArray[np.float64], out_region: NDArray[np.int8], start: int, cap: int,
) -> int:  # fmt: skip
    """One echo's voxels (module doc) written from ``out_*[start]`` on, keys ascending; returns the end index,
    or -1 when more than ``cap`` slots would be needed (nothing beyond ``cap`` is written).

    ``nb`` (K,) lists the neighbours (indices into ``nb_o`` (N, 3), ``nb_u`` (N, 3), ``nb_reach`` (N,): the
    reach of each one's Region II less the margin, :func:`carve_reach`), -1 padding. ``own`` is the echo's own
    error (NaN: the curve ``err_per_m * D``); ``binary`` the dumb method's 0/1 (its error taken as zero, as the
    map's lines take it)."""
    L = A + band + 2.5 * res
    ox, oy, oz = o[0], o[1], o[2]
    ux, uy, uz = u[0], u[1], u[2]
    nx, ny, nz = nrm[0], nrm[1], nrm[2]
    w = 0.5 * res * max(abs(nx), max(abs(ny), abs(nz)))
    inv_r = 1.0 / max_range
    # The cone up to L lies in the hull of its apex and the disc of radius L tan(beta) at L along the axis.
    rho = L * tan_b
    ex = rho * math.sqrt(max(0.0, 1.0 - ux * ux))
    ey = rho * math.sqrt(max(0.0, 1.0 - uy * uy))
    i0 = math.ceil((min(ox, ox + L * ux - ex)) / res - 0.5)
    i1 = math.floor((max(ox, ox + L * ux + ex)) / res - 0.5)
    j0 = math.ceil((min(oy, oy + L * uy - ey)) / res - 0.5)
    j1 = math.floor((max(oy, oy + L * uy + ey)) / res - 0.5)
    L2 = L * L
    n = start
    for i in range(i0, i1 + 1):
        wx = (i + 0.5) * res - ox
        for j in range(j0, j1 + 1):
            wy = (j + 0.5) * res - oy
            lo, hi = _z_span(wx, wy, ux, uy, uz, cos_b, L)
            if lo > hi:
                continue
            k0 = math.ceil((oz + lo) / res - 0.5)
            k1 = math.floor((oz + hi) / res - 0.5)
            if k0 > k1:
                continue
            wz = (k0 + 0.5) * res - oz
            h = d - (nx * wx + ny * wy + nz * wz)  # carried along the run: one addition a step
            dh = -nz * res
            for k in range(k0, k1 + 1):
                if k > k0:
                    wz += res
                    h += dh
                r2 = wx * wx + wy * wy + wz * wz
                if r2 <= 0.0 or r2 > L2:
                    continue
                r = math.sqrt(r2)
                if wx * ux + wy * uy + wz * uz < r * cos_b:
                    continue
                cos_psi = (d - h) / r  # n . v
                if cos_psi <= 1e-9:
                    continue
                dp = max(d / cos_psi, A)
                if dp - A > band or dp >= max_range:
                    continue
                if binary:
                    tol = 0.0
                else:
                    e = err_per_m * dp if math.isnan(own) else own
                    tol = max(es * e, kg * res / max(cos_psi, 0.2))
                reg = 3
                if -w < h <= w:
                    # The hit point o + dp v in a neighbour's Region II: carved, not on the surface.
                    s = dp / r
                    px, py, pz = ox + s * wx, oy + s * wy, oz + s * wz
                    carved = False
                    for t in range(nb.size):
                        q = nb[t]
                        if q < 0:
                            break
                        qx, qy, qz = px - nb_o[q, 0], py - nb_o[q, 1], pz - nb_o[q, 2]
                        dist = math.sqrt(qx * qx + qy * qy + qz * qz)
                        if dist < nb_reach[q] and qx * nb_u[q, 0] + qy * nb_u[q, 1] + qz * nb_u[q, 2] >= dist * cos_b:
                            carved = True
                            break
                    if not carved:
                        reg = 1
                elif h >= tol * cos_psi:
                    reg = 2
                if reg == 3:
                    continue
                if n >= cap:
                    return -1
                out_keys[n] = _pack(i, j, k)
                out_p[n] = _voxel_value(code, prm, dp if reg == 1 else r, 0.0, dp, tol, reg, max_range, inv_r, 0.0,
                                        0.0, mode, binary)  # fmt: skip
                out_region[n] = reg
                n += 1
    return n


@kernel
def _one_echo(
    o: NDArray[np.float64], u: NDArray[np.float64], A: float, nrm: NDArray[np.float64], d: float, own: float,
    cos_b: float, tan_b: float, band: float, max_range: float, err_per_m: float, es: float, kg: float, res: float,
    nb: NDArray[np.int64], nb_o: NDArray[np.float64], nb_u: NDArray[np.float64], nb_reach: NDArray[np.float64],
    code: int, params: NDArray[np.float64], mode: int, binary: bool,
    out_keys: NDArray[np.int64], out_p: NDArray[np.float64], out_region: NDArray[np.int8],
) -> int:  # fmt: skip
    return _echo(o, u, A, nrm, d, own, cos_b, tan_b, band, max_range, err_per_m, es, kg, res, nb, nb_o, nb_u,
                 nb_reach, code, _row(params, 0), mode, binary, out_keys, out_p, out_region, 0,
                 out_keys.size)  # fmt: skip


def carve_reach(ranges: ArrayLike, spec: SensorSpec, margin_m: float) -> _F64:
    """(n,) metres: how far each reading's Region II carves a hit point inside its cone (``_carved``'s rule): a
    valid echo's range less its error E(r), a no-return's the sensor's range, any other reading nothing
    (``-inf``), each less ``margin_m``."""
    r = np.asarray(ranges, np.float64).reshape(-1)
    status = classify_readings(r, spec)
    reach = np.where(status == ReadingStatus.VALID, r - spec.error_at(np.where(np.isfinite(r), r, 0.0)), -np.inf)
    out: _F64 = np.where(status == ReadingStatus.NO_RETURN, spec.max_range_m, reach) - margin_m
    return out


def _line_model(spec: SensorSpec, model: SensorModel, resolution_m: float, binary: bool) -> BeamModel:
    return beam_model([line_spec(spec)], resolution_m, models=[model], binary=binary)


def plane_cone_voxels(
    origin: ArrayLike,
    axis: ArrayLike,
    reading_m: float,
    normal: ArrayLike,
    distance_m: float,
    spec: SensorSpec,
    resolution_m: float,
    *,
    settings: Deconvolution = THIN_BAND,
    model: SensorModel | str = "default",
    neighbour_origins: ArrayLike | None = None,
    neighbour_axes: ArrayLike | None = None,
    neighbour_ranges: ArrayLike | None = None,
    error_m: float | None = None,
    binary: bool = False,
    carve_margin_m: float | None = None,
) -> tuple[_I64, _F64, _I8]:
    """The voxels of one deconvolved echo fused as one reading, its plane cone (module doc).

    Args:
        origin: (3,) metres, the sensor origin ``o`` in ``world``.
        axis: (3,) the unit beam axis ``u``.
        reading_m: the echo's range ``A`` at its axis (a :class:`~rescuemap.mapping.deconvolve.LocalPlanes`'s
            ``range_m``), metres, within the sensor's range.
        normal: (3,) the plane's unit normal ``n`` (``LocalPlanes.normal``), ``n . u > 0``.
        distance_m: the plane's distance ``d > 0`` from the origin (``LocalPlanes.distance_m``): the plane is
            ``{x : n . (x - o) = d}``.
        spec: the cone sensor (half angle, range, error curve E).
        resolution_m: the map's voxel edge.
        settings: the deconvolution's ``error_scale`` ``s_e`` and ``grazing_voxels`` ``k`` (default
            :data:`~rescuemap.mapping.deconvolve.THIN_BAND`'s; its ``form`` is not read).
        model: the line model (a model or its name; ``default``: the default preset's, the spread model with a
            line's Region I its end voxel).
        neighbour_origins, neighbour_axes, neighbour_ranges: (k, 3), (k, 3), (k,) the echo's neighbours (those
            of ``LocalPlanes.neighbours``), whose Region II carves a Region I hit point; None: none.
        error_m: the echo's own error E (metres, a message's variance) in place of the curve E(D); None or NaN:
            the curve.
        binary: the dumb method's values (1 in Region I, 0 in Region II) and its error taken as zero.
        carve_margin_m: a neighbour's Region II ends this much short of its echo less its error (default half a
            voxel, as :func:`~rescuemap.mapping.deconvolve.virtual_rays`).

    Returns:
        ``(keys, p_occupied, region)``: (m,) int64 voxel keys, ascending, each once; (m,) float64 P(occupied);
        (m,) int8 region, 1 (the plane's voxels) or 2 (the air in front of it).

    Raises:
        ConfigError: ``spec`` is not a cone, the resolution or a margin is out of range, or the model unknown.
        ArrayError: a vector is not (3,) finite, the axis or the normal is not unit, ``n . u <= 0``, ``d <= 0``,
            the reading is not a valid echo, or the neighbours' arrays disagree in shape.
    """
    if spec.kind != "cone":
        raise ConfigError(f"a plane cone needs a cone sensor; {spec.name!r} is a {spec.kind}")
    res = check_resolution(resolution_m)
    o = check_array("origin", origin, (3,))
    u = check_array("axis", axis, (3,))
    n = check_array("normal", normal, (3,))
    for name, vec in (("axis", u), ("normal", n)):
        if abs(float(np.linalg.norm(vec)) - 1.0) > 1e-6:
            raise ArrayError(f"{name} must be a unit vector, got length {float(np.linalg.norm(vec)):.6g}")
    A = float(reading_m)
    if classify_readings(np.array([A]), spec)[0] != ReadingStatus.VALID:
        raise ArrayError(f"reading_m must be a valid echo of {spec.name!r} (its range), got {reading_m!r}")
    d = float(distance_m)
    if not (math.isfinite(d) and d > 0.0):
        raise ArrayError(f"distance_m must be a finite distance > 0, got {distance_m!r}")
    if float(n @ u) <= 0.0:
        raise ArrayError("the plane's normal must face away from the sensor (n . u > 0)")
    margin = 0.5 * res if carve_margin_m is None else check_positive("carve_margin_m", carve_margin_m, allow_zero=True)
    given = [a is not None for a in (neighbour_origins, neighbour_axes, neighbour_ranges)]
    if any(given) and not all(given):
        raise ArrayError("neighbour_origins, neighbour_axes and neighbour_ranges go together (all or none)")
    if neighbour_ranges is None or neighbour_origins is None or neighbour_axes is None:
        nb_o, nb_u, nb_reach = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    else:
        nb_reach = carve_reach(neighbour_ranges, spec, margin)
        k = nb_reach.size
        nb_o = check_array("neighbour_origins", neighbour_origins, (k, 3))
        nb_u = check_array("neighbour_axes", neighbour_axes, (k, 3))
    own = math.nan if error_m is None else float(error_m)
    if not (math.isnan(own) or (math.isfinite(own) and own >= 0.0)):
        raise ArrayError(f"error_m must be a finite error >= 0 metres (or NaN), got {error_m!r}")
    bm = _line_model(spec, resolve_model(model), res, binary)
    beta = spec.half_angle_rad
    band = float(echo_band(spec, A, res))
    L = A + band + BALL_VOXELS * res
    cap = int(beam_voxel_bound([True], [beta], [L], res)[0])
    keys, p, region = np.empty(cap, np.int64), np.empty(cap, np.float64), np.empty(cap, np.int8)
    got = _one_echo(
        o, u / np.linalg.norm(u), A, n / np.linalg.norm(n), d, own, math.cos(beta), math.tan(beta), band,
        spec.max_range_m, spec.max_error_m / spec.max_range_m, settings.error_scale, settings.grazing_voxels, res,
        np.arange(nb_reach.size, dtype=np.int64), np.ascontiguousarray(nb_o), np.ascontiguousarray(nb_u),
        np.ascontiguousarray(nb_reach), int(bm.model_code[0]), np.ascontiguousarray(bm.model_params),
        int(bm.angular[0]), bool(bm.binary), keys, p, region,
    )  # fmt: skip
    if got < 0:  # the bound holds every voxel of the cone up to L: a failure here is a bug, not bad input
        raise AssertionError(f"plane cone of {cap} voxels overflowed")
    return keys[:got].copy(), p[:got].copy(), region[:got].copy()


# -- A sweep: the one insertion path of deconvolved readings ----------------------------------------------------


@kernel
def _stream(
    model: BeamModel, beams: Beams, kind: NDArray[np.int8], index: NDArray[np.int64], t0: int,
    e_o: NDArray[np.float64], e_u: NDArray[np.float64], e_a: NDArray[np.float64], e_n: NDArray[np.float64],
    e_d: NDArray[np.float64], e_own: NDArray[np.float64], e_sensor: NDArray[np.int64], e_nb: NDArray[np.int64],
    cos_b: NDArray[np.float64], tan_b: NDArray[np.float64], e_band: NDArray[np.float64],
    max_range: NDArray[np.float64], err_per_m: NDArray[np.float64], es: float, kg: float,
    nb_o: NDArray[np.float64], nb_u: NDArray[np.float64], nb_reach: NDArray[np.float64], line: BeamModel,
    keys: NDArray[np.int64], p: NDArray[np.float64], region: NDArray[np.int8], e_count: NDArray[np.int64],
) -> tuple[int, int, int]:  # fmt: skip
    """The updates of items ``t0`` on, in order, into ``keys``/``p`` until they are full: item ``t`` is beam
    ``index[t]`` (``kind`` 0: its cone or line, :func:`~rescuemap.mapping.sensor_model.beam_voxels`) or echo
    ``index[t]`` (``kind`` 1: its plane cone, of cone sensor ``e_sensor`` whose line model is ``line``'s row
    of that index; its count into ``e_count``). Returns ``(next item, updates, 0)``, or ``(t, 0, need)`` when
    item ``t`` alone needs buffers of ``need`` slots."""
    t = t0
    n = 0
    cap = keys.size
    while t < kind.size:
        b = index[t]
        if kind[t] == 0:
            got = beam_voxels(model, beams, b, keys[n:], p[n:], region[n:])
            if got < 0:
                return (t, 0, n - got) if n == 0 else (t, n, 0)
            n += got
        else:
            s = e_sensor[b]
            end = _echo(
                e_o[b], e_u[b], e_a[b], e_n[b], e_d[b], e_own[b], cos_b[s], tan_b[s], e_band[b], max_range[s],
                err_per_m[s], es, kg, line.resolution_m, e_nb[b], nb_o, nb_u, nb_reach, line.model_code[s],
                _row(line.model_params, s), line.angular[s], line.binary, keys, p, region, n, cap,
            )  # fmt: skip
            if end < 0:
                return (t, 0, 2 * cap) if n == 0 else (t, n, 0)
            e_count[b] = end - n
            n = end
        t += 1
    return t, n, 0


@dataclass
class DeconvolvedInsert:
    """What :func:`insert_deconvolved` fused.

    Attributes:
        stats: the counts of what was fused, as the map's (the rays form: each virtual ray a reading; the plane
            cone: each echo one reading), also added to the map's :attr:`~rescuemap.mapping.voxelmap.VoxelMap.stats`.
        status: (n,) int8 each reading's status as the map gives it (REP 117, or ``too_large``).
        deconvolved: (n,) bool the readings fused deconvolved (valid echoes within the limit, with a fitted
            plane); the rest as given (cones, lines).
        fused: (n,) int64 the readings fused in each reading's place: its virtual rays (rays form), else 1 (0 for
            a reading that touches nothing).
        echo_voxels: (n,) int64 the voxel updates of each deconvolved echo in the plane-cone form (0 otherwise).
    """

    stats: InsertStats
    status: _I8
    deconvolved: NDArray[np.bool_]
    fused: _I64
    echo_voxels: _I64


def insert_deconvolved(
    vmap: VoxelMap,
    specs: Sequence[SensorSpec],
    sensor: ArrayLike,
    sensor2world: ArrayLike,
    distances_m: ArrayLike,
    settings: Deconvolution,
    *,
    error_m: ArrayLike | None = None,
    strict: bool = False,
    max_reading_voxels: int = MAX_READING_VOXELS,
    on_fused: Callable[[int], None] | None = None,
) -> DeconvolvedInsert:
    """Fuse readings of several sensors in order, each cone sensor's readings deconvolved as one sweep.

    Reading ``i`` is of ``specs[sensor[i]]`` from pose ``sensor2world[i]`` (n, 4, 4, world) with distance
    ``distances_m[i]`` (n,) metres, as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed` takes them.
    Each cone sensor's readings are deconvolved together (:meth:`Deconvolution.planes`): a valid echo within
    ``max_reading_voxels`` with a fitted plane is fused, in its place, as its virtual rays (``settings.form ==
    "rays"``: line readings of the sensor's model on a line, :func:`~rescuemap.mapping.deconvolve.line_spec`,
    with :meth:`Deconvolution.line_errors`, an echo's own error scaled as the curve is) or as its plane cone
    (``"plane_cone"``: :func:`plane_cone_voxels`' voxels, the same line model, one reading); every other reading
    (no-returns, echoes without a plane, every line sensor's) is fused as it is. ``error_m`` (n,) metres: each
    reading's own error (NaN: its curve). The one path of :func:`~rescuemap.agent.build.build_map`,
    :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_sweep` and :func:`~rescuemap.agent.replay.map_bag`.
    ``on_fused(k)`` is called with the readings fused since its last call (rays counted one by one).

    Raises:
        ArrayError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`; or an axis is not a unit vector.
        ConfigError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`.
        PoseError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`.
        ReadingError: with ``strict``, as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`.
    """
    dist = np.ravel(np.asarray(distances_m, np.float64))
    n = dist.size
    poses = check_array("sensor2world", sensor2world, (n, 4, 4), finite=False)
    err = np.full(n, np.nan) if error_m is None else check_array("error_m", np.ravel(error_m), (n,), finite=False)
    res = vmap.resolution_m
    fusion = vmap.fusion
    model = beam_model(specs, res, models=vmap.sensor_models(specs), binary=fusion.binary,
                       cone_error_scale=fusion.cone_error_scale)  # fmt: skip
    # Every check before the map is touched (prepare_beams raises as insert_mixed would), and the statuses: only a
    # valid echo within the limit is deconvolved, so a reading's count stays true.
    beams, status = prepare_beams(specs, model, sensor, poses, dist, error_m=None if error_m is None else err,
                                  strict=strict, max_reading_voxels=max_reading_voxels)  # fmt: skip
    which = np.asarray(sensor).reshape(-1).astype(np.int64)
    deconv = np.zeros(n, bool)
    fused = (status == ReadingStatus.VALID) | (status == ReadingStatus.NO_RETURN)
    counts = fused.astype(np.int64)
    cones = [k for k, s in enumerate(specs) if s.kind == "cone"]
    found = []
    for k in cones:
        sel = np.flatnonzero(which == k)
        if sel.size == 0:
            continue
        planes = settings.planes(poses[sel, :3, 3], poses[sel, :3, 0], dist[sel], specs[k])
        mine = planes.valid & planes.fitted & (status[sel] == ReadingStatus.VALID)
        deconv[sel[mine]] = True
        found.append((k, sel, planes, mine))
    if settings.form == "rays":
        stats = _insert_rays(vmap, specs, which, poses, dist, err, status, deconv, counts, found, settings,
                             max_reading_voxels, on_fused)  # fmt: skip
        return DeconvolvedInsert(stats, status, deconv, counts, np.zeros(n, np.int64))
    echo_voxels = np.zeros(n, np.int64)
    if not deconv.any():  # nothing to deconvolve: the readings as they are
        stats = vmap.insert_mixed(specs, which, poses, dist, error_m=None if error_m is None else err,
                                  max_reading_voxels=max_reading_voxels)  # fmt: skip
        if on_fused is not None:
            on_fused(int(fused.sum()))
        return DeconvolvedInsert(stats, status, deconv, counts, echo_voxels)
    stats = _insert_plane_cones(vmap, specs, model, beams, which, poses, dist, err, status, deconv, found, settings,
                                echo_voxels, on_fused)  # fmt: skip
    return DeconvolvedInsert(stats, status, deconv, counts, echo_voxels)


def _insert_rays(
    vmap: VoxelMap, specs: Sequence[SensorSpec], which: _I64, poses: _F64, dist: _F64, err: _F64, status: _I8,
    deconv: NDArray[np.bool_], counts: _I64, found: list[tuple[int, _I64, LocalPlanes, NDArray[np.bool_]]],
    settings: Deconvolution, max_reading_voxels: int, on_fused: Callable[[int], None] | None,
) -> InsertStats:  # fmt: skip
    """The rays form: each deconvolved echo's virtual rays in its place (``counts`` gets how many)."""
    from rescuemap.mapping.voxelmap import InsertStats

    n = dist.size
    res = vmap.resolution_m
    all_specs = list(specs)
    src_parts, org_parts, dir_parts, rng_parts, err_parts, which_parts = [], [], [], [], [], []
    for k, sel, planes, mine in found:
        spec = specs[k]
        rays = virtual_rays(poses[sel, :3, 3], poses[sel, :3, 0], dist[sel], spec, res, planes=planes,
                            max_rays=settings.max_rays)  # fmt: skip
        keep = mine[rays.source]
        per = np.bincount(rays.source[keep], minlength=sel.size)
        counts[sel[mine]] = per[mine]
        all_specs.append(line_spec(spec))
        src_parts.append(sel[rays.source[keep]])
        org_parts.append(rays.origins[keep])
        dir_parts.append(rays.directions[keep])
        rng_parts.append(rays.ranges_m[keep])
        # The Deconvolution's errors, or an echo's own (from its variance) scaled as it scales the curve's.
        own = err[sel][rays.source[keep]]
        curve = settings.line_errors(rays, spec, res)[keep]
        grazing = settings.line_errors(rays, spec.ideal(), res)[keep]
        err_parts.append(np.where(np.isnan(own), curve, np.maximum(settings.error_scale * own, grazing)))
        which_parts.append(np.full(int(keep.sum()), len(all_specs) - 1))
    stats = InsertStats()
    if not src_parts:
        src_parts, org_parts, dir_parts, rng_parts, err_parts = [
            [np.zeros(0, np.int64)],
            [np.zeros((0, 3))],
            [np.zeros((0, 3))],
            [np.zeros(0)],
            [np.zeros(0)],
        ]
        which_parts = [np.zeros(0, np.int64)]  # fmt: skip
    # The rays of one echo together, echoes in the order given: each ray takes its echo's place.
    src = np.concatenate(src_parts)
    order = np.argsort(src, kind="stable")
    origins, dirs = np.concatenate(org_parts)[order], np.concatenate(dir_parts)[order]
    ranges, line_which = np.concatenate(rng_parts)[order], np.concatenate(which_parts)[order]
    ray_err = np.concatenate(err_parts)[order]
    at = np.repeat(np.arange(n), np.where(deconv, counts, 1))  # the reading each fused one stands for
    is_ray = deconv[at]
    ray_at = np.cumsum(is_ray) - 1  # the ray of each fused one that is a ray
    for i in range(0, at.size, RAY_CHUNK):
        part = slice(i, i + RAY_CHUNK)
        a, r = at[part], is_ray[part]
        j = ray_at[part][r]
        chunk_poses = poses[a].copy()
        chunk_poses[r] = line_poses(origins[j], dirs[j])
        chunk_which = which[a].copy()
        chunk_which[r] = line_which[j]
        chunk_dist = dist[a].copy()
        chunk_dist[r] = ranges[j]
        e = err[a].copy()
        e[r] = ray_err[j]
        stats.add(vmap.insert_mixed(all_specs, chunk_which, chunk_poses, chunk_dist, error_m=e,
                                    max_reading_voxels=max_reading_voxels))  # fmt: skip
        if on_fused is not None:
            on_fused(int(a.size))
    return stats


def _insert_plane_cones(
    vmap: VoxelMap, specs: Sequence[SensorSpec], model: BeamModel, beams: Beams, which: _I64, poses: _F64,
    dist: _F64, err: _F64, status: _I8, deconv: NDArray[np.bool_],
    found: list[tuple[int, _I64, LocalPlanes, NDArray[np.bool_]]], settings: Deconvolution, echo_voxels: _I64,
    on_fused: Callable[[int], None] | None,
) -> InsertStats:  # fmt: skip
    """The plane-cone form: each deconvolved echo's plane cone in its place, every other reading's beam, one
    stream of updates in reading order fused into the map's store (each voxel gets its updates in that order:
    the map of one-by-one insertion)."""
    from rescuemap.mapping.voxelmap import InsertStats

    n = dist.size
    res = vmap.resolution_m
    fusion = vmap.fusion
    cone_specs = [specs[k] for k, *_ in found]
    line_specs = [line_spec(s) for s in cone_specs]
    line = beam_model(line_specs, res, models=vmap.sensor_models(line_specs), binary=fusion.binary)
    parts: dict[str, list[NDArray[np.generic]]] = {k: [] for k in ("at", "o", "u", "a", "n", "d", "own", "s", "nb",
                                                                    "band")}  # fmt: skip
    nb_o, nb_u, nb_reach, width, offset = [], [], [], 0, 0
    for s, (k, sel, planes, mine) in enumerate(found):
        spec = specs[k]
        e = np.flatnonzero(mine)
        nb = planes.neighbours[e]
        parts["at"].append(sel[e])
        parts["o"].append(poses[sel[e], :3, 3])
        parts["u"].append(planes_axes(poses[sel, :3, 0])[e])
        parts["a"].append(planes.range_m[e])
        parts["n"].append(planes.normal[e])
        parts["d"].append(planes.distance_m[e])
        parts["own"].append(err[sel[e]])
        parts["s"].append(np.full(e.size, s, np.int64))
        parts["nb"].append(np.where(nb >= 0, nb + offset, -1))
        parts["band"].append(echo_band(spec, planes.range_m[e], res))
        width = max(width, nb.shape[1])
        nb_o.append(poses[sel, :3, 3])
        nb_u.append(planes_axes(poses[sel, :3, 0]))
        nb_reach.append(carve_reach(dist[sel], spec, 0.5 * res))
        offset += sel.size
    m = sum(int(a.size) for a in parts["at"])
    at = np.concatenate(parts["at"]) if m else np.zeros(0, np.int64)
    order = np.argsort(at, kind="stable")  # the echoes in reading order (one sensor's are already)
    cat = {key: np.concatenate(v) for key, v in parts.items() if key != "nb"}
    nb_rows = np.full((m, max(width, 1)), -1, np.int64)
    row = 0
    for block in parts["nb"]:
        nb_rows[row : row + len(block), : block.shape[1]] = block
        row += len(block)
    o = np.ascontiguousarray(cat["o"][order]) if m else np.zeros((0, 3))
    u = np.ascontiguousarray(cat["u"][order]) if m else np.zeros((0, 3))
    a = np.ascontiguousarray(cat["a"][order], np.float64) if m else np.zeros(0)
    nn = np.ascontiguousarray(cat["n"][order]) if m else np.zeros((0, 3))
    d = np.ascontiguousarray(cat["d"][order], np.float64) if m else np.zeros(0)
    own = np.ascontiguousarray(cat["own"][order], np.float64) if m else np.zeros(0)
    es_ = np.ascontiguousarray(cat["s"][order], np.int64) if m else np.zeros(0, np.int64)
    band = np.ascontiguousarray(cat["band"][order], np.float64) if m else np.zeros(0)
    nb_rows = np.ascontiguousarray(nb_rows[order])
    at = at[order]
    beta = np.array([s.half_angle_rad for s in cone_specs] or [0.0])
    max_range = np.array([s.max_range_m for s in cone_specs] or [1.0])
    err_per_m = np.array([s.max_error_m / s.max_range_m for s in cone_specs] or [0.0])
    all_o = np.ascontiguousarray(np.concatenate(nb_o)) if nb_o else np.zeros((0, 3))
    all_u = np.ascontiguousarray(np.concatenate(nb_u)) if nb_u else np.zeros((0, 3))
    all_reach = np.ascontiguousarray(np.concatenate(nb_reach)) if nb_reach else np.zeros(0)
    # The items in reading order: a deconvolved echo's plane cone, or the beam of any other reading that has one.
    has_beam = (status == ReadingStatus.VALID) | (status == ReadingStatus.NO_RETURN)
    beam_of = np.cumsum(has_beam) - 1
    echo_of = np.full(n, -1, np.int64)
    echo_of[at] = np.arange(m)
    items = np.flatnonzero(has_beam | deconv)
    kind = deconv[items].astype(np.int8)
    index = np.where(deconv[items], echo_of[items], beam_of[items]).astype(np.int64)
    e_count = np.zeros(m, np.int64)
    size = STREAM_UPDATES
    keys, p, region = np.empty(size, np.int64), np.empty(size, np.float64), np.empty(size, np.int8)
    stats = InsertStats()
    t = 0
    while t < kind.size:
        t1, got, need = _stream(
            model, beams, kind, index, t, o, u, a, nn, d, own, es_, nb_rows, np.cos(beta), np.tan(beta), band,
            max_range, err_per_m, settings.error_scale, settings.grazing_voxels, all_o, all_u, all_reach, line, keys,
            p, region, e_count,
        )  # fmt: skip
        if need:
            size = max(need, 2 * size)
            keys, p, region = np.empty(size, np.int64), np.empty(size, np.float64), np.empty(size, np.int8)
            continue
        updates, new = vmap._fuse_stream(keys[:got], p[:got])
        stats.voxel_updates += updates
        stats.new_voxels += new
        if on_fused is not None:
            on_fused(t1 - t)
        t = t1
    echo_voxels[at] = e_count
    if on_fused is not None and items.size < n:
        on_fused(n - int(items.size))  # the readings that touch nothing, counted as the map counts them
    # The counts as the map's: every reading offered, by its status (a plane cone is one valid reading).
    names = tuple(stats.by_status)
    tally = np.bincount(status, minlength=len(names)).tolist()
    stats.readings = n
    stats.by_status = dict(zip(names, tally, strict=True))
    vmap.stats.add(stats)
    return stats


def planes_axes(axes: _F64) -> _F64:
    """Unit axes (n, 3) of ``axes`` (the poses' +x, unit to 1e-6: the deconvolution's check)."""
    out: _F64 = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    return out
