"""Claims over seeds: means with 95 % bootstrap intervals, and paired comparisons of two methods.

Every accuracy figure of the report is a mean over noise seeds (and arena seeds) with its 95 % percentile
bootstrap interval (:func:`mean_ci`: resample the seeds with replacement, :data:`BOOTSTRAP_SAMPLES` times, from
a fixed generator, so the report is reproducible). Every "A beats B" is a *paired* comparison
(:func:`paired`): the difference A − B of the two methods on the same scene and seed, its mean and bootstrap
interval, and in how many of the pairs A was ahead; the claim holds when the interval lies above zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rescuemap.checks import check_array, check_range
from rescuemap.errors import ArrayError

__all__ = ["BOOTSTRAP_SAMPLES", "MeanCI", "Paired", "mean_ci", "paired"]

#: Bootstrap resamples of every interval.
BOOTSTRAP_SAMPLES = 4000
_SEED = 20261217


@dataclass(frozen=True)
class MeanCI:
    """A mean over ``n`` values and its bootstrap interval [lo, hi] at ``level`` (NaN for no values)."""

    mean: float
    lo: float
    hi: float
    n: int
    level: float = 0.95

    def text(self, digits: int = 3) -> str:
        """``0.912 [0.904, 0.920]`` (or the bare value when there is one value only)."""
        if self.n == 0:
            return "n/a"
        if self.n == 1:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def mean_ci(values: ArrayLike, *, level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES, seed: int = _SEED) -> MeanCI:
    """The mean of ``values`` (n,) and its percentile bootstrap interval (NaN values are left out).

    Raises:
        ArrayError: ``values`` is not a 1-D array of numbers.
        ConfigError: ``level`` outside (0, 1).
    """
    check_range("level", level, 1e-6, 1 - 1e-6)
    v = check_array("values", values, (None,), finite=False)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return MeanCI(math.nan, math.nan, math.nan, 0, level)
    if v.size == 1:
        return MeanCI(float(v[0]), float(v[0]), float(v[0]), 1, level)
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(samples, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return MeanCI(float(v.mean()), float(lo), float(hi), int(v.size), level)


@dataclass(frozen=True)
class Paired:
    """A paired comparison of A and B over ``n`` pairs: A was ahead in ``wins`` of them (higher is better),
    the mean difference A − B and its bootstrap interval."""

    wins: int
    n: int
    difference: MeanCI

    @property
    def holds(self) -> bool:
        """Whether A beats B: the interval of the difference lies above zero."""
        return self.n > 0 and self.difference.lo > 0

    def text(self, a: str, b: str, digits: int = 3) -> str:
        """``A beats B in 5 of 5 seeds, difference 0.21 [0.19, 0.23]`` (or "does not beat")."""
        verb = "beats" if self.holds else "does not beat"
        return f"{a} {verb} {b} in {self.wins} of {self.n} pairs, difference {self.difference.text(digits)}"


def paired(a: ArrayLike, b: ArrayLike, *, level: float = 0.95, higher_is_better: bool = True) -> Paired:
    """Compare A and B on the same pairs (seeds, scenes): ``a`` (n,) and ``b`` (n,), pair i against pair i.

    With ``higher_is_better=False`` (an error such as the thesis's statistic) A is ahead where it is lower and
    the difference is B − A, so that "beats" always means an interval above zero.

    Raises:
        ArrayError: ``a`` and ``b`` are not 1-D arrays of the same length.
    """
    x = check_array("a", a, (None,), finite=False)
    y = check_array("b", b, (None,), finite=False)
    if x.size != y.size:
        raise ArrayError(f"a paired comparison needs as many values of A ({x.size}) as of B ({y.size})")
    d = x - y if higher_is_better else y - x
    d = d[~np.isnan(d)]
    return Paired(wins=int(np.count_nonzero(d > 0)), n=int(d.size), difference=mean_ci(d, level=level))
