"""How good a map is: the thesis's statistics against a reference map, and metrics against the true geometry.

**Thesis statistics** (thesis 4, SPEC §6), :func:`thesis_statistics`: over the voxels present in both the
noisy map and its reference (the map of the same scan from ideal sensors), the absolute difference
``e = |P_noisy - P_reference|`` of P(occupied): its mean and (population) standard deviation.

**Our weighted mean** (the thesis's formula (5) is lost), :func:`weighted_mean`: the statistics of several
maps pooled with each map weighted by its number of common voxels ``n_i``, i.e. the mean and standard
deviation over all their voxels (:data:`WEIGHTED_MEAN_FORMULA`, which the report quotes).

**True geometry** (:class:`~rescuemap.experiment.truth.Truth`, :func:`truth_metrics`): with ``occupied`` the
voxels of P > threshold (0.5) and a tolerance of ``t`` voxels (default 1):

* precision = occupied voxels within ``t * sqrt(3) * res`` of a true surface voxel (centre to centre; for
  ``t = 1`` exactly the voxel itself or one of its 26 neighbours) / occupied voxels;
* recall = *seen* true surface voxels (those the map holds a value for: a scan cannot be blamed for what it
  never reached) with an occupied voxel within the same distance / seen true surface voxels;
* F1 = 2 P R / (P + R);
* distances, centre to centre, metres: map -> truth (each occupied voxel to the nearest true surface voxel)
  and truth -> map (each seen true surface voxel to the nearest occupied voxel), their means and 95th
  percentiles; ``chamfer_mean_m`` is the mean of the two means.

**Counts** (:func:`map_counts`, :func:`readings_per_voxel`): what a map holds and how many readings its voxels
rest on. Every result is a frozen record whose fields carry the names ``results.json`` and ``rescuemap
evaluate`` give them (:class:`~rescuemap.experiment.keyed.Keyed`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rescuemap.checks import check_int, check_range
from rescuemap.errors import ConfigError
from rescuemap.experiment.keyed import Keyed, key
from rescuemap.experiment.truth import Truth
from rescuemap.geometry.grid import centers_of, unpack_keys
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = [
    "HIST_BINS",
    "READINGS_BINS",
    "WEIGHTED_MEAN_FORMULA",
    "MapCounts",
    "ReadingsPerVoxel",
    "ThesisStats",
    "TruthMetrics",
    "map_counts",
    "readings_per_voxel",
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
    if noisy.resolution_m != reference.resolution_m:
        raise ConfigError(f"the maps have different resolutions ({noisy.resolution_m} and {reference.resolution_m} m)")
    common, i_n, i_r = np.intersect1d(noisy.keys, reference.keys, assume_unique=True, return_indices=True)
    e = np.abs(noisy.probabilities()[i_n] - reference.probabilities()[i_r])
    hist, _ = np.histogram(e, bins=HIST_BINS)
    n = int(common.size)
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
    """A map against the true geometry (module docstring); distances in metres."""

    occupied: int = field(metadata=key("occupied_voxels"))
    seen_surface: int = field(metadata=key("seen_surface_voxels"))
    precision: float
    recall: float
    f1: float
    map_to_truth_mean_m: float
    map_to_truth_p95_m: float
    truth_to_map_mean_m: float
    truth_to_map_p95_m: float
    chamfer_mean_m: float


def truth_metrics(m: VoxelMap, truth: Truth, *, threshold: float = 0.5, tolerance_voxels: int = 1) -> TruthMetrics:
    """Precision, recall, F1 and distances of ``m``'s occupied voxels (P > ``threshold``) against ``truth``.

    A map with no occupied voxel has precision 0 and infinite map-to-truth distances are not defined: they
    are reported as NaN, and so is everything about the surface when the map saw none of it.

    Raises:
        ConfigError: the map's resolution is not the truth's, ``threshold`` is outside [0, 1] or
            ``tolerance_voxels`` outside [0, 10].
    """
    if m.resolution_m != truth.resolution_m:
        raise ConfigError(f"the map's resolution {m.resolution_m} m is not the truth's {truth.resolution_m} m")
    check_range("threshold", threshold, 0.0, 1.0)
    check_int("tolerance_voxels", tolerance_voxels, 0, 10)
    tol = tolerance_voxels * math.sqrt(3.0) * m.resolution_m * (1 + 1e-6) + 1e-9
    keys = m.keys
    occ = keys[m.probabilities() > threshold]
    seen = truth.surface_keys[np.isin(truth.surface_keys, keys, assume_unique=True)]
    d_map = truth.distance_at(occ)
    precision = float(np.mean(d_map <= tol)) if occ.size else 0.0
    if occ.size and seen.size:
        tree = cKDTree(centers_of(unpack_keys(occ), m.resolution_m), balanced_tree=False, compact_nodes=False)
        d_truth, _ = tree.query(centers_of(unpack_keys(seen), m.resolution_m), workers=1)
        d_truth = np.asarray(d_truth, dtype=np.float64)
        recall = float(np.mean(d_truth <= tol))
    else:
        d_truth = np.empty(0)
        recall = 0.0 if seen.size else math.nan
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0

    def mean(x: NDArray[np.float64]) -> float:
        return float(x.mean()) if x.size else math.nan

    def p95(x: NDArray[np.float64]) -> float:
        return float(np.percentile(x, 95)) if x.size else math.nan

    return TruthMetrics(
        occupied=int(occ.size),
        seen_surface=int(seen.size),
        precision=precision,
        recall=recall,
        f1=float(f1),
        map_to_truth_mean_m=mean(d_map),
        map_to_truth_p95_m=p95(d_map),
        truth_to_map_mean_m=mean(d_truth),
        truth_to_map_p95_m=p95(d_truth),
        chamfer_mean_m=(mean(d_map) + mean(d_truth)) / 2,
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
        occupied_at_half=int(np.count_nonzero(m.probabilities() > 0.5)),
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
    occ = n[m.probabilities() > threshold]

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
