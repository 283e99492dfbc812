"""The tables from run records: the thesis's weighted mean and dumb minus Bayesian, the F1 at the held-out
threshold, the summaries over seeds, the paired comparisons, the statistic against the prior, the results."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import cast

import numpy as np
import pytest

from rescuemap.experiment.aggregate import (
    COMPARISONS,
    SUMMARY_METRICS,
    comparisons,
    dumb_minus_bayes,
    heldout_thresholds,
    metric,
    prior_curves,
    results,
    summaries,
    weighted,
)
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import PRIORS
from rescuemap.experiment.metrics import THRESHOLDS
from rescuemap.experiment.records import Comparison, DumbMinusBayes, RunRecord, ScanRecord, Summary, WeightedStats

from ._records import run_record


def _approx(expected: float) -> float:
    """``pytest.approx(expected)`` in a record's float field: the record then compares equal within tolerance
    (typed as the float it stands for; a record's __eq__ compares its fields with ==)."""
    return cast(float, pytest.approx(expected))


def test_weighted_pools_every_position_of_a_sensor_and_variant() -> None:
    records = [
        run_record("1", "sonar", "dumb", 0.1, 0.5, common=1, std=0.0),
        run_record("1", "ir", "dumb", 0.5, 0.5, common=0, std=math.nan),  # no common voxel: left out
        run_record("2", "sonar", "dumb", 0.3, 0.5, common=3, std=0.0),
        run_record("1", "sonar", "bayes", 0.2, 0.5, common=2, std=0.1),
    ]
    got = weighted(records)
    assert [(w.sensor, w.variant) for w in got] == [("sonar", "dumb"), ("sonar", "bayes")]  # first seen first
    w = got[0]
    assert w.mean == pytest.approx(0.25) and w.common_voxels == 4  # (1 * 0.1 + 3 * 0.3) / 4
    assert w.std == pytest.approx(math.sqrt((0.15**2 + 3 * 0.05**2) / 4))
    assert got[1] == WeightedStats("sonar", "bayes", 0.2, _approx(0.1), 2)
    # The seeds of a cell pool with the positions: a second draw of position 1 weighs in by its voxels.
    again = weighted([*records, run_record("1", "sonar", "dumb", 0.5, 0.5, common=4, std=0.0, seed=1)])
    assert again[0].mean == pytest.approx((0.1 + 0.9 + 2.0) / 8) and again[0].common_voxels == 8


def test_dumb_minus_bayes_pairs_the_two_methods_of_a_position_and_sensor() -> None:
    main = [
        run_record("1", "ir", "dumb", 0.05, 0.9, std=0.25),
        run_record("1", "ir", "bayes", 0.01, 0.2, std=0.125),
        run_record("1", "ir", "logodds", 0.5, 0.5),
        run_record("2", "ir", "dumb", 0.05, 0.9),  # no Bayesian run here: no row
    ]
    (row,) = dumb_minus_bayes(main)
    assert row == DumbMinusBayes("1", "ir", _approx(0.04), 0.125, _approx(0.7))


def test_dumb_minus_bayes_pools_the_seeds_of_a_cell() -> None:
    # Two noise seeds of each method: the errors pooled by common voxels, the F1 averaged.
    main = [
        run_record("1", "ir", "dumb", 0.05, 0.9, std=0.0, common=100),
        run_record("1", "ir", "dumb", 0.08, 0.7, std=0.0, common=300, seed=1),
        run_record("1", "ir", "bayes", 0.01, 0.2, std=0.0, common=100),
        run_record("1", "ir", "bayes", 0.03, 0.4, std=0.0, common=100, seed=1),
    ]
    (row,) = dumb_minus_bayes(main)
    # dumb: (100 * 0.05 + 300 * 0.08) / 400 = 0.0725, bayes 0.02; F1 0.8 against 0.3.
    assert row.abs_error_mean == pytest.approx(0.0725 - 0.02)
    # Pooled std: dumb sqrt((100 * 0.0225² + 300 * 0.0075²) / 400), bayes 0.01.
    assert row.abs_error_std == pytest.approx(math.sqrt((100 * 0.0225**2 + 300 * 0.0075**2) / 400) - 0.01)
    assert row.f1 == pytest.approx(0.5)


def test_metric_reads_a_figure_by_its_results_json_name() -> None:
    r = run_record("1", "sonar", "dumb", 0.02, 0.9, completeness=0.3, false_free_rate=0.0625, kl=0.75)
    assert metric(r, "f1") == 0.9 and metric(r, "completeness") == 0.3 and metric(r, "recall_seen") == 0.999
    assert metric(r, "abs_error_mean") == 0.02 and metric(r, "kl_to_reference") == 0.75
    assert metric(r, "false_free_rate") == 0.0625 and metric(r, "heldout_correct") == 0.75
    assert math.isnan(metric(r, "f1_heldout_threshold"))  # not filled in before heldout_thresholds
    assert metric(heldout_thresholds([replace(r, noisy=replace(r.noisy, f1_curve=(0.5,) * 401))])[0],
                  "f1_heldout_threshold") == 0.5  # fmt: skip
    # Every summarised metric is one the records hold.
    assert all(math.isfinite(metric(r, name)) for name, _ in SUMMARY_METRICS if name != "f1_heldout_threshold")


def _curve(peak: float, top: float, slope: float) -> tuple[float, ...]:
    """An F1 curve over the thresholds that peaks at ``peak`` with ``top`` and falls by ``slope`` per unit."""
    return tuple(round(top - slope * abs(float(t) - peak), 6) for t in THRESHOLDS)


def _with_curves(r: RunRecord, noisy: tuple[float, ...], reference: tuple[float, ...] | None = None) -> RunRecord:
    return replace(
        r,
        noisy=replace(r.noisy, f1_curve=noisy),
        reference=replace(r.reference, f1_curve=noisy if reference is None else reference),
    )


def test_the_heldout_threshold_is_the_best_of_the_other_positions() -> None:
    p1 = _with_curves(run_record("1", "ir", "dumb", 0.01, 0.8), _curve(0.3, 0.8, 0.4), _curve(0.5, 0.9, 1.0))
    p2 = _with_curves(run_record("2", "ir", "dumb", 0.01, 0.6), _curve(0.7, 0.6, 0.6), _curve(0.6, 0.9, 1.0))
    p3 = _with_curves(run_record("3", "ir", "dumb", 0.01, 0.7), _curve(0.7, 0.7, 1.0), _curve(0.2, 0.9, 2.0))
    # Another noise seed, another variant and a lone position: not among the "other positions" of p1 to p3.
    s1 = _with_curves(run_record("2", "ir", "dumb", 0.01, 0.6, seed=1), _curve(0.1, 0.9, 2.0))
    bayes = _with_curves(run_record("2", "ir", "bayes", 0.01, 0.6), _curve(0.1, 0.9, 2.0))
    got = heldout_thresholds([p1, p2, p3, s1, bayes])
    f1 = [r.noisy.f1_heldout_threshold for r in got]
    # p1: p2 and p3 both peak at 0.7, where p1's curve is 0.8 - 0.4 * 0.4.
    assert f1[0] == pytest.approx(0.64)
    # p2: the mean of p1 (slope 0.4 from 0.3) and p3 (slope 1.0 from 0.7) rises up to 0.7: p2's own peak.
    assert f1[1] == pytest.approx(0.6)
    # p3: the mean of p1 (0.4 from 0.3) and p2 (0.6 from 0.7) peaks at 0.7 too.
    assert f1[2] == pytest.approx(0.7)
    # Alone in its group (seed 1, or the one Bayesian run): the threshold 0.5, not its own best 0.1.
    assert f1[3] == pytest.approx(0.9 - 2.0 * 0.4) and f1[4] == pytest.approx(0.9 - 2.0 * 0.4)
    # The reference maps are judged the same way, among themselves: for p1 and p2, the mean of the other two
    # reference curves peaks at 0.2 (p3's falls twice as steeply as the one it is averaged with).
    assert got[0].reference.f1_heldout_threshold == pytest.approx(0.9 - 1.0 * 0.3)
    assert got[1].reference.f1_heldout_threshold == pytest.approx(0.9 - 1.0 * 0.4)
    # The curves are dropped: results.json holds the one figure.
    assert all(r.noisy.f1_curve is None and r.reference.f1_curve is None for r in got)
    # A record without a curve (read back from results.json) keeps what it holds.
    assert heldout_thresholds(got) == got


def _draws() -> list[RunRecord]:
    """sonar: dumb and bayes at positions 1 and 2, noise seeds 0 to 2; bayes always behind on F1, ahead on the
    thesis's error."""
    f1_dumb = {(0, "1"): 0.9, (0, "2"): 0.7, (1, "1"): 0.8, (1, "2"): 0.8, (2, "1"): 0.85, (2, "2"): 0.85}
    out = []
    for (seed, pos), f in f1_dumb.items():
        out.append(run_record(pos, "sonar", "dumb", 0.02, f, seed=seed, false_free_rate=0.25))
        out.append(run_record(pos, "sonar", "bayes", 0.01, f - 0.5 - 0.1 * seed, seed=seed, false_free_rate=0.25))
    return out


def test_summaries_are_means_over_the_draws_of_the_means_over_positions() -> None:
    got = summaries(_draws())
    assert [(s.sensor, s.variant) for s in got[:: len(SUMMARY_METRICS)]] == [("sonar", "dumb"), ("sonar", "bayes")]
    assert [s.metric for s in got[: len(SUMMARY_METRICS)]] == [name for name, _ in SUMMARY_METRICS]
    by = {(s.variant, s.metric): s for s in got}
    f1 = by[("dumb", "f1")]
    # Each draw's value is the mean over the positions: 0.8, 0.8, 0.85; n counts the draws, not the runs.
    assert f1.n == 3 and f1.mean == pytest.approx(0.85 * 1 / 3 + 0.8 * 2 / 3)
    assert f1.lo == pytest.approx(0.8) and f1.hi == pytest.approx(0.85)  # the bootstrap of 0.8, 0.8, 0.85
    b = by[("bayes", "f1")]  # 0.3, 0.2, 0.15
    assert b.mean == pytest.approx(0.65 / 3) and b.lo == pytest.approx(0.15) and b.hi == pytest.approx(0.3)
    same = by[("dumb", "abs_error_mean")]
    assert (same.mean, same.lo, same.hi, same.n) == pytest.approx((0.02, 0.02, 0.02, 3))
    # Nothing to summarise (no F1 at a held-out threshold before heldout_thresholds): NaN over no draws.
    none = by[("dumb", "f1_heldout_threshold")]
    assert none.n == 0 and math.isnan(none.mean)


def test_comparisons_are_paired_draw_by_draw() -> None:
    got = comparisons(_draws())
    assert {(c.a, c.b) for c in got} == {("bayes", "dumb")}  # the only pair of COMPARISONS that was run
    assert ("bayes", "dumb") in COMPARISONS
    by = {c.metric: c for c in got}
    assert list(by) == ["f1", "completeness", "pr_auc", "f1_own", "false_free_rate", "abs_error_mean"]
    f1 = by["f1"]  # bayes - dumb: -0.5, -0.6, -0.7 over the three draws
    assert (f1.wins, f1.n, f1.holds) == (0, 3, False)
    assert f1.difference == pytest.approx(-0.6) and f1.lo == pytest.approx(-0.7) and f1.hi == pytest.approx(-0.5)
    # An error: lower is better, the difference is dumb - bayes, and bayes is ahead in every draw.
    err = by["abs_error_mean"]
    assert err == Comparison("sonar", "abs_error_mean", "bayes", "dumb", 3, 3, _approx(0.01),
                             _approx(0.01), _approx(0.01), True)  # fmt: skip
    # A tie is no win and no claim.
    ties = by["false_free_rate"]
    assert (ties.wins, ties.difference, ties.holds) == (0, 0.0, False)
    # Only the draws both have are paired.
    fewer = comparisons([r for r in _draws() if not (r.variant == "bayes" and r.seed == 2)])
    assert {c.n for c in fewer} == {2}


def test_the_statistic_against_the_prior_and_its_crossover() -> None:
    hi = tuple(np.linspace(0.020, 0.010, len(PRIORS)))
    lo = tuple(np.linspace(0.016, 0.006, len(PRIORS)))
    records = [
        run_record("1", "sonar", "bayes", 0.01, 0.2, common=100, by_prior=hi),
        run_record("2", "sonar", "bayes", 0.01, 0.2, common=300, by_prior=lo),
        run_record("1", "sonar", "bayes", 0.01, 0.2, "bayes_prior0.5", by_prior=(1.0,) * len(PRIORS)),  # not it
        run_record("1", "sonar", "dumb", 0.0125, 0.9),
        run_record("1", "ir", "bayes", 0.01, 0.2, by_prior=(0.05,) * len(PRIORS)),
        run_record("1", "ir", "dumb", 0.02, 0.9),
    ]
    sonar, ir = prior_curves(records)
    assert sonar.sensor == "sonar" and sonar.priors == PRIORS and sonar.dumb == pytest.approx(0.0125)
    # Weighted by common voxels: 0.25 * hi + 0.75 * lo = 0.017, 0.016, ..., 0.007.
    np.testing.assert_allclose(sonar.bayes, np.linspace(0.017, 0.007, len(PRIORS)))
    assert sonar.crossover == PRIORS[5] == 0.75  # 0.012 < 0.0125 from there on
    assert ir.crossover is None  # Bayes above dumb at every prior
    # A curve that dips below dumb and comes back has its crossover where it stays below.
    wavy = (0.01, 0.03, *(0.01,) * (len(PRIORS) - 2))
    (w,) = prior_curves([run_record("1", "ir", "bayes", 0.01, 0.2, by_prior=wavy), records[-1]])
    assert w.crossover == PRIORS[2]
    # A NaN (no common voxel at a run) weighs nothing.
    with_nan = (math.nan, *lo[1:])
    (n,) = prior_curves([*records[:1], run_record("2", "sonar", "bayes", 0.01, 0.2, common=300, by_prior=with_nan),
                         records[3]])  # fmt: skip
    assert n.bayes[0] == pytest.approx(hi[0]) and n.bayes[1] == pytest.approx(0.25 * hi[1] + 0.75 * lo[1])


def test_results_split_the_thesis_runs_from_the_variants() -> None:
    config = replace(ExperimentConfig(), positions=("1",), sensors=("ir",))
    main = [run_record("1", "ir", m, 0.01, 0.5, curve=True) for m in ("dumb", "bayes")]
    extra = run_record("1", "ir", "bayes", 0.02, 0.6, "bayes_prior0.5", curve=True)
    scan = ScanRecord(0, "1", "place", 0.0, 361, 30.0, 1, 2, 1.0)
    r = results(config, [main[0], extra, main[1]], [scan])
    filled = heldout_thresholds(main)
    assert r.runs == filled and r.variants == heldout_thresholds([extra]) and r.scans == (scan,)
    assert r.config == config
    assert [w.variant for w in r.weighted] == ["dumb", "bayes_prior0.5", "bayes"]
    assert len(r.dumb_minus_bayes) == 1 and r.timing is None
    # One position: the held-out threshold falls back to 0.5, where the curves peak (at their F1).
    assert [x.noisy.f1_heldout_threshold for x in r.records] == [0.5, 0.5, 0.6]
    assert len(r.summaries) == 3 * len(SUMMARY_METRICS)
    assert Summary("ir", "dumb", "f1_heldout_threshold", 0.5, 0.5, 0.5, 1) in r.summaries
    assert {(c.a, c.b) for c in r.comparisons} == {("bayes", "dumb"), ("bayes", "bayes_prior0.5")}
    assert r.prior_curves == ()  # no Bayesian run with its statistic by prior
