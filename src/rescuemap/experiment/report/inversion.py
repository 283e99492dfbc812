"""Where the thesis's sensor model inverts, in its formula and in the maps: the numbers the report explains the
F1 gap with.

**In the formula** (:func:`cone_shares`, :func:`mean_crossing_m`, :func:`line_values`), evaluated with the mapping
core's own :func:`~rescuemap.mapping.sensor_model.occupancy` so that the report restates no formula. Murphy's
Region II gives ``P_occ = 1 − ((R − r)/R + (β − α)/β)/2``, above 0.5 wherever ``(β − α)/β < r/R``. Over the
cross-section of a cone at range ``r`` (solid-angle weights ``sin α``, so that each share is a share of the
cone's voxels at that range) the voxels with ``α > β(1 − r/R)`` are marked occupied by a reading that saw
through them: a share ``1 − (1 − r/R)²`` (36 % at 1 m, 64 % at 2 m, 84 % at 3 m for R = 5 m), and since
``(β − α)/β`` averages 1/3 over the cross-section, the *mean* Region II value passes 0.5 at ``r = R/3``. The
hit shell mirrors it: Region I's ``m · max_occ`` falls to 0.5 or below where the terms are small.

**In the maps** (:func:`pool_ranges`): the counts per range bin of every run of one sensor and variant
(:class:`~rescuemap.experiment.evaluate.RangeCounts`), summed, so that precision and completeness per bin are
those of the pooled voxels.

**The prior** is no part of it: formula 4 in log-odds adds ``logit(P₋₁)`` once to every voxel, a shift of the
threshold (:func:`prior_shift`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_range
from rescuemap.errors import ConfigError
from rescuemap.experiment.evaluate import logit
from rescuemap.experiment.metrics import RANGE_BIN_M
from rescuemap.experiment.records import RunRecord
from rescuemap.mapping.sensor_model import occupancy
from rescuemap.mapping.sensors import SensorSpec

__all__ = [
    "MIN_BIN_VOXELS",
    "ConeShares",
    "LineValues",
    "PooledRanges",
    "bins_below",
    "cone_shares",
    "line_values",
    "mean_crossing_m",
    "near_far_precision",
    "pool_ranges",
    "prior_shift",
]

#: A range bin with fewer (pooled) voxels than this is neither drawn nor compared: its share would be noise.
MIN_BIN_VOXELS = 20
#: Angles sampled over a cone's half angle (midpoints): the shares are exact to about 1e-6.
_ANGLES = 2001
_F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ConeShares:
    """Per range ``range_m`` (n,) metres: the share of a cone's voxels at that range that Murphy's model marks
    occupied (P > threshold) when the reading saw *through* them (Region II, ``free_marked_occupied``), and the
    share of the hit shell (Region I) that it leaves at or below the threshold (``hit_left_free``)."""

    range_m: _F64
    free_marked_occupied: _F64
    hit_left_free: _F64


def _cone(spec: SensorSpec) -> tuple[_F64, _F64]:
    """Angles (midpoints over [0, β]) and their solid-angle weights, summing to 1."""
    if spec.kind != "cone":
        raise ConfigError(f"the shares of a cone need a cone sensor, got {spec.name} ({spec.kind})")
    edges = np.linspace(0.0, spec.half_angle_rad, _ANGLES + 1)
    alpha = (edges[:-1] + edges[1:]) / 2
    w = np.cos(edges[:-1]) - np.cos(edges[1:])  # the exact solid angle of each ring
    return alpha, w / w.sum()


def _region_values(
    spec: SensorSpec, r: _F64, alpha: _F64, region: int, max_occupied: float, *, angular_term: bool = True
) -> _F64:
    """P_occ of the book's model at ranges ``r`` (n,) × angles ``alpha`` (k,) in Region ``region`` (1 or 2).

    The values depend on the range and the angle only; the reading and its tolerance only say which region a
    range falls in, so one reading beyond every range puts them all in Region II, and one band over them all in
    Region I."""
    rr, aa = np.meshgrid(r, alpha, indexing="ij")
    far = float(r.max(initial=0.0))
    reading, tolerance = (far + 1.0, 0.0) if region == 2 else (far / 2, far / 2 + 1e-9)
    p, _ = occupancy(
        rr, aa, reading=reading, tolerance=tolerance, max_range=spec.max_range_m, half_angle=spec.half_angle_rad,
        max_occupied=max_occupied, angular_term=angular_term,
    )  # fmt: skip
    return p


def cone_shares(spec: SensorSpec, range_m: ArrayLike, *, max_occupied: float, threshold: float = 0.5) -> ConeShares:
    """:class:`ConeShares` of the cone ``spec`` at ranges ``range_m`` (n,) metres, Murphy's formulas with Region I
    capped at ``max_occupied``; occupied means P > ``threshold``.

    Raises:
        ConfigError: ``spec`` is not a cone, or a value is out of range.
        ArrayError: ``range_m`` is not a finite 1-D array.
    """
    r = check_array("range_m", range_m, (None,))
    check_range("max_occupied", max_occupied, 0.0, 1.0)
    check_range("threshold", threshold, 0.0, 1.0)
    alpha, w = _cone(spec)
    free = _region_values(spec, r, alpha, 2, max_occupied) > threshold
    hit = _region_values(spec, r, alpha, 1, max_occupied) <= threshold
    return ConeShares(r, free @ w, hit @ w)


def mean_crossing_m(spec: SensorSpec, *, max_occupied: float, threshold: float = 0.5) -> float | None:
    """The range (metres) beyond which the mean Region II value over the cone's cross-section exceeds
    ``threshold`` (R/3 for Murphy's model at 0.5), found on a 1 cm grid and interpolated; None if it never does.

    Raises:
        ConfigError: ``spec`` is not a cone, or a value is out of range.
    """
    check_range("threshold", threshold, 0.0, 1.0)
    alpha, w = _cone(spec)
    r = np.linspace(0.0, spec.max_range_m, max(2, round(spec.max_range_m / 0.01) + 1))
    mean = _region_values(spec, r, alpha, 2, max_occupied) @ w - threshold
    above = np.flatnonzero(mean > 0)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return 0.0
    return float(r[i - 1] + (r[i] - r[i - 1]) * -mean[i - 1] / (mean[i] - mean[i - 1]))


@dataclass(frozen=True)
class LineValues:
    """P_occ of a line sensor's model along its ray at ``range_m`` (n,): Region II (the ray passed) and Region I
    (the hit)."""

    range_m: _F64
    free: _F64
    hit: _F64


def line_values(spec: SensorSpec, range_m: ArrayLike, *, max_occupied: float, angular_term: bool) -> LineValues:
    """:class:`LineValues` of the line ``spec`` with its angular term taken as 1 (``angular_term``, ours) or 0
    (the thesis's wording).

    Raises:
        ConfigError: ``spec`` is not a line.
        ArrayError: ``range_m`` is not a finite 1-D array.
    """
    if spec.kind != "line":
        raise ConfigError(f"the values along a ray need a line sensor, got {spec.name} ({spec.kind})")
    r = check_array("range_m", range_m, (None,))
    zero = np.zeros(1)
    free, hit = (_region_values(spec, r, zero, k, max_occupied, angular_term=angular_term)[:, 0] for k in (2, 1))
    return LineValues(r, free, hit)


def prior_shift(prior: float, reference: float = 0.5) -> float:
    """How far formula 4 moves every voxel's log-odds with prior ``prior`` instead of ``reference``:
    ``logit(prior) − logit(reference)`` (3.892 for 0.98 against 0.5)."""
    p = check_range("prior", prior, 1e-6, 1 - 1e-6)
    return logit(p) - logit(check_range("reference", reference, 1e-6, 1 - 1e-6))


@dataclass(frozen=True)
class PooledRanges:
    """Counts per range bin ``[k·bin_m, (k+1)·bin_m)`` (the last bin holds everything beyond) summed over runs:
    occupied voxels, those right, mask voxels, those covered; ``runs`` how many were summed."""

    bin_m: float
    occupied: NDArray[np.int64]
    correct: NDArray[np.int64]
    mask: NDArray[np.int64]
    covered: NDArray[np.int64]
    runs: int

    @property
    def starts_m(self) -> _F64:
        """The bins' lower edges, metres."""
        return np.arange(self.occupied.size, dtype=np.float64) * self.bin_m

    @property
    def precision(self) -> _F64:
        """Correct / occupied per bin (NaN where no voxel is occupied)."""
        return _share(self.correct, self.occupied)

    @property
    def completeness(self) -> _F64:
        """Covered / mask per bin (NaN where the mask is empty)."""
        return _share(self.covered, self.mask)


def _share(num: NDArray[np.int64], den: NDArray[np.int64]) -> _F64:
    out: _F64 = np.full(num.shape, math.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


def pool_ranges(records: Sequence[RunRecord], sensor: str, variant: str) -> PooledRanges | None:
    """The test maps' counts by range of every run of ``sensor`` and ``variant`` in ``records``, summed (None if
    there is none).

    Raises:
        ConfigError: the runs have different numbers of range bins.
    """
    rs = [r.noisy.ranges for r in records if r.sensor == sensor and r.variant == variant]
    if not rs:
        return None
    if len({len(c.occupied) for c in rs}) != 1:
        raise ConfigError(f"the {sensor} {variant} runs have different numbers of range bins")

    def total(name: str) -> NDArray[np.int64]:
        out: NDArray[np.int64] = np.sum([getattr(c, name) for c in rs], axis=0, dtype=np.int64)
        return out

    return PooledRanges(RANGE_BIN_M, total("occupied"), total("correct"), total("mask"), total("covered"), len(rs))


def near_far_precision(p: PooledRanges, split_m: float) -> tuple[float, float, float]:
    """(edge, precision below it, precision from it) of pooled counts, the edge being the last bin edge at or
    below ``split_m`` (metres; 1.5 m for R/3 = 1.67 m with 0.5 m bins); NaN where a side has no occupied voxel.

    Raises:
        ConfigError: ``split_m`` is not within the bins.
    """
    check_range("split_m", split_m, p.bin_m, p.bin_m * p.occupied.size)
    k = math.floor(split_m / p.bin_m + 1e-9)

    def prec(sl: slice) -> float:
        n = int(p.occupied[sl].sum())
        return float(p.correct[sl].sum() / n) if n else math.nan

    return k * p.bin_m, prec(slice(0, k)), prec(slice(k, None))


def bins_below(low: Sequence[PooledRanges], high: Sequence[PooledRanges]) -> tuple[int, int]:
    """(k, m): in k of the m range bins where every map of ``low`` and ``high`` holds at least
    :data:`MIN_BIN_VOXELS` occupied voxels, the best precision of ``low`` is below the worst of ``high``."""
    if not low or not high:
        return 0, 0
    every = [*low, *high]
    ok = np.all([p.occupied >= MIN_BIN_VOXELS for p in every], axis=0)
    lo = np.max([p.precision for p in low], axis=0)
    hi = np.min([p.precision for p in high], axis=0)
    return int(np.count_nonzero(ok & (lo < hi))), int(np.count_nonzero(ok))
