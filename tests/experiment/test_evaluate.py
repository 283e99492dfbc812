"""Evaluation: the thesis's statistics on hand-made maps, the weighted mean, true-geometry metrics on a box
against what a robot could see of it (a hand-made visibility), the counts; each record under the names
results.json gives it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from rescuemap.errors import ConfigError
from rescuemap.experiment.evaluate import (
    PRIORS,
    WEIGHTED_MEAN_FORMULA,
    HeldoutRecord,
    MapCounts,
    ReadingsPerVoxel,
    ThesisStats,
    TruthMetrics,
    kl_maps,
    map_counts,
    readings_per_voxel,
    thesis_by_prior,
    thesis_statistics,
    truth_metrics,
    weighted_mean,
)
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.geometry.grid import pack_keys, unpack_keys
from rescuemap.mapping.fusion import Bayes, Count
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


def _surface(truth: Truth) -> list[tuple[int, int, int]]:
    return [(int(i), int(j), int(k)) for i, j, k in unpack_keys(truth.surface_keys)]


#: A held-out ray along +x at j = k = 12 into the cube's face x = 1.0 m: voxels i = 5..8 truly free (i = 9 is
#: within a voxel of the hit, left out), the hit voxel (10, 12, 12) truly occupied.
HELD_FREE = [(i, 12, 12) for i in range(5, 9)]
HELD_HIT = [(10, 12, 12)]


def cube_visibility(truth: Truth, mask: NDArray[np.int64] | None = None) -> Visibility:
    """What a robot at (0, 1.2, 1.2) m could see of the cube: its whole surface (or ``mask``), the sonar's own
    mask, and the IR's (the voxels of the face x = 1.0 m, i = 10, within it), and one held-out ray. Every cube
    voxel is 1.05 to 1.37 m from it: the range bin [1.0, 1.5) m."""
    m = truth.surface_keys if mask is None else mask
    return Visibility(
        resolution_m=RES, mask=m, mask_sonar=m, mask_ir=m[unpack_keys(m)[:, 0] == 10],
        free=np.sort(pack_keys(np.array(HELD_FREE))), occupied=pack_keys(np.array(HELD_HIT)),
        stop_origins_m=np.array([[[0.0, 1.2, 1.2]]] * 2), stop_axes=np.array([[[1.0, 0.0, 0.0]]] * 2),
        heldout_every=5,
    )  # fmt: skip


def test_perfect_map_has_precision_completeness_one_and_zero_distance(truth: Truth) -> None:
    ijk = _surface(truth)
    j = truth_metrics(dumb_map(ijk, [1.0] * len(ijk)), truth, cube_visibility(truth))
    t = j.truth
    assert (t.precision, t.completeness, t.recall_seen, t.f1) == (1.0, 1.0, 1.0, 1.0)
    assert (t.pr_auc, t.f1_best, t.threshold_best) == (1.0, 1.0, 0.0)  # every threshold below 1 gives F1 1
    assert list(t.to_dict())[:7] == [
        "occupied_voxels", "mask_voxels", "seen_surface_voxels", "precision", "completeness", "recall_seen", "f1",
    ]  # fmt: skip
    assert TruthMetrics.from_dict(t.to_dict()) == t
    assert t.chamfer_mean_m == 0.0 and t.map_to_truth_p95_m == 0.0
    assert t.occupied == t.seen_surface == t.mask == 56
    # The held-out hit voxel is occupied (right); the free voxels before it the map does not hold.
    assert j.heldout == HeldoutRecord(0.2, 0.0, 0.8, 0.0, 5, 1)
    assert j.ranges.mask == j.ranges.covered == j.ranges.occupied == j.ranges.correct == (0, 0, 56) + (0,) * 7
    assert j.curve.f1[-1] == 0.0 and j.curve.f1[0] == 1.0  # nothing is above P = 1


def test_metrics_of_a_half_wrong_map(truth: Truth) -> None:
    ijk = _surface(truth)
    # Every surface voxel known, only the 16 of the top layer (k = 13) occupied, plus 4 voxels 0.7 m away.
    p = [1.0 if k == 13 else 0.0 for _, _, k in ijk]
    stray = [(20, 11, 11), (20, 12, 11), (20, 11, 12), (20, 12, 12)]
    j = truth_metrics(dumb_map(ijk + stray, p + [1.0] * 4), truth, cube_visibility(truth))
    t = j.truth
    assert t.occupied == 20 and t.seen_surface == 56 and t.mask == 56
    assert t.precision == pytest.approx(16 / 20)
    # The layer k = 12 touches the top layer (26-neighbourhood): 16 + 12 of the 56 mask voxels are covered.
    assert t.completeness == pytest.approx((16 + 12) / 56)
    assert t.recall_seen == pytest.approx((16 + 12) / 56)  # the map holds the whole surface: the same here
    assert t.f1 == pytest.approx(2 * 0.8 * 0.5 / 1.3)
    # P is 0 or 1: the curve is flat below 1, where nothing is occupied.
    assert t.f1_best == pytest.approx(2 * 0.8 * 0.5 / 1.3) and t.threshold_best == 0.0
    assert t.pr_auc == pytest.approx(0.5 * 0.8)  # one step of completeness, 0 to 0.5, at precision 0.8
    # The stray voxels are 0.7 m (x = 20 vs 13) from the cube's surface voxels.
    assert t.map_to_truth_mean_m == pytest.approx(4 * 0.7 / 20)
    # The held-out hit voxel is a side voxel the map holds at P = 0: a false free, the error that hits walls.
    assert j.heldout == HeldoutRecord(0.0, 0.2, 0.8, 1.0, 5, 1)
    # By range from (0, 1.2, 1.2): the cube in [1.0, 1.5) m, the strays (x = 2.05 m) in [2.0, 2.5).
    assert j.ranges.occupied == (0, 0, 16, 0, 4, 0, 0, 0, 0, 0)
    assert j.ranges.correct == (0, 0, 16) + (0,) * 7
    assert j.ranges.mask == (0, 0, 56) + (0,) * 7 and j.ranges.covered == (0, 0, 28) + (0,) * 7
    # Without tolerance a mask voxel is covered only by itself.
    assert truth_metrics(dumb_map(ijk + stray, p + [1.0] * 4), truth, cube_visibility(truth),
                         tolerance_voxels=0).truth.completeness == pytest.approx(16 / 56)  # fmt: skip
    # The old recall counts only the surface the map holds: a map of the top layer alone "recalls" all of it,
    # completeness does not let it.
    top = [v for v in ijk if v[2] == 13]
    alone = truth_metrics(dumb_map(top, [1.0] * 16), truth, cube_visibility(truth)).truth
    assert alone.recall_seen == 1.0 and alone.precision == 1.0
    assert alone.completeness == pytest.approx(28 / 56) and alone.f1 == pytest.approx(2 * 0.5 / 1.5)
    # Judged on a mask of the top layer alone (what a robot above the cube could see), it is complete.
    top_mask = np.sort(pack_keys(np.array(top)))
    assert truth_metrics(dumb_map(top, [1.0] * 16), truth, cube_visibility(truth, top_mask)).truth.f1 == 1.0
    # The whole true surface, judged on that mask: only the voxels within one voxel of a surface the robot could
    # see are right, the top layer and the 12 of layer 12 touching it: precision 28 / 56, not 1.
    whole = truth_metrics(dumb_map(ijk, [1.0] * 56), truth, cube_visibility(truth, top_mask)).truth
    assert whole.precision == pytest.approx(28 / 56) and whole.completeness == 1.0
    assert whole.map_to_truth_mean_m == 0.0  # every voxel is on the true surface: the distance cannot tell


def _sensor_map(ijk: list[tuple[int, int, int]], sensor: str) -> VoxelMap:
    m = dumb_map(ijk, [1.0] * len(ijk))
    m.metadata["sensor"] = sensor
    return m


def test_each_sensor_is_judged_against_its_own_mask_too(truth: Truth) -> None:
    # The IR saw the face x = 1.0 m (the 16 voxels i = 10), the sonar the whole cube (56): an IR map equal to its
    # own mask is perfect against it, and covers half of the mask of both (the face and the ring of 12 of the
    # layer i = 11 touching it, 28 of 56).
    vis = cube_visibility(truth)
    assert vis.mask_ir.size == 16 and vis.mask_sonar.size == vis.mask.size == 56
    face = [v for v in _surface(truth) if v[0] == 10]
    t = truth_metrics(_sensor_map(face, "ir"), truth, vis).truth
    assert (t.precision_own, t.completeness_own, t.f1_own, t.pr_auc_own) == (1.0, 1.0, 1.0, 1.0)
    assert t.mask_own == 16 and t.mask == 56
    assert t.precision == 1.0 and t.completeness == pytest.approx(28 / 56) and t.f1 == pytest.approx(2 / 3)
    # Precision against the own mask: an IR voxel on a surface no IR ray hit earns nothing, even where the
    # sonar saw it. The whole cube as an IR map: right within a voxel of the face only, 28 of 56.
    whole = truth_metrics(_sensor_map(_surface(truth), "ir"), truth, vis).truth
    assert whole.precision == 1.0 and whole.f1 == 1.0
    assert whole.precision_own == pytest.approx(28 / 56) and whole.completeness_own == 1.0
    assert whole.f1_own == pytest.approx(2 * 0.5 / 1.5) and whole.pr_auc_own == pytest.approx(0.5)
    # The same face as a sonar map is judged on the sonar's mask, the whole cube: as against both.
    sonar = truth_metrics(_sensor_map(face, "sonar"), truth, vis).truth
    assert sonar.mask_own == 56 and sonar.f1_own == sonar.f1 == pytest.approx(2 / 3)
    # A fused map's own mask is the mask of both; so is that of a map that does not say its sensor.
    for m in (_sensor_map(face, "both"), dumb_map(face, [1.0] * 16)):
        b = truth_metrics(m, truth, vis).truth
        assert (b.completeness_own, b.precision_own, b.f1_own, b.pr_auc_own, b.mask_own) == (
            b.completeness,
            b.precision,
            b.f1,
            b.pr_auc,
            b.mask,
        )
    # The sensor given overrides the map's metadata, for the own mask as for the ranges.
    assert truth_metrics(_sensor_map(face, "sonar"), truth, vis, sensor="ir").truth.f1_own == 1.0
    # An empty map: nothing right, nothing covered.
    e = truth_metrics(VoxelMap(RES, "dumb"), truth, vis, sensor="ir").truth
    assert (e.precision_own, e.completeness_own, e.f1_own, e.pr_auc_own) == (0.0, 0.0, 0.0, 0.0)


def test_each_map_measures_its_ranges_from_its_own_sensor(truth: Truth) -> None:
    # The sonar at (0, 1.2, 1.2) and the IR 0.5 m behind it, both looking along +x at the cube: the cube's face
    # x = 1.0 (voxel centres x = 1.05 m, the 16 voxels i = 10) is 1.05 to 1.12 m from the sonar (the bin
    # [1.0, 1.5)) and 1.55 to 1.60 m from the IR (the bin [1.5, 2.0)).
    base = cube_visibility(truth)
    origins = np.array([[[0.0, 1.2, 1.2]], [[-0.5, 1.2, 1.2]]])
    vis = Visibility(
        RES, base.mask, base.free, base.occupied, origins, base.stop_axes, 5, base.mask_sonar, base.mask_ir
    )
    face = [v for v in _surface(truth) if v[0] == 10]
    assert len(face) == 16
    bins = {}
    for sensor in ("sonar", "ir", "both"):
        m = dumb_map(face, [1.0] * 16)
        m.metadata["sensor"] = sensor
        bins[sensor] = truth_metrics(m, truth, vis).ranges.occupied  # the sensor from the map's metadata
        assert truth_metrics(m, truth, vis, sensor=sensor).ranges == truth_metrics(m, truth, vis).ranges
    assert bins["sonar"] == (0, 0, 16) + (0,) * 7
    assert bins["ir"] == (0, 0, 0, 16) + (0,) * 6
    assert bins["both"] == bins["sonar"]  # the nearer of the two
    # The mask is binned from the same sensor: the IR map's mask voxels lie 0.5 m farther out.
    m = dumb_map(face, [1.0] * 16)
    assert sum(truth_metrics(m, truth, vis, sensor="ir").ranges.mask[3:]) > 0
    assert sum(truth_metrics(m, truth, vis, sensor="sonar").ranges.mask[3:]) == 0
    with pytest.raises(ConfigError, match="sensor must be one of sonar, ir, both; got 'lidar'"):
        truth_metrics(m, truth, vis, sensor="lidar")


def test_occupied_means_above_the_threshold_and_every_threshold_is_scored(truth: Truth) -> None:
    ijk = _surface(truth)
    # The top layer at P 0.9, the bottom one (k = 10) at exactly 0.5, the rest at 0.3; the held-out ray free.
    p = [0.9 if k == 13 else 0.5 if k == 10 else 0.3 for _, _, k in ijk]
    m = dumb_map(ijk + HELD_FREE, p + [0.1] * 4)
    j = truth_metrics(m, truth, cube_visibility(truth))
    # P = 0.5 is free at the threshold 0.5: the top layer alone is occupied.
    assert j.truth.occupied == 16 and j.truth.completeness == pytest.approx(28 / 56)
    # At 0.4975 the bottom layer is occupied too: layers 10, 11 (touching it), 12 and 13 are all covered.
    assert j.curve.at(0.4975) == {"precision": 1.0, "completeness": 1.0, "recall_seen": 1.0, "f1": 1.0}
    assert truth_metrics(m, truth, cube_visibility(truth), threshold=0.4975).truth.occupied == 32
    # F1 is 1 from just above the free voxels' P (0.1, held as the float32 0.10000000149: occupied at t = 0.1)
    # up to below the bottom layer's 0.5; the best is the lowest such threshold of the grid.
    assert (j.truth.f1_best, j.truth.threshold_best) == (1.0, 0.1025)
    assert j.curve.at(0.1)["precision"] == pytest.approx(56 / 60) and j.curve.at(0.3)["f1"] == 1.0
    assert j.curve.at(0.5)["f1"] == pytest.approx(2 * 0.5 / 1.5) == j.truth.f1
    # Completeness over the curve: 0 above 0.9, 0.5 down to 0.5, 1 below; precision 1 throughout, until the
    # free voxels at 0.1 and the cube's P = 0.3 voxels (all true surface) come in.
    assert j.truth.pr_auc == pytest.approx(0.5 * 1.0 + 0.5 * 1.0)
    # The held-out ray: four free voxels right (P 0.1), the hit voxel (a side voxel, P 0.3) a false free.
    assert j.heldout == HeldoutRecord(0.8, 0.2, 0.0, 1.0, 5, 1)
    # At a threshold of 0.25 the hit voxel is occupied: no false free.
    assert truth_metrics(m, truth, cube_visibility(truth), threshold=0.25).heldout.false_free_rate == 0.0


def test_metrics_of_maps_without_occupied_or_seen_voxels(truth: Truth) -> None:
    vis = cube_visibility(truth)
    free = truth_metrics(dumb_map([(11, 11, 13)], [0.0]), truth, vis).truth
    assert free.precision == 0.0 and free.completeness == 0.0 and free.f1 == 0.0 and free.recall_seen == 0.0
    assert math.isnan(free.chamfer_mean_m) and math.isnan(free.truth_to_map_mean_m) and free.pr_auc == 0.0
    elsewhere = truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, vis).truth
    assert elsewhere.seen_surface == 0 and elsewhere.recall_seen == 0.0 and elsewhere.precision == 0.0
    assert elsewhere.completeness == 0.0 and elsewhere.map_to_truth_mean_m > 1.0
    # An empty mask (a position that saw nothing): completeness 0, no distance to it.
    blind = truth_metrics(dumb_map(_surface(truth), [1.0] * 56), truth, cube_visibility(truth, np.empty(0, np.int64)))
    # Nothing the map holds lies on a surface the robot could see: no precision either.
    assert blind.truth.mask == 0 and blind.truth.completeness == 0.0 and blind.truth.precision == 0.0
    assert blind.truth.map_to_truth_mean_m == 0.0  # though every voxel is on the true surface
    assert math.isnan(blind.truth.truth_to_map_mean_m)
    empty = truth_metrics(VoxelMap(RES, "dumb"), truth, vis)
    assert empty.truth.occupied == 0 and empty.heldout.unknown == 1.0 and empty.heldout.false_free_rate == 0.0


def test_metrics_refuse_another_grid_or_threshold(truth: Truth) -> None:
    vis = cube_visibility(truth)
    with pytest.raises(ConfigError, match=r"the map \(0.2 m\), the truth \(0.1 m\) and the visibility \(0.1 m\)"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0], res=0.2), truth, vis)
    other = Visibility(
        0.2, vis.mask, vis.free, vis.occupied, vis.stop_origins_m, vis.stop_axes, 5, vis.mask_sonar, vis.mask_ir
    )
    with pytest.raises(ConfigError, match="must be on one grid"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, other)
    with pytest.raises(ConfigError, match="threshold must be within"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, vis, threshold=2.0)
    with pytest.raises(ConfigError, match="not on the curve's grid"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, vis, threshold=0.501)
    with pytest.raises(ConfigError, match="tolerance_voxels must be within"):
        truth_metrics(dumb_map([(0, 0, 0)], [1.0]), truth, vis, tolerance_voxels=11)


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


def _bayes_map(prior: float, rounds: list[list[float]]) -> VoxelMap:
    """A Bayesian map of prior ``prior`` over voxels (0..n-1, 0, 0), fused with one reading per round."""
    m = VoxelMap(RES, Bayes(prior=prior))
    for p in rounds:
        m.update_voxels(pack_keys(np.array([(i, 0, 0) for i in range(len(p))])), np.array(p))
    return m


def test_the_thesis_statistic_at_every_prior_is_that_of_maps_built_with_it() -> None:
    noisy = [[0.9, 0.2, 0.6, 0.5], [0.7, 0.4, 0.55, 0.3]]
    ideal = [[0.98, 0.1, 0.7, 0.5], [0.98, 0.1, 0.5, 0.4]]
    by_prior = thesis_by_prior(_bayes_map(0.98, noisy), _bayes_map(0.98, ideal))
    assert len(by_prior) == len(PRIORS) and PRIORS[0] == 0.5 and PRIORS[-1] == 0.98
    for prior, got in zip(PRIORS, by_prior, strict=True):
        rebuilt = thesis_statistics(_bayes_map(prior, noisy), _bayes_map(prior, ideal)).mean
        assert got == pytest.approx(rebuilt, abs=1e-6), prior
    # Worked at prior 0.5, voxel 0: noisy odds 9 * 7/3 = 21 -> 21/22; ideal 49 * 49 -> 2401/2402.
    e0 = abs(21 / 22 - 2401 / 2402)
    one = thesis_by_prior(
        _bayes_map(0.98, [noisy[0][:1], noisy[1][:1]]), _bayes_map(0.98, [ideal[0][:1], ideal[1][:1]])
    )
    assert one[0] == pytest.approx(e0, abs=1e-6)
    # Maps from another prior give the same curve: the prior is only a shift of the log-odds.
    np.testing.assert_allclose(thesis_by_prior(_bayes_map(0.5, noisy), _bayes_map(0.7, ideal)), by_prior, atol=1e-6)
    apart = thesis_by_prior(_bayes_map(0.98, [[0.9]]), VoxelMap(RES, Bayes()))
    assert all(math.isnan(v) for v in apart)  # no common voxel
    with pytest.raises(ConfigError, match="needs two bayes maps, got dumb and bayes"):
        thesis_by_prior(dumb_map([(0, 0, 0)], [1.0]), _bayes_map(0.98, ideal))
    with pytest.raises(ConfigError, match="different resolutions"):
        thesis_by_prior(_bayes_map(0.98, noisy), VoxelMap(0.2, Bayes()))


def test_kl_of_a_map_from_its_reference() -> None:
    ref = dumb_map([(0, 0, 0), (1, 0, 0), (2, 0, 0)], [0.9, 0.5, 0.25])
    test = dumb_map([(0, 0, 0), (1, 0, 0), (5, 0, 0)], [0.5, 0.5, 1.0])
    # Common voxels 0 (0.9 against 0.5) and 1 (equal): the mean of D(0.9 || 0.5) and 0.
    d = 0.9 * math.log(0.9 / 0.5) + 0.1 * math.log(0.1 / 0.5)
    assert kl_maps(test, ref) == pytest.approx(d / 2, rel=1e-6)
    assert kl_maps(ref, ref) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ConfigError, match="different resolutions"):
        kl_maps(test, dumb_map([(0, 0, 0)], [1.0], res=0.2))


def test_a_map_judged_again_after_it_changed_is_judged_as_it_is_now() -> None:
    # The evaluation keeps a map's P(occupied) and two maps' common voxels between calls: a change to the map
    # must show, as it does in a fresh copy of it.
    ref = dumb_map([(0, 0, 0), (1, 0, 0)], [1.0, 1.0])
    m = dumb_map([(0, 0, 0), (1, 0, 0)], [1.0, 1.0])
    assert map_counts(m).occupied_at_half == 2 and thesis_statistics(m, ref).mean == 0.0
    m.update_voxels(pack_keys(np.array([(1, 0, 0), (2, 0, 0)])), np.array([0.0, 0.0]))
    fresh = m.copy()
    assert map_counts(m) == map_counts(fresh) and map_counts(m).occupied_at_half == 1
    assert thesis_statistics(m, ref) == thesis_statistics(fresh, ref)
    assert thesis_statistics(m, ref).common == 2 and thesis_statistics(m, ref).only_noisy == 1
    assert kl_maps(m, ref) == kl_maps(fresh, ref) > 0
