"""Cross-check: one reading through the desktop kernel (``rescuemap.mapping.sensor_model`` + ``fusion.Bayes``) and
through the emulated CPU running ``kernel.asm``, compared voxel by voxel within a tolerance derived from the
fixed-point format.

The machine sees every input rounded to Q16.16 (pose, angles, reading); the desktop is given the same rounded
values, so the comparison measures the machine's arithmetic, not the quantisation of its inputs. Two stages:

**Stage A, the transform.** The kernel's sensor origin s (voxel units) and axis d against
``frames.sensor2world``. Derived bound (u = 2^-16): each trigonometric result and each ``mulq`` rounds by
u/2, so an entry of R_base (a product of up to three sines/cosines, two products) is within 2.5 u, the PTZ
column within 1.5 u; a component of R_base (R_pt e_x) sums three products (each within 2.5 u + 1.5 u + u/2)
and normalisation adds 1.5 u: |delta d_a| <= 15 u. The origin adds R_base's error times |ptz + R_pt mount|
(< 0.35 m) and six roundings: |delta s_a| <= 6 u metres, plus u/2 voxel units for the conversion.
(:data:`AXIS_BOUND`, :data:`ORIGIN_BOUND_M`.)

**Stage B, the kernel.** Given s and d, per voxel (voxel units, u_v = 2^-16 voxel): r = hyp(hyp) is within
1.5 u_v, the axial distance within 1.5 u_v, the distance from the axis within 3 u_v (two cross-product
terms of 1.5 u_v, two hyp roundings), so alpha is within (3 u_v + 1.5 u_v tan beta)/r + u/2. The model adds
u/2 per divq, mulq and the (floored) halving, and the rounding of max_occupied: delta P <= (delta r / R +
delta alpha / beta)/2 + 2.5 u; that is the book's model, whose slope in the mean of the terms is at most 1
(1 - m, m max_occupied). The bounded form's slope is at most 1/2 ((1 - m)/2, 1/2 + m (max_occupied - 1/2)),
so its delta P is the same with the first term halved; its roundings stay within the same 2.5 u (2 u for a
line, below) (the halving is
folded into the one flooring shift of the mean, and 2 max_occupied - 1 is exact against the rounded
max_occupied). Formula 4 then maps delta P through its slope (evaluated exactly at P +- delta P), adds its
own roundings (u/2 + 1.5 u / den), the rounding of the prior (its slope times |prior_q - prior|)
and the store's saturation (u). A line's crossing times t accumulate one rounding of t_delta per step:
delta t <= (n + 2) u_v at the n-th voxel.

The spread model is the bounded form whose cone maps Region I's x = P - 1/2 to x / (n - 2 (n - 1) x), n = 1 +
(A sin(beta) / footprint)^2: increasing in x, so the bounded form's interval [x - delta x, x + delta x] maps
to an interval, evaluated exactly. The kernel's n carries q = A SPQ's rounding (u/2 plus A times SPQ's own)
and that of q^2 (u/2): delta n <= 2 q delta q + delta q^2 + u/2, moving P by x (1 - 2 x) / den^2 per unit of n
(den = n - 2 (n - 1) x >= 1); the product 2 (n - 1) x and the division add u/2 each (the first divided by
den^2). Region II and a line are the bounded form's; without the free fall-off (``free_falloff`` False) a cone's
Region II has the angular term 1, exact, so its delta P loses the term in delta alpha.

A voxel in one set only, or in different regions, is accepted only if its centre lies within the margins of
a boundary (r near A + tol or A - tol, alpha near beta; for a line, a crossing shorter than 2 delta t or its
end near the line's length): the cone is the set of centres *within* a surface, and a rounding can move a
centre across it by no more than the bounds above. :func:`check_reading` runs stage B from the machine's own
s and d (tight) or from the desktop's transform (``stage="end-to-end"``: the margins then also carry the
measured transform difference). :func:`survey` runs many random readings (:func:`random_reading`) and keeps the
worst; ``python -m rescuemap.embedded.crosscheck [--model NAME] [--readings N]`` prints its figures for the
sonar and the IR (the machine's own frame) and the sonar from the pose, the embedded README's; ``--model spread``
is ``Spread()`` with its default ``free_falloff`` and ``line_band_share``; ``--free-falloff`` / ``--no-free-falloff``
and ``--line-band-share S`` pick the values. A line's band share ``s`` moves two of its boundaries: Region I starts
at ``A - s E`` and the line ends at ``A + s E`` (``s E`` rounded once: its margin carries ``s`` times E's error and
``u/2``), and the end point's voxel, Region I whatever its crossing, may differ where the end point lies within
the crossings' rounding of a face.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_array
from rescuemap.embedded.fixedpoint import ULP, from_fixed, to_fixed
from rescuemap.embedded.kernel import KERNEL_MODELS, EmbeddedMapper, KernelConfig, kernel_model
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.geometry.grid import pack_keys, unpack_keys
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.models import SensorModel, Spread
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import region_band

__all__ = [
    "AXIS_BOUND",
    "ORIGIN_BOUND_M",
    "CrossCheck",
    "DeconvolutionCheck",
    "PlaneRaster",
    "check_deconvolution",
    "check_reading",
    "frame_from_axis",
    "main",
    "normal_bound_rad",
    "plane_raster",
    "random_reading",
    "room_raster",
    "survey",
]

#: Bound of each component of the kernel's axis error (stage A), dimensionless.
AXIS_BOUND = 15 * ULP
#: Bound of each component of the kernel's origin error (stage A), metres.
ORIGIN_BOUND_M = 6 * ULP


@dataclass(frozen=True)
class CrossCheck:
    """Result of one reading through both kernels.

    Attributes:
        n_desktop, n_machine, n_common: voxel counts.
        only_desktop, only_machine: voxels in one set only, all of them (explained or not).
        unexplained: voxels in one set only, or with a probability beyond tolerance, that are **not** within
            the margins of a boundary: 0 for a pass.
        max_abs_diff: largest |P_machine - P_desktop| over common voxels of the same region.
        max_ratio: largest |P_machine - P_desktop| / tolerance over those voxels (< 1 for a pass).
        max_ratio_region1: the same over the Region I voxels alone (where the models differ most).
        origin_error_m, axis_error: stage A, the largest component errors of s and d.
        cycles: instructions the machine ran for the reading.
    """

    n_desktop: int
    n_machine: int
    n_common: int
    only_desktop: int
    only_machine: int
    unexplained: int
    max_abs_diff: float
    max_ratio: float
    max_ratio_region1: float
    origin_error_m: float
    axis_error: float
    cycles: int

    @property
    def passed(self) -> bool:
        """Whether every difference is within the derived tolerance and both transform bounds hold."""
        return (
            self.unexplained == 0
            and self.max_ratio <= 1.0
            and self.origin_error_m <= ORIGIN_BOUND_M + 0.5 * ULP
            and self.axis_error <= AXIS_BOUND
        )


def frame_from_axis(origin_m: NDArray[np.float64], axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rigid ``sensor -> world`` transform (4, 4) with its x axis along ``axis`` (3,) and origin (3,) m.

    Raises:
        ArrayError: ``origin_m`` or ``axis`` is not three finite numbers, or ``axis`` is zero.
    """
    origin = check_array("origin_m", origin_m, (3,))
    x = check_array("axis", axis, (3,))
    norm = float(np.linalg.norm(x))
    if norm == 0.0:
        raise ArrayError("axis must not be zero: it has no direction")
    x = x / norm
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, origin
    return T


def _bayes_tolerance(
    p: NDArray[np.float64],
    dp: NDArray[np.float64],
    prior: float | NDArray[np.float64],
    prior_q: float | NDArray[np.float64],
) -> NDArray[np.float64]:
    f = Bayes.update_probability
    lo = np.clip(p - dp, 0.0, 1.0)
    hi = np.clip(p + dp, 0.0, 1.0)
    centre = f(prior, p)
    slope_spread = np.maximum(np.abs(f(prior, hi) - centre), np.abs(f(prior, lo) - centre))
    den = p * prior + (1.0 - p) * (1.0 - prior)
    dprev = (p * (1.0 - p)) / np.maximum(den, 1e-12) ** 2 * np.abs(np.asarray(prior_q) - prior)
    return np.asarray(slope_spread + dprev + 0.5 * ULP + 1.5 * ULP / np.maximum(den, 1e-12) + ULP)


def _spread_margin(p: NDArray[np.float64], dp: NDArray[np.float64], n: float, dn: float) -> NDArray[np.float64]:
    """delta P of the spread model's Region I voxels of P ``p`` (the desktop's), given the bounded form's delta P
    ``dp`` of the same voxels and the kernel's error ``dn`` in n (module doc)."""

    def spread(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(x / (n - 2.0 * (n - 1.0) * x), dtype=np.float64)

    y = p - 0.5
    x = y * n / (1.0 + 2.0 * (n - 1.0) * y)  # the bounded form's x, inverted from the spread P
    hi = spread(np.clip(x + dp, -0.5, 0.5)) - y
    lo = y - spread(np.clip(x - dp, -0.5, 0.5))
    den = n - 2.0 * (n - 1.0) * x
    own = (x * (1.0 - 2.0 * x) * dn + 0.5 * ULP * np.abs(x)) / den**2 + 0.5 * ULP
    return np.asarray(np.maximum(hi, lo) + own, dtype=np.float64)


def _crossings(
    ijk: NDArray[np.int64], origin_v: NDArray[np.float64], axis: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Entry and exit t (voxel units) of the ray through each voxel (n, 3) (slab method)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (ijk - origin_v) / axis
        b = (ijk + 1.0 - origin_v) / axis
    lo = np.where(axis == 0.0, -np.inf, np.minimum(a, b))
    hi = np.where(axis == 0.0, np.inf, np.maximum(a, b))
    return lo.max(axis=1), hi.min(axis=1)


@dataclass(frozen=True)
class _Geometry:
    """The desktop's ray and the reading's bands, in voxel units, with the margins of the machine's roundings."""

    origin_v: NDArray[np.float64]
    axis: NDArray[np.float64]
    delta_s: float  # |s_machine - s_used|, voxels
    delta_d: float  # |d_machine - d_used|
    R_v: float
    L_v: float
    alo_v: float
    margin_r: float
    a_v: float  # the reading A (the end point's t on a line)
    a1lo_v: float  # where Region I starts: alo_v, or a line's A - s E (its band share s)
    margin_band: float  # the rounding of a line's s E (LBS E), voxels
    slope: float  # the model's largest slope in the mean of its terms: 1 (the book's) or 1/2 (bounded)


def _cone_margins(
    geo: _Geometry,
    beta: float,
    common: NDArray[np.int64],
    others: NDArray[np.int64],
    flat: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """(delta P of the model, region may flip) for ``common`` voxels; near a boundary for ``others``. ``flat``
    marks the common voxels whose angular term is the constant 1 (spread's Region II without the fall-off):
    alpha's error does not reach their P."""
    uv = ULP

    def r_alpha(keys: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        v = unpack_keys(keys) + 0.5 - geo.origin_v
        r = np.linalg.norm(v, axis=1)
        alpha = np.arctan2(np.linalg.norm(np.cross(v, geo.axis), axis=1), v @ geo.axis)
        margin_a = geo.delta_d + (5.0 * uv + geo.delta_s) / np.maximum(r, 1e-9) + ULP
        return r, alpha, margin_a

    r, alpha, margin_a = r_alpha(others)
    near = (np.abs(r - geo.L_v) <= geo.margin_r) | (np.abs(alpha - beta) <= margin_a)
    near |= np.abs(r - geo.alo_v) <= geo.margin_r
    r_c, _, margin_c = r_alpha(common)
    dalpha = margin_c + 1.5 * uv * math.tan(beta) / np.maximum(r_c, 1e-9)
    if flat is not None:
        dalpha = np.where(flat, 0.0, dalpha)
    dp = np.asarray(geo.slope * 0.5 * (geo.margin_r / geo.R_v + dalpha / beta) + 2.5 * ULP, dtype=np.float64)
    return dp, np.abs(r_c - geo.alo_v) <= geo.margin_r, near


def _line_margins(
    geo: _Geometry, traversal: NDArray[np.int64], common: NDArray[np.int64], others: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """As :func:`_cone_margins` for a line whose voxels, in traversal order, are ``traversal``."""
    uv = ULP
    n = traversal.size
    # The n-th voxel's crossing times carry n roundings of t_delta.
    dt_max = (n + 2.0) * uv + geo.delta_s
    t_in, t_out = _crossings(unpack_keys(others).astype(np.float64), geo.origin_v, geo.axis)
    near = (t_out - t_in <= 2 * dt_max) | (np.abs(t_in - geo.L_v) <= 2 * dt_max + 1.5 * uv + geo.margin_band)
    # Region I's start (a thinner band leaves the voxels before it untouched) and the end point's voxel, whose
    # face the end point may lie on within the rounding of s + A d.
    near |= np.abs(t_out - geo.a1lo_v) <= 2 * dt_max + 1.5 * uv + geo.margin_band
    near |= np.minimum(np.abs(t_in - geo.a_v), np.abs(t_out - geo.a_v)) <= 2 * dt_max + 1.5 * uv
    order = np.argsort(traversal)
    step = order[np.searchsorted(traversal[order], common)]
    dt = (step + 2.0) * uv + geo.delta_s
    _, t_out_c = _crossings(unpack_keys(common).astype(np.float64), geo.origin_v, geo.axis)
    dp = np.asarray(geo.slope * 0.5 * (dt + uv + geo.margin_band) / geo.R_v + 2.0 * ULP, dtype=np.float64)
    return dp, np.abs(t_out_c - geo.alo_v) <= dt + 1.5 * uv, near


def check_reading(
    config: KernelConfig,
    sensor: Literal["sonar", "ir"],
    distance_m: float,
    xyz_m: tuple[float, float, float],
    rpy_rad: tuple[float, float, float],
    pan_rad: float,
    tilt_rad: float,
    *,
    stage: Literal["kernel", "end-to-end"] = "kernel",
    mapper: EmbeddedMapper | None = None,
) -> CrossCheck:
    """Run one reading into the machine's store and through the desktop kernel; compare.

    ``stage="kernel"`` feeds the desktop the machine's own sensor origin and axis (stage B alone); with
    ``"end-to-end"`` the desktop computes them from the pose (the cone only: a line's crossings move by the
    transform difference over |d_a|, which has no useful bound). ``mapper`` saves assembling; it may hold points
    already (a populated store): the reading's voxels are then the ones the same reading stores into an empty
    store of the same program (the cone and the line do not depend on the store), and each one's P is compared
    with formula 4 of the desktop's P and the store's P before the reading (the prior for a new point).

    Raises:
        ConfigError: ``sensor`` is neither ``sonar`` nor ``ir``.
        ReadingError: ``distance_m`` is not within [0, max range].
        ArrayError: a coordinate or an angle of the pose is NaN.
        MachineError: the machine faults, its store is full, or the beam leaves the key range.
    """
    em = mapper if mapper is not None else EmbeddedMapper(config)
    spec = config.spec(sensor)
    res = config.resolution_m
    held_ijk, held_p = em.points()
    stats = em.reading(sensor, distance_m, xyz_m, rpy_rad, pan_rad, tilt_rad)
    m_ijk, m_p = em.points()
    prior_q = float(from_fixed(to_fixed(config.prior)))
    if held_p.size:
        after_keys = pack_keys(m_ijk)
        fresh = EmbeddedMapper(config, program=em.program)
        fresh.reading(sensor, distance_m, xyz_m, rpy_rad, pan_rad, tilt_rad)
        m_ijk = fresh.points()[0]
        m_p = m_p[np.searchsorted(after_keys, pack_keys(m_ijk))]
    s_m, d_m = em.sensor_frame()
    # The inputs as the machine saw them.
    qx = from_fixed(to_fixed([*xyz_m, *rpy_rad, pan_rad, tilt_rad]))
    A = float(from_fixed(to_fixed(distance_m)))
    T_desk = sensor2world(pose_to_transform(*qx[:6]), qx[6], qx[7], spec.mount_xyz_m, config.ptz)
    T_used = frame_from_axis(s_m, d_m) if stage == "kernel" else T_desk
    rv = reading_voxels(spec, T_used, A, res, model=config.model)
    # The bands in voxel units; E(A) carries the rounding of EMAX and two roundings of its own.
    R_v = spec.max_range_m / res
    E_v = spec.max_error_m * A / spec.max_range_m / res
    emax_q = float(from_fixed(to_fixed(spec.max_error_m)))
    delta_e = E_v * abs(emax_q - spec.max_error_m) / spec.max_error_m + 2.0 * ULP
    delta_s = float(np.linalg.norm(s_m - T_used[:3, 3])) / res
    no_return = spec.max_range_m <= A
    # The desktop's rule in voxel units (a voxel edge of 1); a no-return has no band.
    tol_v = 0.0 if no_return else float(region_band(E_v, 1.0, spec.kind == "cone"))
    # A line's Region I is the band share s of its band (the spread model's line_band_share; 1 otherwise).
    share = config.line_band_share if spec.kind == "line" else 1.0
    geo = _Geometry(
        origin_v=T_used[:3, 3] / res,
        axis=T_used[:3, 0],
        delta_s=delta_s,
        delta_d=float(np.linalg.norm(d_m - T_used[:3, 0])),
        R_v=R_v,
        L_v=R_v if no_return else A / res + share * tol_v,
        alo_v=math.inf if no_return else A / res - tol_v,
        margin_r=3.0 * ULP + delta_s + delta_e,
        slope=0.5 if config.bounded else 1.0,
        a_v=math.inf if no_return else A / res,
        a1lo_v=math.inf if no_return else A / res - share * tol_v,
        margin_band=share * delta_e + 0.5 * ULP,
    )
    m_keys = pack_keys(m_ijk)
    common, di, mi = np.intersect1d(rv.keys, m_keys, return_indices=True)
    only_d = np.setdiff1d(rv.keys, m_keys)
    only_m = np.setdiff1d(m_keys, rv.keys)
    others = np.concatenate([only_d, only_m])
    if spec.kind == "cone":
        flat = rv.region[di] == 2 if not config.free_falloff else None
        dp_model, flip, near = _cone_margins(geo, spec.half_angle_rad, common, others, flat)
    else:
        dp_model, flip, near = _line_margins(geo, rv.keys, common, others)
    p_model = rv.p_occupied[di]
    if spec.kind == "cone" and config.footprint_m is not None and not no_return:
        # n as the desktop has it; the kernel's q = A SPQ carries its own rounding and SPQ's (module doc).
        q = A * config.spread_q
        spq_q = float(from_fixed(to_fixed(config.spread_q)))
        dq = 0.5 * ULP + A * abs(spq_q - config.spread_q)
        region1 = rv.region[di] == 1
        dp_model[region1] = _spread_margin(
            p_model[region1], dp_model[region1], 1.0 + q * q, 2.0 * q * dq + dq * dq + 0.5 * ULP
        )
    # P before the reading: the store's (exact in Q16.16: no rounding of its own) or the prior for a new point
    prev: NDArray[np.float64] = np.full(common.size, config.prior)
    prev_q: NDArray[np.float64] = np.full(common.size, prior_q)
    if held_p.size:
        held_keys = pack_keys(held_ijk)
        at = np.minimum(np.searchsorted(held_keys, common), held_keys.size - 1)
        stored = held_keys[at] == common
        prev[stored] = prev_q[stored] = held_p[at[stored]]
    tol = _bayes_tolerance(p_model, dp_model, prev, prev_q)
    diff = np.abs(m_p[mi] - Bayes.update_probability(prev, p_model))
    same = ~flip
    occupied = same & (rv.region[di] == 1)
    return CrossCheck(
        n_desktop=int(rv.keys.size),
        n_machine=int(m_keys.size),
        n_common=int(common.size),
        only_desktop=int(only_d.size),
        only_machine=int(only_m.size),
        unexplained=int(np.count_nonzero(~near) + np.count_nonzero((diff > tol) & same)),
        max_abs_diff=float(diff[same].max(initial=0.0)),
        max_ratio=float((diff[same] / tol[same]).max(initial=0.0)),
        max_ratio_region1=float((diff[occupied] / tol[occupied]).max(initial=0.0)),
        origin_error_m=float(np.max(np.abs(s_m - T_desk[:3, 3]))),
        axis_error=float(np.max(np.abs(d_m - T_desk[:3, 0]))),
        cycles=stats.cycles,
    )


Pose = tuple[tuple[float, float, float], tuple[float, float, float], float, float]


def random_reading(rng: np.random.Generator) -> tuple[float, Pose]:
    """A random reading (m) and pose (xyz, rpy, pan, tilt) of the robot within 2 m of the origin: level to
    within 0.3 rad, any heading, the PTZ anywhere (tilted steeply three times in ten), a no-return one time
    in ten."""
    xyz = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.3, 0.3))
    rpy = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi))
    pan = rng.uniform(-1.5, 1.5)
    tilt = rng.uniform(-1.5, 1.5) if rng.uniform() < 0.3 else rng.uniform(-0.4, 0.4)
    distance = 5.0 if rng.uniform() < 0.1 else rng.uniform(0.05, 4.99)
    return distance, (xyz, rpy, pan, tilt)


def survey(
    config: KernelConfig,
    sensor: Literal["sonar", "ir"],
    readings: int,
    *,
    seed: int = 0,
    stage: Literal["kernel", "end-to-end"] = "kernel",
) -> tuple[int, float, float]:
    """(readings that failed, the worst ``max_ratio``, the worst ``max_ratio_region1``) over ``readings`` random
    readings (:func:`random_reading`, generator ``seed``), each into an empty store.

    Raises:
        MachineError: as :func:`check_reading`.
    """
    program = config.program()
    rng = np.random.default_rng(seed)
    failed, worst, worst1 = 0, 0.0, 0.0
    for _ in range(readings):
        distance, pose = random_reading(rng)
        r = check_reading(config, sensor, distance, *pose, stage=stage, mapper=EmbeddedMapper(config, program=program))
        failed += not r.passed
        worst = max(worst, r.max_ratio)
        worst1 = max(worst1, r.max_ratio_region1)
    return failed, worst, worst1


def main(argv: list[str] | None = None) -> int:
    """The survey's figures for one model: sonar and IR from the machine's own frame, sonar from the pose."""
    p = argparse.ArgumentParser(prog="python -m rescuemap.embedded.crosscheck", description=main.__doc__)
    p.add_argument("--model", default="default", help=f"{', '.join(c.name for c in KERNEL_MODELS)} or default")
    p.add_argument(
        "--free-falloff", action=argparse.BooleanOptionalAction, default=None,
        help="spread: a cone's Region II with the angular fall-off or (--no-free-falloff) without it "
        "(default: Spread()'s)",
    )  # fmt: skip
    p.add_argument(
        "--line-band-share", type=float, default=None, metavar="S",
        help="spread: a line's Region I is |r - A| <= S E (default: Spread()'s)",
    )  # fmt: skip
    p.add_argument(
        "--deconvolve", action="store_true",
        help="also the deconvolution: planes at 2.01 m facing, at 30 and 60 degrees (ideal and 0.5 %% noise) and the "
        "box room, against the desktop's planes and rays (Deconvolution()'s settings, and refine 0)",
    )  # fmt: skip
    p.add_argument(
        "--deconvolve-form", choices=("rays", "plane_cone"), default=None,
        help="with --deconvolve, the form checked: rays (the planes and virtual rays against the desktop's) or "
        "plane_cone (the plane cone's voxels against plane_cone_voxels); default: both",
    )  # fmt: skip
    p.add_argument("--readings", type=int, default=100, help="random readings per figure (default 100)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    chosen = kernel_model(args.model, free_falloff=args.free_falloff, line_band_share=args.line_band_share)
    config = KernelConfig.for_model(chosen, resolution_m=0.02, capacity=60000)
    variant = (
        f", free_falloff {str(chosen.free_falloff).lower()}, line_band_share {chosen.line_band_share:g}"
        if isinstance(chosen, Spread)
        else ""
    )
    print(f"model {chosen.name}{variant}, {args.readings} random readings each, seed {args.seed}, 0.02 m")
    total = 0
    for sensor, stage in (("sonar", "kernel"), ("ir", "kernel"), ("sonar", "end-to-end")):
        failed, worst, worst1 = survey(config, sensor, args.readings, seed=args.seed, stage=stage)  # type: ignore[arg-type]
        print(
            f"  {sensor:5s} {stage:10s}: worst difference {worst:.2f} of the tolerance ({worst1:.2f} in Region I), "
            f"{failed} failed"
        )
        total += failed
    if args.deconvolve:
        forms = ("rays", "plane_cone") if args.deconvolve_form is None else (args.deconvolve_form,)
        total += _deconvolution_survey(chosen, args.seed, forms)
    return 1 if total else 0


def _deconvolution_survey(model: SensorModel, seed: int, forms: tuple[str, ...] = ("rays", "plane_cone")) -> int:
    """Print the deconvolution's cross-check on the analytic planes and the arena, for each of ``forms``: the rays
    (:func:`check_deconvolution`, the default preset's settings, four rings of rays at most, and ``refine`` 0 with
    400 rays) and the plane cone (:func:`check_plane_cone`, :data:`~rescuemap.mapping.deconvolve.THIN_BAND`'s
    settings and ``refine`` 0); the count
    of scenes that fail (compared planes beyond the normal's bound, rays not all matched; voxels unexplained or P
    beyond its tolerance)."""
    from dataclasses import replace

    from rescuemap.mapping.deconvolve import THIN_BAND, Deconvolution
    from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION

    failed = 0
    for form in forms:
        first = THIN_BAND if form == "plane_cone" else DEFAULT_DECONVOLUTION
        for settings in (replace(first, form=form), Deconvolution(refine=0, form=form)):
            config = KernelConfig.for_model(model, resolution_m=0.02, capacity=400000, deconvolve=settings)
            failed += _deconvolution_scenes(config, seed)
    return failed


def _scenes(config: KernelConfig, seed: int) -> list[tuple[str, PlaneRaster, list[int]]]:
    """The deconvolution's scenes: planes at 2.01 m facing, at 30 and 60 degrees, ideal and with 0.5 % noise (7 x 7
    stops, the inner 3 x 3 deconvolved), and the box room from the benchmarks' robot in four orientations (9 x 9
    stops, the inner 5 x 5)."""
    scenes: list[tuple[str, PlaneRaster, list[int]]] = []
    for incidence in (0.0, 30.0, 60.0):
        for noise in (0.0, 0.005):
            # 2.01 m: off the grid's faces (a refined plane on a face puts every ray's end point on it)
            raster = plane_raster(config, width=7, distance_m=2.01, incidence_deg=incidence, noise=noise, seed=seed)
            inner = [i * 7 + j for i in range(2, 5) for j in range(2, 5)]
            scenes.append((f"plane {incidence:g} deg, noise {noise:g}", raster, inner))
    for yaw, tilt in ((0.0, 0.0), (3.0, -0.3), (0.7, 0.2), (-2.0, 0.9)):
        raster = room_raster(config, yaw=yaw, tilt=tilt, width=9, seed=seed)
        scenes.append(
            (f"box room yaw {yaw:g} tilt {tilt:g}", raster, [i * 9 + j for i in range(2, 7) for j in range(2, 7)])
        )
    return scenes


def _deconvolution_scenes(config: KernelConfig, seed: int) -> int:
    assert config.deconvolve is not None
    if config.deconvolve_form == "plane_cone":
        return _plane_cone_scenes(config, seed)
    scenes = _scenes(config, seed)
    print(f"deconvolution, refine {config.deconvolve.refine}, 0.02 m: the kernel against the desktop's")
    failed = 0
    for name, raster, targets in scenes:
        c = check_deconvolution(config, raster, targets)
        bad = c.normal_error_rad > c.normal_bound_rad or not c.rays_explained
        failed += bad
        print(
            f"  {name:28s}: normal {c.normal_error_rad:.1e} rad (bound {c.normal_bound_rad:.1e}; {c.used_differ} of "
            f"{c.stops} set aside, {c.t0_differ} unpaired), rays {c.rays_matched}/{c.rays_desktop} matched (machine "
            f"{c.rays_machine}), range {1e3 * c.range_error_m:.2f} mm, voxels {c.voxels_common}/"
            f"{max(c.voxels_desktop, c.voxels_machine)} common, P within {c.max_p_diff:.1e} ({c.p_beyond} beyond 1e-3)"
            + (" FAILED" if bad else "")
        )
    return failed


# ---------------------------------------------------------------------------------------------------------------
# The deconvolution (deconvolve.asm) against the desktop's local planes and virtual rays.


def normal_bound_rad(beta: float) -> float:
    """The derived bound of the kernel's plane normal error (rad) for a half angle ``beta`` (rad): the offsets'
    relative error ``eps`` = 4 (3 u / (beta / 2)), psi within ``eps / 2``, the gradient's direction within ``eps``,
    the construction's roundings 10 u (:func:`check_deconvolution`)."""
    eps = 4.0 * 3.0 * ULP / (beta / 2.0)
    return 1.5 * eps + 10.0 * ULP


@dataclass(frozen=True)
class PlaneRaster:
    """A raster of sonar stops around a centre orientation, its readings, and the robot's pose.

    Attributes:
        stops: (n, 2) pan, tilt (rad), serpentine rows of ``width`` stops a half angle apart.
        readings_m: (n,) the first echoes (the max range for none).
        xyz_m, rpy_rad: the robot's pose (level at the origin, its yaw).
        width: stops a row (and rows).
    """

    stops: NDArray[np.float64]
    readings_m: NDArray[np.float64]
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]
    width: int


def _raster_frames(
    config: KernelConfig,
    yaw: float,
    tilt: float,
    width: int,
    xyz_m: tuple[float, float, float],
    pitch: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Serpentine stops (n, 2) of a ``width`` x ``width`` raster a half angle apart around pan 0 and ``tilt``, the
    sonar's frames (n, 4, 4) from the robot at ``xyz_m`` with ``yaw`` (and ``pitch``; level by default), and the
    centre stop's frame."""
    beta = config.sonar.half_angle_rad
    rows = []
    for i in range(width):
        cols = range(width) if i % 2 == 0 else range(width - 1, -1, -1)
        rows += [((j - width // 2) * beta, tilt + (i - width // 2) * beta) for j in cols]
    stops = np.array(rows)
    base = pose_to_transform(*xyz_m, 0.0, pitch, yaw)
    frames = sensor2world(base, stops[:, 0], stops[:, 1], config.sonar.mount_xyz_m, config.ptz)
    return stops, frames, sensor2world(base, 0.0, tilt, config.sonar.mount_xyz_m, config.ptz)


def plane_raster(
    config: KernelConfig,
    *,
    yaw: float = 0.0,
    tilt: float = 0.0,
    width: int = 5,
    distance_m: float = 2.0,
    incidence_deg: float = 0.0,
    noise: float = 0.0,
    seed: int = 0,
    pitch: float = 0.0,
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> PlaneRaster:
    """The sonar's raster of ``width`` x ``width`` stops (a half angle apart, centred on pan 0 and ``tilt``, the
    robot at ``xyz_m`` (the origin by default) with ``yaw``, level or pitched by ``pitch``) of a plane through the
    centre stop's axis at ``distance_m``, turned by ``incidence_deg`` about the centre sensor's z axis: each reading
    is the plane's first echo over the cone (its distance over the cosine of the normal's angle from the cone's
    nearest direction), with Gaussian noise of ``noise`` times the reading (0: ideal); the max range where there is
    none.
    """
    beta = config.sonar.half_angle_rad
    xyz = (float(xyz_m[0]), float(xyz_m[1]), float(xyz_m[2]))
    stops, T, centre = _raster_frames(config, yaw, tilt, width, xyz, pitch)
    a = math.radians(incidence_deg)
    normal = math.cos(a) * centre[:3, 0] + math.sin(a) * centre[:3, 1]
    point = centre[:3, 3] + distance_m * centre[:3, 0]
    dist = (point - T[:, :3, 3]) @ normal
    gamma = np.arccos(np.clip(T[:, :3, 0] @ normal, -1.0, 1.0))
    r = dist / np.cos(np.minimum(np.maximum(gamma - beta, 0.0), 1.5))
    if noise:
        r = r + np.random.default_rng(seed).normal(0.0, noise, r.shape) * r
    rmax = config.sonar.max_range_m
    r = np.where((dist > 0) & (gamma - beta < math.pi / 2) & (r > 0) & (r < rmax), r, rmax)
    return PlaneRaster(stops, r, xyz, (0.0, pitch, yaw), width)


def room_raster(
    config: KernelConfig,
    *,
    base: tuple[float, float, float] = (0.8, 1.5, 0.0),
    yaw: float = 0.0,
    tilt: float = 0.0,
    width: int = 9,
    seed: int | None = 0,
) -> PlaneRaster:
    """The sonar's raster (as :func:`plane_raster`'s) of the box room (:class:`~rescuemap.arenas.synthetic.BoxRoom`)
    from the robot at ``base`` = (x, y, yaw0) turned by ``yaw`` more: its readings as the arena's sensor reads
    them (the bundle of rays' nearest, with its noise from ``seed``; None: ideal)."""
    from rescuemap.arenas.synthetic import BoxRoom

    xyz = (base[0], base[1], 0.0)
    stops, T, _ = _raster_frames(config, base[2] + yaw, tilt, width, xyz)
    rng = None if seed is None else np.random.default_rng(seed)
    r = np.minimum(BoxRoom().read(config.sonar, T, rng), config.sonar.max_range_m)
    return PlaneRaster(stops, np.asarray(r, np.float64), xyz, (0.0, 0.0, base[2] + yaw), width)


@dataclass(frozen=True)
class DeconvolutionCheck:
    """The kernel's deconvolution of a raster's stops against the desktop's (:func:`check_deconvolution`).

    Attributes:
        stops: the stops deconvolved (echoes).
        fitted_agree: stops whose ``fitted`` is the same on both.
        used_differ: stops whose neighbours differ, or their fitted ones in number (more neighbours within the
            radius than ``max_neighbours``: the desktop keeps the nearest, the kernel the first in its buffer; or a
            test decided on its edge), or whose refined plane misses its echo within a millimetre of the
            anchoring's threshold: the planes, and their rays, are then not compared.
        t0_differ: compared stops whose rays are not paired: their patterns' azimuths (from the gradient's
            direction t0) differ by more than a quarter of the rays' spacing, as where the plane nearly faces the
            axis (a small gradient, whose direction the rounding turns).
        normal_error_rad: the largest angle between the two planes' normals; ``normal_bound_rad`` its bound.
        distance_error_m: the largest difference of the planes' distances from their origins.
        rays_desktop, rays_machine, rays_matched: rays in all; matched: the same direction within
            ``ray_bound`` on both.
        range_error_m: the largest range difference of matched rays; error_error_m: of their Region I widths.
        unmatched_near_edge: unmatched rays (of either side) within the range margin of the echo band's edge (a ray
            on it may be kept on one side only): a pass has ``rays_desktop + rays_machine - 2 rays_matched`` of
            them (:attr:`rays_explained`).
        voxels_desktop, voxels_machine, voxels_common: the map after the stops' rays, on each side: the
            machine's rays (its origin, directions, ranges and errors) as the desktop's line readings fused by
            formula 4, against the machine's store (as the single reading's ``stage="kernel"``).
        max_p_diff: the largest |P_machine - P_desktop| over the common voxels; p_beyond: how many differ by
            more than 1e-3 (a voxel whose region one ray's rounding flips, at a face or the band's edge).
        cycles: instructions of each deconvolved stop (its push excluded).
    """

    stops: int
    fitted_agree: int
    used_differ: int
    t0_differ: int
    normal_error_rad: float
    normal_bound_rad: float
    distance_error_m: float
    rays_desktop: int
    rays_machine: int
    rays_matched: int
    range_error_m: float
    error_error_m: float
    unmatched_near_edge: int
    voxels_desktop: int
    voxels_machine: int
    voxels_common: int
    max_p_diff: float
    p_beyond: int
    cycles: list[int]

    @property
    def rays_explained(self) -> bool:
        """Whether every ray on one side only lies at the edge of the echo band."""
        return self.rays_desktop + self.rays_machine - 2 * self.rays_matched == self.unmatched_near_edge


def check_deconvolution(
    config: KernelConfig, raster: PlaneRaster, targets: list[int] | None = None, *, voxels: bool = True
) -> DeconvolutionCheck:
    """Push every stop of ``raster`` into the kernel, deconvolve ``targets`` (default: the centre stop), and
    compare with the desktop's ``local_planes``/``virtual_rays`` with ``config.deconvolve``'s settings run on the
    machine's own inputs (its sensor origins and axes, the readings as Q16.16 words).

    The planes: the normal within :func:`normal_bound_rad`, derived for the first-order plane (the offsets delta =
    (u_j . e1, u_j . e2) angle / sin(angle) carry about 3 u each and are at least half a step long, so the normal
    equations' solution is within a relative ``eps`` of the desktop's; psi moves by at most ``eps / 2``, the
    gradient's direction by ``eps``, and the normal's construction adds 10 u). The refinement's steps are not
    bounded on their own: where the readings constrain the plane weakly (noise, a flat patch) the two iterations
    may stop apart along what the readings do not fix; the refined planes are held to the same bound.
    The rays: matched by direction (within the normal's bound plus 20 u);
    a ray on one side only must lie within the range margin of the echo band's edge. The voxels: the machine's
    rays fused as the desktop's line readings (``reading_voxels`` with each ray's error) against the machine's
    store (a ray's voxels depend on its direction to the last bit at the faces, so the desktop's own rays would
    measure the ray stage again); their P difference is measured, not bounded (it accumulates the fusions of
    up to hundreds of rays a voxel).

    Raises:
        ConfigError: ``config`` does not deconvolve.
        MachineError: as :meth:`~rescuemap.embedded.kernel.DeconvolvingMapper.push`.
    """
    from rescuemap.embedded.kernel import DeconvolvingMapper
    from rescuemap.mapping.deconvolve import line_spec, local_planes, virtual_rays
    from rescuemap.mapping.sensors import echo_band

    settings = config.deconvolve
    if settings is None:
        raise ConfigError("check_deconvolution needs KernelConfig.deconvolve")
    em = DeconvolvingMapper(config)
    for k, (pan, tilt) in enumerate(raster.stops):
        em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(tilt))
    n = len(raster.stops)
    m = em.machine
    res = config.resolution_m
    spec = config.sonar
    beta = spec.half_angle_rad
    origins = np.stack([from_fixed(m.array(a)[:n]) for a in ("dv_ox", "dv_oy", "dv_oz")], axis=1) * res
    axes = np.stack([from_fixed(m.array(a)[:n]) for a in ("dv_ux", "dv_uy", "dv_uz")], axis=1)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)  # the desktop wants unit axes; within 2 u of the words
    ranges = from_fixed(to_fixed(raster.readings_m))
    planes = local_planes(
        origins, axes, ranges, spec, radius_rad=settings.radius_half_angles * beta,
        origin_tol_m=settings.origin_tol_m, max_incidence_rad=math.radians(settings.max_incidence_deg),
        max_neighbours=settings.max_neighbours, refine=settings.refine, anchor_tol_m=settings.anchor_tol_m,
    )  # fmt: skip
    rays = virtual_rays(origins, axes, ranges, spec, res, planes=planes, max_rays=settings.max_rays)
    errors = settings.line_errors(rays, spec, res)
    # how far each refined plane is from the anchoring's threshold (its miss of its echo against E + anchor_tol_m):
    # a plane within a millimetre of it may be anchored on one side only
    anchor_edge = np.full(n, np.inf)
    if settings.refine:
        loose = local_planes(
            origins, axes, ranges, spec, radius_rad=settings.radius_half_angles * beta,
            origin_tol_m=settings.origin_tol_m, max_incidence_rad=math.radians(settings.max_incidence_deg),
            max_neighbours=settings.max_neighbours, refine=settings.refine, anchor_tol_m=1e9,
        )  # fmt: skip
        with np.errstate(invalid="ignore"):
            miss = np.abs(loose.distance_m / np.cos(loose.incidence_rad) - ranges)
            anchor_edge = np.abs(miss - spec.error_at(ranges) - settings.anchor_tol_m)
    chosen = [n // 2] if targets is None else targets
    bound = normal_bound_rad(beta)
    fitted_agree = used_differ = t0_differ = 0
    worst_n = worst_d = worst_r = worst_e = 0.0
    n_desk = n_mach = matched = near_edge = 0
    cycles = []
    held: dict[int, float] = {}
    line = line_spec(spec)
    for k in chosen:
        stats = em.deconvolve(k)
        cycles.append(stats.cycles)
        plane = em.plane()
        if not plane.valid:
            continue
        dirs, dist, err = em.rays()
        if voxels:  # the machine's own rays as the desktop's line readings: its arithmetic alone
            for i in range(len(dist)):
                T = frame_from_axis(origins[k], dirs[i])
                rv = reading_voxels(line, T, float(dist[i]), res, error_m=float(err[i]), model=config.model)
                for key, p in zip(rv.keys.tolist(), rv.p_occupied.tolist(), strict=True):
                    held[key] = float(Bayes.update_probability(held.get(key, config.prior), p))
        fitted_agree += plane.fitted == bool(planes.fitted[k])
        mine = {int(j) for j in m.array("dv_nb")[: plane.neighbours]}
        theirs = {int(j) % config.ring_size for j in planes.neighbours[k] if j >= 0}
        if plane.used != int(planes.used[k].sum()) or mine != theirs or anchor_edge[k] <= 1e-3:
            # more neighbours within the radius than max_neighbours (the desktop keeps the nearest, the kernel the
            # first in its buffer), or one on the edge of a test (the range change at its reach: a depth jump), or
            # the plane on the edge of the anchoring: the two planes are not the same fit, so not compared
            used_differ += 1
            continue
        cos = float(np.clip(plane.normal @ planes.normal[k] / np.linalg.norm(plane.normal), -1.0, 1.0))
        worst_n = max(worst_n, math.acos(cos))
        worst_d = max(worst_d, abs(plane.distance_m - float(planes.distance_m[k])))
        # the rays' azimuths start at t0, the gradient's direction: where the plane nearly faces the axis (a small
        # gradient) t0 turns with the gradient's rounding, and the two patterns with it; their rays are not paired
        t_desk = planes.tangent[k] - float(planes.tangent[k] @ axes[k]) * axes[k]
        cos_t = float(t_desk @ plane.tangent_start) / max(
            float(np.linalg.norm(t_desk) * np.linalg.norm(plane.tangent_start)), 1e-12
        )
        if math.acos(min(1.0, max(-1.0, cos_t))) * beta > 0.25 * beta / max(1, int(em.machine.peek("dv_nring"))):
            t0_differ += 1
            continue
        sel = np.flatnonzero(rays.source == k)
        n_desk += sel.size
        n_mach += len(dist)
        ray_bound = bound + 20 * ULP
        # pairs: each the other's nearest direction (the rays lie a ring's spacing apart, beta / rings, less than
        # the bound: a ray kept on one side only must not take its neighbour's partner), within the bound
        used = np.zeros(sel.size, bool)
        mine_used = np.zeros(len(dist), bool)
        if sel.size and len(dist):
            # angles from the cross product: a Q16.16 direction is unit within a few ulp, which arccos of the
            # dot product would turn into milliradians
            desk = rays.directions[sel]
            sin = np.linalg.norm(np.cross(dirs[:, None, :], desk[None, :, :]), axis=2)
            ang = np.arctan2(sin, dirs @ desk.T)
            near_d, near_m = np.argmin(ang, axis=1), np.argmin(ang, axis=0)
            for i in range(len(dist)):
                jd = int(near_d[i])
                if near_m[jd] == i and ang[i, jd] <= ray_bound:
                    used[jd] = mine_used[i] = True
                    matched += 1
                    worst_r = max(worst_r, abs(dist[i] - float(rays.ranges_m[sel[jd]])))
                    worst_e = max(worst_e, abs(err[i] - float(errors[sel[jd]])))
        # a ray on one side only: its plane range within the margin of the band's edge (the band is the range at
        # the axis's)
        axis_m = float(planes.range_m[k])
        band = float(echo_band(spec, axis_m, res))
        margin = 2.0 * axis_m * bound * math.tan(float(planes.incidence_rad[k]) + beta) + 1e-4
        edge = np.abs(rays.ranges_m[sel] - axis_m - band) <= margin
        near_edge += int(np.count_nonzero(edge & ~used))
        edge_m = np.abs(dist - plane.range_m - float(echo_band(spec, plane.range_m, res))) <= margin
        near_edge += int(np.count_nonzero(edge_m & ~mine_used))
    # the stops without an echo were fused by the machine as their cones when pushed: the desktop's too
    if voxels:
        for k in np.flatnonzero(ranges >= spec.max_range_m).tolist():
            pan, tilt = (float(a) for a in raster.stops[k])
            base = pose_to_transform(*raster.xyz_m, *raster.rpy_rad)
            T = sensor2world(base, pan, tilt, spec.mount_xyz_m, config.ptz)
            rv = reading_voxels(spec, T, float(ranges[k]), res, model=config.model)
            for key, p in zip(rv.keys.tolist(), rv.p_occupied.tolist(), strict=True):
                held[key] = float(Bayes.update_probability(held.get(key, config.prior), p))
    m_ijk, m_p = em.points()
    m_keys = pack_keys(m_ijk)
    d_keys = np.array(sorted(held), dtype=np.int64)
    d_p = np.array([held[k] for k in d_keys.tolist()])
    common, di, mi = np.intersect1d(d_keys, m_keys, return_indices=True)
    return DeconvolutionCheck(
        stops=len(chosen),
        fitted_agree=fitted_agree,
        used_differ=used_differ,
        t0_differ=t0_differ,
        normal_error_rad=worst_n,
        normal_bound_rad=bound,
        distance_error_m=worst_d,
        rays_desktop=n_desk,
        rays_machine=n_mach,
        rays_matched=matched,
        range_error_m=worst_r,
        error_error_m=worst_e,
        unmatched_near_edge=near_edge,
        voxels_desktop=int(d_keys.size),
        voxels_machine=int(m_keys.size),
        voxels_common=int(common.size),
        max_p_diff=float(np.abs(m_p[mi] - d_p[di]).max(initial=0.0)),
        p_beyond=int(np.count_nonzero(np.abs(m_p[mi] - d_p[di]) > 1e-3)),
        cycles=cycles,
    )


# ---------------------------------------------------------------------------------------------------------------
# The plane cone (deconvolve.asm, form "plane_cone") against the desktop's plane_cone_voxels.

#: The rounding allowed to the machine's boundary quantities (heights, ranges, the cone's and the ball's tests,
#: the carving's distances), voxel units: its h carries three roundings and exact additions of n_z, its direction
#: test products of floored 2^-PSH scalings (a few u each, over cos psi), its cone test the kernel's (3 u over r).
PLANE_CONE_MARGIN_VOXELS = 64 * ULP


@dataclass(frozen=True)
class PlaneConeCheck:
    """The kernel's plane cones of a raster's stops against the desktop's (:func:`check_plane_cone`).

    Attributes:
        stops: the stops deconvolved; plane_cones: those compared (echoes with a fitted plane); cones: echoes
            without one (fused as their cones, the desktop's split; not compared here).
        voxels_desktop, voxels_machine, voxels_common: the voxels each side's plane cones updated (summed over the
            stops), and those on both sides.
        region_differ: common voxels whose region (I or II) differs.
        boundary: voxels on one side only or of different regions whose centre lies within the rounding of a
            boundary (the ball, the cone, the direction's band and range, Region I's faces, Region II's height, a
            carving neighbour's reach or cone): the two inputs' difference plus
            :data:`PLANE_CONE_MARGIN_VOXELS` plus the machine's rounding of D / r carried into D and the hit point,
            which grows with the range (:func:`_hit_rounding`); unexplained: the rest (a pass has none).
        max_ratio: the largest |P_machine - P_desktop| over the tolerance (formula 4 of the stored prior and the
            desktop's P, the model's P within its rounding), over the common voxels of the same region;
            max_p_diff: the largest |P_machine - P_desktop| there.
        cycles: instructions of each deconvolved stop.
    """

    stops: int
    plane_cones: int
    cones: int
    voxels_desktop: int
    voxels_machine: int
    voxels_common: int
    region_differ: int
    boundary: int
    unexplained: int
    max_ratio: float
    max_p_diff: float
    cycles: list[int]

    @property
    def passed(self) -> bool:
        """No voxel unexplained, every P within its tolerance."""
        return self.unexplained == 0 and self.max_ratio <= 1.0


def _plane_cone_quantities(
    c: NDArray[np.float64], o: NDArray[np.float64], u: NDArray[np.float64], n: NDArray[np.float64], d: float, A: float,
    band: float, rmax: float, cos_b: float, es_per: float, k: float, nb_o: NDArray[np.float64],
    nb_u: NDArray[np.float64], reach: NDArray[np.float64],
) -> NDArray[np.float64]:  # fmt: skip
    """(m, 9) the signed distances of voxel centres ``c`` (m, 3) from each boundary of the plane cone's definition
    (voxel units, every length in voxels): the ball, the cone, the direction's band and range, Region I's two
    faces, Region II's height, and the nearest carving neighbour's reach and cone (inf without neighbours)."""
    v = c - o
    r = np.linalg.norm(v, axis=1)
    g = v @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        D = np.maximum(d * r / g, A)
        cos = g / r
    h = d - g
    w = 0.5 * float(np.max(np.abs(n)))
    H = np.maximum(es_per * D, k / np.maximum(cos, 0.2)) * cos
    out = np.full((c.shape[0], 9), np.inf)
    out[:, 0] = r - (A + band + 2.5)
    out[:, 1] = v @ u - r * cos_b
    out[:, 2] = D - A - band
    out[:, 3] = D - rmax
    out[:, 4] = h + w
    out[:, 5] = h - w
    out[:, 6] = h - H
    if nb_o.shape[0]:
        hit = o + (D / r)[:, None] * v
        q = hit[:, None, :] - nb_o[None, :, :]
        dist = np.linalg.norm(q, axis=2)
        out[:, 7] = np.min(np.abs(dist - reach[None, :]), axis=1)
        out[:, 8] = np.min(np.abs(np.einsum("mki,ki->mk", q, nb_u) - dist * cos_b), axis=1)
    return np.asarray(np.nan_to_num(out, nan=0.0), dtype=np.float64)


def _hit_rounding(c: NDArray[np.float64], o: NDArray[np.float64]) -> NDArray[np.float64]:
    """(m, 9) what the machine's rounding of D / r adds to each boundary quantity of :func:`_plane_cone_quantities`
    (voxel units) at voxel centres ``c`` (m, 3) from origin ``o``: it takes ``t = D / r`` to one unit, then
    ``D = t r`` and the hit point ``o + t (c - o)`` (each to one unit more), so D is off by up to ``(r + 1)`` units
    and the hit point by ``(|c - o|_1 + 3)`` units, r times what the fixed margin allows at a few metres. Enters
    D's band and range and Region II's height (D's), the neighbour's reach (the hit point's) and its cone (twice
    that: the dot product and the distance)."""
    w = c - o
    d_D = ULP * (np.linalg.norm(w, axis=1) + 1.0)
    d_hit = ULP * (np.abs(w).sum(axis=1) + 3.0)
    out = np.zeros((c.shape[0], 9))
    out[:, 2] = out[:, 3] = out[:, 6] = d_D
    out[:, 7] = d_hit
    out[:, 8] = 2.0 * d_hit
    return out


def check_plane_cone(config: KernelConfig, raster: PlaneRaster, targets: list[int] | None = None) -> PlaneConeCheck:
    """Push every stop of ``raster`` into the kernel (form ``plane_cone``), deconvolve each of ``targets`` (default:
    the centre stop) into the store as the pushes left it, and compare the voxels it updated with the desktop's
    :func:`~rescuemap.mapping.planecone.plane_cone_voxels` on the machine's own plane: its origin, axis, normal,
    distance and range at the axis, its neighbours (their origins, axes and readings as buffered), the
    configuration's settings and model (the axis and normal normalised, which the desktop requires; the
    difference enters the margins).

    A voxel on one side only, or in different regions, passes when its centre lies within a boundary's margin
    (:class:`PlaneConeCheck`); every other voxel's P must be within the tolerance: formula 4 from the voxel's
    stored P (or the prior) of the desktop's P moved by the model's rounding (Region II's P at r within 1.5 u of r
    and 2.5 u; Region I's at D within D's difference between the two inputs and the machine's roundings).

    Raises:
        ConfigError: ``config`` does not deconvolve in the plane cone's form.
        MachineError: as :meth:`~rescuemap.embedded.kernel.DeconvolvingMapper.push`.
    """
    from rescuemap.embedded.kernel import DeconvolvingMapper
    from rescuemap.mapping.planecone import plane_cone_voxels
    from rescuemap.mapping.sensors import echo_band

    settings = config.deconvolve
    if settings is None or config.deconvolve_form != "plane_cone":
        raise ConfigError("check_plane_cone needs KernelConfig.deconvolve with form plane_cone")
    em = DeconvolvingMapper(config)
    for k, (pan, tilt) in enumerate(raster.stops):
        em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(tilt))
    m = em.machine
    snapshot = m.memory.copy()
    n_stops = len(raster.stops)
    res = config.resolution_m
    spec = config.sonar
    beta = spec.half_angle_rad
    cos_b = math.cos(beta)
    ring = config.ring_size
    o_v = np.stack([from_fixed(m.array(a)) for a in ("dv_ox", "dv_oy", "dv_oz")], axis=1)  # voxel units
    u_q = np.stack([from_fixed(m.array(a)) for a in ("dv_ux", "dv_uy", "dv_uz")], axis=1)
    u_unit = u_q / np.maximum(np.linalg.norm(u_q, axis=1, keepdims=True), 1e-12)
    r_v = from_fixed(m.array("dv_r"))
    before_ijk, before_p = em.points()
    before = dict(zip(pack_keys(before_ijk).tolist(), before_p.tolist(), strict=True))
    prior_q = float(from_fixed(to_fixed(config.prior)))
    rmax_v = spec.max_range_m / res
    es_per = settings.error_scale * spec.max_error_m / spec.max_range_m
    chosen = [n_stops // 2] if targets is None else targets
    plane_cones = cones = n_desk = n_mach = n_common = region_differ = boundary = unexplained = 0
    worst_ratio = worst_p = 0.0
    cycles: list[int] = []
    for k in chosen:
        np.copyto(m.memory, snapshot)
        stats = em.deconvolve(k)
        cycles.append(stats.cycles)
        plane = em.plane()
        if not plane.valid:
            continue
        if not plane.fitted:
            cones += 1
            continue
        plane_cones += 1
        slot = k % ring
        a_ijk, a_p = em.points()
        a_keys = pack_keys(a_ijk)
        had = np.array([key in before for key in a_keys.tolist()], dtype=bool)
        prior_m = np.array([before.get(key, prior_q) for key in a_keys.tolist()])
        touched = ~had | (a_p != prior_m)
        m_keys, m_post, m_prior, m_had = a_keys[touched], a_p[touched], prior_m[touched], had[touched]
        m_region = np.where(m_post > m_prior, 1, 2)
        n_q = plane.normal
        n_unit = n_q / np.linalg.norm(n_q)
        nb = m.array("dv_nb")[: plane.neighbours].astype(np.int64)
        d_keys, d_p, d_region = plane_cone_voxels(
            o_v[slot] * res, u_unit[slot], plane.range_m, n_unit, plane.distance_m, spec, res, settings=settings,
            model=config.model, neighbour_origins=o_v[nb] * res, neighbour_axes=u_unit[nb],
            neighbour_ranges=r_v[nb] * res,
        )  # fmt: skip
        n_desk += d_keys.size
        n_mach += m_keys.size
        common, di, mi = np.intersect1d(d_keys, m_keys, return_indices=True)
        n_common += common.size
        same = d_region[di] == m_region[mi]
        region_differ += int(np.count_nonzero(~same))
        # the voxels on one side only or of different regions: within a boundary's margin?
        odd = np.union1d(np.setxor1d(d_keys, m_keys), common[~same])
        if odd.size:
            c = unpack_keys(odd).astype(np.float64) + 0.5
            A, d = plane.range_m / res, plane.distance_m / res
            band = float(echo_band(spec, plane.range_m, res)) / res
            reach = np.array([
                r_v[j] - spec.error_at(r_v[j] * res) / res - 0.5 if r_v[j] < rmax_v else rmax_v - 0.5 for j in nb
            ])  # fmt: skip
            common_args = (d, A, band, rmax_v, cos_b, es_per, settings.grazing_voxels)
            q_d = _plane_cone_quantities(c, o_v[slot], u_unit[slot], n_unit, *common_args, o_v[nb], u_unit[nb], reach)
            q_m = _plane_cone_quantities(c, o_v[slot], u_q[slot], n_q, *common_args, o_v[nb], u_q[nb], reach)
            near = np.abs(q_d) <= np.abs(q_d - q_m) + PLANE_CONE_MARGIN_VOXELS + _hit_rounding(c, o_v[slot])
            ok = near.any(axis=1)
            boundary += int(np.count_nonzero(ok))
            unexplained += int(np.count_nonzero(~ok))
        if common.size:
            di, mi = di[same], mi[same]
            p_d = d_p[di]
            c = unpack_keys(common[same]).astype(np.float64) + 0.5
            v = c - o_v[slot]
            r = np.linalg.norm(v, axis=1)
            rmax = rmax_v
            region1 = d_region[di] == 1
            # Region I's P at D: D's difference between the two inputs and the machine's roundings (divq, mulq)
            with np.errstate(divide="ignore", invalid="ignore"):
                D_d = np.maximum(plane.distance_m / res * r / (v @ n_unit), plane.range_m / res)
                D_m = np.maximum(plane.distance_m / res * r / (v @ n_q), plane.range_m / res)
            dD = np.abs(D_d - D_m) + (r + D_d) * 2.0 * ULP + 4.0 * ULP
            dr = np.where(region1, dD, 1.5 * ULP)
            dp = dr / rmax / 2.0 + 2.5 * ULP
            prior = np.where(m_had[mi], m_prior[mi], config.prior)
            tol = _bayes_tolerance(p_d, dp, prior, m_prior[mi])
            expected = Bayes.update_probability(prior, p_d)
            diff = np.abs(m_post[mi] - expected)
            if diff.size:
                worst_p = max(worst_p, float(diff.max()))
                worst_ratio = max(worst_ratio, float((diff / tol).max()))
    return PlaneConeCheck(
        stops=len(chosen),
        plane_cones=plane_cones,
        cones=cones,
        voxels_desktop=n_desk,
        voxels_machine=n_mach,
        voxels_common=n_common,
        region_differ=region_differ,
        boundary=boundary,
        unexplained=unexplained,
        max_ratio=worst_ratio,
        max_p_diff=worst_p,
        cycles=cycles,
    )


def _plane_cone_scenes(config: KernelConfig, seed: int) -> int:
    assert config.deconvolve is not None
    dc = config.deconvolve
    print(
        f"plane cone, refine {dc.refine}, grazing_voxels {dc.grazing_voxels:g}, 0.02 m: the kernel against "
        "plane_cone_voxels"
    )
    failed = 0
    for name, raster, targets in _scenes(config, seed):
        c = check_plane_cone(config, raster, targets)
        failed += not c.passed
        print(
            f"  {name:28s}: {c.plane_cones} plane cones ({c.cones} cones), voxels {c.voxels_common}/"
            f"{max(c.voxels_desktop, c.voxels_machine)} common (desktop {c.voxels_desktop}, machine "
            f"{c.voxels_machine}; {c.region_differ} of another region), {c.boundary} at a boundary, "
            f"{c.unexplained} unexplained; P within {c.max_ratio:.2f} of the tolerance ({c.max_p_diff:.1e})"
            + ("" if c.passed else " FAILED")
        )
    return failed


if __name__ == "__main__":
    sys.exit(main())
