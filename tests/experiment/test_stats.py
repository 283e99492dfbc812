"""Bootstrap intervals and paired comparisons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.errors import ArrayError
from rescuemap.experiment.stats import mean_ci, paired


def test_mean_ci_covers_the_mean_and_shrinks_with_n() -> None:
    rng = np.random.default_rng(1)
    small = mean_ci(rng.normal(0.5, 0.1, 5))
    large = mean_ci(rng.normal(0.5, 0.1, 500))
    assert small.lo < small.mean < small.hi and large.lo < large.mean < large.hi
    assert (large.hi - large.lo) < (small.hi - small.lo) / 4
    assert abs(large.mean - 0.5) < 0.02
    # Reproducible: a fixed generator.
    assert mean_ci([1.0, 2.0, 4.0]) == mean_ci([1.0, 2.0, 4.0])


def test_mean_ci_edge_cases() -> None:
    assert mean_ci([]).n == 0 and math.isnan(mean_ci([]).mean) and mean_ci([]).text() == "n/a"
    one = mean_ci([0.25])
    assert (one.mean, one.lo, one.hi, one.n) == (0.25, 0.25, 0.25, 1) and one.text() == "0.250"
    assert mean_ci([1.0, np.nan, 3.0]).n == 2
    same = mean_ci([0.7] * 6)
    assert same.lo == pytest.approx(0.7) and same.hi == pytest.approx(0.7)
    with pytest.raises(ArrayError, match="shape"):
        mean_ci([[1.0, 2.0]])


def test_paired_comparisons() -> None:
    a = np.array([0.90, 0.91, 0.89, 0.92, 0.90])
    b = a - np.array([0.20, 0.21, 0.19, 0.22, 0.18])
    p = paired(a, b)
    assert p.holds and p.wins == 5 and p.n == 5
    assert p.difference.mean == pytest.approx(0.2)
    assert p.text("default", "dumb").startswith("default beats dumb in 5 of 5 pairs, difference 0.200 [")
    # Noise around zero: no claim.
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1, 40)
    q = paired(x, x + rng.normal(0, 1, 40) * 0.0 + rng.choice([-0.01, 0.01], 40))
    assert not q.holds
    # Lower is better (an error): A with the lower error beats B.
    err = paired([0.01, 0.02], [0.05, 0.06], higher_is_better=False)
    assert err.wins == 2 and err.difference.mean == pytest.approx(0.04)
    with pytest.raises(ArrayError, match="as many values"):
        paired([1.0], [1.0, 2.0])
