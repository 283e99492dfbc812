"""Bootstrap intervals over scenes and paired comparisons, on records with chosen numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.experiment.stats import mean_ci
from rescuemap.experiment.sweep.stats import MIN_SCENES, compare, scene_means, summarize

from ._records import BAYES, DUMB, record


def test_the_intervals_are_the_experiments_bootstrap_over_scene_means() -> None:
    recs = [record(p, seed=s, f1=v + s / 10) for p, v in (("1", 0.2), ("2", 0.5), ("3", 0.9)) for s in (0, 1)]
    # One home for the bootstrap: the sweep's interval is the experiment's mean_ci over the three scene means.
    assert summarize(recs, "f1") == mean_ci(np.array([0.25, 0.55, 0.95]))
    assert summarize([record("1", f1=math.nan)], "f1").n == 0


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
