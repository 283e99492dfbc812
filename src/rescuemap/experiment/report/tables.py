"""The report's tables, each added to a :class:`~rescuemap.experiment.report.document.Document` with the
paragraph that says what it holds: the summary over the draws, the provenance of what was run, the sensor
model at a few ranges, the thesis's statistics, the true geometry, the counts."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import WEIGHTED_MEAN_FORMULA, ReadingsPerVoxel, weighted_mean
from rescuemap.experiment.records import Results, RunRecord
from rescuemap.experiment.report.conclusions import Facts, draws_text, thresholds_text
from rescuemap.experiment.report.document import Document
from rescuemap.experiment.report.inversion import cone_shares, line_values
from rescuemap.mapping.fusion import Bayes, LogOdds

__all__ = [
    "counts_table",
    "first_draw",
    "model_table",
    "provenance_table",
    "summary_tables",
    "thesis_tables",
    "truth_table",
]


def _f(v: Any, digits: int = 4) -> str:
    if isinstance(v, int | np.integer):
        return f"{int(v):,}"
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{float(v):.{digits}f}"


def first_draw(results: Results) -> list[RunRecord]:
    """The runs of the first draw (the configured arena seed, noise seed 0): those whose test maps are kept."""
    return [r for r in results.records if r.seed == 0 and r.arena_seed == results.config.arena_seed]


def _pairs(results: Results, config: ExperimentConfig) -> list[tuple[str, str]]:
    """(sensor, variant) in the report's order: the configured sensors, the variants as they were run."""
    variants = list(dict.fromkeys(r.variant for r in results.records))
    have = {(r.sensor, r.variant) for r in results.records}
    return [(s, v) for s in config.sensors for v in variants if (s, v) in have]


def summary_tables(results: Results, config: ExperimentConfig, doc: Document) -> None:
    """Every metric per sensor and variant as mean [lo, hi] over the draws (from ``results.summaries``)."""
    f = Facts.of(results)
    t = thresholds_text(results.records)
    pairs = _pairs(results, config)
    doc.p(
        f"Each value: the mean over {draws_text(results)} and its 95 % bootstrap interval over them, a draw's "
        f"value being the mean over the positions. Occupied means P > {t}. Precision: occupied voxels within "
        f"{config.evaluation.tolerance_voxels} voxel of a true surface; completeness: the position's visible-surface "
        "mask (the true surface the ideal rays of the mapped stops hit, every stop but the held-out ones: the "
        "same for every map) with an occupied "
        "voxel that near; F1 of the two; recall seen: the old recall over the surface voxels the map holds "
        "(near 1 for every map: it cannot tell a good map from a few correct voxels); PR AUC: the area under "
        "precision against completeness over every threshold; best F1: at the map's own best threshold "
        "(the threshold: median and range over the runs, each the lowest threshold that reaches the best F1 where "
        "several tie, as dumb's few distinct values do); held-out F1: at the threshold best on the other "
        "positions."
    )

    def best_threshold(s: str, v: str) -> str:
        ts = np.array([r.noisy.truth.threshold_best for r in results.records if r.sensor == s and r.variant == v])
        ts = ts[np.isfinite(ts)]
        if not ts.size:
            return "–"
        return f"{np.median(ts):.3f} ({ts.min():.3f}–{ts.max():.3f})"

    truth = ("f1", "precision", "completeness", "recall_seen", "pr_auc", "f1_best")
    doc.table(
        ["sensor", "variant", "F1", "precision", "completeness", "recall seen", "PR AUC", "best F1",
         "best threshold", "held-out F1"],
        [[s, v, *(f.ci(s, v, m) for m in truth), best_threshold(s, v), f.ci(s, v, "f1_heldout_threshold")]
         for s, v in pairs],
    )  # fmt: skip
    doc.p(
        "Against each sensor's own mask (the true surface voxels that sensor's ideal readings' first echoes could "
        "have come from: the sonar bundle's hits near its nearest one, the IR's one ray a stop; for the fused "
        "maps, the mask above), what a "
        "per-sensor target is judged on: the IR's one ray a stop sees a fraction of the surface the sonar's "
        "bundle sees, so against the mask of both its completeness, and F1, are bounded by that fraction. An "
        "occupied voxel is right within the tolerance of its own sensor's mask (a voxel on a surface only the "
        "other sensor's rays hit earns nothing); the same threshold."
    )

    def figures(titles: Sequence[str], metrics: Sequence[str]) -> None:
        """A table of each (sensor, variant) pair's mean and interval of ``metrics``, headed by ``titles``."""
        doc.table(["sensor", "variant", *titles], [[s, v, *(f.ci(s, v, m) for m in metrics)] for s, v in pairs])

    figures(["F1 own", "precision own", "completeness own", "PR AUC own"],
            ["f1_own", "precision_own", "completeness_own", "pr_auc_own"])  # fmt: skip
    doc.p(
        "The held-out beams and the maps against their references: false-free rate, the share of the held-out "
        "rays' truly occupied voxels that the map calls free, P at most 0.5 (lower is better); held-out correct, the "
        "share of the judged voxels the map gets right (the rest wrong, not in the map, or between free and its "
        "occupied threshold); mean |ΔP|, the thesis's "
        "statistic against the ideal-sensor reference; KL to the reference, the mean KL divergence "
        "D(P_ref || P_test) over the common voxels, in nats (as OctoMap's compare_octrees)."
    )
    figures(["false-free rate", "held-out correct", "mean |ΔP| (thesis)", "KL to reference"],
            ["false_free_rate", "heldout_correct", "abs_error_mean", "kl_to_reference"])  # fmt: skip


def _by_variant(records: Sequence[RunRecord], get: Callable[[RunRecord], Any]) -> str:
    """``1 (bayes_ir_literal: 0)``: a property's most common value over the runs and the variants that differ."""
    values: dict[str, Any] = {}
    for r in records:
        values.setdefault(r.variant, get(r))
    if not values:
        return "–"
    counts: dict[Any, int] = {}
    for v in values.values():
        counts[v] = counts.get(v, 0) + 1
    common = max(counts, key=lambda k: counts[k])
    rest = ", ".join(f"{k}: {v}" for k, v in values.items() if v != common)
    return f"{common}" + (f" ({rest})" if rest else "")


def provenance_table(results: Results, config: ExperimentConfig, doc: Document) -> None:
    """What was run and where it departs from the thesis, read from the records themselves."""
    rs = results.records
    bayes = [r for r in rs if isinstance(r.fusion, Bayes)]
    logodds = [r for r in rs if isinstance(r.fusion, LogOdds)]
    ir = [r for r in rs if r.sensor != "sonar"]
    draws = sorted({(r.arena_seed, r.seed) for r in rs})
    extra = [r for r in rs if r.variant != r.method]
    rows = [
        ["sensor model", _by_variant(rs, lambda r: r.sensor_model), "Murphy's three regions (3.4.2)",
         "the thesis's; the bounded form is ours (logodds_bounded)"],
        ["IR angular term (β − α)/β of a line", _by_variant(ir, lambda r: r.ir_angular_term),
         "0 (3.4.2, literally)", "ours: the ray as a cone's axis (α = 0); the thesis's 0 runs as bayes_ir_literal"],
        ["reference maps", _by_variant(rs, lambda r: r.reference_error_model),
         "the maps of the same scan from ideal sensors (4)", "ours: how 'ideal' is read"],
        ["threshold operator", _by_variant(rs, lambda r: r.threshold_operator) + "; free P <= threshold; unknown "
         "not in the map", "–", "ours, the same in every metric"],
        ["Bayes prior P₋₁", _by_variant(bayes, lambda r: f"{r.fusion.prior:g}" if isinstance(r.fusion, Bayes) else "–"),
         "max_occupied (its value is lost)", "0.98 is ours (Murphy's max_occupied); bayes_prior0.5 and the "
         "figure of the statistic against the prior show what it does"],
        ["max_occupied (Region I cap)", f"{config.map.max_occupied:g}", "lost", "ours (Murphy's)"],
        ["log-odds", _by_variant(logodds, lambda r: f"prior {r.fusion.prior:g}, clamp [{r.fusion.clamp_min:g}, "
                                 f"{r.fusion.clamp_max:g}]" if isinstance(r.fusion, LogOdds) else "–"),
         "not in the thesis", "ours, OctoMap's defaults"],
        ["noise", f"{config.noise.kind} within ± {config.noise.error_scale:g} E(d)", "E(d) of Table 10",
         "ours: the draw of the noise"],
        ["draws", f"{len(draws)}: arena seeds {sorted({a for a, _ in draws})} × noise seeds "
         f"{sorted({s for _, s in draws})}", "–", "ours: every interval is over them"],
        *([["extra variants' draws", f"noise seeds {sorted({r.seed for r in extra})} only", "–",
            "ours: the full run's time budget; their comparisons are over the draws both sides have"]]
          if extra and {r.seed for r in extra} != {s for _, s in draws} else []),
        ["held-out stops", f"every {config.evaluation.heldout_every}th PTZ stop, left out of every map", "–",
         "ours, as OctoMap's eval_octree_accuracy"],
        ["match tolerance", f"{config.evaluation.tolerance_voxels} voxel ({config.map.resolution_m:g} m voxels)",
         "–", "ours"],
        ["precision and completeness", "an occupied voxel is right within the tolerance of the visible-surface "
         "mask (the true surface the ideal readings' first echoes at the mapped stops could have come from: a "
         "surface the robot could see; beyond a reading's echo is its Region III); a mask "
         "voxel is covered within the tolerance of an occupied voxel", "–",
         "ours: a voxel on a surface no ray reached earns nothing (a map filling the box cannot score)"],
        ["the own metrics (*_own)", "the same against the own mask of the map's sensor (the surface its "
         "first echoes alone could have come from; a fused map: the mask of both), precision too", "–",
         "ours (issue 15's per-sensor targets)"],
        ["range of a voxel (figures by range)", "from the sensor that observed it, at the stop whose beam axis "
         "points nearest to it (PTZ chain); a fused map: the nearer of the two sensors", "–", "ours"],
    ]  # fmt: skip
    doc.table(["what", "this run", "the thesis", "whose"], rows)


def model_table(config: ExperimentConfig, doc: Document) -> None:
    """The thesis's model at a few ranges, evaluated with the mapping core's own formula."""
    mocc, R = config.map.max_occupied, config.sonar.max_range_m
    ranges = [r for r in (0.5, 1.0, R / 3, 2.0, 3.0, 4.0) if r < R]
    cone = cone_shares(config.sonar, ranges, max_occupied=mocc)
    ours = line_values(config.ir, ranges, max_occupied=mocc, angular_term=True)
    lit = line_values(config.ir, ranges, max_occupied=mocc, angular_term=False)
    doc.p(
        "The thesis's model at a few ranges, computed with the mapping core's own formula (rescuemap.mapping."
        "sensor_model.occupancy): for the sonar's cone, the share of its voxels at that range that a reading which "
        "saw through them marks occupied (Region II, P > 0.5; 1 − (1 − r/R)²) and the share of its hit shell "
        "left at or below 0.5 (Region I); for the IR's ray, P_occ of a voxel it passed and of the one it hit, with "
        "our angular term 1 and the thesis's literal 0."
    )
    doc.table(
        ["range (m)", "sonar: free voxels marked occupied", "sonar: hit shell left free", "IR ours: passed",
         "IR ours: hit", "IR literal: passed", "IR literal: hit"],
        [[f"{r:.2f}" + (" (R/3)" if abs(r - R / 3) < 1e-9 else ""), f"{100 * a:.0f} %", f"{100 * b:.0f} %",
          _f(c, 3), _f(d, 3), _f(e, 3), _f(g, 3)]
         for r, a, b, c, d, e, g in zip(ranges, cone.free_marked_occupied, cone.hit_left_free, ours.free, ours.hit,
                                        lit.free, lit.hit, strict=True)],
    )  # fmt: skip


def thesis_tables(results: Results, config: ExperimentConfig, doc: Document) -> None:
    """The thesis's tables: mean and std of |ΔP| per position, dumb minus Bayesian, the weighted means."""
    doc.p(
        "Over the voxels present in both the test map and its reference, the absolute difference of P(occupied): "
        "its mean and standard deviation (the thesis's statistics), per position, sensor and method, pooled over "
        "the draws (each map weighted by its common voxels, as below)."
    )
    for p in config.positions:
        rows = []
        for s in config.sensors:
            for m in config.fusion.methods:
                rs = [x for x in results.runs if x.position == p and x.sensor == s and x.method == m]
                if rs:
                    mean, std, common = weighted_mean([x.thesis for x in rs])
                    rows.append([s, m, _f(mean), _f(std), _f(common)])
        doc.h(4, f"Position {p}")
        doc.table(["sensor", "method", "mean |ΔP|", "std |ΔP|", "common voxels"], rows)
    doc.h(4, "Dumb minus Bayesian")
    doc.p(
        "Positive: the Bayesian map lies closer to its reference than the dumb one. Pooled over the draws; the "
        "cells of one arena are not independent (the paired comparisons over the draws are in the conclusion)."
    )
    doc.table(
        ["position", "sensor", "Δ mean", "Δ std", "Δ F1 (true geometry)"],
        [
            [r.position, r.sensor, _f(r.abs_error_mean), _f(r.abs_error_std), _f(r.f1, 3)]
            for r in results.dumb_minus_bayes
        ],
    )
    doc.h(4, "Weighted over the positions")
    doc.p(f"Our weighted mean (the thesis's formula (5) is lost), over positions and draws: {WEIGHTED_MEAN_FORMULA}.")
    doc.table(
        ["sensor", "variant", "mean_w |ΔP|", "std_w |ΔP|", "common voxels"],
        [[w.sensor, w.variant, _f(w.mean), _f(w.std), _f(w.common_voxels)] for w in results.weighted],
    )


def truth_table(results: Results, doc: Document) -> None:
    """Every map of the first draw against the true geometry."""
    doc.p(
        f"Occupied means P > {thresholds_text(results.records)}. Precision, completeness, recall seen and F1 as "
        "in the summary; distances "
        "centre to centre in metres (map→truth: each occupied voxel to the nearest true surface voxel; "
        "truth→map: each mask voxel to the nearest occupied one); chamfer = mean of the two mean distances. "
        "'ref F1' is the reference (ideal-sensor) map's F1. One draw only (arena seed "
        f"{results.config.arena_seed}, noise seed 0), the maps pictured below: the intervals over the draws are "
        "in the summary."
    )
    rows = [
        [
            r.position, r.sensor, r.variant, _f(t.precision, 3), _f(t.completeness, 3), _f(t.recall_seen, 3),
            _f(t.f1, 3), _f(r.reference.truth.f1, 3), _f(t.map_to_truth_mean_m, 3), _f(t.map_to_truth_p95_m, 3),
            _f(t.truth_to_map_mean_m, 3), _f(t.truth_to_map_p95_m, 3), _f(t.chamfer_mean_m, 3),
        ]
        for r in first_draw(results)
        for t in (r.noisy.truth,)
    ]  # fmt: skip
    doc.table(
        ["pos", "sensor", "variant", "precision", "completeness", "recall seen", "F1", "ref F1", "map→truth mean",
         "map→truth p95", "truth→map mean", "truth→map p95", "chamfer"],
        rows,
    )  # fmt: skip


def _per_voxel(r: RunRecord, get: Callable[[ReadingsPerVoxel], float]) -> float:
    counted = r.noisy.readings_per_voxel
    return get(counted) if counted is not None else math.nan


def counts_table(results: Results, doc: Document) -> None:
    """What the maps of the first draw hold, and how many readings their voxels rest on."""
    rows = [
        [
            r.position, r.sensor, r.variant, _f(c.readings), _f(c.voxels), _f(r.noisy.truth.occupied),
            _f(_per_voxel(r, lambda v: v.median), 0), _f(100 * _per_voxel(r, lambda v: v.read_once_share), 0),
            _f(_per_voxel(r, lambda v: v.occupied_median), 0),
            f"{c.memory_bytes / 2**20:.1f}", _f(c.bytes_per_voxel, 1), _f(r.noisy.seconds, 2),
        ]
        for r in first_draw(results)
        for c in (r.noisy.counts,)
    ]  # fmt: skip
    doc.p(
        "Readings per voxel: how many readings touched each voxel of the test map (median over all its voxels, "
        "the share that one reading touched, and the median over its occupied voxels), counted from the same "
        "readings. One draw (noise seed 0)."
    )
    doc.table(
        ["pos", "sensor", "variant", "readings", "voxels", "occupied", "readings/voxel", "read once %",
         "readings/occupied voxel", "MiB", "B/voxel", "build s"],
        rows,
    )  # fmt: skip


def scans_table(results: Results, doc: Document) -> None:
    """The scans: stops, readings with no return, simulated settling."""
    if results.scans:
        doc.table(
            ["arena seed", "position", "PTZ stops", "sonar no-return", "IR no-return", "simulated settling s"],
            [
                [_f(s.arena_seed), s.position, _f(s.stops), _f(s.sonar_no_return), _f(s.ir_no_return),
                 _f(s.settle_simulated_s, 1)]
                for s in results.scans
            ],
        )  # fmt: skip
