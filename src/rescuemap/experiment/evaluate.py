"""How good a map is: the thesis's statistics against a reference map, and metrics against the true geometry.

**Thesis statistics** (thesis 4, SPEC §6), :func:`thesis_statistics`: over the voxels present in both the
noisy map and its reference (the map of the same scan from ideal sensors), the absolute difference
``e = |P_noisy - P_reference|`` of P(occupied): its mean and (population) standard deviation.

**Our weighted mean** (the thesis's formula (5) is lost), :func:`weighted_mean`: the statistics of several
maps pooled with each map weighted by its number of common voxels ``n_i``, i.e. the mean over all their
voxels::

    mean_w = sum_i n_i * mean_i / sum_i n_i
    std_w  = sqrt( sum_i n_i * (std_i**2 + (mean_i - mean_w)**2) / sum_i n_i )

**True geometry** (:class:`Truth`, :func:`truth_metrics`): the arena's surfaces are sampled (every half a
voxel) and voxelised on the map's grid; those are the *true surface voxels*. With ``occupied`` the voxels of
P > threshold (0.5) and a tolerance of ``t`` voxels (default 1):

* precision = occupied voxels within ``t * sqrt(3) * res`` of a true surface voxel (centre to centre; for
  ``t = 1`` exactly the voxel itself or one of its 26 neighbours) / occupied voxels;
* recall = *seen* true surface voxels (those the map holds a value for: a scan cannot be blamed for what it
  never reached) with an occupied voxel within the same distance / seen true surface voxels;
* F1 = 2 P R / (P + R);
* distances, centre to centre, metres: map -> truth (each occupied voxel to the nearest true surface voxel)
  and truth -> map (each seen true surface voxel to the nearest occupied voxel), their means and 95th
  percentiles; ``chamfer_mean_m`` is the mean of the two means.

The true surface lies within ``res * sqrt(3) / 2`` of its voxel's centre, so the distances are those of the
grid, not of the continuous surface.

**How the truth is built, and how fast**: the surface samples are voxelised by scattering them into a boolean
grid (its true cells, in C order, are the sorted unique voxels), and the distance grid is an exact Euclidean
distance transform (Felzenszwalb and Huttenlocher's lower envelope of parabolas, one pass per axis, compiled
with numba) of squared distances in whole voxels, which are integers and so exact; the metres are
``sqrt(d2) * res`` rounded to float32. It equals scipy's ``distance_transform_edt`` (used before: 7-8x
slower here, and needing three int32 index grids besides) to within one float32 rounding, 4e-7 m at the
distances of an arena; on the three arenas at 0.02 m and yellow at 0.01 m it came out bit-identical
(``tests/experiment/test_truth_grid.py`` pins it against scipy's and against the analytic distances of a box).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rescuemap._jitcache import kernel
from rescuemap.arenas import Arena
from rescuemap.atomic import atomic_path
from rescuemap.checks import check_int, check_range
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.geometry.grid import centers_of, indices_of, pack_keys, unpack_keys
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = [
    "HIST_BINS",
    "READINGS_BINS",
    "ThesisStats",
    "Truth",
    "TruthMetrics",
    "map_counts",
    "readings_per_voxel",
    "thesis_statistics",
    "truth_metrics",
    "weighted_mean",
]

TRUTH_FORMAT = "rescuemap-truth"
#: Truth files: 1 held the distance grid; 2 holds the surface voxels only (distances recomputed on load).
TRUTH_VERSION = 2

#: Bin edges of the readings-per-voxel histograms (a voxel with n readings falls in [edge_i, edge_i+1)).
READINGS_BINS = (1, 2, 3, 4, 6, 11, 21, 51, 101, 1 << 31)

#: Bin edges of the error histograms (absolute difference of probabilities).
HIST_BINS = np.linspace(0.0, 1.0, 21)


@dataclass(frozen=True)
class ThesisStats:
    """Absolute difference of P(occupied) over the voxels in both maps (``common``); ``histogram`` counts it
    in the bins :data:`HIST_BINS`; ``only_noisy``/``only_reference`` count the voxels in one map only."""

    common: int
    mean: float
    std: float
    only_noisy: int
    only_reference: int
    histogram: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "common_voxels": self.common,
            "abs_error_mean": self.mean,
            "abs_error_std": self.std,
            "only_noisy_voxels": self.only_noisy,
            "only_reference_voxels": self.only_reference,
            "abs_error_histogram": list(self.histogram),
        }


def thesis_statistics(noisy: VoxelMap, reference: VoxelMap) -> ThesisStats:
    """The thesis's statistics of ``noisy`` against ``reference`` (same resolution required)."""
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
    (the module docstring gives the formula); NaN when no map has a common voxel."""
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


@kernel
def _envelope_1d(
    f: NDArray[np.float64], out: NDArray[np.float64], v: NDArray[np.int64], z: NDArray[np.float64]
) -> None:
    """``out[q] = min_p f[p] + (q - p)**2`` over one line (n,) of squared distances, inf where there is no
    finite ``f``; ``v`` (n,) and ``z`` (n + 1,) are scratch. Every intersection of two parabolas is compared
    with whole numbers only, where float64 division of integers cannot land on the wrong side."""
    n = f.size
    k = -1
    for q in range(n):
        fq = f[q]
        if fq == np.inf:
            continue
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
            else:
                break
        k += 1
        v[k] = q
        z[k] = s if k > 0 else -np.inf
        z[k + 1] = np.inf
    if k < 0:
        out[:] = np.inf
        return
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        d = q - v[j]
        out[q] = d * d + f[v[j]]


@kernel
def _distance_grid(surface: NDArray[np.bool_], resolution_m: float) -> NDArray[np.float32]:
    """Euclidean distance (nx, ny, nz) float32 metres from each cell centre to the nearest ``surface`` cell
    centre (inf everywhere if there is none): squared distances in voxels along z, then y, then x.

    The y and x lines are strided in memory; each (ny, nz) or (nx, nz) slab is copied transposed into a
    small buffer first, so that the lines are read from cache, not from all over a grid of 100 M cells.
    """
    nx, ny, nz = surface.shape
    d2 = np.empty((nx, ny, nz), dtype=np.float64)
    v = np.empty(max(nx, ny, nz), dtype=np.int64)
    z = np.empty(max(nx, ny, nz) + 1)
    f = np.empty(nz)
    g = np.empty(nz)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                f[k] = 0.0 if surface[i, j, k] else np.inf
            _envelope_1d(f, g, v, z)
            d2[i, j, :] = g
    slab = np.empty((nz, ny))
    line = np.empty(ny)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                slab[k, j] = d2[i, j, k]
        for k in range(nz):
            _envelope_1d(slab[k], line, v, z)
            slab[k, :] = line
        for j in range(ny):
            for k in range(nz):
                d2[i, j, k] = slab[k, j]
    out = np.empty((nx, ny, nz), dtype=np.float32)
    slab = np.empty((nz, nx))
    line = np.empty(nx)
    for j in range(ny):
        for i in range(nx):
            for k in range(nz):
                slab[k, i] = d2[i, j, k]
        for k in range(nz):
            _envelope_1d(slab[k], line, v, z)
            slab[k, :] = line
        for i in range(nx):
            for k in range(nz):
                out[i, j, k] = np.sqrt(slab[k, i]) * resolution_m
    return out


@dataclass(frozen=True, eq=False)
class Truth:
    """The true surface voxels of an arena on a grid of ``resolution_m`` inside ``bounds_m``.

    Attributes:
        arena, seed: which arena.
        resolution_m: the grid (that of the maps it judges).
        lo_index: (3,) int64 voxel index of the grid's first cell.
        surface_keys: (s,) sorted packed keys of the true surface voxels.
        distance_m: (nx, ny, nz) float32, distance from each cell's centre to the nearest true surface voxel
            centre, metres (Euclidean distance transform; inf everywhere if no surface voxel is in the grid).
    """

    arena: str
    seed: int
    resolution_m: float
    lo_index: NDArray[np.int64]
    surface_keys: NDArray[np.int64]
    distance_m: NDArray[np.float32]

    @classmethod
    def from_arena(
        cls,
        arena: Arena,
        resolution_m: float,
        bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]],
        *,
        seed: int = 0,
    ) -> Truth:
        """Sample the arena's visible surfaces every ``resolution_m / 2`` (seeded) and voxelise them.

        Each sample is moved ``resolution_m / 20`` into its solid first, so that a face lying on a voxel
        boundary (the floor at z = 0) belongs to the voxel of the solid, not to the free voxel above it.
        """
        check_range("resolution_m", resolution_m, 0.005, 1.0)
        pts, normals, _ = arena.sample_surface_with_normals(resolution_m / 2, np.random.default_rng(seed))
        pts = pts - normals * (resolution_m / 20)
        lo_i = indices_of(np.asarray(bounds_m[0]), resolution_m)[0]
        hi_i = indices_of(np.asarray(bounds_m[1]), resolution_m)[0]
        shape = tuple(int(v) for v in hi_i - lo_i + 1)
        idx = indices_of(pts, resolution_m) - lo_i
        inside = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
        idx = idx[inside]
        surface = np.zeros(shape, dtype=bool)
        surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        dist = _distance_grid(surface, float(resolution_m))
        keys = np.sort(pack_keys(np.argwhere(surface) + lo_i))
        return cls(arena.name, arena.seed, float(resolution_m), lo_i.astype(np.int64), keys, dist)

    def distance_at(self, keys: NDArray[np.int64]) -> NDArray[np.float64]:
        """Distance (n,) metres from voxels ``keys`` (n,) to the nearest true surface voxel (centre to centre);
        voxels outside the grid get the distance of the nearest cell plus the way there (an upper bound)."""
        idx = unpack_keys(keys) - self.lo_index
        hi = np.array(self.distance_m.shape) - 1
        clipped = np.clip(idx, 0, hi)
        extra: NDArray[np.float64] = np.linalg.norm((idx - clipped).astype(np.float64), axis=1) * self.resolution_m
        near: NDArray[np.float64] = np.asarray(self.distance_m[clipped[:, 0], clipped[:, 1], clipped[:, 2]], np.float64)
        return near + extra

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (``.npz``) atomically.

        The file holds the surface voxels (keys as differences, deflated) and the grid, not the distances: they
        are the distance transform of the surface, recomputed on load (a second at 0.02 m), which keeps the
        file at about 1 MB instead of the grid's 40-70 MB.
        """
        keys = np.ascontiguousarray(self.surface_keys, np.int64)
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez_compressed(
                tmp, format=np.array(TRUTH_FORMAT), version=np.array(TRUTH_VERSION), arena=np.array(self.arena),
                seed=np.array(self.seed), resolution_m=np.array(self.resolution_m), lo_index=self.lo_index,
                shape=np.array(self.distance_m.shape, np.int64), surface_keys_delta=np.diff(keys, prepend=np.int64(0)),
            )  # fmt: skip
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> Truth:
        """Read what :meth:`save` wrote (or a version-1 file, distances included); raises :class:`MapFormatError`
        naming the file."""
        try:
            with np.load(path, allow_pickle=False) as z:
                head = (str(z["arena"]), int(z["seed"]), float(z["resolution_m"]), z["lo_index"].astype(np.int64))
                if "distance_m" in z.files:  # version 1
                    return cls(*head, z["surface_keys"].astype(np.int64), z["distance_m"].astype(np.float32))
                version = int(z["version"])
                if str(z["format"]) != TRUTH_FORMAT or version != TRUTH_VERSION:
                    raise MapFormatError(f"{path}: truth format {str(z['format'])!r} version {version} is unknown")
                keys = np.cumsum(z["surface_keys_delta"].astype(np.int64))
                shape = tuple(int(v) for v in z["shape"])
        except MapFormatError:
            raise
        except (OSError, KeyError, ValueError, EOFError) as err:
            raise MapFormatError(f"{path}: not a readable truth file ({err})") from err
        idx = unpack_keys(keys) - head[3]
        if (
            len(shape) != 3
            or min(shape, default=0) < 1
            or (keys.size and (idx.min() < 0 or np.any(idx.max(0) >= shape)))
        ):
            raise MapFormatError(f"{path}: surface voxels outside the truth's grid {shape} (a corrupt file)")
        if keys.size > 1 and not np.all(np.diff(keys) > 0):
            raise MapFormatError(f"{path}: surface keys are not strictly ascending (a corrupt file)")
        surface = np.zeros(shape, dtype=bool)
        surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        return cls(*head, keys, _distance_grid(surface, head[2]))


@dataclass(frozen=True)
class TruthMetrics:
    """A map against the true geometry (module docstring); distances in metres."""

    occupied: int
    seen_surface: int
    precision: float
    recall: float
    f1: float
    map_to_truth_mean_m: float
    map_to_truth_p95_m: float
    truth_to_map_mean_m: float
    truth_to_map_p95_m: float
    chamfer_mean_m: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "occupied_voxels": self.occupied,
            "seen_surface_voxels": self.seen_surface,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
            "map_to_truth_mean_m": self.map_to_truth_mean_m,
            "map_to_truth_p95_m": self.map_to_truth_p95_m,
            "truth_to_map_mean_m": self.truth_to_map_mean_m,
            "truth_to_map_p95_m": self.truth_to_map_p95_m,
            "chamfer_mean_m": self.chamfer_mean_m,
        }


def truth_metrics(m: VoxelMap, truth: Truth, *, threshold: float = 0.5, tolerance_voxels: int = 1) -> TruthMetrics:
    """Precision, recall, F1 and distances of ``m``'s occupied voxels (P > ``threshold``) against ``truth``.

    A map with no occupied voxel has precision 0 and infinite map-to-truth distances are not defined: they
    are reported as NaN, and so is everything about the surface when the map saw none of it.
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


def map_counts(m: VoxelMap) -> dict[str, Any]:
    """Readings fused (from the map's life statistics), voxels, store bytes and bytes per voxel."""
    n = len(m)
    return {
        "readings": int(m.stats.readings),
        "voxels": n,
        "occupied_voxels_at_0.5": int(np.count_nonzero(m.probabilities() > 0.5)),
        "memory_bytes": int(m.nbytes),
        "bytes_per_voxel": m.nbytes / n if n else math.nan,
    }


def readings_per_voxel(m: VoxelMap, counts: VoxelMap, *, threshold: float = 0.5) -> dict[str, Any]:
    """How many readings ``m``'s voxels rest on, from ``counts``, a :class:`~rescuemap.mapping.fusion.Count` map of the
    same readings: median, mean and 90th percentile over all voxels and over the occupied ones (P >
    ``threshold``), the share of voxels one reading touched, and the histogram over :data:`READINGS_BINS`."""
    if counts.method != "count":
        raise ConfigError(f"the counts must be a count map, got a {counts.method} map")
    if not np.array_equal(m.keys, counts.keys):
        raise ConfigError("the count map holds other voxels than the map: it was built from other readings")
    n = counts.values.astype(np.float64)
    occ = n[m.probabilities() > threshold]

    def stat(a: NDArray[np.float64], f: Callable[[NDArray[np.float64]], float]) -> float:
        return float(f(a)) if a.size else math.nan

    hist, _ = np.histogram(n, bins=np.array(READINGS_BINS, dtype=np.float64))
    return {
        "readings_per_voxel_histogram": hist.astype(int).tolist(),
        "readings_per_voxel_median": stat(n, np.median),
        "readings_per_voxel_mean": stat(n, np.mean),
        "readings_per_voxel_p90": stat(n, lambda a: np.percentile(a, 90)),
        "voxels_read_once_share": stat(n, lambda a: np.mean(a == 1)),
        "readings_per_occupied_voxel_median": stat(occ, np.median),
        "readings_per_occupied_voxel_mean": stat(occ, np.mean),
    }
