"""The experiment's tables from the run records: the thesis's weighted means and dumb minus Bayesian, the F1
at the held-out threshold, every metric with its interval over seeds, paired comparisons, the thesis's
statistic against the prior, and ``results.json``'s content.

Seeds are the unit of every interval: a *draw* is one (arena seed, noise seed); a variant's value in a draw is
its mean over the positions (the positions of one arena share its geometry and are not independent), and the
intervals are bootstrap intervals over the draws (:mod:`rescuemap.experiment.stats`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import PRIORS, weighted_mean
from rescuemap.experiment.metrics import THRESHOLDS
from rescuemap.experiment.records import (
    Comparison,
    DumbMinusBayes,
    MapRecord,
    PriorCurve,
    Results,
    RunRecord,
    ScanRecord,
    Summary,
    WeightedStats,
)
from rescuemap.experiment.stats import mean_ci, paired

__all__ = [
    "COMPARISONS",
    "SUMMARY_METRICS",
    "comparisons",
    "dumb_minus_bayes",
    "heldout_thresholds",
    "metric",
    "prior_curves",
    "results",
    "summaries",
    "weighted",
]

#: The metrics summarised with intervals: (name, whether higher is better).
SUMMARY_METRICS: tuple[tuple[str, bool], ...] = (
    ("f1", True),
    ("precision", True),
    ("completeness", True),
    ("recall_seen", True),
    ("pr_auc", True),
    ("f1_best", True),
    ("f1_heldout_threshold", True),
    ("f1_own", True),
    ("precision_own", True),
    ("completeness_own", True),
    ("pr_auc_own", True),
    ("false_free_rate", False),
    ("heldout_correct", True),
    ("abs_error_mean", False),
    ("kl_to_reference", False),
)

#: The paired comparisons the report states: (A, B), variant names, on each metric of :data:`SUMMARY_METRICS`
#: that is not a diagnostic.
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("bayes", "dumb"),
    ("logodds", "dumb"),
    ("logodds_bounded", "logodds"),
    ("logodds_bounded", "dumb"),
    ("bayes", "bayes_prior0.5"),
    ("bayes", "bayes_ir_literal"),
)
_COMPARED = ("f1", "completeness", "pr_auc", "f1_own", "false_free_rate", "abs_error_mean")


def metric(r: RunRecord, name: str) -> float:
    """One figure of a run by its name in ``results.json`` (a test map's, or the pair's)."""
    getters: dict[str, Callable[[RunRecord], float | None]] = {
        "abs_error_mean": lambda r: r.thesis.mean,
        "kl_to_reference": lambda r: r.kl_to_reference,
        "f1_heldout_threshold": lambda r: r.noisy.f1_heldout_threshold,
        "false_free_rate": lambda r: r.noisy.heldout.false_free_rate,
        "heldout_correct": lambda r: r.noisy.heldout.correct,
    }
    get = getters.get(name)
    v = get(r) if get is not None else getattr(r.noisy.truth, name)
    return math.nan if v is None else float(v)


def heldout_thresholds(records: Sequence[RunRecord]) -> tuple[RunRecord, ...]:
    """The records with ``f1_heldout_threshold`` filled in and ``f1_curve`` dropped: each map's F1 at the
    threshold with the highest mean F1 over the *other* positions' maps of its kind (same arena seed, noise
    seed, sensor, variant; reference or test map); 0.5 when it has no other position."""
    groups: dict[tuple[int, int, str, str], list[RunRecord]] = {}
    for r in records:
        groups.setdefault((r.arena_seed, r.seed, r.sensor, r.variant), []).append(r)

    def fill(m: MapRecord, others: list[MapRecord]) -> MapRecord:
        curves = [o.f1_curve for o in others if o.f1_curve is not None]
        if m.f1_curve is None:
            return replace(m, f1_heldout_threshold=m.f1_heldout_threshold)
        i = int(np.argmax(np.mean(curves, axis=0))) if curves else int(np.argmin(np.abs(THRESHOLDS - 0.5)))
        return replace(m, f1_curve=None, f1_heldout_threshold=float(m.f1_curve[i]))

    out = []
    for r in records:
        rest = [o for o in groups[(r.arena_seed, r.seed, r.sensor, r.variant)] if o.position != r.position]
        out.append(
            replace(
                r,
                noisy=fill(r.noisy, [o.noisy for o in rest]),
                reference=fill(r.reference, [o.reference for o in rest]),
            )
        )
    return tuple(out)


def weighted(records: Sequence[RunRecord]) -> tuple[WeightedStats, ...]:
    """Per sensor and variant (in the order they first appear), the thesis's statistics over every position and
    seed, each run weighted by its common voxels; a sensor and variant without any common voxel is left out."""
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
    """The thesis's table: dumb minus Bayesian, of the mean and std of the absolute error (pooled over the seeds,
    weighted by common voxels) and of the mean F1, per position and sensor that has both, in the order of the
    dumb runs."""
    by: dict[tuple[str, str, str], list[RunRecord]] = {}
    for r in main:
        by.setdefault((r.position, r.sensor, r.method), []).append(r)

    def pooled(rs: list[RunRecord]) -> tuple[float, float, float]:
        mean, std, _ = weighted_mean([r.thesis for r in rs])
        return mean, std, float(np.mean([r.noisy.truth.f1 for r in rs]))

    out = []
    for (position, sensor, method), rs in by.items():
        b = by.get((position, sensor, "bayes"))
        if method != "dumb" or b is None:
            continue
        (dm, ds, df), (bm, bs, bf) = pooled(rs), pooled(b)
        out.append(DumbMinusBayes(position, sensor, dm - bm, ds - bs, df - bf))
    return tuple(out)


def _by_draw(records: Sequence[RunRecord], name: str) -> dict[tuple[int, int], float]:
    """A variant's value of ``name`` per draw (arena seed, noise seed): the mean over its positions."""
    draws: dict[tuple[int, int], list[float]] = {}
    for r in records:
        draws.setdefault((r.arena_seed, r.seed), []).append(metric(r, name))
    return {d: float(np.nanmean(v)) if not np.all(np.isnan(v)) else math.nan for d, v in sorted(draws.items())}


def _groups(records: Sequence[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    out: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        out.setdefault((r.sensor, r.variant), []).append(r)
    return out


def summaries(records: Sequence[RunRecord]) -> tuple[Summary, ...]:
    """Every metric of :data:`SUMMARY_METRICS` per sensor and variant: mean and 95 % interval over the draws."""
    out = []
    for (sensor, variant), rs in _groups(records).items():
        for name, _ in SUMMARY_METRICS:
            ci = mean_ci(list(_by_draw(rs, name).values()))
            out.append(Summary(sensor, variant, name, ci.mean, ci.lo, ci.hi, ci.n))
    return tuple(out)


def comparisons(records: Sequence[RunRecord]) -> tuple[Comparison, ...]:
    """The paired comparisons of :data:`COMPARISONS` per sensor on the compared metrics, draw against draw."""
    groups = _groups(records)
    better = dict(SUMMARY_METRICS)
    out = []
    sensors = list(dict.fromkeys(r.sensor for r in records))
    for sensor in sensors:
        for a, b in COMPARISONS:
            ra, rb = groups.get((sensor, a)), groups.get((sensor, b))
            if not ra or not rb:
                continue
            for name in _COMPARED:
                da, db = _by_draw(ra, name), _by_draw(rb, name)
                draws = sorted(set(da) & set(db))
                p = paired([da[d] for d in draws], [db[d] for d in draws], higher_is_better=better[name])
                out.append(
                    Comparison(
                        sensor, name, a, b, p.wins, p.n, p.difference.mean, p.difference.lo, p.difference.hi, p.holds
                    )
                )
    return tuple(out)


def prior_curves(records: Sequence[RunRecord]) -> tuple[PriorCurve, ...]:
    """Per sensor, the thesis's statistic of the Bayesian runs (the thesis's variant) at every prior of
    :data:`~rescuemap.experiment.evaluate.PRIORS`, weighted by common voxels over positions and seeds, the dumb
    runs' beside it, and the lowest prior from which Bayes stays below dumb."""
    out = []
    for sensor in dict.fromkeys(r.sensor for r in records):
        bayes = [r for r in records if r.sensor == sensor and r.variant == "bayes" and r.abs_error_mean_by_prior]
        dumb = [r for r in records if r.sensor == sensor and r.variant == "dumb"]
        if not bayes or not dumb:
            continue
        n = np.array([r.thesis.common for r in bayes], dtype=np.float64)
        by = np.array([r.abs_error_mean_by_prior for r in bayes], dtype=np.float64)
        ok = (n > 0)[:, None] & ~np.isnan(by)
        curve = np.sum(np.where(ok, by * n[:, None], 0.0), axis=0) / np.maximum(np.sum(ok * n[:, None], axis=0), 1)
        d = weighted_mean([r.thesis for r in dumb])[0]
        below = curve < d
        cross = None
        for i in range(len(PRIORS)):
            if below[i:].all():
                cross = float(PRIORS[i])
                break
        out.append(PriorCurve(sensor, PRIORS, tuple(float(v) for v in curve), float(d), cross))
    return tuple(out)


def results(config: ExperimentConfig, records: Sequence[RunRecord], scans: Sequence[ScanRecord]) -> Results:
    """``results.json``'s content (without timing) from every run's record, in the plan's order, and the
    scans."""
    filled = heldout_thresholds(records)
    main = tuple(r for r in filled if r.main)
    return Results(
        config=config,
        runs=main,
        variants=tuple(r for r in filled if not r.main),
        weighted=weighted(filled),
        dumb_minus_bayes=dumb_minus_bayes(main),
        summaries=summaries(filled),
        comparisons=comparisons(filled),
        prior_curves=prior_curves(filled),
        scans=tuple(scans),
    )
