"""The three-region inverse sensor model (thesis 3.4.2, after Murphy, *Introduction to AI Robotics*, 11.3).

A reading ``A`` with tolerance ``E`` splits the beam into:

* Region II, ``r < A - E``: probably empty, ``P_occ = 1 - ((R - r)/R + (beta - alpha)/beta) / 2``;
* Region I, ``A - E <= r <= A + E``: probably occupied, ``P_occ = ((R - r)/R + (beta - alpha)/beta) / 2 * max_occ``;
* Region III, ``r > A + E``: unknown, no update.

``r`` is the distance from the sensor origin (metres), ``alpha`` the angle from the beam axis (radians), ``R``
the max range, ``beta`` the beam half angle.

That is Murphy's model; the others (bounded, OctoMap's constant, Elfes's profiles, the learned one, the
bounded one spread over the arc) are described in :mod:`rescuemap.mapping.models`, which gives each a kernel
code and a parameter row. Every model is written once: ``_voxel_value`` (P(occupied) of a voxel from its
``r``, ``alpha`` and region under the model's code and row, the dumb method's 0/1, a no-return's cap and
weight) serves the point-wise formula :func:`occupancy` and both kernels. A reading reaches the kernels as a beam
(:mod:`rescuemap.mapping.beams`: the one preparation, error band and checks included), and :func:`beam_voxels`
turns a beam into the voxels of its cone (sonar) or line (IR), each voxel at most once, for
:func:`reading_voxels` and for the map's insertion loop alike.

Discretisation (project choices, documented because the thesis is silent):

* A **cone** holds every voxel whose *centre* lies within ``r <= A + tol`` and ``alpha <= beta``; ``r`` is the
  centre's distance. Near the apex, where the beam is thinner than a voxel, it may therefore hold none of the
  voxels it crosses (at 0.05 m and the thesis's 5-degree beam, for the first ~0.6 m). The Region I band is
  widened by half a voxel, ``tol = E(A) + res/2``, so that an ideal reading (``E = 0``) still has a
  one-voxel-thick occupied shell.
* A **line** holds the voxels its ray traverses (Amanatides & Woo, with OctoMap's tie rule). A voxel crossed
  over ``[t0, t1]`` is Region II if ``t1 <= A - E``, Region I if ``t0 <= A + E`` and ``t1 > A - E``; its ``r`` is
  the midpoint of the crossing (for Region I clipped into the band). The end point's voxel (``floor(p / res)``,
  OctoMap's ``coordToKey``) is Region I whatever its crossing: a reading that ends exactly on a face belongs to
  the voxel above the face on that axis, which the walk leaves at ``t = A`` going down an axis (``t1 = A``, so
  Region II by the rule) and never enters going up it (the walk ends at ``A + E = A``); at an edge or corner
  the walk may pass beside it. With ``E = 0`` the end point's voxel is the only Region I voxel, and these are
  exactly the voxels OctoMap marks free (``computeRayKeys``) and occupied (the end point's voxel). The spread
  model's ``line_band_share`` ``s`` narrows Region I to ``|r - A| <= s E`` with Region II where it was
  (``t1 <= A - E``): the voxels crossed between the two are not listed.
* A **no-return** reading (``+Inf`` or exactly the max range) carves free space only: every voxel up to ``R`` is
  Region II, with P(occupied) capped at 0.5. (Murphy's Region II gives P_occ = 1 - mean(terms), which exceeds 0.5
  near the range and beam edges; for a reading that saw something we keep the book's formula, for a no-return,
  which is no evidence of anything solid, we do not let it mark occupied.)
* Region I is clipped at the sensor's **reach**, ``R + E(R)`` (plus half a voxel for a cone): the farthest a
  reading of the sensor's own error curve reaches, so the curve's readings are unchanged, and a reading's own
  error (a message's variance) widens its beam only up to there. The voxels a beam may touch are bounded before
  anything is allocated (:func:`~rescuemap.mapping.beams.beam_voxel_bound`).
* ``(R - r)/R`` is floored at 0, so a band reaching past ``R`` never gives a negative probability.

The book's formulas let Region II reach P_occ > 0.5 near the range and beam edges (``1 - m`` with a small mean
``m`` of the terms) and Region I fall below 0.5 there; the **bounded** form (project option, ``bounded=True``)
maps the same evidence ``m`` to ``(1 - m)/2`` in Region II and ``0.5 + m (max_occ - 0.5)`` in Region I, so a
region only ever pushes towards its own side. Without a model named, these functions use the book's, as the
thesis did.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.checks import check_array, check_positive, check_range
from rescuemap.errors import ArrayError, ReadingError
from rescuemap.geometry.grid import BITS, BRICK_BITS, OFFSET
from rescuemap.mapping.beams import (
    ANGULAR_AXIS,
    ANGULAR_CONE,
    ANGULAR_ZERO,
    MAX_READING_VOXELS,
    TOO_LARGE,
    BeamModel,
    Beams,
    angular_mode,
    beam_model,
    check_max_occupied,
    prepare_beams,
)
from rescuemap.mapping.models import (
    BOUNDED,
    CONSTANT,
    ELFES,
    MURPHY,
    NO_RETURN_SLOT,
    SPREAD,
    ModelLike,
    resolve_model,
)
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec

__all__ = [
    "ANGULAR_AXIS",
    "ANGULAR_CONE",
    "ANGULAR_ZERO",
    "ReadingVoxels",
    "beam_voxels",
    "occupancy",
    "reading_voxels",
    "scratch_buffers",
]


@kernel(inline="always")
def _terms(
    r: float, alpha: float, max_range: float, inv_range: float, beta: float, inv_beta: float, mode: int
) -> float:
    """The mean of the range and angular terms, ((R - r)/R + (beta - alpha)/beta) / 2, each floored at 0.

    ``alpha`` >= 0 (the angle from the axis, unsigned); the angular term is that of ``mode`` (``ANGULAR_*``).
    ``inv_range`` = 1/R and ``inv_beta`` = 1/beta (any value when the mode is not a cone) are passed in because
    the kernels evaluate this per voxel, where a multiplication costs less than a division.
    """
    term_r = (max_range - r) * inv_range
    if term_r < 0.0:
        term_r = 0.0
    if mode == ANGULAR_CONE:
        term_a = (beta - alpha) * inv_beta
        if term_a < 0.0:
            term_a = 0.0
    elif mode == ANGULAR_AXIS:
        term_a = 1.0
    else:
        term_a = 0.0
    return 0.5 * (term_r + term_a)


@kernel(inline="always")
def _evidence(m: float, region: int, max_occ: float, bounded: bool) -> float:
    """P_occ from the mean of the terms ``m``: Murphy's formulas, or their bounded form (see module doc)."""
    if region == 2:
        return 0.5 * (1.0 - m) if bounded else 1.0 - m
    return 0.5 + m * (max_occ - 0.5) if bounded else m * max_occ


@kernel(inline="always")
def _elfes(
    r: float, alpha: float, reading: float, tol: float, region: int, max_range: float, inv_beta: float, mode: int,
    p_occ: float, p_free: float,
) -> float:  # fmt: skip
    """Moravec and Elfes's profiles (:class:`~rescuemap.mapping.models.Elfes`): O_r or E_r times A_a, around 0.5."""
    fall = 1.0
    if mode == ANGULAR_CONE:
        q = alpha * inv_beta
        fall = max(1.0 - q * q, 0.0)
    if region == 1:
        z = (r - reading) / tol if tol > 0.0 else 0.0
        return 0.5 + (p_occ - 0.5) * max(1.0 - z * z, 0.0) * fall
    extent = max_range if math.isinf(reading) else reading - tol
    q = r / extent if extent > 0.0 else 1.0
    return 0.5 - (0.5 - p_free) * max(1.0 - q * q, 0.0) * fall


@kernel(inline="always")
def _learned(
    r: float, alpha: float, reading: float, tol: float, region: int, inv_range: float, inv_beta: float, mode: int,
    prm: tuple[float, ...],
) -> float:  # fmt: skip
    """The learned logistic model (:class:`~rescuemap.mapping.models.Learned`; features as
    :func:`~rescuemap.mapping.models.learned.features` computes them)."""
    cone = mode == ANGULAR_CONE
    a2 = 0.0
    if cone:
        a2 = alpha * inv_beta
        a2 *= a2
    q = 1.0 if math.isinf(reading) else reading * inv_range
    if region == 1:
        f = (r - reading) / tol if tol > 0.0 else 0.0
        if cone:
            c0, c1, c2, c3, c4 = prm[0], prm[1], prm[2], prm[3], prm[4]
        else:
            c0, c1, c2, c3, c4 = prm[10], prm[11], prm[12], prm[13], prm[14]
    else:
        extent = 1.0 / inv_range if math.isinf(reading) else reading - tol
        f = min(r / extent, 1.0) if extent > 0.0 else 1.0
        if cone:
            c0, c1, c2, c3, c4 = prm[5], prm[6], prm[7], prm[8], prm[9]
        else:
            c0, c1, c2, c3, c4 = prm[15], prm[16], prm[17], prm[18], prm[19]
    # Clipped so that exp cannot overflow; a probability 2e-9 from 0 or 1 is as sure as the fusion clamps allow.
    x = min(max(c0 + f * (c1 + f * c2) + c3 * a2 + c4 * q, -20.0), 20.0)
    return 1.0 / (1.0 + math.exp(-x))


@kernel(inline="always")
def _spread(
    r: float, alpha: float, reading: float, region: int, max_range: float, inv_range: float, beta: float,
    inv_beta: float, mode: int, max_occ: float, footprint: float, falloff: float,
) -> float:  # fmt: skip
    """The bounded model with its Region I evidence spread over the arc (:class:`~rescuemap.mapping.models.Spread`).

    The bounded ``p``'s odds keep ``1/n`` of their excess over 1, ``n = 1 + (A sin(beta) / footprint)^2``,
    computed as ``(u + d) / (2u + d)`` with ``d = 2p - 1`` and ``u = (1 - p) n``: no division by ``1 - p``, so
    ``p = 1`` stays 1, and no transcendental but the one ``sin`` of a Region I voxel. ``falloff`` 0 (the row's
    ``free_falloff`` false) gives a cone's Region II the axis's angular term 1, as a line has.
    """
    if region == 2:
        free_mode = ANGULAR_AXIS if mode == ANGULAR_CONE and falloff == 0.0 else mode
        return _evidence(_terms(r, alpha, max_range, inv_range, beta, inv_beta, free_mode), 2, max_occ, True)
    p = _evidence(_terms(r, alpha, max_range, inv_range, beta, inv_beta, mode), region, max_occ, True)
    if mode != ANGULAR_CONE:
        return p
    q = reading * math.sin(beta) / footprint
    u = (1.0 - p) * (1.0 + q * q)
    d = 2.0 * p - 1.0
    return (u + d) / (2.0 * u + d)


@kernel(inline="always")
def _line_band(code: int, prm: tuple[float, ...], tol: float) -> float:
    """The half width of a line's Region I under model ``code``: the spread model's ``line_band_share`` of the
    band ``tol`` (:class:`~rescuemap.mapping.models.Spread`), the whole band for the others. Region II still ends
    at ``A - tol``: between the two a line's voxels are left untouched."""
    return tol * prm[3] if code == SPREAD else tol


@kernel(inline="always")
def _voxel_value(
    code: int,
    prm: tuple[float, ...],
    r: float,
    alpha: float,
    reading: float,
    tol: float,
    region: int,
    max_range: float,
    inv_range: float,
    beta: float,
    inv_beta: float,
    mode: int,
    binary: bool,
) -> float:
    """A voxel's P(occupied) in ``region`` (1 or 2) under model ``code`` with parameter row ``prm``: every path's
    one rule (the formulas are in :mod:`rescuemap.mapping.models`).

    ``r`` metres and ``alpha`` radians (>= 0) locate the voxel; ``reading`` and ``tol`` are the beam's A (inf for
    a no-return) and band; ``binary`` gives the dumb method's 1 and 0.
    """
    if binary:
        return 1.0 if region == 1 else 0.0
    if code <= BOUNDED:  # MURPHY or BOUNDED
        m = _terms(r, alpha, max_range, inv_range, beta, inv_beta, mode)
        p = _evidence(m, region, prm[0], code == BOUNDED)
    elif code == CONSTANT:
        p = prm[0] if region == 1 else prm[1]
    elif code == ELFES:
        p = _elfes(r, alpha, reading, tol, region, max_range, inv_beta, mode, prm[0], prm[1])
    elif code == SPREAD:
        p = _spread(r, alpha, reading, region, max_range, inv_range, beta, inv_beta, mode, prm[0], prm[1], prm[2])
    else:
        p = _learned(r, alpha, reading, tol, region, inv_range, inv_beta, mode, prm)
    return _no_return(p, region, reading, prm)


@kernel(inline="always")
def _no_return(p: float, region: int, reading: float, prm: tuple[float, ...]) -> float:
    """A no-return is no evidence of anything solid: its Region II ``p`` moves towards 0.5 by its weight (models
    module doc); any other ``p`` is returned as it is."""
    if region == 2 and math.isinf(reading):
        p = min(p, 0.5)
        w = prm[NO_RETURN_SLOT]
        if w != 1.0:
            p = 0.5 - w * (0.5 - p)
    return p


# :func:`_voxel_value` for one model, the code and flag it branches on fixed: the same arithmetic, for the cone's
# specialised brick loops (:func:`_brick_values_with`), each of which so holds one model's code only.


@kernel(inline="always")
def _binary_value(
    code: int, prm: tuple[float, ...], r: float, alpha: float, reading: float, tol: float, region: int,
    max_range: float, inv_range: float, beta: float, inv_beta: float, mode: int, binary: bool,
) -> float:  # fmt: skip
    """:func:`_voxel_value` with ``binary``."""
    return 1.0 if region == 1 else 0.0


def _terms_value_with(bounded: bool) -> Any:
    """:func:`_voxel_value` of ``BOUNDED`` (``bounded``) or ``MURPHY``, not ``binary``."""

    @kernel(inline="always")
    def terms_value(
        code: int, prm: tuple[float, ...], r: float, alpha: float, reading: float, tol: float, region: int,
        max_range: float, inv_range: float, beta: float, inv_beta: float, mode: int, binary: bool,
    ) -> float:  # fmt: skip
        m = _terms(r, alpha, max_range, inv_range, beta, inv_beta, mode)
        return _no_return(_evidence(m, region, prm[0], bounded), region, reading, prm)

    return terms_value


_murphy_value = _terms_value_with(False)
_bounded_value = _terms_value_with(True)


@kernel(inline="always")
def _constant_value(
    code: int, prm: tuple[float, ...], r: float, alpha: float, reading: float, tol: float, region: int,
    max_range: float, inv_range: float, beta: float, inv_beta: float, mode: int, binary: bool,
) -> float:  # fmt: skip
    """:func:`_voxel_value` of ``CONSTANT``, not ``binary``."""
    return _no_return(prm[0] if region == 1 else prm[1], region, reading, prm)


@kernel(inline="always")
def _spread_value(
    code: int, prm: tuple[float, ...], r: float, alpha: float, reading: float, tol: float, region: int,
    max_range: float, inv_range: float, beta: float, inv_beta: float, mode: int, binary: bool,
) -> float:  # fmt: skip
    """:func:`_voxel_value` of ``SPREAD``, not ``binary``."""
    p = _spread(r, alpha, reading, region, max_range, inv_range, beta, inv_beta, mode, prm[0], prm[1], prm[2])
    return _no_return(p, region, reading, prm)


@kernel(inline="always")
def _row(params: NDArray[np.float64], s: int) -> tuple[float, ...]:
    """Sensor ``s``'s parameter row as a tuple of scalars: a store into the kernels' output buffers cannot alias
    it, so it is read once per beam, not once per voxel."""
    return (
        params[s, 0], params[s, 1], params[s, 2], params[s, 3], params[s, 4], params[s, 5], params[s, 6],
        params[s, 7], params[s, 8], params[s, 9], params[s, 10], params[s, 11], params[s, 12], params[s, 13],
        params[s, 14], params[s, 15], params[s, 16], params[s, 17], params[s, 18], params[s, 19], params[s, 20],
        params[s, 21],
    )  # fmt: skip


@kernel
def _occupancy_array(
    r: NDArray[np.float64],
    alpha: NDArray[np.float64],
    reading: float,
    tol: float,
    max_range: float,
    beta: float,
    mode: int,
    code: int,
    params: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    n = r.size
    p = np.empty(n, dtype=np.float64)
    region = np.empty(n, dtype=np.int8)
    inv_range = 1.0 / max_range
    inv_beta = 1.0 / beta if beta > 0.0 else 0.0
    prm = _row(params, 0)
    occ = tol if beta > 0.0 else _line_band(code, prm, tol)
    for i in range(n):
        # Beyond the beam, past Region I, or (a line's thinner Region I) between Region II and Region I.
        if (beta > 0.0 and abs(alpha[i]) > beta) or r[i] > reading + occ or reading - tol <= r[i] < reading - occ:
            p[i] = math.nan
            region[i] = 3
        else:
            reg = 2 if r[i] < reading - tol else 1
            p[i] = _voxel_value(
                code, prm, r[i], abs(alpha[i]), reading, tol, reg, max_range, inv_range, beta, inv_beta, mode, False
            )
            region[i] = reg
    return p, region


def occupancy(
    r: ArrayLike,
    alpha: ArrayLike,
    *,
    reading: float,
    tolerance: float,
    max_range: float,
    half_angle: float,
    max_occupied: float = 0.98,
    angular_term: bool = True,
    bounded: bool = False,
    model: ModelLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """P(occupied) and region of beam elements: the point-wise formula of SPEC §3, as the kernels evaluate it.

    Args:
        r: distances from the sensor origin, metres (any shape, broadcast with ``alpha``).
        alpha: angles from the beam axis, radians; elements with ``|alpha| > half_angle`` lie outside the beam
            and get region 3 (for ``half_angle = 0`` alpha is ignored: a line).
        reading: the measured distance A, metres (``inf`` for a no-return reading: all Region II, with
            P(occupied) capped at 0.5).
        tolerance: the half width E of Region I, metres.
        max_range: R, metres.
        half_angle: beta, radians; 0 for a line.
        max_occupied: the cap of Region I (Murphy's 0.98; the thesis's value is lost: project default).
        angular_term: use ``(beta - alpha)/beta``; for a line (``half_angle = 0``) True takes the term as 1 (the
            axis, project default) and False as 0 (the thesis's wording).
        bounded: the bounded form of the model (project option): Region II gives ``(1 - m)/2`` and Region I
            ``0.5 + m (max_occupied - 0.5)``, so that a region only ever pushes towards its own side of 0.5.
        model: the inverse model (:mod:`rescuemap.mapping.models`: a model or its name); None: Murphy's, or with
            ``bounded`` the bounded form, with ``max_occupied``.

    Returns:
        ``(p_occupied, region)``: float64 and int8 arrays of the broadcast shape; region is 1, 2 or 3 and
        ``p_occupied`` is NaN in region 3.

    Raises:
        ConfigError: ``max_range``, ``half_angle``, ``tolerance`` or ``max_occupied`` is out of range, or the
            model is unknown.
        ReadingError: ``reading`` is NaN or negative.
        ArrayError: ``r`` and ``alpha`` do not broadcast, ``r`` is negative or not finite, or ``alpha`` is not
            finite.

    Murphy's worked example (R = 10, beta = 15 deg, reading 6, tolerance 0.5): r = 3.5, alpha = 0 gives
    P_occ = 0.175; r = 6, alpha = 5 deg gives 0.52267.
    """
    R = check_positive("max_range", max_range)
    beta = check_range("half_angle", half_angle, 0.0, math.pi / 2)
    tol = check_positive("tolerance", tolerance, allow_zero=True)
    mocc = check_max_occupied(max_occupied)
    chosen = resolve_model(("bounded" if bounded else "murphy") if model is None else model, max_occupied=mocc)
    A = float(reading)
    if math.isnan(A) or A < 0.0:
        raise ReadingError(f"reading must be >= 0 (or inf for no return), got {reading!r}")
    r_in = np.asarray(r, dtype=np.float64)
    a_in = np.asarray(alpha, dtype=np.float64)
    try:
        r_arr, a_arr = np.broadcast_arrays(r_in, a_in)
    except ValueError as err:
        raise ArrayError(f"r {r_in.shape} and alpha {a_in.shape} do not broadcast together") from err
    r_flat = check_array("r", r_arr.ravel(), (None,))
    if not np.all(r_flat >= 0.0):
        raise ArrayError(f"r must be finite and >= 0, got {float(r_flat[np.argmin(r_flat >= 0.0)])}")
    p, region = _occupancy_array(
        r_flat, check_array("alpha", a_arr.ravel(), (None,)), A, tol, R, beta, angular_mode(beta > 0.0, angular_term),
        chosen.code, np.array([chosen.row()], np.float64),
    )  # fmt: skip
    return p.reshape(r_arr.shape), region.reshape(r_arr.shape)


# ---------------------------------------------------------------------------------------------------------
# Kernels: one reading -> voxel keys (int64), P_occ (float64), region (int8), written into caller buffers.


@kernel(inline="always")
def _pack(i: int, j: int, k: int) -> int:
    return ((i + OFFSET) << (2 * BITS)) | ((j + OFFSET) << BITS) | (k + OFFSET)


@kernel(inline="always")
def _column_interval(
    wx: float, wy: float, dx: float, dy: float, dz: float, c2: float, A: float, inv_2a: float, rmax2: float
) -> tuple[float, float]:
    """Interval of u = z - apex_z on the vertical line (wx, wy) relative to the apex inside the cone.

    The cone is ``t >= cos_b * |v|`` (front nappe) and ``|v| <= rmax`` where ``v = (wx, wy, u)`` and
    ``t = v . d``. Returns (lo, hi) with lo > hi when the line misses it. The cone's constants come in computed
    once per cone: ``c2 = cos_b^2``, ``A = dz^2 - c2``, ``inv_2a = 1 / (2 A)`` (any value when ``|A| < 1e-12``)
    and ``rmax2 = rmax^2``. The interval only bounds the candidates (widened against rounding; the exact test of
    each voxel decides), so a product by ``inv_2a`` in place of a division changes no voxel.
    """
    W = wx * wx + wy * wy
    h2 = rmax2 - W
    if h2 < 0.0:
        return 1.0, -1.0
    h = math.sqrt(h2)
    lo, hi = -h, h
    T0 = wx * dx + wy * dy
    B = 2.0 * T0 * dz
    C = T0 * T0 - c2 * W
    if abs(A) < 1e-12:
        # f(u) = B u + C is linear; front nappe needs t = T0 + u dz >= 0 too.
        if abs(B) < 1e-15:
            if C < 0.0 or T0 < 0.0:
                return 1.0, -1.0
        elif B > 0.0:
            lo = max(lo, -C / B)
        else:
            hi = min(hi, -C / B)
    else:
        disc = B * B - 4.0 * A * C
        if A < 0.0:
            if disc < 0.0:
                return 1.0, -1.0
            s = math.sqrt(disc)
            u1 = (-B + s) * inv_2a
            u2 = (-B - s) * inv_2a
            if u1 > u2:
                u1, u2 = u2, u1
            if T0 + 0.5 * (u1 + u2) * dz < 0.0:  # that bounded piece is the back nappe
                return 1.0, -1.0
            lo = max(lo, u1)
            hi = min(hi, u2)
        else:
            if disc >= 0.0:
                s = math.sqrt(disc)
                u1 = (-B - s) * inv_2a
                u2 = (-B + s) * inv_2a
                if dz > 0.0:
                    lo = max(lo, u2)
                else:
                    hi = min(hi, u1)
            elif dz > 0.0:
                lo = max(lo, -T0 / dz)
            else:
                hi = min(hi, -T0 / dz)
    # Rounding: widen slightly; the exact per-voxel test below decides.
    return lo - 1e-9, hi + 1e-9


@kernel(inline="always")
def _cone_columns(
    apex: NDArray[np.float64], d: NDArray[np.float64], tan_b: float, rmax: float, res: float
) -> tuple[int, int, int, int]:
    # The cone lies in the hull of its apex and the disc of radius rmax*tan(beta) at rmax along the axis.
    rho = rmax * tan_b
    cx = apex[0] + rmax * d[0]
    cy = apex[1] + rmax * d[1]
    ex = rho * math.sqrt(max(0.0, 1.0 - d[0] * d[0]))
    ey = rho * math.sqrt(max(0.0, 1.0 - d[1] * d[1]))
    xlo = min(apex[0], cx - ex)
    xhi = max(apex[0], cx + ex)
    ylo = min(apex[1], cy - ey)
    yhi = max(apex[1], cy + ey)
    return (
        math.floor(xlo / res),
        math.floor(xhi / res),
        math.floor(ylo / res),
        math.floor(yhi / res),
    )


@kernel(inline="always")
def _edge_span(
    x: float, x0: float, y0: float, x1: float, y1: float, pad: float, lo: float, hi: float
) -> tuple[float, float]:
    """(lo, hi) grown by where the line at ``x`` crosses the segment from (x0, y0) to (x1, y1), if it passes
    within ``pad`` of its ends' x (then at the nearer end)."""
    if min(x0, x1) - pad <= x <= max(x0, x1) + pad:
        if x0 == x1:
            return min(lo, y0, y1), max(hi, y0, y1)
        t = min(max((x - x0) / (x1 - x0), 0.0), 1.0)
        y = y0 + t * (y1 - y0)
        return min(lo, y), max(hi, y)
    return lo, hi


@kernel(inline="always")
def _hull_span(x: float, ex: float, ey: float, rho: float, pad: float) -> tuple[float, float]:
    """The interval of y on the line at ``x`` inside the convex hull of (0, 0) and the disc of radius ``rho``
    around (ex, ey), grown by ``pad``: (lo, hi), lo > hi when the line misses it. The hull is the disc and the
    triangle of (0, 0) and the points where the disc's two tangents from (0, 0) touch it (the disc alone when it
    holds (0, 0))."""
    lo = math.inf
    hi = -math.inf
    r = rho + pad
    h2 = r * r - (x - ex) * (x - ex)
    if h2 >= 0.0:
        h = math.sqrt(h2)
        lo, hi = ey - h, ey + h
    d2 = ex * ex + ey * ey
    if d2 > rho * rho:
        d = math.sqrt(d2)
        ux, uy = ex / d, ey / d
        s = rho / d
        c = math.sqrt(max(1.0 - s * s, 0.0))
        t1x, t1y = ex - rho * (s * ux + c * uy), ey - rho * (s * uy - c * ux)
        t2x, t2y = ex - rho * (s * ux - c * uy), ey - rho * (s * uy + c * ux)
        lo, hi = _edge_span(x, 0.0, 0.0, t1x, t1y, pad, lo, hi)
        lo, hi = _edge_span(x, 0.0, 0.0, t2x, t2y, pad, lo, hi)
        lo, hi = _edge_span(x, t1x, t1y, t2x, t2y, pad, lo, hi)
    return lo - pad, hi + pad


def _brick_values_with(value: Any) -> Any:
    """The brick loop of :func:`cone_kernel` with ``value`` for each voxel's P (:func:`_voxel_value` or one
    model's copy of it). Each specialised loop so inlines its own model's code only: with every model's code in
    each of the loops, numba typed it all eight times over and compiling the cone kernel took 23 s."""

    @kernel(inline="always")
    def brick_values(
        nv: int, n: int, vwxy2: NDArray[np.float64], vtxy: NDArray[np.float64], vwz: NDArray[np.float64],
        vin: NDArray[np.bool_], dz: float, rmax2: float, cos_b: float, lo_band: float, series: bool, code: int,
        prm: tuple[float, ...], reading: float, tol: float, max_range: float, inv_r: float, beta: float, inv_b: float,
        binary: bool, free_only: bool, out_p: NDArray[np.float64], out_region: NDArray[np.int8],
    ) -> int:  # fmt: skip
        """P and region of one brick's ``nv`` candidate voxels of a cone into ``out_*[n:n + nv]``, whether each is
        inside into ``vin``; returns how many are not (a column's interval is widened against rounding).

        ``vwxy2``, ``vtxy`` and ``vwz`` give each candidate's centre relative to the apex: its column's squared
        horizontal distance and horizontal part of the dot product with the axis, and its height. ``series``: every
        voxel inside the cone is close enough to the axis for acos's series (see :func:`cone_kernel`). ``free_only``:
        every candidate is nearer than ``lo_band`` (Region II) and the model's Region II value does not depend on
        the angle, so none is computed (the values are the same).
        """
        outside = 0
        for v in range(nv):
            wz = vwz[v]
            r2 = vwxy2[v] + wz * wz
            r = math.sqrt(r2)
            ca = (vtxy[v] + wz * dz) / r
            inside = r2 <= rmax2 and (r == 0.0 or ca >= cos_b)
            # A centre on the axis can give ca a rounding above 1: alpha is then 0, never NaN.
            if free_only:
                alpha = 0.0
                reg = 2
            else:
                x = max(1.0 - ca, 0.0)
                # acos near 1 by its series (relative error < 1e-8 for x < 0.01), else the library.
                if series or x < 0.01:
                    alpha = math.sqrt(2.0 * x) * (1.0 + x * (1.0 / 12.0 + x * (3.0 / 160.0)))
                else:
                    alpha = math.acos(ca)
                if r == 0.0:
                    alpha = 0.0
                reg = 2 if r < lo_band else 1
            u = np.uint64(n + v)
            out_p[u] = value(
                code, prm, r, alpha, reading, tol, reg, max_range, inv_r, beta, inv_b, ANGULAR_CONE, binary
            )
            out_region[u] = reg
            vin[v] = inside
            outside += 0 if inside else 1
        return outside

    return brick_values


_brick_values = _brick_values_with(_voxel_value)
_binary_brick_values = _brick_values_with(_binary_value)
_murphy_brick_values = _brick_values_with(_murphy_value)
_bounded_brick_values = _brick_values_with(_bounded_value)
_constant_brick_values = _brick_values_with(_constant_value)
_spread_brick_values = _brick_values_with(_spread_value)


@kernel(error_model="numpy")
def cone_kernel(
    apex: NDArray[np.float64],
    d: NDArray[np.float64],
    reading: float,
    tol: float,
    beta: float,
    max_range: float,
    reach: float,
    code: int,
    prm: tuple[float, ...],
    binary: bool,
    res: float,
    out_keys: NDArray[np.int64],
    out_p: NDArray[np.float64],
    out_region: NDArray[np.int8],
) -> int:
    """Voxels of one cone beam, written brick by brick into the ``out_*`` buffers.

    The order is the one the map's store applies fastest: bricks of 8 x 8 x 8 voxels (:data:`BRICK_BITS`) by
    ``(i, j, k) >> 3``, and within a brick by ``(i, j, k)``; :func:`reading_voxels` sorts them by key.

    ``apex`` (3,) metres in world, ``d`` (3,) unit axis, ``reading`` and ``tol`` the beam's distance and Region I
    half width (:class:`~rescuemap.mapping.beams.Beams`; ``reading`` = inf for a no-return, then the cone is
    carved to ``max_range``; Region I ends at ``reach`` at the farthest), the rest the
    :class:`~rescuemap.mapping.beams.BeamModel`'s. Returns the count, or
    ``-bound`` when the buffers are too small (the caller grows them and calls again).
    """
    # Clipped at the sensor's reach: a reading's own error (a message's variance) cannot stretch the cone past it.
    rmax = max_range if math.isinf(reading) else min(reading + tol, reach)
    tan_b = math.tan(beta)
    cos_b = math.cos(beta)
    ilo, ihi, jlo, jhi = _cone_columns(apex, d, tan_b, rmax, res)
    # In scalars: the stores into the out_* buffers might alias the arrays, which would reload them per voxel.
    ax, ay, az = apex[0], apex[1], apex[2]
    dx, dy, dz = d[0], d[1], d[2]
    rmax2 = rmax * rmax
    lo_band = reading - tol
    inv_r = 1.0 / max_range
    inv_b = 1.0 / beta
    # Per cone, not per column: the columns' quadratic, and products in place of divisions where only the
    # candidates' bounds depend on them (the exact test of each voxel decides which are in).
    inv_res = 1.0 / res
    c2 = cos_b * cos_b
    A = dz * dz - c2
    inv_2a = 0.5 / A if A != 0.0 else 0.0
    cap = out_keys.size
    n = 0
    # Per column (i, j) of one brick column: its k range, the terms shared by its voxels, and its key base. (The
    # kernel's scratch arrays are views of three allocations, not twelve: a cone of the thesis's narrow beam has
    # 600 voxels or so, and an allocation costs as much as a few of them.)
    rows = ihi - ilo + 1
    ints = np.empty(4 * 64 + 2 * rows, np.int64)
    floats = np.empty(2 * 64 + 3 * (512 + 8), np.float64)
    ck0 = ints[0:64]
    ck1 = ints[64:128]
    cbase = ints[128:192]
    active = ints[192:256]
    cwxy2 = floats[0:64]
    ctxy = floats[64:128]
    # Per candidate voxel of one brick (at most 512): the terms of its r and alpha, and whether it is inside.
    # (8 more than a brick holds: each column's stretch is written 8 long, see below.)
    vwxy2 = floats[128:648]
    vtxy = floats[648:1168]
    vwz = floats[1168:1688]
    vin = np.empty(512, np.bool_)
    # A voxel inside has alpha <= beta, so 1 - cos(alpha) <= 1 - cos(beta) (rounding is monotonic): below the
    # series' bound, every voxel takes the series and the brick's loop has no call to acos (it vectorises).
    series = 1.0 - cos_b < 0.01
    # Region II values that do not depend on the angle (the dumb method's 0, a constant, the spread model's
    # without the fall-off): a brick wholly nearer than lo_band (its farthest centre, with a margin against
    # rounding) is computed without one.
    angle_free = binary or code == CONSTANT or (code == SPREAD and prm[2] == 0.0)
    free2 = (lo_band * (1.0 - 1e-9)) ** 2 if lo_band > 0.0 else -1.0
    # The columns a cone can cross, row by row: the cone lies in the hull of its apex and the disc of radius
    # rmax*tan(beta) at rmax along its axis, so its columns lie in the hull of the apex's and the disc's
    # projections, and the disc's projection in the disc of that radius (padded against rounding: the exact tests
    # of each column and voxel decide, this only skips columns that cannot hold one).
    row_j0 = ints[256 : 256 + rows]
    row_j1 = ints[256 + rows : 256 + 2 * rows]
    rho = rmax * tan_b
    pad = 1e-7 * rmax
    for di in range(rows):
        ylo, yhi = _hull_span((ilo + di + 0.5) * res - ax, rmax * dx, rmax * dy, rho, pad)
        row_j0[di] = max(jlo, math.ceil((ay + ylo) / res - 0.5)) if ylo <= yhi else 1
        row_j1[di] = min(jhi, math.floor((ay + yhi) / res - 0.5)) if ylo <= yhi else 0
    for bi in range(ilo >> BRICK_BITS, (ihi >> BRICK_BITS) + 1):
        # The brick columns of this row of bricks that the rows' spans reach.
        r0 = max(ilo, bi << BRICK_BITS) - ilo
        r1 = min(ihi, (bi << BRICK_BITS) + 7) - ilo
        span0 = 1 << 40
        span1 = -(1 << 40)
        for di in range(r0, r1 + 1):
            if row_j0[di] <= row_j1[di]:
                span0 = min(span0, row_j0[di])
                span1 = max(span1, row_j1[di])
        if span0 > span1:
            continue
        xb = max(abs(((bi << BRICK_BITS) + 0.5) * res - ax), abs(((bi << BRICK_BITS) + 7.5) * res - ax))
        for bj in range(span0 >> BRICK_BITS, (span1 >> BRICK_BITS) + 1):
            yb = max(abs(((bj << BRICK_BITS) + 0.5) * res - ay), abs(((bj << BRICK_BITS) + 7.5) * res - ay))
            xy2 = xb * xb + yb * yb
            kmin = 1 << 40
            kmax = -(1 << 40)
            total = 0
            na = 0
            for di in range(r0, r1 + 1):
                i = ilo + di
                for j in range(max(row_j0[di], bj << BRICK_BITS), min(row_j1[di], (bj << BRICK_BITS) + 7) + 1):
                    c = (i & 7) << BRICK_BITS | (j & 7)
                    wx = (i + 0.5) * res - ax
                    wy = (j + 0.5) * res - ay
                    lo, hi = _column_interval(wx, wy, dx, dy, dz, c2, A, inv_2a, rmax2)
                    if lo > hi:
                        continue
                    k0 = math.ceil((az + lo) * inv_res - 0.5)
                    k1 = math.floor((az + hi) * inv_res - 0.5)
                    if k0 > k1:
                        continue
                    ck0[c] = k0
                    ck1[c] = k1
                    cwxy2[c] = wx * wx + wy * wy
                    ctxy[c] = wx * dx + wy * dy
                    cbase[c] = (i + OFFSET) << (2 * BITS) | (j + OFFSET) << BITS
                    kmin = min(kmin, k0)
                    kmax = max(kmax, k1)
                    total += k1 - k0 + 1
                    active[na] = c
                    na += 1
            if total == 0:
                continue
            if n + total + 8 > cap:
                return int(-2 * (cap + total + 8))
            for bk in range(kmin >> BRICK_BITS, (kmax >> BRICK_BITS) + 1):
                klo = bk << BRICK_BITS
                # The brick's candidates (its columns' k ranges, in key order), keyed straight into the output.
                nv = 0
                for t in range(na):
                    c = active[t]
                    # In scalars: the stores below might alias the column arrays, which would reload them per voxel.
                    k0 = max(ck0[c], klo)
                    run = min(ck1[c], klo + 7) - k0 + 1
                    if run <= 0:
                        continue  # a column of a tilted cone misses most bricks of its brick column: skipped
                    wxy2 = cwxy2[c]
                    txy = ctxy[c]
                    key = cbase[c] + OFFSET + k0
                    # Eight written whatever the stretch's length (1 to 8), the next stretch written over the rest:
                    # no branch on a length of 2-3 voxels on average to mispredict, and the stores vectorise (the
                    # indices unsigned, so that numba adds no wrap-around of negative indices to them).
                    for e in range(8):
                        u = np.uint64(nv + e)
                        vwxy2[u] = wxy2
                        vtxy[u] = txy
                        vwz[u] = (k0 + e + 0.5) * res - az
                        out_keys[np.uint64(n + nv + e)] = key + e
                    nv += run
                # Specialised with constants for the common models, so that the loop has no branch left with a
                # library call in it (acos, exp) and compiles to vector instructions; the values are the same.
                zb = max(abs((klo + 0.5) * res - az), abs((klo + 7.5) * res - az))
                if angle_free and xy2 + zb * zb < free2:
                    if binary:
                        outside = _binary_brick_values(
                            nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, MURPHY, prm, reading, tol,
                            max_range, inv_r, beta, inv_b, True, True, out_p, out_region,
                        )  # fmt: skip
                    elif code == SPREAD:
                        outside = _spread_brick_values(
                            nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, SPREAD, prm, reading, tol,
                            max_range, inv_r, beta, inv_b, False, True, out_p, out_region,
                        )  # fmt: skip
                    else:  # CONSTANT: the one other model whose Region II has no angle
                        outside = _constant_brick_values(
                            nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, series, code, prm, reading, tol,
                            max_range, inv_r, beta, inv_b, binary, True, out_p, out_region,
                        )  # fmt: skip
                elif series and binary:
                    outside = _binary_brick_values(
                        nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, MURPHY, prm, reading, tol,
                        max_range, inv_r, beta, inv_b, True, False, out_p, out_region,
                    )  # fmt: skip
                elif series and code == MURPHY:
                    outside = _murphy_brick_values(
                        nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, MURPHY, prm, reading, tol,
                        max_range, inv_r, beta, inv_b, False, False, out_p, out_region,
                    )  # fmt: skip
                elif series and code == BOUNDED:
                    outside = _bounded_brick_values(
                        nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, BOUNDED, prm, reading, tol,
                        max_range, inv_r, beta, inv_b, False, False, out_p, out_region,
                    )  # fmt: skip
                elif series and code == SPREAD:
                    outside = _spread_brick_values(
                        nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, True, SPREAD, prm, reading, tol,
                        max_range, inv_r, beta, inv_b, False, False, out_p, out_region,
                    )  # fmt: skip
                else:
                    outside = _brick_values(
                        nv, n, vwxy2, vtxy, vwz, vin, dz, rmax2, cos_b, lo_band, series, code, prm, reading, tol,
                        max_range, inv_r, beta, inv_b, binary, False, out_p, out_region,
                    )  # fmt: skip
                if outside:
                    m = n
                    for v in range(nv):
                        if vin[v]:
                            out_keys[m] = out_keys[n + v]
                            out_p[m] = out_p[n + v]
                            out_region[m] = out_region[n + v]
                            m += 1
                    nv -= outside
                n += nv
    return n


@kernel(inline="always")
def _axis_start(o: float, da: float, res: float) -> tuple[int, int, float, float]:
    """A line walk's start along one axis from ``o`` with direction component ``da``: (voxel index, step, the t
    of the first boundary crossed, t between boundaries)."""
    c = math.floor(o / res)
    if da > 0.0:
        return c, 1, ((c + 1) * res - o) / da, res / da
    if da < 0.0:
        return c, -1, (c * res - o) / da, -res / da
    return c, 0, math.inf, math.inf


@kernel
def line_kernel(
    origin: NDArray[np.float64],
    d: NDArray[np.float64],
    reading: float,
    tol: float,
    mode: int,
    max_range: float,
    reach: float,
    code: int,
    prm: tuple[float, ...],
    binary: bool,
    res: float,
    out_keys: NDArray[np.int64],
    out_p: NDArray[np.float64],
    out_region: NDArray[np.int8],
) -> int:
    """Voxels traversed by one line beam, in traversal order (Amanatides & Woo; OctoMap's tie rule).

    Arguments as :func:`cone_kernel`'s, with the angular-term ``mode`` in place of the half angle. Returns the
    count, or ``-bound`` when the buffers are too small.
    """
    inv_r = 1.0 / max_range
    occ = _line_band(code, prm, tol)
    length = max_range if math.isinf(reading) else min(reading + occ, reach)  # clipped as a cone is
    bound = 3 * (int(length / res) + 2)
    if bound > out_keys.size:
        return -bound
    # The walk's state in scalars, not arrays: no allocation per line, and all of it stays in registers.
    ci, si, ti, di = _axis_start(origin[0], d[0], res)
    cj, sj, tj, dj = _axis_start(origin[1], d[1], res)
    ck, sk, tk, dk = _axis_start(origin[2], d[2], res)
    # The end point's voxel, as OctoMap's coordToKey picks it (and the map keys a point): a reading that ends on a
    # face belongs to the voxel above it on that axis, which the walk leaves (-) or never enters (+) at t = A.
    # It is Region I whatever the crossing says, and the only one when E = 0.
    end_key = -1
    if not math.isinf(reading):
        end_key = _pack(
            math.floor((origin[0] + reading * d[0]) / res),
            math.floor((origin[1] + reading * d[1]) / res),
            math.floor((origin[2] + reading * d[2]) / res),
        )
    seen_end = end_key < 0
    t0 = 0.0
    n = 0
    while t0 <= length and n < bound:
        # This voxel is crossed over [t0, t1].
        t1 = min(ti, min(tj, tk))
        key = _pack(ci, cj, ck)
        if key == end_key:
            seen_end = True
            reg = 1
        elif t1 <= reading - tol:
            reg = 2
        elif occ > 0.0 and t0 <= reading + occ and t1 > reading - occ:
            reg = 1
        elif t1 <= reading - occ:  # a thinner Region I: the gap between it and Region II is not touched
            reg = 3
        else:  # with E = 0 a voxel the walk reaches past the end point's is beyond it: Region III
            break
        if reg == 2:
            r = 0.5 * (t0 + min(t1, length))
        else:
            r = min(max(0.5 * (t0 + t1), reading - occ), reading + occ)
        if reg != 3:
            out_keys[n] = key
            out_p[n] = _voxel_value(code, prm, r, 0.0, reading, tol, reg, max_range, inv_r, 0.0, 0.0, mode, binary)
            out_region[n] = reg
            n += 1
        if t1 >= length:
            break
        # OctoMap's tie rule for the axis to step along.
        if ti < tj:
            dim = 0 if ti < tk else 2
        else:
            dim = 1 if tj < tk else 2
        if dim == 0:
            t0 = ti
            ci += si
            ti += di
        elif dim == 1:
            t0 = tj
            cj += sj
            tj += dj
        else:
            t0 = tk
            ck += sk
            tk += dk
    if not seen_end:
        # The walk stopped at the face or passed the corner beside the end point's voxel: the one slot left is its.
        # (A walk over [0, L] crosses at most floor(L / res) + 1 faces an axis, so it lists at most 3 floor(L / res)
        # + 4 voxels, two fewer than the bound.)
        out_keys[n] = end_key
        out_p[n] = _voxel_value(code, prm, reading, 0.0, reading, tol, 1, max_range, inv_r, 0.0, 0.0, mode, binary)
        out_region[n] = 1
        n += 1
    return n


@kernel(inline="always")
def beam_voxels(
    model: BeamModel,
    beams: Beams,
    b: int,
    out_keys: NDArray[np.int64],
    out_p: NDArray[np.float64],
    out_region: NDArray[np.int8],
) -> int:
    """Voxels of beam ``b`` (its cone or its line), with P(occupied) and region, into the ``out_*`` buffers.

    The one entry point of every path from a beam to its voxels: :func:`reading_voxels` and the map's insertion
    loop. Returns the count, or ``-bound`` when the buffers are too small (grow them to ``bound`` and call again).
    """
    s = beams.sensor[b]
    if model.cone[s]:
        return cone_kernel(
            beams.origin[b], beams.axis[b], beams.reading[b], beams.band[b], model.half_angle_rad[s],
            model.max_range_m[s], model.reach_m[s], model.model_code[s], _row(model.model_params, s), model.binary,
            model.resolution_m, out_keys, out_p, out_region,
        )  # fmt: skip
    return line_kernel(
        beams.origin[b], beams.axis[b], beams.reading[b], beams.band[b], model.angular[s], model.max_range_m[s],
        model.reach_m[s], model.model_code[s], _row(model.model_params, s), model.binary, model.resolution_m,
        out_keys, out_p, out_region,
    )  # fmt: skip


_SCRATCH = threading.local()
#: Voxels the per-thread scratch buffers hold at first (they grow for the largest cone asked for).
SCRATCH_VOXELS = 1 << 18


def scratch_buffers(need: int = 0) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int8]]:
    """This thread's scratch buffers (keys, p, region) for :func:`beam_voxels`, holding at least ``need`` voxels.

    Shared by every map and call of the thread, so that a call with one reading allocates (and page-faults)
    nothing; what a caller keeps of them it copies.
    """
    buf: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int8]] | None = getattr(_SCRATCH, "buffers", None)
    if buf is None or buf[0].size < need:
        n = max(SCRATCH_VOXELS, need, 0 if buf is None else 2 * buf[0].size)
        buf = (np.empty(n, np.int64), np.empty(n, np.float64), np.empty(n, np.int8))
        _SCRATCH.buffers = buf
    return buf


# ---------------------------------------------------------------------------------------------------------
# The public entry point for one reading.


@dataclass(frozen=True)
class ReadingVoxels:
    """The voxels of one reading.

    Attributes:
        keys: (n,) int64 packed voxel keys (see :mod:`rescuemap.geometry.grid`), each at most once; ascending for a
            cone, traversal order for a line.
        p_occupied: (n,) float64 P(occupied) from the model (0/1 for the dumb method).
        region: (n,) int8, 1 (probably occupied) or 2 (probably empty).
        status: what the reading was (:class:`ReadingStatus`); no voxels unless VALID or NO_RETURN.
    """

    keys: NDArray[np.int64]
    p_occupied: NDArray[np.float64]
    region: NDArray[np.int8]
    status: ReadingStatus

    @property
    def ijk(self) -> NDArray[np.int64]:
        """Voxel indices (n, 3) of :attr:`keys`."""
        from rescuemap.geometry.grid import unpack_keys

        return unpack_keys(self.keys)


def reading_voxels(
    spec: SensorSpec,
    sensor2world: ArrayLike,
    distance_m: float,
    resolution_m: float,
    *,
    max_occupied: float = 0.98,
    ideal: bool = False,
    binary: bool = False,
    bounded: bool = False,
    error_m: float | None = None,
    model: ModelLike | None = None,
    max_reading_voxels: int = MAX_READING_VOXELS,
) -> ReadingVoxels:
    """The cone (sonar) or line (IR) of one reading, with region and P(occupied) for each voxel.

    The voxels and values are those the map fuses for the same reading (one preparation,
    :func:`~rescuemap.mapping.beams.prepare_beams`, and one kernel, :func:`beam_voxels`, serve both).

    Args:
        spec: the sensor.
        sensor2world: (4, 4) pose of the sensor frame in ``world`` (it looks along its +x).
        distance_m: the reading, metres; REP 117 values are classified (NaN, -Inf, out of range: no voxels).
        resolution_m: voxel edge, metres.
        max_occupied: cap of Region I.
        ideal: take the error as zero (as for the dumb method and the ideal reference sensors).
        binary: the dumb method's values: 1.0 in Region I, 0.0 in Region II.
        bounded: the bounded form of the model (see :func:`occupancy`).
        error_m: the reading's own error E, metres, instead of the sensor's curve E(d) (None or NaN: the curve).
        model: the inverse model (a model or its name, :mod:`rescuemap.mapping.models`); None: Murphy's, or with
            ``bounded`` the bounded form, with ``max_occupied``.
        max_reading_voxels: the per-reading limit (:func:`~rescuemap.mapping.beams.prepare_beams`).

    Raises:
        ConfigError: the resolution or ``max_occupied`` is out of range, the model is unknown, or
            ``max_reading_voxels`` is not an integer >= 1.
        ArrayError: ``sensor2world`` is not a (4, 4) array, or ``error_m`` is negative or infinite.
        PoseError: the pose is not a finite rigid transform, or its origin lies outside the addressable grid.
        ReadingError: the reading's voxels, estimated from its geometry, exceed ``max_reading_voxels`` (one
            reading has no count to report it in, so it is refused; a map skips and counts it).
    """
    T = check_array("sensor2world", sensor2world, (4, 4), finite=False)
    chosen = resolve_model(
        ("bounded" if bounded else "murphy") if model is None else model, max_occupied=check_max_occupied(max_occupied)
    )
    bm = beam_model([spec], resolution_m, models=[chosen], binary=binary)
    own = None if error_m is None else [error_m]
    # One reading has no count to put a skip in: over the limit it is refused (strict), as the map counts it.
    beams, status = prepare_beams([spec], bm, [0], T[None], [distance_m], error_m=own, ideal=ideal,
                                  max_reading_voxels=max_reading_voxels)  # fmt: skip
    if status[0] == TOO_LARGE:
        prepare_beams([spec], bm, [0], T[None], [distance_m], error_m=own, ideal=ideal, strict=True,
                      max_reading_voxels=max_reading_voxels)  # fmt: skip
    state = ReadingStatus(int(status[0]))
    if beams.reading.size == 0:
        return ReadingVoxels(np.empty(0, np.int64), np.empty(0, np.float64), np.empty(0, np.int8), state)
    need = 0
    while True:
        keys, p, region = scratch_buffers(need)
        n = beam_voxels(bm, beams, 0, keys, p, region)
        if n >= 0:
            break
        need = -n
    # Copies out of the scratch buffers, sorted by key for a cone (a line keeps its traversal order).
    order = np.argsort(keys[:n], kind="stable") if bm.cone[0] else np.arange(n)
    return ReadingVoxels(keys[order], p[order], region[order], state)
