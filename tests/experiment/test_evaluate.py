"""Evaluation: the thesis's statistics on hand-made maps, the weighted mean, true-geometry metrics on a box,
the counts; each record under the names results.json gives it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.experiment.evaluate import (
    WEIGHTED_MEAN_FORMULA,
    MapCounts,
    ReadingsPerVoxel,
    ThesisStats,
    TruthMetrics,
    map_counts,
    readings_per_voxel,
    thesis_statistics,
    truth_metrics,
    weighted_mean,
)
from rescuemap.experiment.truth import Truth
from rescuemap.geometry.grid import pack_keys, unpack_keys
from rescuemap.mapping.fusion import Count
from rescuemap.mapping.voxelmap import VoxelMap

from .conftest import RES


def dumb_map(ijk: list[tuple[int, int, int]], p: list[float], res: float = RES) -> VoxelMap:
    """A dumb-method map holding exactly the voxels ``ijk`` with probabilities ``p``."""
    m = VoxelMap(res, "dumb")
    m.update_voxels(pack_keys(np.array(ijk)), np.array(p))
    return m


def test_thesis_statistics_of_hand_made_maps() -> None:
    ref = dumb_map([(0, 0, 0), (1, 0, 0), (2, 0, 0), (9, 9, 9)], [1.0, 0.0, 0.5, 1.0])
    noisy = dumb_map([(0, 0, 0), (1, 0, 0), (2, 0, 0), (5, 5, 5), (6, 6, 6)], [0.5, 0.0, 1.0, 1.0, 0.0])
    s = thesis_statistics(noisy, ref)
    # Common voxels: the first three; |dP| = 0.5, 0, 0.5.
    assert s.common == 3 and s.only_noisy == 2 and s.only_reference == 1
    assert s.mean == pytest.approx(1 / 3)
    assert s.std == pytest.approx(math.sqrt(1 / 18))  # deviations 1/6, -1/3, 1/6
    assert sum(s.histogram) == 3 and s.histogram[0] == 1 and s.histogram[10] == 2
    assert s.to_dict() == {
        "common_voxels": 3, "abs_error_mean": s.mean, "abs_error_std": s.std, "only_noisy_voxels": 2,
        "only_reference_voxels": 1, "abs_error_histogram": list(s.histogram),
    }  # fmt: skip
    self_stats = thesis_statistics(ref, ref)
    assert self_stats.mean == 0.0 and self_stats.std == 0.0 and self_stats.common == 4


def test_thesis_statistics_without_common_voxels_is_nan() -> None:
    s = thesis_statistics(dumb_map([(0, 0, 0)], [1.0]), dumb_map([(1, 1, 1)], [1.0]))
    assert s.common == 0 and math.isnan(s.mean) and math.isnan(s.std)


def test_thesis_statistics_needs_one_resolution() -> None:
    with pytest.raises(ConfigError, match="different resolutions"):
        thesis_statistics(dumb_map([(0, 0, 0)], [1.0]), dumb_map([(0, 0, 0)], [1.0], res=0.2))


def test_weighted_mean_worked_example() -> None:
    a = ThesisStats(1, 0.1, 0.0, 0, 0, ())
    b = ThesisStats(3, 0.3, 0.0, 0, 0, ())
    empty = ThesisStats(0, math.nan, math.nan, 0, 0, ())
    m, s, n = weighted_mean([a, b, empty])
    assert n == 4
    assert m == pytest.approx(0.25)  # (1 * 0.1 + 3 * 0.3) / 4
    assert s == pytest.approx(math.sqrt((0.15**2 + 3 * 0.05**2) / 4))
    assert math.isnan(weighted_mean([empty])[0])
    assert "mean_w = Σ_i n_i·mean_i / Σ_i n_i" in WEIGHTED_MEAN_FORMULA  # the words the report quotes


@settings(max_examples=30, deadline=None)
@given(groups=st.lists(st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=1, max_size=20), min_size=1, max_size=5))
def test_weighted_mean_is_the_pooled_mean_and_std(groups: list[list[float]]) -> None:
    stats = [ThesisStats(len(g), float(np.mean(g)), float(np.std(g)), 0, 0, ()) for g in groups]
    m, s, n = weighted_mean(stats)
    pooled = np.concatenate([np.array(g) for g in groups])
    assert n == pooled.size
    assert m == pytest.approx(float(pooled.mean()), abs=1e-9)
    assert s == pytest.approx(float(pooled.std()), abs=1e-7)


def test_perfect_map_has_precision_recall_one_and_zero_distance(truth: Truth) -> None:
    ijk = [tuple(int(v) for v in row) for row in unpack_keys(truth.surface_keys)]
    m = dumb_map(ijk, [1.0] * len(ijk))
    t = truth_metrics(m, truth)
    assert (t.precision, t.recall, t.f1) == (1.0, 1.0, 1.0)
    assert list(t.to_dict())[:2] == ["occupied_voxels", "seen_surface_voxels"]
    assert TruthMetrics.from_dict(t.to_dict()) == t
    assert t.chamfer_mean_m == 0.0 and t.map_to_truth_p95_m == 0.0
    assert t.occupied == t.seen_surface == 56


def test_metrics_of_a_half_wrong_map(truth: Truth) -> None:
    ijk = [tuple(int(v) for v in row) for row in unpack_keys(truth.surface_keys)]
    # Every surface voxel known, only the 16 of the top layer (k = 13) occupied, plus 4 voxels 0.5 m away.
    p = [1.0 if k == 13 else 0.0 for _, _, k in ijk]
    stray = [(20, 11, 11), (20, 12, 11), (20, 11, 12), (20, 12, 12)]
    t = truth_metrics(dumb_map(ijk + stray, p + [1.0] * 4), truth)
    assert t.occupied == 20 and t.seen_surface == 56
    assert t.precision == pytest.approx(16 / 20)
    # The layer k = 12 touches the top layer (26-neighbourhood): 16 + 12 recalled of 56.
    assert t.recall == pytest.approx((16 + 12) / 56)
    assert t.f1 == pytest.approx(2 * 0.8 * 0.5 / 1.3)
    # The stray voxels are 0.7 m (x = 20 vs 13) from the cube's surface voxels.
    assert t.map_to_truth_mean_m == pytest.approx(4 * 0.7 / 20)
    # Recall counts only the surface the map holds: a map of the top layer alone recalls all of it.
    top = [v for v in ijk if v[2] == 13]
    assert truth_metrics(dumb_map(top, [1.0] * 16), truth).recall == 1.0


def test_metrics_of_maps_without_occupied_or_seen_voxels(truth: Truth) -> None:
    free = truth_metrics(dumb_map([(11, 11, 13)], [0.0]), truth)
    assert free.precision == 0.0 and free.recall == 0.0 and free.f1 == 0.0 and math.isnan(free.chamfer_mean_m)
    elsewhere = truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth)
    assert elsewhere.seen_surface == 0 and math.isnan(elsewhere.recall)


def test_metrics_refuse_another_resolution(truth: Truth) -> None:
    with pytest.raises(ConfigError, match="is not the truth's"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0], res=0.2), truth)
    with pytest.raises(ConfigError, match="threshold must be within"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, threshold=2.0)


def test_map_counts() -> None:
    m = dumb_map([(0, 0, 0), (1, 0, 0), (2, 0, 0)], [1.0, 0.0, 0.75])
    c = map_counts(m)
    assert c.voxels == 3 and c.occupied_at_half == 2 and c.readings == 0
    assert c.memory_bytes == m.nbytes and c.bytes_per_voxel == pytest.approx(m.nbytes / 3)
    assert c.to_dict() == {
        "readings": 0, "voxels": 3, "occupied_voxels_at_0.5": 2, "memory_bytes": m.nbytes,
        "bytes_per_voxel": m.nbytes / 3,
    }  # fmt: skip
    assert MapCounts.from_dict(c.to_dict()) == c
    assert math.isnan(map_counts(VoxelMap(RES, "dumb")).bytes_per_voxel)


def test_readings_per_voxel_of_a_hand_made_tally() -> None:
    m = dumb_map([(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)], [1.0, 0.0, 0.75, 0.25])
    tally = VoxelMap(RES, Count())
    keys = pack_keys(np.array([(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)]))
    for n_readings, k in zip([1, 1, 3, 5], keys, strict=True):
        for _ in range(n_readings):
            tally.update_voxels([k], [0.5])
    r = readings_per_voxel(m, tally)
    assert r.median == 2.0 and r.mean == 2.5 and r.p90 == pytest.approx(4.4)
    assert r.read_once_share == 0.5
    assert r.occupied_median == 2.0 and r.occupied_mean == 2.0  # voxels 0 (1 reading) and 2 (3 readings)
    # Bins [1, 2), [2, 3), [3, 4), [4, 6), ...: 1, 1 -> first; 3 -> third; 5 -> fourth.
    assert r.histogram[:4] == (2, 0, 1, 1) and sum(r.histogram) == 4
    assert list(r.to_dict()) == [
        "readings_per_voxel_histogram", "readings_per_voxel_median", "readings_per_voxel_mean",
        "readings_per_voxel_p90", "voxels_read_once_share", "readings_per_occupied_voxel_median",
        "readings_per_occupied_voxel_mean",
    ]  # fmt: skip
    assert r.to_dict()["readings_per_voxel_histogram"] == [2, 0, 1, 1, 0, 0, 0, 0, 0]
    assert ReadingsPerVoxel.from_dict(r.to_dict()) == r
    with pytest.raises(ConfigError, match="must be a count map"):
        readings_per_voxel(m, m)
    other = VoxelMap(RES, Count())
    other.update_voxels(keys[:2], [0.5, 0.5])
    with pytest.raises(ConfigError, match="other voxels"):
        readings_per_voxel(m, other)
