"""The thesis's tables from the run records: the weighted means over the positions, dumb minus Bayesian, and
``results.json``'s content."""

from __future__ import annotations

from collections.abc import Sequence

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import weighted_mean
from rescuemap.experiment.records import DumbMinusBayes, Results, RunRecord, ScanRecord, WeightedStats

__all__ = ["dumb_minus_bayes", "results", "weighted"]


def weighted(records: Sequence[RunRecord]) -> tuple[WeightedStats, ...]:
    """Per sensor and variant (in the order they first appear), the thesis's statistics over every position,
    each run weighted by its common voxels; a sensor and variant without any common voxel is left out."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        groups.setdefault((r.sensor, r.variant), []).append(r)
    out = []
    for (sensor, variant), group in groups.items():
        mean, std, common = weighted_mean([r.thesis for r in group])
        if common > 0:
            out.append(WeightedStats(sensor, variant, mean, std, common))
    return tuple(out)


def dumb_minus_bayes(main: Sequence[RunRecord]) -> tuple[DumbMinusBayes, ...]:
    """The thesis's table: dumb minus Bayesian, of the mean and std of the absolute error (and of the F1 against
    the true geometry), per position and sensor that has both runs, in the order of the dumb runs."""
    by = {(r.position, r.sensor, r.method): r for r in main}
    out = []
    for (position, sensor, method), r in by.items():
        b = by.get((position, sensor, "bayes"))
        if method != "dumb" or b is None:
            continue
        out.append(
            DumbMinusBayes(
                position=position,
                sensor=sensor,
                abs_error_mean=r.thesis.mean - b.thesis.mean,
                abs_error_std=r.thesis.std - b.thesis.std,
                f1=r.noisy.truth.f1 - b.noisy.truth.f1,
            )
        )
    return tuple(out)


def results(config: ExperimentConfig, records: Sequence[RunRecord], scans: Sequence[ScanRecord]) -> Results:
    """``results.json``'s content (without timing) from every run's record, in the plan's order, and the
    scans."""
    main = tuple(r for r in records if r.main)
    return Results(
        config=config,
        runs=main,
        variants=tuple(r for r in records if not r.main),
        weighted=weighted(records),
        dumb_minus_bayes=dumb_minus_bayes(main),
        scans=tuple(scans),
    )
