"""The report's conclusion, worded from the numbers of the results: every value a mean over the (arena seed,
noise seed) draws with its 95 % interval, every "A beats B" a paired comparison over the draws, and the causes
the numbers support (the sensor model; the prior only as a shift of the threshold).

Nothing here is written in advance: a sentence whose numbers are missing (a variant not run, a sensor not
mapped) is left out, and a comparison over fewer than two draws is stated as no claim.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import ReadingsPerVoxel
from rescuemap.experiment.records import Comparison, PriorCurve, Results, RunRecord, Summary
from rescuemap.experiment.report.inversion import (
    bins_below,
    cone_shares,
    line_values,
    mean_crossing_m,
    near_far_precision,
    pool_ranges,
    prior_shift,
)
from rescuemap.experiment.stats import MeanCI

__all__ = [
    "DIGITS",
    "METRIC_NAMES",
    "Facts",
    "claim",
    "conclusions",
    "draws_text",
    "interval",
    "prior_sentence",
    "unknown_text",
]

#: How the text names the metrics of ``results.json``.
METRIC_NAMES = {
    "f1": "F1",
    "precision": "precision",
    "completeness": "completeness",
    "recall_seen": "recall seen",
    "pr_auc": "PR AUC",
    "f1_best": "F1 at the map's best threshold",
    "f1_heldout_threshold": "F1 at the held-out threshold",
    "false_free_rate": "false-free rate",
    "heldout_correct": "held-out correct",
    "abs_error_mean": "mean |ΔP|",
    "kl_to_reference": "KL to the reference",
}
#: Digits of the metrics whose values are small (the rest get 3).
DIGITS = {"false_free_rate": 4, "heldout_correct": 4, "abs_error_mean": 4, "kl_to_reference": 4}
#: The sonar variants with Murphy's graded values, and those that do not invert (0/1 values, the bounded form).
_MURPHY = ("bayes", "logodds", "bayes_prior0.5")
_UNINVERTED = ("dumb", "logodds_bounded")
#: The ranges (metres) the sensor-model explanation quotes.
QUOTED_RANGES_M = (1.0, 2.0, 3.0)


def interval(s: Summary | None, digits: int | None = None) -> str:
    """``0.468 [0.465, 0.471]``: a summary's mean and interval over the draws (the bare mean for one draw), to
    ``digits`` (default: :data:`DIGITS` of its metric, or 3)."""
    if s is None:
        return "n/a"
    return MeanCI(s.mean, s.lo, s.hi, s.n).text(DIGITS.get(s.metric, 3) if digits is None else digits)


def claim(c: Comparison, digits: int | None = None) -> str:
    """A paired comparison in words: ``A beats B in k of n draws, difference d [lo, hi]``, ``d`` being A's
    advantage (A − B for a score, B − A for an error); the other way round when the interval lies below zero;
    no claim when it holds zero or rests on fewer than two draws. ``digits`` as :func:`interval`'s."""
    digits = DIGITS.get(c.metric, 3) if digits is None else digits
    d = MeanCI(c.difference, c.lo, c.hi, c.n).text(digits)
    on = METRIC_NAMES.get(c.metric, c.metric)
    if c.n < 2:
        return f"{c.a} against {c.b} on {on}: one draw only, difference {d}, no claim"
    if c.holds:
        return f"{c.a} beats {c.b} on {on} in {c.wins} of {c.n} draws, difference {d}"
    if c.hi < 0:
        flipped = MeanCI(-c.difference, -c.hi, -c.lo, c.n).text(digits)
        return f"{c.b} beats {c.a} on {on}, difference {flipped} ({c.a} ahead in {c.wins} of {c.n} draws)"
    return f"neither {c.a} nor {c.b} beats the other on {on}: {c.a} ahead in {c.wins} of {c.n} draws, difference {d}"


def prior_sentence(c: PriorCurve, digits: int = 4) -> str:
    """The thesis's statistic against the prior in words: from which prior Bayes beats dumb, and the values at
    the ends of the curve beside dumb's."""
    lo, hi = c.priors[0], c.priors[-1]
    if c.crossover is None:
        when = f"at no prior from {lo:g} to {hi:g}"
    elif c.crossover == lo:
        when = f"when the prior is >= {lo:g}, that is at every prior tried up to {hi:g}"
    else:
        when = f"when the prior is >= {c.crossover:g}"
    return (
        f"{c.sensor}: Bayes beats dumb {when} (Bayes {c.bayes[0]:.{digits}f} at {lo:g} and {c.bayes[-1]:.{digits}f} "
        f"at {hi:g}, dumb {c.dumb:.{digits}f})"
    )


def thresholds_text(records: Sequence[RunRecord]) -> str:
    """``0.5`` when every map was judged at it, else ``0.5 (0.7 for default, logodds_bounded)``: the threshold
    most variants were judged at, then the others' (each the export threshold of its preset)."""
    by: dict[float, list[str]] = {}
    for r in records:
        names = by.setdefault(r.threshold, [])
        if r.variant not in names:
            names.append(r.variant)
    if not by:
        return "0.5"
    common = max(by, key=lambda t: len(by[t]))
    others = "; ".join(f"{t:g} for {', '.join(v)}" for t, v in sorted(by.items()) if t != common)
    return f"{common:g}" + (f" ({others}: their preset's export threshold)" if others else "")


def draws_text(results: Results) -> str:
    """``4 draws (2 arena seeds × 2 noise seeds)``: what the intervals are over."""
    draws = {(r.arena_seed, r.seed) for r in results.records}
    arenas = len({a for a, _ in draws})
    seeds = len({s for _, s in draws})
    return (
        f"{len(draws)} draw{'' if len(draws) == 1 else 's'} ({arenas} arena seed{'' if arenas == 1 else 's'} × "
        f"{seeds} noise seed{'' if seeds == 1 else 's'})"
    )


@dataclass(frozen=True)
class Facts:
    """The results indexed for wording: summaries by (sensor, variant, metric), comparisons by (sensor, metric,
    A, B), prior curves by sensor."""

    summaries: dict[tuple[str, str, str], Summary]
    comparisons: dict[tuple[str, str, str, str], Comparison]
    curves: dict[str, PriorCurve]

    @classmethod
    def of(cls, results: Results) -> Facts:
        return cls(
            {(s.sensor, s.variant, s.metric): s for s in results.summaries},
            {(c.sensor, c.metric, c.a, c.b): c for c in results.comparisons},
            {c.sensor: c for c in results.prior_curves},
        )

    def ci(self, sensor: str, variant: str, metric: str) -> str:
        return interval(self.summaries.get((sensor, variant, metric)))

    def claim(self, sensor: str, metric: str, a: str, b: str) -> str | None:
        c = self.comparisons.get((sensor, metric, a, b))
        return None if c is None else claim(c)

    def variants(self, sensor: str, metric: str, *, higher_is_better: bool = True) -> list[tuple[str, Summary]]:
        """The variants of ``sensor`` with a value of ``metric``, best first (NaN last)."""
        out = [(v, s) for (se, v, m), s in self.summaries.items() if se == sensor and m == metric]
        sign = -1.0 if higher_is_better else 1.0
        return sorted(out, key=lambda vs: sign * vs[1].mean if math.isfinite(vs[1].mean) else math.inf)


def _mean(xs: Sequence[float]) -> float:
    a = np.array([x for x in xs if math.isfinite(x)], dtype=np.float64)
    return float(a.mean()) if a.size else math.nan


def _per_voxel(r: RunRecord, get: Callable[[ReadingsPerVoxel], float]) -> float:
    counted = r.noisy.readings_per_voxel
    return get(counted) if counted is not None else math.nan


def _few_readings(results: Results) -> str:
    """How few readings decide a voxel, measured on the Bayesian sonar maps, as a clause (or nothing)."""
    rs = [r for r in results.records if r.variant == "bayes" and r.sensor == "sonar"]
    med = _mean([_per_voxel(r, lambda v: v.median) for r in rs])
    once = _mean([_per_voxel(r, lambda v: v.read_once_share) for r in rs])
    if not (math.isfinite(med) and math.isfinite(once)):
        return ""
    return (
        f" A scan corrects few of them: a voxel of the Bayesian sonar maps rests on a median of {med:.0f} "
        f"reading{'' if round(med) == 1 else 's'}, {100 * once:.0f} % of them on a single one, whose value decides it."
    )


def _joined(parts: Sequence[str | None]) -> str:
    return "; ".join(p for p in parts if p)


def _on(sensor: str, text: str | None) -> str | None:
    """``sonar: text`` (None stays None)."""
    return None if text is None else f"{sensor}: {text}"


def _how_to_read(results: Results, config: ExperimentConfig) -> str:
    ops = sorted({r.threshold_operator for r in results.records})
    n = len({(r.arena_seed, r.seed) for r in results.records})
    t = thresholds_text(results.records)
    text = (
        f"How to read the numbers. Occupied means P > {t} (threshold operator '{', '.join(ops) or f'P > {t}'}'); "
        "free P <= the same threshold; unknown, not in the map. "
        f"Every figure is over {draws_text(results)}: a draw's value of a metric is its mean over the "
        f"{len(config.positions)} positions, because the positions (cells) of one "
        "arena share its walls and debris and are not independent samples; no interval is taken over them. A value "
        "reads 'mean [lo, hi]', the mean over the draws and its 95 % percentile bootstrap interval over the draws. "
        "Every 'A beats B' is a paired comparison, draw against draw: 'A beats B in k of n draws, difference d "
        "[lo, hi]', d being A's advantage (A − B for a score, B − A for an error such as mean |ΔP|), and it is "
        "claimed only when the interval lies above zero."
    )
    if n < 5:
        text += (
            f" With {n} draw{'' if n == 1 else 's'} an interval spans little more than the draws seen: read it as "
            "their spread, not as a 95 % guarantee (the full run has more)."
        )
    return text


def _sensor_text(f: Facts, sensor: str) -> str | None:
    ranked = f.variants(sensor, "f1")
    if not ranked:
        return None
    listing = ", ".join(f"{v} {interval(s)}" for v, s in ranked)
    best = f.variants(sensor, "f1_best")
    text = f"{sensor}, against the true geometry: F1 at P > 0.5 (best first) {listing}."
    if best:
        v, s = best[0]
        text += (
            f" At each map's own best threshold the best is {v} ({interval(s)}); at the threshold that was best on "
            f"the other positions, {f.ci(sensor, v, 'f1_heldout_threshold')}."
        )
    claims = _joined([f.claim(sensor, "f1", a, b) for a, b in
                      (("bayes", "dumb"), ("logodds", "dumb"), ("logodds_bounded", "dumb"))])  # fmt: skip
    return text + (f" Paired: {claims}." if claims else "")


def _thesis_text(results: Results, config: ExperimentConfig, f: Facts) -> str | None:
    sensors = [s for s in config.sensors if (s, "abs_error_mean", "bayes", "dumb") in f.comparisons]
    if not sensors:
        return None
    comps = [f.comparisons[(s, "abs_error_mean", "bayes", "dumb")] for s in sensors]
    held = sum(1 for c in comps if c.holds and c.n >= 2)
    text = (
        "The thesis's conclusion, by its own statistic (mean |ΔP| between a test map and its ideal-sensor "
        "reference, lower is closer): "
        + _joined([f"{s}: {claim(c)}" for s, c in zip(sensors, comps, strict=True)])
        + f". So by that statistic Bayes is better than dumb for {held} of {len(sensors)} sensor set-ups"
        + (", as the thesis concluded." if held == len(sensors) else ".")
    )
    dmb = results.dumb_minus_bayes
    if dmb:
        closer = sum(1 for r in dmb if r.abs_error_mean > 0)
        text += (
            f" Position by position (the dumb minus Bayesian table, pooled over the draws) the Bayesian map is the "
            f"closer in {closer} of {len(dmb)} position × sensor cells; the cells share their arena and are not "
            "independent, so that count adds nothing to the paired comparisons."
        )
    curves = [f.curves[s] for s in config.sensors if s in f.curves]
    if curves:
        text += (
            f" The conclusion rests on the prior P₋₁, which the thesis sets to max_occupied without giving its value "
            f"({config.fusion.bayes_prior:g} is ours, Murphy's max_occupied). Against the prior (the figure below, "
            "pooled over every draw and position, weighted by common voxels: a curve, not a paired claim): "
            + "; ".join(prior_sentence(c) for c in curves)
            + "."
        )
    truth = _joined([_on(s, f.claim(s, "f1", "bayes", "dumb")) for s in sensors])
    if truth:
        text += (
            " A small |ΔP| says the noise changed the map little, not that the map is right: against the true "
            f"geometry, {truth}."
        )
    return text


def _sensor_model_text(results: Results, config: ExperimentConfig, f: Facts) -> str | None:
    if "sonar" not in config.sensors and "both" not in config.sensors:
        return None
    spec, mocc = config.sonar, config.map.max_occupied
    R = spec.max_range_m
    quoted = [r for r in QUOTED_RANGES_M if r < R]
    shares = cone_shares(spec, quoted, max_occupied=mocc)
    crossing = mean_crossing_m(spec, max_occupied=mocc)
    at = ", ".join(f"{100 * s:.0f} % at {r:g} m" for r, s in zip(quoted, shares.free_marked_occupied, strict=True))
    hit = ", ".join(f"{100 * s:.0f} %" for s in shares.hit_left_free)
    sensor = "sonar" if "sonar" in config.sensors else "both"
    gap = f.comparisons.get((sensor, "f1", "bayes", "dumb"))
    lead = (
        f"Sensor model: why dumb beats the probabilistic {sensor} maps against the true geometry."
        if gap is not None and gap.n >= 2 and gap.hi < 0
        else "Sensor model: where Murphy's formulas invert."
    )
    text = (
        lead + " Murphy's Region II, "
        "P_occ = 1 − ((R − r)/R + (β − α)/β)/2, exceeds 0.5 wherever (β − α)/β < r/R; (β − α)/β averages 1/3 over "
        f"a cone's cross-section, so on average beyond r = R/3 = {R / 3:.2f} m (R = {R:g} m"
        + (f"; from the model: {crossing:.2f} m" if crossing is not None else "")
        + "). A reading that saw through a voxel marks it occupied for a share 1 − (1 − r/R)² of a cone's free "
        f"voxels: {at}. The hit shell mirrors it: Region I's m · max_occupied leaves {hit} of it at or below 0.5 "
        "at those ranges."
        + _few_readings(results)
        + " Dumb reads Region II as 0 and Region I as 1, and the bounded form keeps each region on its own side of "
        "0.5, so neither inverts."
    )
    pooled = {v: p for v in _MURPHY + _UNINVERTED if (p := pool_ranges(results.records, sensor, v)) is not None}
    if pooled and min(p.bin_m for p in pooled.values()) <= R / 3:
        split = []
        for v, p in pooled.items():
            edge, near, far = near_far_precision(p, R / 3)
            split.append(f"{v} {near:.2f} → {far:.2f}")
        k, m = bins_below([pooled[v] for v in _MURPHY if v in pooled], [pooled[v] for v in _UNINVERTED if v in pooled])
        text += (
            f" By range (the figure below, pooled over every run), {sensor} precision below {edge:g} m and from it: "
            + ", ".join(split)
            + "."
            + (
                f" The Murphy-model maps ({', '.join(v for v in _MURPHY if v in pooled)}) are below both dumb and "
                f"the bounded model in {k} of the {m} range bins that hold enough voxels to tell."
                if m
                else ""
            )
        )
    closes = _joined(
        [_on(s, f.claim(s, "f1", "logodds_bounded", b)) for s in ("sonar", "both") for b in ("logodds", "dumb")]
    )
    if closes:
        text += f" With the bounded form instead, the same evidence kept on its own side of 0.5: {closes}."
    return text


def _prior_text(config: ExperimentConfig, f: Facts) -> str | None:
    sensors = [s for s in config.sensors if (s, "bayes_prior0.5", "f1") in f.summaries and (s, "bayes", "f1") in
               f.summaries]  # fmt: skip
    if not sensors:
        return None
    prior = config.fusion.bayes_prior
    shift = prior_shift(prior)
    equivalent = 1.0 / (1.0 + math.exp(shift))
    per = "; ".join(
        f"{s}: F1 at P > 0.5 bayes {f.ci(s, 'bayes', 'f1')} against bayes_prior0.5 {f.ci(s, 'bayes_prior0.5', 'f1')}, "
        f"at the best threshold {f.ci(s, 'bayes', 'f1_best')} against {f.ci(s, 'bayes_prior0.5', 'f1_best')} "
        f"(dumb {f.ci(s, 'dumb', 'f1')})"
        for s in sensors
    )
    gaps = [
        abs(f.summaries[(s, "bayes", "f1_best")].mean - f.summaries[(s, "bayes_prior0.5", "f1_best")].mean)
        for s in sensors
        if (s, "bayes", "f1_best") in f.summaries and (s, "bayes_prior0.5", "f1_best") in f.summaries
    ]
    agree = (
        f" At the fixed threshold the prior moves the line; at each map's best threshold the two differ by at most "
        f"{max(gaps):.3f} in F1 (what the threshold grid and the store's clamp leave)."
        if gaps
        else ""
    )
    return (
        f"The prior, only a shift of the threshold: formula 4 in log-odds adds logit(P₋₁) once to every voxel, so "
        f"prior {prior:g} is prior 0.5 plus logit({prior:g}) = {shift:.3f} (but where a voxel hit the store's "
        f"clamp): 'P > 0.5' with prior {prior:g} is 'P > {equivalent:.3f}' with prior 0.5, and both priors rank "
        f"the voxels alike.{agree} {per}. Whatever gap to dumb remains at the best threshold is therefore not the "
        "prior's: the prior cannot explain it."
    )


def _ir_text(config: ExperimentConfig, f: Facts) -> str | None:
    sensors = [s for s in config.sensors if (s, "f1", "bayes", "bayes_ir_literal") in f.comparisons]
    if not sensors:
        return None
    mocc = config.map.max_occupied
    ours = line_values(config.ir, [1.0], max_occupied=mocc, angular_term=True)
    lit = line_values(config.ir, [1.0], max_occupied=mocc, angular_term=False)
    claims = _joined([_on(s, f.claim(s, m, "bayes", "bayes_ir_literal")) for s in sensors for m in ("f1", "pr_auc")])
    return (
        "The IR's angular term: we take a line's (β − α)/β as 1 (the ray is the axis of a cone, α = 0); the "
        "thesis's words (3.4.2) set it to 0 for the IR. Then Region II gives P_occ = 0.5 + r/2R, above 0.5 "
        "everywhere, and Region I ((R − r)/R)/2 · max_occupied, below 0.5 everywhere (at 1 m: "
        f"{lit.free[0]:.3f} and {lit.hit[0]:.3f}; ours {ours.free[0]:.3f} and {ours.hit[0]:.3f}): the literal "
        "model calls what the ray passed occupied and what it hit free. It runs beside ours as "
        f"bayes_ir_literal: {claims}."
    )


def unknown_text(results: Results, config: ExperimentConfig) -> str | None:
    """How much of the held-out voxels the test maps do not know, per sensor (the range over variants of the
    mean over runs), and why: whether the raster's step lets a mapped stop's cone reach a held-out stop's rays."""
    shares = []
    for s in config.sensors:
        by_variant: dict[str, list[float]] = {}
        for r in results.records:
            if r.sensor == s and r.noisy.heldout.voxels:
                by_variant.setdefault(r.variant, []).append(r.noisy.heldout.unknown)
        if by_variant:
            means = [float(np.mean(v)) for v in by_variant.values()]
            lo, hi = min(means), max(means)
            shares.append(f"{s} {lo:.0%}" + (f" to {hi:.0%}" if round(hi, 2) != round(lo, 2) else ""))
    if not shares:
        return None
    step = math.degrees(config.scan.step_rad)
    beam = math.degrees(2 * config.sonar.half_angle_rad)
    why = (
        f"the raster's step, {step:.1f}°, is wider than the sonar's beam, {beam:.1f}°, so the cones of the mapped "
        "stops do not reach the rays of a held-out stop beyond the first centimetres: the share is the raster's, "
        "not the maps' fault, and the false-free rate rests on the few voxels the maps do know"
        if step > beam
        else f"the raster's step, {step:.1f}°, is within the sonar's beam, {beam:.1f}°, so the mapped stops' cones "
        "cover the held-out stops' rays; the IR's single rays, one step apart, do not"
    )
    return (
        "Of the held-out voxels the test maps do not know (hold no value for) on average "
        + ", ".join(shares)
        + f": {why}."
    )


def _heldout_text(results: Results, config: ExperimentConfig, f: Facts) -> str | None:
    parts = []
    for s in config.sensors:
        ranked = f.variants(s, "false_free_rate", higher_is_better=False)
        if ranked:
            parts.append(f"{s}: " + ", ".join(f"{v} {interval(x)}" for v, x in ranked))
    if not parts:
        return None
    unknown = unknown_text(results, config)
    return (
        f"Held-out beams: every {config.evaluation.heldout_every}th PTZ stop is left out of the maps, and along "
        "its ideal rays the voxels before the hit are truly free and the hit truly occupied. The false-free rate, "
        "the share of those truly occupied voxels that a map calls free (the error that drives a robot into a "
        "wall), lowest first: " + "; ".join(parts) + "." + (f" {unknown}" if unknown else "")
    )


def conclusions(results: Results, config: ExperimentConfig) -> list[str]:
    """The conclusion's paragraphs, worded from the numbers of ``results``: how to read them, each sensor against
    the true geometry, the thesis's conclusion and its prior, the sensor model's inversion, the prior as a
    threshold shift, the IR's angular term, the held-out beams (each left out when its numbers are missing)."""
    f = Facts.of(results)
    parts = [
        _how_to_read(results, config),
        *(_sensor_text(f, s) for s in config.sensors),
        _thesis_text(results, config, f),
        _sensor_model_text(results, config, f),
        _prior_text(config, f),
        _ir_text(config, f),
        _heldout_text(results, config, f),
    ]
    return [p for p in parts if p]
