"""A sweep's report: ``sweep.md`` and ``sweep.html`` with PNG figures, from what ``sweep.json`` holds.

What it shows, every number from the records (:mod:`.stats` for the intervals and the pairing):

* the thesis's claims tested over the whole sweep (:data:`CLAIMS`), and this project's own, each with its
  paired comparison and a verdict;
* each metric against the noise scale, one line per method and one panel per sensor, with 95 % bootstrap bands;
* per arena, each method's metrics with their intervals;
* paired comparisons one factor at a time (two methods that differ in the fusion only, or in the sensor model
  only): "A beats B in k of n scenes, difference d [lo, hi]".

The metrics are read from the records: those of :data:`~rescuemap.experiment.sweep.evaluation.BETTER` that the
records hold, in its order, so a metric the evaluation gains shows up here once its direction is named there.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from rescuemap.atomic import write_atomic, write_text_atomic
from rescuemap.experiment.report.document import Document
from rescuemap.experiment.sweep.config import FusionSpec, SweepConfig, sweep_toml
from rescuemap.experiment.sweep.evaluation import BETTER
from rescuemap.experiment.sweep.plan import method_name, methods
from rescuemap.experiment.sweep.records import SweepRecord, SweepResults
from rescuemap.experiment.sweep.stats import MIN_SCENES, Comparison, compare, summarize

__all__ = ["CLAIMS", "Claim", "headline_metrics", "write_sweep_report"]

#: The thesis's statistic: the claims' own test of its conclusion.
THESIS_STATISTIC = "abs_error_mean"


@dataclass(frozen=True)
class Claim:
    """A claim that method ``a`` (a fusion and a sensor model) beats method ``b``, made by ``source``, tested on
    ``metrics`` (None: every headline metric but the thesis's statistic) for ``sensors`` (None: every one)."""

    statement: str
    source: str
    a: tuple[FusionSpec, str]
    b: tuple[FusionSpec, str]
    metrics: tuple[str, ...] | None = None
    sensors: tuple[str, ...] | None = None

    @staticmethod
    def method(side: tuple[FusionSpec, str]) -> str:
        return method_name(*side)


_BAYES, _DUMB = (FusionSpec("bayes"), "murphy"), (FusionSpec("dumb"), "murphy")
#: The claims the report tests: the thesis's conclusion, by its own statistic and against the true geometry,
#: and this project's finding about the sensor model (README, "A finding").
CLAIMS = (
    Claim(
        "The Bayesian method (prior 0.98) beats the dumb one by the thesis's statistic, the mean |ΔP| between a "
        "noisy map and its ideal-sensor reference",
        "the thesis (chapter 4)",
        _BAYES,
        _DUMB,
        (THESIS_STATISTIC,),
    ),
    Claim(
        "The Bayesian method's maps are better than the dumb method's, judged against the arena's true geometry",
        "the thesis's conclusion",
        _BAYES,
        _DUMB,
    ),
    Claim(
        "The bounded sensor model gives better sonar maps than the book's, with log-odds fusion",
        "this project (README)",
        (FusionSpec("logodds"), "bounded"),
        (FusionSpec("logodds"), "murphy"),
        sensors=("sonar", "both"),
    ),
)


def headline_metrics(results: SweepResults) -> list[str]:
    """The metrics the report shows: those with a direction that the records hold, in :data:`BETTER`'s order."""
    held = set(results.metrics)
    return [m for m in BETTER if m in held]


def _methods(config: SweepConfig) -> list[str]:
    return [method_name(f, m) for f, m in methods(config)]


class _Index:
    """The records grouped by the keys the report asks for."""

    def __init__(self, records: Sequence[SweepRecord]) -> None:
        self.records = records
        self.by: defaultdict[tuple[Any, ...], list[SweepRecord]] = defaultdict(list)
        for r in records:
            v, t = r.task.variant, r.task
            self.by[("cell", v.sensor, v.method, t.draw.noise_scale, v.resolution_m)].append(r)
            self.by[("arena", t.scene.arena, v.sensor, v.method)].append(r)

    def get(self, *key: Any) -> list[SweepRecord]:
        return self.by.get(key, [])


def _save(fig: Any, path: Path) -> Path:
    # Through a file object: the temporary then needs no extension and has no name until it is renamed.
    write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=90, bbox_inches="tight"))
    plt.close(fig)
    return path


def _noise_figure(
    path: Path, index: _Index, config: SweepConfig, metric: str, resolution_m: float, methods: list[str]
) -> Path:
    """``metric`` against the noise scale: one panel per sensor, one line per method with its 95 % band."""
    sensors = config.sensors
    fig, axes = plt.subplots(1, len(sensors), figsize=(4.4 * len(sensors), 3.6), squeeze=False, sharey=True)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        for i, method in enumerate(methods):
            points = [
                (x, summarize(index.get("cell", sensor, method, x, resolution_m), metric)) for x in config.noise_scales
            ]
            points = [(x, iv) for x, iv in points if iv.n]
            if not points:
                continue
            xs = [x for x, _ in points]
            colour = f"C{i % 10}"
            ax.plot(xs, [iv.mean for _, iv in points], marker="o", ms=3, lw=1.4, color=colour, label=method)
            ax.fill_between(xs, [iv.lo for _, iv in points], [iv.hi for _, iv in points], color=colour, alpha=0.15)
        ax.set_title(sensor)
        ax.set_xlabel("noise scale (× the error curve)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"{metric} ({BETTER[metric]} is better)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.suptitle(f"{metric} at {resolution_m} m: mean over scenes, 95 % bootstrap band", fontsize=10)
    fig.tight_layout()
    ncol = min(4, max(1, len(labels)))
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=ncol, fontsize=8, frameon=False)
    return _save(fig, path)


def _contrasts(config: SweepConfig) -> list[tuple[str, str, str]]:
    """Pairs of methods that differ in one factor only: (what differs, A, B)."""
    models, fusions = config.sensor_models, config.fusions
    out = [
        ("sensor model", method_name(f, m1), method_name(f, m2))
        for f in fusions
        for m1, m2 in itertools.combinations(models, 2)
    ]
    out += [
        ("fusion", method_name(f1, m), method_name(f2, m))
        for m in models
        for f1, f2 in itertools.combinations(fusions, 2)
    ]
    return out


def _picker(method: str, sensor: str) -> Any:
    return lambda r: r.task.variant.method == method and r.task.variant.sensor == sensor


def _comparison(records: Sequence[SweepRecord], metric: str, a: str, b: str, sensor: str) -> Comparison | None:
    return compare(records, metric, BETTER[metric], _picker(a, sensor), _picker(b, sensor), (a, b))


def _claims(doc: Document, results: SweepResults, metrics: list[str]) -> None:
    doc.h(2, "The claims, tested over the whole sweep")
    doc.p(
        "Each claim is tested by a paired comparison for each sensor and metric: the two methods' records of the "
        "same scene, noise draw and resolution are paired, a scene's difference is the mean of its pairs', and "
        "the interval is a bootstrap over the scenes. A claim holds where the interval of the difference lies on "
        f"its side of zero; a verdict needs {MIN_SCENES} scenes at least."
    )
    methods = set(_methods(results.config))
    for n, claim in enumerate(CLAIMS, 1):
        a, b = Claim.method(claim.a), Claim.method(claim.b)
        doc.h(3, f"Claim {n}, by {claim.source}: {claim.statement}")
        wanted = claim.metrics or tuple(m for m in metrics if m != THESIS_STATISTIC)
        tested = [m for m in wanted if m in metrics]
        missing = [x for x in (a, b) if x not in methods]
        if missing or not tested:
            doc.p(f"Not tested: the sweep has no {', '.join(missing) or ', '.join(wanted)}.")
            continue
        rows, held = [], 0
        sensors = [s for s in results.config.sensors if claim.sensors is None or s in claim.sensors]
        for sensor in sensors:
            for metric in tested:
                c = _comparison(results.records, metric, a, b, sensor)
                verdict = _verdict(c, a) if c else "no paired records"
                held += verdict == "holds"
                rows.append([sensor, metric, c.sentence() if c else "–", verdict])
        doc.p(f"{a} against {b}: the claim holds in {held} of {len(rows)} tests (sensor × metric).")
        doc.table(["sensor", "metric", "over the sweep", "verdict"], rows)


def _verdict(c: Comparison, a: str) -> str:
    v = c.verdict
    if v == f"{a} better":
        return "holds"
    if v.endswith("better"):
        return "does not hold: the other is better"
    return v if v.startswith("too few") else f"undecided: {v}"


def _per_arena(doc: Document, index: _Index, config: SweepConfig, metrics: list[str]) -> None:
    doc.h(2, "Per arena")
    doc.p(
        "Each method's metrics in each arena, averaged over every noise draw and resolution of a scene, then "
        "over the arena's scenes: mean [95 % bootstrap interval over scenes]."
    )
    shown = metrics[:4]
    for arena in config.arenas:
        doc.h(3, arena)
        rows = []
        for sensor in config.sensors:
            for method in _methods(config):
                recs = index.get("arena", arena, sensor, method)
                if recs:
                    n = len({r.task.scene for r in recs})
                    rows.append([sensor, method, str(n), *(summarize(recs, m).text() for m in shown)])
        doc.table(["sensor", "method", "scenes", *shown], rows)


def _paired(doc: Document, results: SweepResults, metrics: list[str]) -> None:
    doc.h(2, "Paired comparisons, one factor at a time")
    chosen = list(dict.fromkeys([*metrics[:1], *(m for m in metrics if m == THESIS_STATISTIC)]))
    doc.p(
        "Two methods that differ in one factor only (the fusion, or the sensor model), on the same readings. "
        f"Shown for {' and '.join(chosen)}; every other metric is in sweep.json. 'A beats B in k of n scenes' "
        "counts the scenes whose mean difference favours A; d = A − B, mean over scenes [95 % interval]."
    )
    contrasts = _contrasts(results.config)
    for metric in chosen:
        doc.h(3, f"{metric} ({BETTER[metric]} is better)")
        rows = []
        for sensor in results.config.sensors:
            for factor, a, b in contrasts:
                c = _comparison(results.records, metric, a, b, sensor)
                if c is not None:
                    rows.append([sensor, factor, c.sentence(), c.verdict])
        doc.table(["sensor", "differs in", "over the sweep", "verdict"], rows)


def _overview(doc: Document, results: SweepResults, metrics: list[str]) -> None:
    c, n = results.config, len(results.records)
    scenes = len({r.task.scene for r in results.records})
    draws = len({r.task.draw for r in results.records})
    variants = len({r.task.variant for r in results.records})
    presets = f"; presets {', '.join(c.presets)}" if c.presets else ""
    doc.h(1, f"rescuemap sweep: {n:,} mapping runs")
    doc.p(
        f"{scenes} scenes ({', '.join(c.arenas)}; debris seeds {', '.join(map(str, c.arena_seeds))}; positions "
        f"{', '.join(c.positions)}) × {draws} noise draws (scales {', '.join(f'{x:g}' for x in c.noise_scales)} of "
        f"the error curve, seeds {', '.join(map(str, c.noise_seeds))}; scale 0 is the ideal readings, drawn once) "
        f"× {variants} variants (sensors {', '.join(c.sensors)}; {len(c.fusions)} fusions; sensor models "
        f"{', '.join(c.sensor_models)}{presets}; voxels of {', '.join(f'{r:g}' for r in c.resolutions_m)} m) = {n:,} "
        f"tasks, each a reference map from the ideal readings and a test map from the noisy ones, evaluated. "
        f"This run took {results.seconds:.0f} s on {results.workers} workers"
        + (", finishing an interrupted sweep." if results.resumed else ".")
    )
    doc.p(
        "How to read the numbers: the unit of evidence is the scene (an arena, its debris, a position), since "
        "the noise draws of one scene share its geometry. A figure is averaged over a scene's records first; "
        "intervals are 95 % percentile bootstraps over the scenes (4,000 resamples, seeded, as the experiment's "
        "report). Metrics and their directions: "
        + "; ".join(f"{m} ({BETTER[m]} is better)" for m in metrics)
        + ". Every record, with every metric, is in sweep.json."
    )


def write_sweep_report(out: str | Path, results: SweepResults) -> Path:
    """Write ``out/sweep.md``, ``out/sweep.html`` and ``out/figures/*.png``; returns the HTML's path."""
    out = Path(out)
    metrics = headline_metrics(results)
    index = _Index(results.records)
    doc = Document()
    _overview(doc, results, metrics)
    _claims(doc, results, metrics)
    doc.h(2, "Metrics against the noise")
    doc.p(
        "Each metric against the noise scale (0: ideal readings; 1: the sensors' error curve; 2: twice it, with "
        "the sensor model still assuming 1), one line per method, one panel per sensor; the band is the 95 % "
        "bootstrap interval over scenes."
    )
    methods = _methods(results.config)
    for metric in metrics:
        for res in results.config.resolutions_m:
            name = f"noise_{metric}_r{res:g}.png".replace("/", "_")
            _noise_figure(out / "figures" / name, index, results.config, metric, res, methods)
            doc.img(f"figures/{name}", f"{metric} against the noise scale at {res} m")
    _per_arena(doc, index, results.config, metrics)
    _paired(doc, results, metrics)
    doc.h(2, "Configuration")
    doc.pre(sweep_toml(results.config))
    write_text_atomic(out / "sweep.md", doc.markdown())
    html_path = out / "sweep.html"
    write_text_atomic(html_path, doc.html("rescuemap sweep"))
    return html_path
