"""The honest metrics on small worked examples, and maps that try to cheat."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import NDArray

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.experiment.metrics import (
    THRESHOLDS,
    ThresholdCurve,
    by_range,
    common_indices,
    dilate_keys,
    heldout_beams,
    heldout_threshold,
    in_sorted,
    kl_to_reference,
    near_max,
    observed_range,
    threshold_curve,
)
from rescuemap.frames import sensor2world
from rescuemap.geometry.grid import pack_keys, unpack_keys
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec


def _keys(*ijk: tuple[int, int, int]) -> NDArray[np.int64]:
    return pack_keys(np.array(ijk, dtype=np.int64))


def test_dilate_keys_grows_a_voxel_into_its_cube() -> None:
    grown = dilate_keys(_keys((0, 0, 0), (1, 0, 0)))
    # Two neighbours' cubes of 27 overlap in 18: 36 voxels, x from -1 to 2.
    assert grown.size == 36 and np.all(np.diff(grown) > 0)
    assert set(unpack_keys(grown)[:, 0]) == {-1, 0, 1, 2}
    np.testing.assert_array_equal(dilate_keys(_keys((5, 5, 5)), 0), _keys((5, 5, 5)))
    assert dilate_keys(_keys((0, 0, 0)), 2).size == 125
    with pytest.raises(ConfigError, match="radius_voxels must be within"):
        dilate_keys(_keys((0, 0, 0)), 11)


def test_near_max_looks_at_the_voxel_and_its_26_neighbours() -> None:
    m_keys = np.sort(_keys((0, 0, 0), (1, 1, 1), (5, 5, 5)))
    order = np.argsort(_keys((0, 0, 0), (1, 1, 1), (5, 5, 5)))
    vals = np.array([0.2, 0.9, 0.7])[order]
    q = _keys((0, 0, 0), (2, 2, 2), (3, 3, 3), (5, 5, 6))
    got = near_max(m_keys, vals, q)
    np.testing.assert_array_equal(got, [0.9, 0.9, -np.inf, 0.7])
    np.testing.assert_array_equal(near_max(m_keys, vals, q, radius_voxels=0), [0.2, -np.inf, -np.inf, -np.inf])
    with pytest.raises(ArrayError, match="strictly ascending"):
        near_max(m_keys[::-1], vals, q)
    with pytest.raises(ArrayError, match="differ in length"):
        near_max(m_keys, vals[:2], q)


def test_a_worked_curve() -> None:
    # Four map voxels: P 0.9 (right), 0.8 (wrong), 0.6 (right), 0.3 (right); a mask of 5 voxels whose nearest
    # map voxels have P 0.9, 0.6, 0.3, and none for two of them.
    p = np.array([0.9, 0.8, 0.6, 0.3])
    ok = np.array([True, False, True, True])
    mask = np.array([0.9, 0.6, 0.3, -np.inf, -np.inf])
    c = threshold_curve(p, ok, mask, mask[:3])
    at = c.at(0.5)
    assert at["precision"] == pytest.approx(2 / 3)
    assert at["completeness"] == pytest.approx(2 / 5)
    assert at["recall_seen"] == pytest.approx(2 / 3)
    assert at["f1"] == pytest.approx(2 * (2 / 3) * 0.4 / (2 / 3 + 0.4))
    # At t = 0.25 everything is occupied: precision 3/4, completeness 3/5.
    assert c.at(0.25)["precision"] == pytest.approx(0.75)
    assert c.at(0.25)["completeness"] == pytest.approx(0.6)
    f1_best, t_best = c.best
    assert f1_best == pytest.approx(2 * 0.75 * 0.6 / 1.35)
    assert t_best == 0.0  # the lowest threshold that reaches it
    # Average precision: completeness steps 0 -> 1/5 (p 1 at t in [0.8, 0.9)), -> 2/5 (p 2/3), -> 3/5 (p 3/4).
    assert c.pr_auc == pytest.approx(0.2 * 1.0 + 0.2 * (2 / 3) + 0.2 * 0.75)
    with pytest.raises(ConfigError, match="not on the curve's grid"):
        c.at(0.5001)


def test_ties_at_the_threshold_are_not_occupied() -> None:
    c = threshold_curve(np.array([0.5, 0.5]), np.array([True, True]), np.array([0.5]), np.array([0.5]))
    assert c.at(0.5) == {"precision": 0.0, "completeness": 0.0, "recall_seen": 0.0, "f1": 0.0}
    assert c.at(0.4975)["f1"] == 1.0


def test_cheating_maps_fail() -> None:
    rng = np.random.default_rng(0)
    mask_n = 5000
    # A handful of correct voxels: precision 1, completeness tiny.
    few = threshold_curve(np.full(20, 0.99), np.ones(20, bool), np.r_[np.full(20, 0.99), np.full(mask_n - 20, -np.inf)],
                          np.full(20, 0.99))  # fmt: skip
    assert few.at(0.5)["precision"] == 1.0
    assert few.at(0.5)["recall_seen"] == 1.0  # the old recall is fooled...
    assert few.at(0.5)["completeness"] < 0.05  # ...completeness is not
    assert few.best[0] < 0.05 and few.pr_auc < 0.05
    # A box full of P = 0.99: every mask voxel covered, but almost every occupied voxel wrong.
    n = 400_000
    full = threshold_curve(np.full(n, 0.99), rng.random(n) < 0.03, np.full(mask_n, 0.99), np.full(mask_n, 0.99))
    assert full.at(0.5)["completeness"] == 1.0
    assert full.at(0.5)["precision"] < 0.1
    assert full.best[0] < 0.1
    # The mask itself, as a map: f1 = 1.
    exact = threshold_curve(np.full(mask_n, 0.99), np.ones(mask_n, bool), np.full(mask_n, 0.99), np.full(mask_n, 0.99))
    assert exact.at(0.5)["f1"] == 1.0 and exact.pr_auc == pytest.approx(1.0)


def test_the_heldout_threshold_comes_from_the_other_curves() -> None:
    def curve(best: float) -> ThresholdCurve:  # precision falls and completeness rises as t drops; F1 peaks near `best`
        p = np.linspace(0, 1, 1001)
        ok = np.abs(p - best) < 0.2
        return threshold_curve(p, ok, p[ok], p[ok])

    others = [curve(0.7), curve(0.72)]
    t = heldout_threshold(others)
    assert 0.45 <= t <= 0.55
    assert heldout_threshold([]) == 0.5
    assert t in THRESHOLDS


def test_heldout_beams_counts_and_a_map_of_free_space_only() -> None:
    free = _keys((0, 0, 0), (1, 0, 0), (2, 0, 0))
    occ = _keys((4, 0, 0))
    keys = np.sort(np.r_[free, occ])
    # Map: free, free, occupied (wrong), and the hit voxel free (a false free).
    probs = np.empty(4)
    probs[np.searchsorted(keys, free)] = [0.1, 0.2, 0.9]
    probs[np.searchsorted(keys, occ)] = 0.3
    h = heldout_beams(keys, probs, free, occ)
    assert (h.correct, h.wrong, h.unknown) == (0.5, 0.5, 0.0)
    assert h.false_free_rate == 1.0 and h.voxels == 4 and h.occupied_voxels == 1
    # A map of free space only, where the space is truly free: no false free, the hit unknown.
    fk = np.sort(free)
    h = heldout_beams(fk, np.full(3, 0.1), free, occ)
    assert h.false_free_rate == 0.0 and h.correct == 0.75 and h.unknown == 0.25
    # An empty map knows nothing.
    h = heldout_beams(np.empty(0, np.int64), np.empty(0), free, occ)
    assert h.unknown == 1.0 and h.false_free_rate == 0.0


def test_heldout_beams_at_a_higher_threshold_call_the_middle_unknown_not_free() -> None:
    """At an occupied threshold of 0.7 (the default preset's) a voxel at 0.6 is neither occupied nor free: a hit held
    there is no false free, a free voxel there is not wrong; free still means P <= 0.5."""
    free = _keys((0, 0, 0), (1, 0, 0), (2, 0, 0))
    occ = _keys((4, 0, 0), (5, 0, 0))
    keys = np.sort(np.r_[free, occ])
    probs = np.empty(5)
    probs[np.searchsorted(keys, free)] = [0.5, 0.6, 0.8]  # free (at most 0.5), unknown, wrong
    probs[np.searchsorted(keys, occ)] = [0.6, 0.4]  # unknown, false free
    h = heldout_beams(keys, probs, free, occ, threshold=0.7)
    assert (h.correct, h.wrong, h.unknown) == (0.2, 0.4, 0.4)
    assert h.false_free_rate == 0.5
    # At 0.5 the same map: the 0.6 hit is occupied, the 0.6 free voxel wrong.
    h = heldout_beams(keys, probs, free, occ, threshold=0.5)
    assert (h.correct, h.wrong, h.unknown) == (0.4, 0.6, 0.0) and h.false_free_rate == 0.5
    # Below 0.5 the threshold is the free bound too: at 0.3 a hit at 0.4 is occupied.
    h = heldout_beams(keys, probs, free, occ, threshold=0.3)
    assert h.false_free_rate == 0.0


def test_by_range_bins_the_ranges_it_is_given() -> None:
    # Occupied voxels at 0.2, 0.7, 0.8, 4.9 and 7.0 m (the last bin holds everything beyond 4.5 m).
    ranges = np.array([0.2, 0.7, 0.8, 4.9, 7.0])
    ok = np.array([True, False, True, True, True])
    out = by_range(ranges, ok, np.array([0.3, 2.2]), np.array([True, False]))
    assert len(out["range_m"]) == 10 and out["range_m"][1] == 0.5
    assert out["precision"][0] == 1.0 and out["precision"][1] == 0.5 and out["precision"][9] == 1.0
    assert out["occupied"] == [1, 2, 0, 0, 0, 0, 0, 0, 0, 2] and out["correct"][9] == 2
    assert math.isnan(out["precision"][2])
    assert out["completeness"][0] == 1.0 and out["completeness"][4] == 0.0
    with pytest.raises(ArrayError, match=r"map_correct must have shape \(5,\)"):
        by_range(ranges, ok[:3], np.array([0.3]), np.array([True]))
    with pytest.raises(ArrayError, match="ranges must be >= 0"):
        by_range(-ranges, ok, np.array([0.3]), np.array([True]))


def _ptz_stops(spec: SensorSpec) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's (origins, axes) at two stops of the PTZ chain, the base at the world's origin: pan 0 (looking
    along +x) and pan pi/2 (along +y), tilt 0."""
    T = sensor2world(np.eye(4), np.array([0.0, math.pi / 2]), np.zeros(2), spec.mount_xyz_m)
    return T[:, :3, 3], T[:, :3, 0]


def test_the_range_is_from_the_stop_that_observed_the_voxel_a_worked_example() -> None:
    # The PTZ chain puts the sonar at (0.36, 0, 0.155) and the IR 2 cm below it, (0.36, 0, 0.135), at pan 0; at
    # pan pi/2 both swing to x = 0.30, y = 0.06.
    so, sa = _ptz_stops(SONAR)
    io, ia = _ptz_stops(IR)
    np.testing.assert_allclose(so, [(0.36, 0.0, 0.155), (0.30, 0.06, 0.155)], atol=1e-12)
    np.testing.assert_allclose(io, so - (0.0, 0.0, 0.02), atol=1e-12)
    # A voxel 0.49 m ahead of the sonar and 0.11 m below it, seen at pan 0: from the sonar sqrt(0.49^2 + 0.11^2)
    # = 0.50220 m (bin [0.5, 1.0)), from the IR sqrt(0.49^2 + 0.09^2) = 0.49820 m (bin [0, 0.5)). A voxel 1 m to
    # the IR's left, level with it, is seen at pan pi/2: 1 m from the IR, sqrt(1 + 0.02^2) from the sonar.
    ahead = so[0] + (0.49, 0.0, -0.11)
    left = io[1] + (0.0, 1.0, 0.0)
    centres = np.array([ahead, left])
    sonar_r = observed_range(centres, so, sa)
    ir_r = observed_range(centres, io, ia)
    np.testing.assert_allclose(sonar_r, [math.hypot(0.49, 0.11), math.hypot(1.0, 0.02)], rtol=1e-12)
    np.testing.assert_allclose(ir_r, [math.hypot(0.49, 0.09), 1.0], rtol=1e-12)
    # The stop's own origin, not the nearest one: from pan pi/2's sonar the voxel ahead is 0.5639 m away.
    assert np.linalg.norm(ahead - so[1]) == pytest.approx(math.sqrt(0.55**2 + 0.06**2 + 0.11**2))
    # Binned, the two sensors put the voxel ahead in different bins.
    ok = np.ones(2, dtype=bool)
    assert by_range(sonar_r, ok, sonar_r, ok)["occupied"][:3] == [0, 1, 1]
    assert by_range(ir_r, ok, ir_r, ok)["occupied"][:3] == [1, 0, 1]
    # A finer lookup grid of directions gives the same stops.
    np.testing.assert_array_equal(observed_range(centres, so, sa, grid_deg=0.1), sonar_r)
    assert observed_range(np.empty((0, 3)), so, sa).shape == (0,)
    with pytest.raises(ArrayError, match="at least one stop"):
        observed_range(centres, np.empty((0, 3)), np.empty((0, 3)))
    with pytest.raises(ArrayError, match=r"stop_axes must have shape \(2, 3\)"):
        observed_range(centres, so, sa[:1])


def test_kl_to_reference() -> None:
    k = _keys((0, 0, 0), (1, 0, 0))
    assert kl_to_reference(k, [0.3, 0.8], k, [0.3, 0.8]) == 0.0
    p, q = 0.9, 0.5
    want = (p * math.log(p / q) + (1 - p) * math.log((1 - p) / (1 - q))) / 2
    assert kl_to_reference(k, [0.5, 0.8], k, [0.9, 0.8]) == pytest.approx(want)
    assert kl_to_reference(k[:1], [0.5], _keys((9, 9, 9)), [0.9]) == 0.0
    assert math.isfinite(kl_to_reference(k, [0.0, 1.0], k, [1.0, 0.0]))


def test_the_observing_stop_is_found_to_within_millimetres_of_range() -> None:
    # A raster of 2.5 degree steps through the PTZ chain; voxels 0.5 to 5 m out in the directions it covers.
    pan, tilt = np.meshgrid(np.radians(np.arange(-50, 51, 2.5)), np.radians(np.arange(-20, 21, 2.5)))
    T = sensor2world(np.eye(4), pan.ravel(), tilt.ravel(), SONAR.mount_xyz_m)
    origins, axes = T[:, :3, 3], T[:, :3, 0]
    rng = np.random.default_rng(4)
    pick = rng.integers(0, len(axes), 300)
    centres = origins[pick] + axes[pick] * rng.uniform(0.5, 5.0, (300, 1)) + rng.normal(0, 0.01, (300, 3))
    # Brute force: every stop, from its own origin, the largest cosine.
    v = centres[:, None, :] - origins[None]
    cos = np.einsum("nsj,sj->ns", v, axes) / np.linalg.norm(v, axis=2)
    exact = np.linalg.norm(centres - origins[np.argmax(cos, axis=1)], axis=1)
    np.testing.assert_allclose(observed_range(centres, origins, axes), exact, atol=5e-3)


def test_common_indices_are_those_of_intersect1d() -> None:
    rng = np.random.default_rng(7)
    a = np.unique(rng.integers(0, 5000, 3000))
    b = np.unique(rng.integers(0, 5000, 2000))
    _, want_a, want_b = np.intersect1d(a, b, assume_unique=True, return_indices=True)
    got_a, got_b = common_indices(a, b)
    np.testing.assert_array_equal(got_a, want_a)
    np.testing.assert_array_equal(got_b, want_b)
    assert [x.size for x in common_indices(a, np.empty(0, np.int64))] == [0, 0]
    with pytest.raises(ArrayError, match="b_keys must be strictly ascending"):
        common_indices(a, b[::-1])


@given(st.sets(st.integers(-(1 << 40), 1 << 40), max_size=60), st.lists(st.integers(-(1 << 40), 1 << 40), max_size=60))
def test_in_sorted_is_isin(keys: set[int], query: list[int]) -> None:
    k = np.array(sorted(keys), dtype=np.int64)
    q = np.array(query + sorted(keys)[:5], dtype=np.int64)
    np.testing.assert_array_equal(in_sorted(k, q), np.isin(q, k))
