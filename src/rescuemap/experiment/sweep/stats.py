"""What a sweep's records say, with how sure: bootstrap intervals and paired comparisons over scenes.

The unit of evidence is the **scene** (an arena, its debris seed, a position): the noise draws of one scene
share its geometry, so they are not independent evidence about a method. A figure is first averaged over the
records of each scene that the question pools (its draws, say), and its interval is a percentile bootstrap
over the scenes, the experiment's own (:func:`rescuemap.experiment.stats.mean_ci`: the 2.5 % and 97.5 % points of
the means of 4,000 resamples of the scene means, drawn from a seeded generator so that a report reads the same
every time it is written). With one scene the interval is the value itself; with few it is wide, as it should
be.

A **paired comparison** of method A against method B (same sensor) pairs each record of A with the record of B
of the same scene, draw and resolution, so that both saw the same readings; a scene's difference is the mean of
its pairs' differences A - B. "A beats B in k of n scenes" counts the scenes whose difference favours A (by the
metric's direction), and the difference d is the mean over scenes with its bootstrap interval. The verdict is
A's (or B's) when the interval lies on one side of zero, and "no clear difference" when it holds zero; it
needs :data:`MIN_SCENES` scenes.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from rescuemap.experiment.stats import MeanCI, mean_ci
from rescuemap.experiment.sweep.plan import Scene
from rescuemap.experiment.sweep.records import SweepRecord

__all__ = ["MIN_SCENES", "Comparison", "compare", "scene_means", "summarize"]

#: Scenes a verdict needs: a bootstrap over fewer values has next to no resamples that differ.
MIN_SCENES = 3

Better = Literal["higher", "lower"]


def scene_means(records: Iterable[SweepRecord], metric: str) -> dict[Scene, float]:
    """The mean of ``metric`` over each scene's ``records`` (NaN left out; a scene with none is left out)."""
    by: defaultdict[Scene, list[float]] = defaultdict(list)
    for r in records:
        v = r.metrics.get(metric, math.nan)
        if math.isfinite(v):
            by[r.task.scene].append(v)
    return {scene: float(np.mean(v)) for scene, v in by.items()}


def summarize(records: Iterable[SweepRecord], metric: str) -> MeanCI:
    """``metric`` over ``records``: averaged per scene, the mean over scenes with its interval."""
    return mean_ci(np.array(list(scene_means(records, metric).values()), dtype=np.float64))


@dataclass(frozen=True)
class Comparison:
    """Method ``a`` against method ``b`` on ``metric`` (``better`` its direction): ``wins`` of ``n`` scenes
    favour ``a``; ``diff`` is the mean over scenes of a - b, with its interval."""

    a: str
    b: str
    metric: str
    better: Better
    wins: int
    n: int
    diff: MeanCI

    @property
    def verdict(self) -> str:
        """Which method the interval favours (``a``'s or ``b``'s name), or ``no clear difference``."""
        d, sign = self.diff, 1.0 if self.better == "higher" else -1.0
        if d.n < MIN_SCENES or not (math.isfinite(d.lo) and math.isfinite(d.hi)):
            return f"too few scenes ({d.n})"
        lo, hi = sorted((sign * d.lo, sign * d.hi))
        if lo > 0:
            return f"{self.a} better"
        if hi < 0:
            return f"{self.b} better"
        return "no clear difference"

    def sentence(self) -> str:
        """``A beats B in k of n scenes, difference d [lo, hi]``."""
        return f"{self.a} beats {self.b} in {self.wins} of {self.n} scenes, difference {self.diff.text()}"


def compare(
    records: Sequence[SweepRecord],
    metric: str,
    better: Better,
    a: Callable[[SweepRecord], bool],
    b: Callable[[SweepRecord], bool],
    names: tuple[str, str],
) -> Comparison | None:
    """The paired comparison of the records ``a`` picks against those ``b`` picks (see the module docstring),
    or None when no record of one has a partner in the other."""

    def pair_key(r: SweepRecord) -> tuple[object, ...]:
        return (r.task.scene, r.task.draw, r.task.variant.resolution_m, r.task.variant.sensor)

    partners = {pair_key(r): r for r in records if b(r)}
    by_scene: defaultdict[Scene, list[float]] = defaultdict(list)
    for r in records:
        other = partners.get(pair_key(r)) if a(r) else None
        if other is None:
            continue
        d = r.metrics.get(metric, math.nan) - other.metrics.get(metric, math.nan)
        if math.isfinite(d):
            by_scene[r.task.scene].append(d)
    if not by_scene:
        return None
    diffs = np.array([np.mean(v) for v in by_scene.values()])
    sign = 1.0 if better == "higher" else -1.0
    wins = int(np.count_nonzero(sign * diffs > 0))
    return Comparison(names[0], names[1], metric, better, wins, int(diffs.size), mean_ci(diffs))
