"""Bootstrap intervals over scenes and paired comparisons, on records with chosen numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.experiment.sweep.stats import MIN_SCENES, Interval, bootstrap_mean, compare, scene_means, summarize

from ._records import BAYES, DUMB, record


def test_the_bootstrap_of_known_values() -> None:
    empty = bootstrap_mean([math.nan])
    assert empty.n == 0 and math.isnan(empty.mean) and math.isnan(empty.lo)
    assert bootstrap_mean([0.25]) == Interval(0.25, 0.25, 0.25, 1)
    assert bootstrap_mean([0.5, 0.5, 0.5]) == Interval(0.5, 0.5, 0.5, 3)
    iv = bootstrap_mean([1.0, 2.0, 3.0, 4.0, math.nan])
    assert (iv.mean, iv.n) == (2.5, 4) and 1.0 <= iv.lo < 2.5 < iv.hi <= 4.0
    assert iv == bootstrap_mean([1.0, 2.0, 3.0, 4.0])  # seeded: the same interval every time
    # Many values: the percentile interval approaches mean +- 1.96 standard errors.
    x = np.random.default_rng(1).normal(10.0, 2.0, 400)
    big = bootstrap_mean(x)
    se = x.std() / math.sqrt(x.size)
    assert big.lo == pytest.approx(x.mean() - 1.96 * se, abs=0.35 * se)
    assert big.hi == pytest.approx(x.mean() + 1.96 * se, abs=0.35 * se)
    assert iv.text(2) == f"2.50 [{iv.lo:.2f}, {iv.hi:.2f}]" and Interval(math.nan, 0, 0, 0).text() == "–"


def test_a_scene_is_one_value_however_many_draws_it_has() -> None:
    recs = [record("1", seed=0, f1=0.2), record("1", seed=1, f1=0.4), record("2", f1=0.9), record("3", f1=math.nan)]
    means = {s.position: v for s, v in scene_means(recs, "f1").items()}
    assert means == {"1": pytest.approx(0.3), "2": 0.9}
    assert summarize(recs, "f1").mean == pytest.approx(0.6) and summarize(recs, "f1").n == 2


def test_a_paired_comparison_counts_scenes_and_pairs_the_same_readings() -> None:
    recs = []
    # A (bayes) minus B (dumb): +0.1, +0.2, +0.3 in scenes 1-3, -0.1 in scene 4; scene 5 has no B partner.
    for position, diff in (("1", 0.1), ("2", 0.2), ("3", 0.3), ("4", -0.1)):
        for seed in (0, 1):
            recs.append(record(position, seed=seed, fusion=DUMB, f1=0.5, abs_error_mean=0.02))
            recs.append(record(position, seed=seed, fusion=BAYES, f1=0.5 + diff, abs_error_mean=0.01))
    recs.append(record("5", fusion=BAYES, f1=0.0))
    recs.append(record("1", fusion=BAYES, sensor="ir", f1=0.0))  # another sensor: not a partner
    a = lambda r: r.task.variant.fusion == BAYES and r.task.variant.sensor == "sonar"  # noqa: E731
    b = lambda r: r.task.variant.fusion == DUMB and r.task.variant.sensor == "sonar"  # noqa: E731
    c = compare(recs, "f1", "higher", a, b, ("bayes", "dumb"))
    assert c is not None and (c.wins, c.n) == (3, 4)
    assert c.diff.mean == pytest.approx(0.125) and c.diff.lo < 0.125 < c.diff.hi
    assert c.sentence() == f"bayes beats dumb in 3 of 4 scenes, difference {c.diff.text()}"
    assert c.verdict == "no clear difference"  # scene 4 goes the other way: the interval holds zero
    lower = compare(recs, "abs_error_mean", "lower", a, b, ("bayes", "dumb"))
    assert lower is not None and (lower.wins, lower.n) == (4, 4) and lower.verdict == "bayes better"
    worse = compare(recs, "abs_error_mean", "lower", b, a, ("dumb", "bayes"))
    assert worse is not None and worse.wins == 0 and worse.verdict == "bayes better"
    assert compare(recs, "f1", "higher", a, lambda r: False, ("bayes", "none")) is None


def test_a_verdict_needs_enough_scenes() -> None:
    recs = [record(p, fusion=f, f1=v) for p in ("1", "2") for f, v in ((DUMB, 0.1), (BAYES, 0.9))]
    c = compare(recs, "f1", "higher", lambda r: r.task.variant.fusion == BAYES, lambda r: r.task.variant.fusion == DUMB,
                ("bayes", "dumb"))  # fmt: skip
    assert c is not None and c.n == 2 < MIN_SCENES and c.verdict == "too few scenes (2)"
