"""Metrics a degenerate map cannot pass: coverage of what could be seen, every threshold, held-out beams.

Every figure here is measured against what the robot *could* have seen from its position, the same for every
method and sensor, so that a map of a handful of correct voxels, or a map that fills the arena's box, scores
badly (SPEC §9, OctoMap's ``eval_octree_accuracy`` and ``compare_octrees`` as models).

**Occupied means P > t** for a threshold ``t`` (0.5 unless a curve says otherwise); a voxel the map holds with
P <= t is *free*; a voxel it does not hold is *unknown*. The same operator is used everywhere.

**The visible-surface mask** of a position (:mod:`.visible` builds it) is the set of true surface voxels that
the ideal readings' first echoes at the mapped stops of that position's PTZ sweep could have come from, both
sensors' within their range: the IR ray's hit, and the hits of the sonar's ray bundle within the echo band of
the bundle's nearest hit (:func:`~rescuemap.experiment.visible.first_echoes`; a reading is that nearest hit,
and a surface a ray reaches beyond it lies in the reading's Region III, which no map learns from it). A voxel
matches within ``tolerance_voxels`` (1: the voxel itself or one of
its 26 neighbours; centre to centre ``<= t * sqrt(3) * res``).

* ``precision(t)``: the share of the map's occupied voxels within the tolerance of a *mask* voxel (a surface the
  robot could have seen). A voxel on a true surface no ray of the sweep reached earns nothing: crediting any
  true surface voxel let a map of the arena's whole box score 0.239 on the cluttered yellow arena (0.04 m;
  0.133 at 0.02 m), since a quarter of its box lies within a voxel of some surface, seen or not; now it scores
  0.013. Precision and completeness are then the two directions of one relation, "within the tolerance of",
  between the occupied voxels and the mask, and the mask itself scores 1 on both. What it costs honest maps
  (``--quick``, noise seed 0, mean of positions 1-3): sonar precision 0.699 -> 0.691 (dumb), 0.638 -> 0.624
  (bounded), 0.053 -> 0.048 (Bayes); IR 1.000 -> 0.999 (bounded), 0.085 -> 0.074 (Bayes); F1 moves by at most
  0.016 (the sonar's cone holds surface voxels between the rays of its simulated bundle, that no ray hit). The
  mask grown by the tolerance scores as the mask does: the metric cannot see inside its own tolerance (its
  ``map_to_truth_mean_m`` can);
* ``completeness(t)``: the share of the mask that has an occupied map voxel within the tolerance;
* ``f1(t)``: their harmonic mean;
* ``recall_seen(t)``: the old recall, over the true surface voxels the map holds a value for (kept to show
  why it fooled us: it is near 1 for every method);
* ``pr_auc``: the area under the precision-completeness curve over the thresholds of :data:`THRESHOLDS`,
  completeness on the x axis, integrated as a step function from the strictest threshold down (average
  precision, as retrieval defines it): ``sum_i (c_i - c_{i-1}) * p_i``;
* ``f1_best`` and ``threshold_best``: the best F1 over :data:`THRESHOLDS` and the threshold that gives it;
* ``f1_heldout_threshold``: F1 at the threshold that was best (highest mean F1) on the *other* positions of the
  same method, sensor and seed (:func:`heldout_threshold`), so that a per-map threshold cannot flatter a map.

**Each sensor's own mask**: the same figures against the true surface voxels one sensor's first echoes could
have come from (the sonar's bundle near its nearest hit, or the IR's one ray a stop; for a map of both, the
mask above), under the
``_own`` keys (``completeness_own``, ``precision_own``, ``f1_own``, ``pr_auc_own``). The mask of both is what
every map is compared on; the own mask is what a sensor could have mapped, which a per-sensor target asks of
it: an IR map covers 13-20 % of the mask of both at best. Precision is judged against the own mask too (an IR
voxel on a surface only the sonar's bundle hit earns nothing): the own figures then ask one question, whether
the sensor put its voxels where its own rays say the surface is, and the own mask as a map scores 1 on both.

**Held-out beams** (:func:`heldout_beams`): every k-th PTZ stop is left out of mapping; along each of its ideal
rays the voxels before the hit are truly free (those within the tolerance of the hit voxel are left out: the
grid cannot tell them apart) and the hit voxel is truly occupied. Each such voxel is *correct* (the map says
what the truth is), *wrong* (the opposite) or *unknown* (no value, or one between free and occupied);
``false_free_rate`` is the share of the truly occupied held-out voxels that the map calls free: the error that
drives a robot into a wall. Occupied means P above the map's occupied threshold, free P at most 0.5 (the
readings' evidence leans free, or says nothing): a voxel a map of the ``default`` preset holds at 0.6 is not
occupied at its threshold 0.7, but nor does the map call it free, and a planner that keeps out of uncertain space
(nav2's trinary map, free below 0.196) does not drive into it.

**By range** (:func:`by_range`): precision and completeness per range bin, a voxel's range being its distance
from the sensor that observed it at the stop that observed it (:func:`observed_range`: the stop whose beam axis
points nearest to the voxel, the sensor's origin there from the PTZ chain); for a map of both sensors, the
nearer of the two.

**Map against map** (:func:`kl_to_reference`): over the voxels in both maps, the mean Kullback-Leibler
divergence ``D(P_ref || P_test)`` of the Bernoulli occupancies, in nats, with both probabilities clipped to
``[1e-6, 1 - 1e-6]`` (OctoMap's ``compare_octrees`` sums the same divergence; the mean makes maps comparable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from rescuemap.checks import check_array, check_int, check_range
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.grid import pack_keys, unique_keys, unpack_keys

__all__ = [
    "FREE_AT_MOST",
    "OBSERVER_GRID_DEG",
    "RANGE_BIN_M",
    "THRESHOLDS",
    "HeldoutMetrics",
    "Observer",
    "ThresholdCurve",
    "by_range",
    "common_indices",
    "dilate_keys",
    "heldout_beams",
    "heldout_threshold",
    "in_sorted",
    "kl_to_reference",
    "near_max",
    "observed_range",
    "threshold_curve",
]

#: The thresholds of every curve: 0, 0.0025, ..., 1 (401; 0.5 is one of them, exactly).
THRESHOLDS: NDArray[np.float64] = np.round(np.linspace(0.0, 1.0, 401), 6)
#: Width of the range bins of :func:`by_range`, metres.
RANGE_BIN_M = 0.5
#: The cell of :func:`observed_range`'s lookup grid of directions, degrees.
OBSERVER_GRID_DEG = 1.0
_KL_EPS = 1e-6
_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]


def _offsets(radius: int) -> _I64:
    r = np.arange(-radius, radius + 1)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)


def common_indices(a_keys: ArrayLike, b_keys: ArrayLike) -> tuple[_I64, _I64]:
    """(ia, ib): the indices into ``a_keys`` and ``b_keys`` of the keys both hold, in ascending key order (what
    ``np.intersect1d(..., return_indices=True)`` gives, by one sorted lookup instead of sorting the two arrays
    together: maps hold millions of voxels).

    Raises:
        ArrayError: keys not 1-D int64, or not strictly ascending.
    """
    a = check_array("a_keys", a_keys, (None,), dtype=np.int64)
    b = check_array("b_keys", b_keys, (None,), dtype=np.int64)
    for name, k in (("a_keys", a), ("b_keys", b)):
        if k.size > 1 and not np.all(k[1:] > k[:-1]):
            raise ArrayError(f"{name} must be strictly ascending")
    if a.size == 0 or b.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    pos = np.minimum(np.searchsorted(b, a), b.size - 1)
    ia: _I64 = np.flatnonzero(b[pos] == a).astype(np.int64)
    ib: _I64 = pos[ia].astype(np.int64)
    return ia, ib


def in_sorted(sorted_keys: ArrayLike, query: ArrayLike) -> NDArray[np.bool_]:
    """(m,) whether each of ``query`` (m,) is one of ``sorted_keys`` (strictly ascending int64): one sorted lookup
    per query key, what ``np.isin`` gives without sorting the two arrays together (maps hold millions of voxels).

    Raises:
        ArrayError: keys not 1-D int64.
    """
    keys = check_array("sorted_keys", sorted_keys, (None,), dtype=np.int64)
    q = check_array("query", query, (None,), dtype=np.int64)
    if keys.size == 0:
        return np.zeros(q.size, dtype=np.bool_)
    found: NDArray[np.bool_] = keys[np.minimum(np.searchsorted(keys, q), keys.size - 1)] == q
    return found


def dilate_keys(keys: ArrayLike, radius_voxels: int = 1) -> _I64:
    """The voxels within ``radius_voxels`` on each axis of any of ``keys`` (the keys themselves and their
    neighbours: 27 a voxel for radius 1), sorted and unique.

    Raises:
        ArrayError: ``keys`` not a 1-D int64 array.
        ConfigError: ``radius_voxels`` outside [0, 10].
    """
    k = check_array("keys", keys, (None,), dtype=np.int64)
    check_int("radius_voxels", radius_voxels, 0, 10)
    ijk = unpack_keys(k)
    grown: _I64 = unique_keys(pack_keys((ijk[:, None, :] + _offsets(radius_voxels)[None]).reshape(-1, 3)))
    return grown


def near_max(map_keys: ArrayLike, map_values: ArrayLike, query_keys: ArrayLike, *, radius_voxels: int = 1) -> _F64:
    """For each query voxel, the largest value among the map's voxels within ``radius_voxels`` on each axis
    (the voxel and its neighbours: 27 for radius 1), or ``-inf`` where the map holds none of them.

    Args:
        map_keys: (n,) packed keys of the map, strictly ascending.
        map_values: (n,) values beside them (P(occupied)).
        query_keys: (m,) packed keys.

    Raises:
        ArrayError: keys and values of different lengths, or map keys not strictly ascending.
    """
    keys = check_array("map_keys", map_keys, (None,), dtype=np.int64)
    vals = check_array("map_values", map_values, (None,), finite=False)
    query = check_array("query_keys", query_keys, (None,), dtype=np.int64)
    if keys.size != vals.size:
        raise ArrayError(f"map_keys ({keys.size}) and map_values ({vals.size}) differ in length")
    if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):
        raise ArrayError("map_keys must be strictly ascending")
    best = np.full(query.size, -np.inf)
    if keys.size == 0 or query.size == 0:
        return best
    ijk = unpack_keys(query)
    for off in _offsets(radius_voxels):
        k = pack_keys(ijk + off)
        pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
        hit = keys[pos] == k
        np.maximum(best, np.where(hit, vals[pos], -np.inf), out=best)
    return best


@dataclass(frozen=True)
class ThresholdCurve:
    """Counts and shares at every threshold of :data:`THRESHOLDS` (occupied means P > t).

    Attributes:
        thresholds: (T,) the thresholds.
        occupied: (T,) occupied voxels of the map.
        correct: (T,) occupied voxels within the tolerance of a true surface voxel.
        covered: (T,) mask voxels with an occupied map voxel within the tolerance.
        mask_size: voxels in the visible-surface mask.
        seen_covered: (T,) true surface voxels the map holds (any value) with an occupied voxel near.
        seen_size: true surface voxels the map holds a value for.
    """

    thresholds: _F64
    occupied: _I64
    correct: _I64
    covered: _I64
    mask_size: int
    seen_covered: _I64
    seen_size: int

    @property
    def precision(self) -> _F64:
        """(T,) correct / occupied; 0 where nothing is occupied (an empty map claims nothing right)."""
        return np.where(self.occupied > 0, self.correct / np.maximum(self.occupied, 1), 0.0)

    @property
    def completeness(self) -> _F64:
        """(T,) covered / mask size (0 for an empty mask)."""
        return self.covered / self.mask_size if self.mask_size else np.zeros(self.thresholds.size)

    @property
    def recall_seen(self) -> _F64:
        """(T,) the old recall: over the true surface voxels the map holds a value for."""
        return self.seen_covered / self.seen_size if self.seen_size else np.zeros(self.thresholds.size)

    @property
    def f1(self) -> _F64:
        """(T,) harmonic mean of precision and completeness (0 where both are 0)."""
        p, c = self.precision, self.completeness
        return np.where(p + c > 0, 2 * p * c / np.maximum(p + c, 1e-300), 0.0)

    def index(self, threshold: float) -> int:
        """Index of ``threshold`` in :attr:`thresholds`.

        Raises:
            ConfigError: ``threshold`` outside [0, 1] or not one of the curve's thresholds.
        """
        check_range("threshold", threshold, 0.0, 1.0)
        i = int(np.argmin(np.abs(self.thresholds - threshold)))
        if abs(self.thresholds[i] - threshold) > 1e-9:
            raise ConfigError(f"threshold {threshold} is not on the curve's grid (steps of {THRESHOLDS[1]})")
        return i

    def at(self, threshold: float) -> dict[str, float]:
        """precision, completeness, recall_seen and f1 at one threshold of the grid."""
        i = self.index(threshold)
        return {
            "precision": float(self.precision[i]),
            "completeness": float(self.completeness[i]),
            "recall_seen": float(self.recall_seen[i]),
            "f1": float(self.f1[i]),
        }

    @property
    def pr_auc(self) -> float:
        """Area under the precision-completeness curve (average precision; module docstring)."""
        order = np.argsort(-self.thresholds)  # strictest first: completeness grows
        c = np.concatenate(([0.0], self.completeness[order]))
        p = self.precision[order]
        return float(np.sum(np.diff(c) * p))

    @property
    def best(self) -> tuple[float, float]:
        """(f1_best, threshold_best): the best F1 on the grid and its threshold (the lowest such, if tied)."""
        f1 = self.f1
        i = int(np.argmax(f1))
        return float(f1[i]), float(self.thresholds[i])


def _count_above(sorted_values: _F64, thresholds: _F64) -> _I64:
    return (sorted_values.size - np.searchsorted(sorted_values, thresholds, side="right")).astype(np.int64)


def threshold_curve(
    probabilities: ArrayLike,
    correct: ArrayLike,
    mask_near_max: ArrayLike,
    seen_near_max: ArrayLike,
    thresholds: ArrayLike = THRESHOLDS,
) -> ThresholdCurve:
    """The counts of :class:`ThresholdCurve` at every threshold, from per-voxel facts.

    Args:
        probabilities: (n,) P(occupied) of the map's voxels.
        correct: (n,) bool, whether each map voxel lies within the tolerance of a true surface voxel.
        mask_near_max: (m,) for each mask voxel, the largest P of a map voxel within the tolerance
            (:func:`near_max`; ``-inf`` where there is none).
        seen_near_max: (s,) the same for the true surface voxels the map holds.
        thresholds: (T,) ascending thresholds in [0, 1].

    Raises:
        ArrayError: arrays of mismatched lengths, or thresholds not ascending within [0, 1].
    """
    p = check_array("probabilities", probabilities, (None,), finite=False)
    ok = check_array("correct", correct, (None,), dtype=np.bool_)
    if ok.size != p.size:
        raise ArrayError(f"correct ({ok.size}) and probabilities ({p.size}) differ in length")
    t = check_array("thresholds", thresholds, (None,))
    if t.size == 0 or not (np.all(np.diff(t) > 0) and t[0] >= 0.0 and t[-1] <= 1.0):
        raise ArrayError("thresholds must be ascending within [0, 1]")
    mask = np.sort(check_array("mask_near_max", mask_near_max, (None,), finite=False))
    seen = np.sort(check_array("seen_near_max", seen_near_max, (None,), finite=False))
    return ThresholdCurve(
        thresholds=t,
        occupied=_count_above(np.sort(p), t),
        correct=_count_above(np.sort(p[ok]), t),
        covered=_count_above(mask, t),
        mask_size=int(mask.size),
        seen_covered=_count_above(seen, t),
        seen_size=int(seen.size),
    )


def heldout_threshold(curves: Sequence[ThresholdCurve]) -> float:
    """The threshold with the highest mean F1 over ``curves`` (the *other* positions' curves of a method): the
    one a user would pick without looking at the map being judged. 0.5 if there are no curves.

    Raises:
        ArrayError: curves on different threshold grids.
    """
    if not curves:
        return 0.5
    grid = curves[0].thresholds
    if any(c.thresholds.shape != grid.shape or not np.array_equal(c.thresholds, grid) for c in curves):
        raise ArrayError("the curves are on different threshold grids")
    mean_f1 = np.mean([c.f1 for c in curves], axis=0)
    return float(grid[int(np.argmax(mean_f1))])


#: The most P a voxel may have for a held-out beam's judgement to call it free, whatever the occupied threshold.
FREE_AT_MOST = 0.5


@dataclass(frozen=True)
class HeldoutMetrics:
    """Held-out beams (module docstring): shares of the held-out voxels the map gets right, wrong, or does
    not know, and the false-free rate; ``voxels`` and ``occupied_voxels`` count what was judged."""

    correct: float
    wrong: float
    unknown: float
    false_free_rate: float
    voxels: int
    occupied_voxels: int


def heldout_beams(
    map_keys: ArrayLike,
    map_probabilities: ArrayLike,
    free_keys: ArrayLike,
    occupied_keys: ArrayLike,
    *,
    threshold: float = 0.5,
) -> HeldoutMetrics:
    """Judge a map on the voxels of held-out beams (:mod:`.visible` lists them from the ideal rays).

    Args:
        map_keys: (n,) packed keys of the map, strictly ascending; ``map_probabilities`` (n,) beside them.
        free_keys: (f,) keys the held-out rays crossed before their hits (truly free), unique.
        occupied_keys: (o,) keys of the held-out rays' hit voxels (truly occupied), unique.
        threshold: occupied means P > threshold; free means P <= min(threshold, :data:`FREE_AT_MOST`), and
            a voxel between the two is unknown (module doc).

    A map with no held-out voxel to judge gets zeros (and 0 false-free: it called nothing free).

    Raises:
        ArrayError: keys and probabilities of different lengths, or map keys not strictly ascending.
        ConfigError: ``threshold`` outside [0, 1].
    """
    check_range("threshold", threshold, 0.0, 1.0)
    keys = check_array("map_keys", map_keys, (None,), dtype=np.int64)
    probs = check_array("map_probabilities", map_probabilities, (None,), finite=False)
    if keys.size != probs.size:
        raise ArrayError(f"map_keys ({keys.size}) and map_probabilities ({probs.size}) differ in length")
    if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):
        raise ArrayError("map_keys must be strictly ascending")

    def lookup(q: _I64) -> _F64:
        out = np.full(q.size, np.nan)
        if keys.size and q.size:
            pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
            hit = keys[pos] == q
            out[hit] = probs[pos[hit]]
        return out

    pf = lookup(check_array("free_keys", free_keys, (None,), dtype=np.int64))
    po = lookup(check_array("occupied_keys", occupied_keys, (None,), dtype=np.int64))
    total = pf.size + po.size
    if total == 0:
        return HeldoutMetrics(0.0, 0.0, 0.0, 0.0, 0, 0)
    free_at_most = min(threshold, FREE_AT_MOST)
    right = int(np.count_nonzero(pf <= free_at_most) + np.count_nonzero(po > threshold))
    false_free = int(np.count_nonzero(po <= free_at_most))
    wrong = int(np.count_nonzero(pf > threshold)) + false_free
    return HeldoutMetrics(
        correct=right / total,
        wrong=wrong / total,
        unknown=(total - right - wrong) / total,
        false_free_rate=false_free / po.size if po.size else 0.0,
        voxels=total,
        occupied_voxels=int(po.size),
    )


def observed_range(
    centers_m: ArrayLike, stop_origins_m: ArrayLike, stop_axes: ArrayLike, *, grid_deg: float = OBSERVER_GRID_DEG
) -> _F64:
    """The range of each voxel from the stop of a sweep that observed it: the distance from that stop's sensor
    origin, the observing stop being the one whose beam axis points nearest to the voxel's direction.

    The direction is taken from the sweep's mean origin and looked up on a grid of ``grid_deg`` in azimuth and
    elevation, whose cells hold their nearest stop (a k-d tree on the axes, queried once per cell, not once per
    voxel: a map holds up to millions of voxels). The origins move a few centimetres with pan and tilt, so a stop
    or two off changes the origin, and the range, by millimetres (a 6 cm lever times a step of 2.5 degrees),
    while the two sensors, 2 cm apart, and the stops of a sweep stay what the bins tell apart.
    :class:`Observer` keeps the grid for a sweep's many maps.

    Args:
        centers_m: (n, 3) voxel centres, metres, world.
        stop_origins_m: (s, 3) the sensor's origin at each stop, metres, world.
        stop_axes: (s, 3) its unit beam axis at each stop, world.
        grid_deg: the lookup grid's cell, degrees.

    Returns (n,) metres.

    Raises:
        ArrayError: arrays of mismatched shapes, no stop, or non-finite values.
        ConfigError: ``grid_deg`` outside [0.01, 10].
    """
    return Observer(stop_origins_m, stop_axes, grid_deg=grid_deg).range(centers_m)


class Observer:
    """:func:`observed_range` for one sweep: the lookup grid of its stops, built once and kept for every map
    judged on that sweep (the grid's 64,800 cells cost more than an IR map's voxels).

    Raises:
        ArrayError: arrays of mismatched shapes, no stop, or non-finite values.
        ConfigError: ``grid_deg`` outside [0.01, 10].
    """

    def __init__(self, stop_origins_m: ArrayLike, stop_axes: ArrayLike, *, grid_deg: float = OBSERVER_GRID_DEG):
        o = check_array("stop_origins_m", stop_origins_m, (None, 3))
        a = check_array("stop_axes", stop_axes, o.shape)
        check_range("grid_deg", grid_deg, 0.01, 10.0)
        if o.shape[0] == 0:
            raise ArrayError("observed_range needs at least one stop")
        cell = math.radians(grid_deg)
        n_az, n_el = math.ceil(2 * math.pi / cell), math.ceil(math.pi / cell)
        az_c = (np.arange(n_az) + 0.5) * (2 * math.pi / n_az) - math.pi
        el_c = (np.arange(n_el) + 0.5) * (math.pi / n_el) - math.pi / 2
        az_g, el_g = np.meshgrid(az_c, el_c, indexing="ij")
        dirs = np.stack((np.cos(el_g) * np.cos(az_g), np.cos(el_g) * np.sin(az_g), np.sin(el_g)), axis=-1)
        _, table = cKDTree(a).query(dirs.reshape(-1, 3), k=1, workers=1)
        self._origins = o
        self._mean = o.mean(axis=0)
        self._table: _I64 = np.asarray(table, dtype=np.int64).reshape(n_az, n_el)
        self._n_az, self._n_el = n_az, n_el

    def range(self, centers_m: ArrayLike) -> _F64:
        """(n,) metres: the range of each voxel centre ``centers_m`` (n, 3) from the stop that observed it.

        Raises:
            ArrayError: centres not (n, 3) finite metres.
        """
        c = check_array("centers_m", centers_m, (None, 3))
        if c.shape[0] == 0:
            return np.empty(0)
        n_az, n_el = self._n_az, self._n_el
        u = c - self._mean
        az = np.arctan2(u[:, 1], u[:, 0])
        el = np.arctan2(u[:, 2], np.hypot(u[:, 0], u[:, 1]))
        i = np.clip(((az + math.pi) / (2 * math.pi) * n_az).astype(np.int64), 0, n_az - 1)
        j = np.clip(((el + math.pi / 2) / math.pi * n_el).astype(np.int64), 0, n_el - 1)
        d = c - self._origins[self._table[i, j]]
        out: _F64 = np.sqrt(np.einsum("ij,ij->i", d, d))
        return out


def by_range(
    map_range_m: ArrayLike,
    map_correct: ArrayLike,
    mask_range_m: ArrayLike,
    mask_covered: ArrayLike,
    *,
    max_range_m: float = 5.0,
    bin_m: float = RANGE_BIN_M,
) -> dict[str, list[float]]:
    """Precision and completeness per range bin ``[k * bin_m, (k + 1) * bin_m)`` up to ``max_range_m`` (the last
    bin holds everything beyond).

    Args:
        map_range_m: (n,) the range of each of the map's occupied voxels (:func:`observed_range`), metres;
            ``map_correct`` (n,) bool, whether each is right (module docstring).
        mask_range_m: (m,) the range of each visible-surface mask voxel; ``mask_covered`` (m,) bool.

    Returns ``range_m`` (bin starts), ``precision`` and ``completeness`` (NaN for an empty bin), and the counts
    ``occupied``, ``correct``, ``mask`` and ``covered`` per bin.

    Raises:
        ArrayError: arrays of mismatched shapes, or negative or non-finite ranges.
        ConfigError: a non-positive bin or range.
    """
    check_range("bin_m", bin_m, 1e-3, 100.0)
    check_range("max_range_m", max_range_m, bin_m, 1000.0)
    rm = check_array("map_range_m", map_range_m, (None,))
    ok = check_array("map_correct", map_correct, rm.shape, dtype=np.bool_)
    rk = check_array("mask_range_m", mask_range_m, (None,))
    cov = check_array("mask_covered", mask_covered, rk.shape, dtype=np.bool_)
    if np.any(rm < 0) or np.any(rk < 0):
        raise ArrayError("ranges must be >= 0")
    nbins = math.ceil(max_range_m / bin_m - 1e-9)

    def bins(r: _F64) -> _I64:
        b: _I64 = np.minimum((r / bin_m).astype(np.int64), nbins - 1)
        return b

    bm, bk = bins(rm), bins(rk)
    n_occ = np.bincount(bm, minlength=nbins)[:nbins]
    n_ok = np.bincount(bm, weights=ok.astype(np.float64), minlength=nbins)[:nbins]
    n_mask = np.bincount(bk, minlength=nbins)[:nbins]
    n_cov = np.bincount(bk, weights=cov.astype(np.float64), minlength=nbins)[:nbins]
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(n_occ > 0, n_ok / np.maximum(n_occ, 1), np.nan)
        completeness = np.where(n_mask > 0, n_cov / np.maximum(n_mask, 1), np.nan)
    return {
        "range_m": [float(k * bin_m) for k in range(nbins)],
        "precision": [float(v) for v in precision],
        "completeness": [float(v) for v in completeness],
        "occupied": [int(v) for v in n_occ],
        "correct": [int(v) for v in np.rint(n_ok)],
        "mask": [int(v) for v in n_mask],
        "covered": [int(v) for v in np.rint(n_cov)],
    }


def kl_to_reference(
    test_keys: ArrayLike,
    test_probabilities: ArrayLike,
    ref_keys: ArrayLike,
    ref_probabilities: ArrayLike,
    *,
    common: tuple[_I64, _I64] | None = None,
) -> float:
    """Mean ``D(P_ref || P_test)`` in nats over the voxels in both maps (module docstring); 0 if none.
    ``common`` is :func:`common_indices` of the two key arrays, when the caller has it already.

    Raises:
        ArrayError: keys and probabilities of different lengths.
    """
    tk = check_array("test_keys", test_keys, (None,), dtype=np.int64)
    tp = check_array("test_probabilities", test_probabilities, (tk.size,))
    rk = check_array("ref_keys", ref_keys, (None,), dtype=np.int64)
    rp = check_array("ref_probabilities", ref_probabilities, (rk.size,))
    it, ir = common_indices(tk, rk) if common is None else common
    if it.size == 0:
        return 0.0
    q = np.clip(tp[it], _KL_EPS, 1 - _KL_EPS)
    p = np.clip(rp[ir], _KL_EPS, 1 - _KL_EPS)
    kl = p * np.log(p / q) + (1 - p) * np.log((1 - p) / (1 - q))
    return float(np.mean(kl))
