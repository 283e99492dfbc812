"""How good a map is: the thesis's statistics against a reference map, and metrics against the true geometry.

**Thesis statistics** (thesis 4, SPEC §6), :func:`thesis_statistics`: over the voxels present in both the
noisy map and its reference (the map of the same scan from ideal sensors), the absolute difference
``e = |P_noisy - P_reference|`` of P(occupied): its mean and (population) standard deviation.

**Our weighted mean** (the thesis's formula (5) is lost), :func:`weighted_mean`: the statistics of several
maps pooled with each map weighted by its number of common voxels ``n_i``, i.e. the mean and standard
deviation over all their voxels (:data:`WEIGHTED_MEAN_FORMULA`, which the report quotes).

**True geometry and what could be seen** (:func:`truth_metrics`): the measures of :mod:`.metrics`, which a
degenerate map cannot pass: precision of the occupied voxels (P > threshold) against the surface the robot
could see (within the tolerance of the position's visible-surface mask,
:class:`~rescuemap.experiment.visibility.Visibility`), completeness against that mask, F1 of the two,
``recall_seen`` (the old recall, over the true surface voxels the map holds: near 1 for every map, kept to
show it), the curve over every threshold (``pr_auc``, ``f1_best`` at ``threshold_best``), the
held-out beams (``heldout_*``, ``false_free_rate``) and counts by range. Distances, centre to centre, metres:
map -> truth (each occupied voxel to the nearest true surface voxel) and truth -> map (each mask voxel to the
nearest occupied voxel), their means and 95th percentiles; ``chamfer_mean_m`` is the mean of the two means.

**Against the reference** beyond the thesis: ``kl_to_reference`` (:func:`kl_maps`) and the thesis's statistic
as a function of the Bayes prior (:func:`thesis_by_prior`).

**Counts** (:func:`map_counts`, :func:`readings_per_voxel`): what a map holds and how many readings its voxels
rest on. Every result is a frozen record whose fields carry the names ``results.json`` and ``rescuemap
evaluate`` give them (:class:`~rescuemap.experiment.keyed.Keyed`).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rescuemap.checks import check_choice, check_int, check_range
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import SENSORS
from rescuemap.experiment.keyed import Keyed, key
from rescuemap.experiment.metrics import (
    Observer,
    ThresholdCurve,
    by_range,
    common_indices,
    dilate_keys,
    heldout_beams,
    in_sorted,
    kl_to_reference,
    near_max,
    threshold_curve,
)
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import STOP_SENSORS, Visibility
from rescuemap.geometry.grid import centers_of, unpack_keys
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = [
    "HIST_BINS",
    "PRIORS",
    "READINGS_BINS",
    "WEIGHTED_MEAN_FORMULA",
    "HeldoutRecord",
    "Judgement",
    "MapCounts",
    "RangeCounts",
    "ReadingsPerVoxel",
    "ThesisStats",
    "TruthMetrics",
    "kl_maps",
    "logit",
    "map_counts",
    "map_sensor",
    "readings_per_voxel",
    "thesis_by_prior",
    "thesis_statistics",
    "truth_metrics",
    "weighted_mean",
]

#: Bin edges of the readings-per-voxel histograms (a voxel with n readings falls in [edge_i, edge_i+1)).
READINGS_BINS = (1, 2, 3, 4, 6, 11, 21, 51, 101, 1 << 31)

#: Bin edges of the error histograms (absolute difference of probabilities).
HIST_BINS = np.linspace(0.0, 1.0, 21)

#: What :func:`weighted_mean` computes, in words for the report.
WEIGHTED_MEAN_FORMULA = (
    "mean_w = Σ_i n_i·mean_i / Σ_i n_i,  std_w = sqrt(Σ_i n_i·(std_i² + (mean_i − mean_w)²) / Σ_i n_i), "
    "with n_i the voxels common to map i and its reference (the pooled mean and standard deviation of all "
    "those voxels)"
)


_T = TypeVar("_T")
#: P(occupied) of a map, computed once per state of the map: a run's test map is judged, counted and compared
#: with its reference (five conversions of millions of values otherwise). Keyed by the map's identity and checked
#: against its ``values`` array, which the map lists anew whenever it changes.
_PROBABILITIES: dict[int, tuple[weakref.ref[VoxelMap], NDArray[np.float32], NDArray[np.float64]]] = {}
#: What judging derives from a visibility alone (the observers' lookup grids, the mask's ranges, the grown mask),
#: kept while the visibility lives: it is the same for every map of the position, and it was most of an IR run's
#: judging.
_DERIVED: weakref.WeakKeyDictionary[Visibility, dict[tuple[Any, ...], Any]] = weakref.WeakKeyDictionary()


def _probabilities(m: VoxelMap) -> NDArray[np.float64]:
    values = m.values
    hit = _PROBABILITIES.get(id(m))
    if hit is not None and hit[0]() is m and hit[1] is values:
        return hit[2]
    p = m.probabilities()
    p.flags.writeable = False  # shared by every caller
    if hit is None or hit[0]() is not m:
        weakref.finalize(m, _PROBABILITIES.pop, id(m), None)
    _PROBABILITIES[id(m)] = (weakref.ref(m), values, p)
    return p


def _derived(vis: Visibility, key: tuple[Any, ...], make: Callable[[], _T]) -> _T:
    cache = _DERIVED.setdefault(vis, {})
    if key not in cache:
        cache[key] = make()
    out: _T = cache[key]
    return out


def _compared(noisy: VoxelMap, reference: VoxelMap) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The common voxels of two maps (:func:`~rescuemap.experiment.metrics.common_indices`), found once for the
    three comparisons of a run (the thesis's statistic, the KL divergence, the statistic against the prior)."""
    if noisy.resolution_m != reference.resolution_m:
        raise ConfigError(f"the maps have different resolutions ({noisy.resolution_m} and {reference.resolution_m} m)")
    nk, rk = noisy.keys, reference.keys
    last = _COMMON[0]
    if last is not None and last[0] is nk and last[1] is rk:
        return last[2], last[3]
    ia, ib = common_indices(nk, rk)
    _COMMON[0] = (nk, rk, ia, ib)
    return ia, ib


#: The last pair of key arrays :func:`_compared` was asked about, and their common indices.
_COMMON: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None] = [None]


@dataclass(frozen=True)
class ThesisStats(Keyed):
    """Absolute difference of P(occupied) over the voxels in both maps (``common``); ``histogram`` counts it
    in the bins :data:`HIST_BINS`; ``only_noisy``/``only_reference`` count the voxels in one map only."""

    common: int = field(metadata=key("common_voxels"))
    mean: float = field(metadata=key("abs_error_mean"))
    std: float = field(metadata=key("abs_error_std"))
    only_noisy: int = field(metadata=key("only_noisy_voxels"))
    only_reference: int = field(metadata=key("only_reference_voxels"))
    histogram: tuple[int, ...] = field(metadata=key("abs_error_histogram"))


def thesis_statistics(noisy: VoxelMap, reference: VoxelMap) -> ThesisStats:
    """The thesis's statistics of ``noisy`` against ``reference``.

    Raises:
        ConfigError: the two maps have different resolutions.
    """
    i_n, i_r = _compared(noisy, reference)
    e = np.abs(_probabilities(noisy)[i_n] - _probabilities(reference)[i_r])
    hist, _ = np.histogram(e, bins=HIST_BINS)
    n = int(i_n.size)
    return ThesisStats(
        common=n,
        mean=float(e.mean()) if n else math.nan,
        std=float(e.std()) if n else math.nan,
        only_noisy=len(noisy) - n,
        only_reference=len(reference) - n,
        histogram=tuple(int(h) for h in hist),
    )


def weighted_mean(stats: Sequence[ThesisStats]) -> tuple[float, float, int]:
    """(mean_w, std_w, total common voxels) of several maps' statistics, each weighted by its common voxels
    (:data:`WEIGHTED_MEAN_FORMULA`); maps without a common voxel add nothing; NaN when no map has one."""
    n = np.array([s.common for s in stats], dtype=np.float64)
    keep = n > 0
    if not np.any(keep):
        return math.nan, math.nan, 0
    n = n[keep]
    m = np.array([s.mean for s in stats])[keep]
    sd = np.array([s.std for s in stats])[keep]
    mw = float(np.sum(n * m) / np.sum(n))
    sw = float(math.sqrt(np.sum(n * (sd**2 + (m - mw) ** 2)) / np.sum(n)))
    return mw, sw, int(n.sum())


@dataclass(frozen=True)
class TruthMetrics(Keyed):
    """A map against the true geometry and what its scan could see (:mod:`.metrics`); distances in metres.

    ``precision``, ``completeness``, ``recall_seen`` and ``f1`` at the configured threshold (occupied means P >
    threshold); ``pr_auc``, ``f1_best`` and ``threshold_best`` over every threshold of the curves' grid. The
    ``*_own`` figures are the same against the map's sensor's own mask (``mask_own_voxels`` of them; for a map
    of both sensors, the mask itself): ``completeness_own``, ``precision_own``, ``f1_own``, ``pr_auc_own``."""

    occupied: int = field(metadata=key("occupied_voxels"))
    mask: int = field(metadata=key("mask_voxels"))
    seen_surface: int = field(metadata=key("seen_surface_voxels"))
    precision: float
    completeness: float
    recall_seen: float
    f1: float
    pr_auc: float
    f1_best: float
    threshold_best: float
    map_to_truth_mean_m: float
    map_to_truth_p95_m: float
    truth_to_map_mean_m: float
    truth_to_map_p95_m: float
    chamfer_mean_m: float
    mask_own: int = field(metadata=key("mask_own_voxels"))
    completeness_own: float = field(metadata=key("completeness_own"))
    precision_own: float = field(metadata=key("precision_own"))
    f1_own: float = field(metadata=key("f1_own"))
    pr_auc_own: float = field(metadata=key("pr_auc_own"))


@dataclass(frozen=True)
class HeldoutRecord(Keyed):
    """The held-out beams' verdict on a map (:func:`~rescuemap.experiment.metrics.heldout_beams`): shares of the
    judged voxels, the false-free rate, and how many voxels were judged (of which truly occupied)."""

    correct: float = field(metadata=key("heldout_correct"))
    wrong: float = field(metadata=key("heldout_wrong"))
    unknown: float = field(metadata=key("heldout_unknown"))
    false_free_rate: float
    voxels: int = field(metadata=key("heldout_voxels"))
    occupied_voxels: int = field(metadata=key("heldout_occupied_voxels"))


@dataclass(frozen=True)
class RangeCounts(Keyed):
    """Counts per range bin of :data:`~rescuemap.experiment.metrics.RANGE_BIN_M`, each voxel's range from the
    sensor that observed it (:func:`truth_metrics`), to pool over runs: occupied voxels, those right, mask voxels,
    those covered."""

    occupied: tuple[int, ...] = field(metadata=key("range_occupied"))
    correct: tuple[int, ...] = field(metadata=key("range_correct"))
    mask: tuple[int, ...] = field(metadata=key("range_mask"))
    covered: tuple[int, ...] = field(metadata=key("range_covered"))


@dataclass(frozen=True)
class Judgement:
    """Everything :func:`truth_metrics` finds about one map: the metrics, the held-out beams' verdict, the
    counts by range, and the curves over every threshold, against the mask of both sensors (``curve``) and
    against the map's sensor's own mask (``own_curve``; the same curve for a map of both)."""

    truth: TruthMetrics
    heldout: HeldoutRecord
    ranges: RangeCounts
    curve: ThresholdCurve
    own_curve: ThresholdCurve


def map_sensor(m: VoxelMap) -> str:
    """The sensor a map is of, from its ``sensor`` metadata (``sonar``, ``ir``, ``both``); ``both`` when it does
    not say (the nearer of the two is the range of a voxel either may have observed)."""
    meta = m.metadata.get("sensor")
    return meta if isinstance(meta, str) and meta in SENSORS else "both"


def _observer(vis: Visibility, sensor: str) -> Observer:
    return _derived(vis, ("observer", sensor), lambda: Observer(*vis.stops_of(sensor)))


def _ranges(vis: Visibility, sensor: str, centers_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """The range of each voxel from the sensor that observed it (:func:`~rescuemap.experiment.metrics.
    observed_range` over the sweep's stops): the sonar's for a sonar map, the IR's for an IR map, the nearer of
    the two for a fused one (either may have put the voxel there; the two sit 2 cm apart on the tilt link)."""
    names = STOP_SENSORS if sensor == "both" else (sensor,)
    ranges = [_observer(vis, n).range(centers_m) for n in names]
    out: NDArray[np.float64] = np.minimum.reduce(ranges)
    return out


def _against(
    vis: Visibility, sensor: str, keys: NDArray[np.int64], probs: NDArray[np.float64], tolerance_voxels: int
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(correct (n,), mask_best (m,)) against the mask of ``sensor`` (``"both"``: the union): whether each map
    voxel lies within the tolerance of a mask voxel, and for each mask voxel the largest P of a map voxel within
    the tolerance (:func:`~rescuemap.experiment.metrics.near_max`)."""
    mask = vis.mask_of(sensor)
    # The mask grown by the tolerance once per position (about 27 keys a mask voxel), then one sorted lookup per
    # map voxel: a map holds millions of voxels, the mask thousands.
    near_mask = _derived(vis, ("grown", sensor, tolerance_voxels), lambda: dilate_keys(mask, tolerance_voxels))
    return in_sorted(near_mask, keys), near_max(keys, probs, mask, radius_voxels=tolerance_voxels)


def truth_metrics(
    m: VoxelMap,
    truth: Truth,
    vis: Visibility,
    *,
    threshold: float = 0.5,
    tolerance_voxels: int = 1,
    max_range_m: float = 5.0,
    sensor: str | None = None,
) -> Judgement:
    """Judge ``m`` against ``truth`` and what its scan could see (``vis``), occupied meaning P > ``threshold``.

    An occupied voxel is right when it lies within ``tolerance_voxels`` of a voxel of the visible-surface mask
    (:mod:`.metrics`): a voxel on a surface the sweep could not see earns nothing. The ``*_own`` figures judge
    it against the own mask of the map's sensor (``sensor``) instead, completeness and precision alike. A map
    with no occupied voxel has precision 0; distances that are not defined (no occupied voxel, an empty mask)
    are NaN. The range bins reach ``max_range_m`` (the sensors' range), each voxel's range measured from the
    sensor that observed it (``sensor``: ``sonar``, ``ir`` or ``both``, the nearer of the two; by default the
    map's own ``sensor`` metadata, else ``both``).

    Raises:
        ConfigError: the map, the truth and the visibility are on different grids, ``threshold`` is outside
            [0, 1] or not on the curves' grid, ``tolerance_voxels`` outside [0, 10], or ``sensor`` unknown.
    """
    res = m.resolution_m
    if res != truth.resolution_m or res != vis.resolution_m:
        raise ConfigError(
            f"the map ({res} m), the truth ({truth.resolution_m} m) and the visibility ({vis.resolution_m} m) "
            "must be on one grid"
        )
    check_range("threshold", threshold, 0.0, 1.0)
    check_int("tolerance_voxels", tolerance_voxels, 0, 10)
    sensor = check_choice("sensor", map_sensor(m) if sensor is None else sensor, SENSORS)
    keys, probs = m.keys, _probabilities(m)
    seen = truth.surface_keys[in_sorted(keys, truth.surface_keys)]
    seen_best = near_max(keys, probs, seen, radius_voxels=tolerance_voxels)
    correct, mask_best = _against(vis, "both", keys, probs, tolerance_voxels)
    covered = mask_best > threshold
    curve = threshold_curve(probs, correct, mask_best, seen_best)
    own_mask = vis.mask_of(sensor)
    # A map of both sensors is judged against the mask of both: its own curve is the curve.
    own = curve if sensor == "both" else threshold_curve(
        probs, *_against(vis, sensor, keys, probs, tolerance_voxels), seen_best
    )  # fmt: skip
    at_own = own.at(threshold)
    at = curve.at(threshold)
    occupied = probs > threshold
    occ = keys[occupied]
    d_map = truth.distance_at(occ)
    occ_c = centers_of(unpack_keys(occ), res)
    mask_c = _derived(vis, ("centers",), lambda: centers_of(unpack_keys(vis.mask), res))
    if occ.size and vis.mask.size:
        tree = cKDTree(occ_c, balanced_tree=False, compact_nodes=False)
        d_truth = np.asarray(tree.query(mask_c, workers=1)[0], dtype=np.float64)
    else:
        d_truth = np.empty(0)

    def mean(x: NDArray[np.float64]) -> float:
        return float(x.mean()) if x.size else math.nan

    def p95(x: NDArray[np.float64]) -> float:
        return float(np.percentile(x, 95)) if x.size else math.nan

    f1_best, threshold_best = curve.best
    metrics = TruthMetrics(
        occupied=int(occ.size),
        mask=int(vis.mask.size),
        seen_surface=int(seen.size),
        precision=at["precision"],
        completeness=at["completeness"],
        recall_seen=at["recall_seen"],
        f1=at["f1"],
        pr_auc=curve.pr_auc,
        f1_best=f1_best,
        threshold_best=threshold_best,
        map_to_truth_mean_m=mean(d_map),
        map_to_truth_p95_m=p95(d_map),
        truth_to_map_mean_m=mean(d_truth),
        truth_to_map_p95_m=p95(d_truth),
        chamfer_mean_m=(mean(d_map) + mean(d_truth)) / 2,
        mask_own=int(own_mask.size),
        completeness_own=at_own["completeness"],
        precision_own=at_own["precision"],
        f1_own=at_own["f1"],
        pr_auc_own=own.pr_auc,
    )
    h = heldout_beams(keys, probs, vis.free, vis.occupied, threshold=threshold)
    heldout = HeldoutRecord(h.correct, h.wrong, h.unknown, h.false_free_rate, h.voxels, h.occupied_voxels)
    mask_ranges = _derived(vis, ("mask ranges", sensor), lambda: _ranges(vis, sensor, mask_c))
    rng = by_range(_ranges(vis, sensor, occ_c), correct[occupied], mask_ranges, covered, max_range_m=max_range_m)
    ranges = RangeCounts(*(tuple(int(v) for v in rng[k]) for k in ("occupied", "correct", "mask", "covered")))
    return Judgement(metrics, heldout, ranges, curve, own)


#: The priors of the thesis's statistic against the prior (:func:`thesis_by_prior`).
PRIORS: tuple[float, ...] = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 0.98)


def thesis_by_prior(noisy: VoxelMap, reference: VoxelMap, priors: Sequence[float] = PRIORS) -> tuple[float, ...]:
    """The thesis's mean |ΔP| of two Bayesian maps of formula 4 as if both had been built with each prior.

    Formula 4 in log-odds adds the prior's log-odds once to the sum of the readings' (the map stores exactly
    that), so a map of another prior is the same map shifted by ``logit(p) − logit(p_map)``: one pair of maps
    gives the statistic at every prior, bit for bit what rebuilding them would give (but where a voxel hit the
    store's clamp). NaN where the maps share no voxel.

    Raises:
        ConfigError: either map is not a Bayesian map, or their resolutions differ.
    """
    if not (isinstance(noisy.fusion, Bayes) and isinstance(reference.fusion, Bayes)):
        raise ConfigError(
            f"the statistic against the prior needs two bayes maps, got {noisy.method} and {reference.method}"
        )
    i_n, i_r = _compared(noisy, reference)
    if i_n.size == 0:
        return tuple(math.nan for _ in priors)
    ln = noisy.values[i_n].astype(np.float64) - logit(noisy.fusion.prior)
    lr = reference.values[i_r].astype(np.float64) - logit(reference.fusion.prior)
    out = []
    for p in priors:
        s = logit(check_range("prior", p, 1e-6, 1 - 1e-6))
        out.append(float(np.mean(np.abs(_sigmoid(ln + s) - _sigmoid(lr + s)))))
    return tuple(out)


def _sigmoid(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = 0.5 * (1.0 + np.tanh(0.5 * x))
    return out


def logit(p: float) -> float:
    """log(p / (1 - p))."""
    return math.log(p / (1.0 - p))


def kl_maps(noisy: VoxelMap, reference: VoxelMap) -> float:
    """:func:`~rescuemap.experiment.metrics.kl_to_reference` of two maps.

    Raises:
        ConfigError: the maps have different resolutions.
    """
    i_n, i_r = _compared(noisy, reference)
    return kl_to_reference(
        noisy.keys, _probabilities(noisy), reference.keys, _probabilities(reference), common=(i_n, i_r)
    )


@dataclass(frozen=True)
class MapCounts(Keyed):
    """What a map holds: readings fused (its life statistics), voxels, occupied voxels (P > 0.5), store bytes
    and bytes per voxel (NaN for an empty map)."""

    readings: int
    voxels: int
    occupied_at_half: int = field(metadata=key("occupied_voxels_at_0.5"))
    memory_bytes: int
    bytes_per_voxel: float


def map_counts(m: VoxelMap) -> MapCounts:
    """The counts of ``m``."""
    n = len(m)
    return MapCounts(
        readings=int(m.stats.readings),
        voxels=n,
        occupied_at_half=int(np.count_nonzero(_probabilities(m) > 0.5)),
        memory_bytes=int(m.nbytes),
        bytes_per_voxel=m.nbytes / n if n else math.nan,
    )


@dataclass(frozen=True)
class ReadingsPerVoxel(Keyed):
    """How many readings a map's voxels rest on: the histogram over :data:`READINGS_BINS`, median, mean and
    90th percentile over all voxels, the share that one reading touched, median and mean over the occupied
    voxels (NaN where there is no voxel to count)."""

    histogram: tuple[int, ...] = field(metadata=key("readings_per_voxel_histogram"))
    median: float = field(metadata=key("readings_per_voxel_median"))
    mean: float = field(metadata=key("readings_per_voxel_mean"))
    p90: float = field(metadata=key("readings_per_voxel_p90"))
    read_once_share: float = field(metadata=key("voxels_read_once_share"))
    occupied_median: float = field(metadata=key("readings_per_occupied_voxel_median"))
    occupied_mean: float = field(metadata=key("readings_per_occupied_voxel_mean"))


def readings_per_voxel(m: VoxelMap, counts: VoxelMap, *, threshold: float = 0.5) -> ReadingsPerVoxel:
    """How many readings ``m``'s voxels rest on, from ``counts``, a :class:`~rescuemap.mapping.fusion.Count` map
    of the same readings; a voxel of P > ``threshold`` is occupied.

    Raises:
        ConfigError: ``counts`` is not a count map, or holds other voxels than ``m``.
    """
    if counts.method != "count":
        raise ConfigError(f"the counts must be a count map, got a {counts.method} map")
    if not np.array_equal(m.keys, counts.keys):
        raise ConfigError("the count map holds other voxels than the map: it was built from other readings")
    n = counts.values.astype(np.float64)
    occ = n[_probabilities(m) > threshold]

    def stat(a: NDArray[np.float64], f: Callable[[NDArray[np.float64]], float]) -> float:
        return float(f(a)) if a.size else math.nan

    hist, _ = np.histogram(n, bins=np.array(READINGS_BINS, dtype=np.float64))
    return ReadingsPerVoxel(
        histogram=tuple(int(h) for h in hist),
        median=stat(n, np.median),
        mean=stat(n, np.mean),
        p90=stat(n, lambda a: np.percentile(a, 90)),
        read_once_share=stat(n, lambda a: np.mean(a == 1)),
        occupied_median=stat(occ, np.median),
        occupied_mean=stat(occ, np.mean),
    )
