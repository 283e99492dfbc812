"""The experiment's report: ``report.md`` and ``report.html`` from the results and the saved maps.

The document is built once as a list of blocks (headings, paragraphs, tables, images) and written in both
forms, so the two always say the same. Every number in the text comes from the results
(:class:`~rescuemap.experiment.records.Results`, what ``results.json`` holds); the conclusion is worded from
those numbers (which method wins where), not written in advance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rescuemap.atomic import write_text_atomic
from rescuemap.embedded.report import worst_case
from rescuemap.errors import MachineError
from rescuemap.experiment.config import PROVENANCE, ExperimentConfig
from rescuemap.experiment.config import default_toml as _default_toml
from rescuemap.experiment.evaluate import WEIGHTED_MEAN_FORMULA, ReadingsPerVoxel
from rescuemap.experiment.records import Results, RunRecord
from rescuemap.experiment.report.document import Document as _Doc
from rescuemap.experiment.report.figures import arena_pictures, error_histograms, map_grid, readings_histograms
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["conclusions", "write_report"]


def _f(v: Any, digits: int = 4) -> str:
    if isinstance(v, int | np.integer):
        return f"{int(v):,}"
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{float(v):.{digits}f}"


def _mean(xs: Sequence[float]) -> float:
    a = np.array([x for x in xs if x is not None and math.isfinite(x)], dtype=np.float64)
    return float(a.mean()) if a.size else math.nan


def _per_voxel(r: RunRecord, get: Callable[[ReadingsPerVoxel], float]) -> float:
    """A figure of the readings per voxel of ``r``'s test map (NaN if it was not counted)."""
    counted = r.noisy.readings_per_voxel
    return get(counted) if counted is not None else math.nan


def _load(out: Path, rel: str) -> VoxelMap | None:
    path = out / rel
    return VoxelMap.load(path) if path.exists() else None


def _hero(out: Path, results: Results, config: ExperimentConfig, doc: _Doc) -> None:
    """One picture from the map viewer (headless Chromium): the first position's 'both' maps of the dumb
    method and of the best variant by F1, occupied voxels only, side by side."""
    p = config.positions[0]
    cands = [r for r in results.records if r.position == p and r.sensor == "both"]
    dumb = next((r for r in cands if r.variant == "dumb"), None)
    other = max((r for r in cands if r.variant != "dumb"), key=lambda r: r.noisy.truth.f1, default=None)
    if dumb is None or other is None:
        return
    path = out / "figures" / f"viewer_position_{p}.png"
    try:
        from rescuemap.viewer.snapshot import snapshot
        from rescuemap.viewer.view_state import ViewState

        snapshot(
            [out / dumb.noisy.map, out / other.noisy.map], path, view="iso", width=1400, height=600,
            state=ViewState(p_min=0.5, layout="beside"), timeout_s=60.0,
        )  # fmt: skip
    except Exception as err:  # a missing or failing browser must not cost the report
        doc.p(f"(The map viewer's picture could not be made here: {type(err).__name__}: {err})")
        return
    doc.p(
        f"The map viewer (rescuemap view), position {p}, sensors fused ('both'), occupied voxels (P ≥ 0.5), "
        f"coloured by probability band: {dumb.variant} (left) and {other.variant} (right)."
    )
    doc.img(f"figures/{path.name}", "map viewer picture")


def _figures(out: Path, results: Results, config: ExperimentConfig, doc: _Doc) -> None:
    from rescuemap.arenas import get_arena

    arena = get_arena(config.arena, config.arena_seed)
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    runs, variants = results.runs, results.variants
    methods = list(config.fusion.methods)
    sensors = list(config.sensors)
    for p in config.positions:
        pos = arena.position(p)
        doc.h(3, f"Position {p}: {pos.description}")
        by = {(r.sensor, r.variant): r for r in runs + variants if r.position == p}
        grid = [[_load(out, by[(s, m)].noisy.map) if (s, m) in by else None for m in methods] for s in sensors]
        path = map_grid(
            grid, sensors, methods, fig_dir / f"maps_position_{p}.png",
            title=f"Position {p}: test maps (noisy sensors), occupied voxels coloured by P", robot_xy=(pos.x, pos.y),
        )  # fmt: skip
        doc.img(f"figures/{path.name}", f"maps of position {p}")
        names = sorted({r.variant for r in variants})
        if names:
            grid = [[_load(out, by[(s, v)].noisy.map) if (s, v) in by else None for v in names] for s in sensors]
            path = map_grid(
                grid, sensors, names, fig_dir / f"variants_position_{p}.png",
                title=f"Position {p}: extra variants (noisy sensors)", robot_xy=(pos.x, pos.y),
            )  # fmt: skip
            doc.img(f"figures/{path.name}", f"variant maps of position {p}")
    path = error_histograms(runs + variants, sensors, fig_dir / "error_histograms.png")
    doc.h(3, "Error histograms")
    doc.p("The distribution of |P_noisy − P_reference| over the common voxels, pooled over the positions (log scale).")
    doc.img(f"figures/{path.name}", "error histograms")


def _thesis_tables(results: Results, config: ExperimentConfig, doc: _Doc) -> None:
    runs = results.runs
    doc.p(
        "Over the voxels present in both the test map and its reference, the absolute difference of P(occupied): "
        "its mean and standard deviation (the thesis's statistics), per position, sensor and method."
    )
    for p in config.positions:
        rows = []
        for s in config.sensors:
            for m in config.fusion.methods:
                r = next((x for x in runs if x.position == p and x.sensor == s and x.method == m), None)
                if r:
                    rows.append([s, m, _f(r.thesis.mean), _f(r.thesis.std), _f(r.thesis.common)])
        doc.h(4, f"Position {p}")
        doc.table(["sensor", "method", "mean |ΔP|", "std |ΔP|", "common voxels"], rows)
    doc.h(4, "Dumb minus Bayesian")
    doc.p("Positive: the Bayesian map lies closer to its reference than the dumb one.")
    doc.table(
        ["position", "sensor", "Δ mean", "Δ std", "Δ F1 (true geometry)"],
        [
            [r.position, r.sensor, _f(r.abs_error_mean), _f(r.abs_error_std), _f(r.f1, 3)]
            for r in results.dumb_minus_bayes
        ],
    )
    doc.h(4, "Weighted over the positions")
    doc.p(f"Our weighted mean (the thesis's formula (5) is lost): {WEIGHTED_MEAN_FORMULA}.")
    doc.table(
        ["sensor", "variant", "mean_w |ΔP|", "std_w |ΔP|", "common voxels"],
        [[w.sensor, w.variant, _f(w.mean), _f(w.std), _f(w.common_voxels)] for w in results.weighted],
    )


def _truth_table(results: Results, doc: _Doc) -> None:
    doc.p(
        "Occupied voxels (P > 0.5) against the voxels of the arena's true surfaces. Precision: occupied voxels "
        "within one voxel (26-neighbourhood) of a true surface voxel. Recall: true surface voxels the map holds "
        "a value for (seen) with an occupied voxel within one voxel. Distances centre to centre in metres; "
        "chamfer = mean of the two mean distances. 'ref F1' is the reference (ideal-sensor) map's F1."
    )
    rows = [
        [
            r.position, r.sensor, r.variant, _f(t.precision, 3), _f(t.recall, 3), _f(t.f1, 3),
            _f(r.reference.truth.f1, 3), _f(t.map_to_truth_mean_m, 3), _f(t.map_to_truth_p95_m, 3),
            _f(t.truth_to_map_mean_m, 3), _f(t.truth_to_map_p95_m, 3), _f(t.chamfer_mean_m, 3),
        ]
        for r in results.records
        for t in (r.noisy.truth,)
    ]  # fmt: skip
    doc.table(
        ["pos", "sensor", "variant", "precision", "recall", "F1", "ref F1", "map→truth mean", "map→truth p95",
         "truth→map mean", "truth→map p95", "chamfer"],
        rows,
    )  # fmt: skip


def _counts_table(results: Results, doc: _Doc, fig_dir: Path | None = None) -> None:
    rows = [
        [
            r.position, r.sensor, r.variant, _f(c.readings), _f(c.voxels), _f(r.noisy.truth.occupied),
            _f(_per_voxel(r, lambda v: v.median), 0), _f(100 * _per_voxel(r, lambda v: v.read_once_share), 0),
            _f(_per_voxel(r, lambda v: v.occupied_median), 0),
            f"{c.memory_bytes / 2**20:.1f}", _f(c.bytes_per_voxel, 1), _f(r.noisy.seconds, 2),
        ]
        for r in results.records
        for c in (r.noisy.counts,)
    ]  # fmt: skip
    doc.p(
        "Readings per voxel: how many readings touched each voxel of the test map (median over all its voxels, "
        "the share that one reading touched, and the median over its occupied voxels), counted from the same "
        "readings."
    )
    doc.table(
        ["pos", "sensor", "variant", "readings", "voxels", "occupied", "readings/voxel", "read once %",
         "readings/occupied voxel", "MiB", "B/voxel", "build s"],
        rows,
    )  # fmt: skip
    records = [r for r in results.runs if r.noisy.readings_per_voxel is not None]
    if records and fig_dir is not None:
        sensors = list(dict.fromkeys(r.sensor for r in records))
        path = readings_histograms(records, sensors, fig_dir / "readings_per_voxel.png")
        doc.p("How many readings touched each voxel of the test maps, pooled over the positions (log scale).")
        doc.img(f"figures/{path.name}", "readings per voxel")
    if results.scans:
        doc.table(
            ["position", "PTZ stops", "sonar no-return", "IR no-return", "simulated settling s"],
            [
                [s.position, _f(s.stops), _f(s.sonar_no_return), _f(s.ir_no_return), _f(s.settle_simulated_s, 1)]
                for s in results.scans
            ],
        )


def _by_variant(records: Sequence[RunRecord], sensor: str, get: Callable[[RunRecord], float]) -> dict[str, float]:
    out: dict[str, list[float]] = {}
    for r in records:
        if r.sensor == sensor:
            out.setdefault(r.variant, []).append(get(r))
    return {k: _mean(v) for k, v in out.items()}


def _f1(r: RunRecord) -> float:
    return r.noisy.truth.f1


def _few_readings(results: Results) -> str:
    """How few, measured: the readings per voxel of the Bayesian sonar maps, as a parenthesis (or nothing)."""
    rs = [r for r in results.runs if r.variant == "bayes" and r.sensor == "sonar"]
    med = _mean([_per_voxel(r, lambda v: v.median) for r in rs])
    once = _mean([_per_voxel(r, lambda v: v.read_once_share) for r in rs])
    if not (math.isfinite(med) and math.isfinite(once)):
        return ""
    return (
        f" (measured: a voxel of the Bayesian sonar maps rests on a median of {med:.0f} "
        f"reading{'' if round(med) == 1 else 's'}, and {100 * once:.0f}% of them on a single one)"
    )


def conclusions(results: Results, config: ExperimentConfig) -> list[str]:
    """The conclusion's paragraphs, worded from the numbers of ``results``."""
    allr = results.records
    text = []
    weighted = {(w.sensor, w.variant): w.mean for w in results.weighted}
    for s in config.sensors:
        err = {m: weighted[(s, m)] for m in config.fusion.methods if (s, m) in weighted}
        f1 = _by_variant(allr, s, _f1)
        main_f1 = {m: f1[m] for m in config.fusion.methods if m in f1}
        if not err or not f1:
            continue
        best_err = min(err, key=lambda k: err[k])
        best_f1 = max(main_f1, key=lambda k: main_f1[k])
        best_any = max(f1, key=lambda k: f1[k])
        text.append(
            f"{s}: closest to its own reference (thesis statistic, weighted mean |ΔP|) is {best_err} "
            f"({err[best_err]:.4f}; "
            + ", ".join(f"{m} {v:.4f}" for m, v in err.items() if m != best_err)
            + f"). Closest to the true geometry among the thesis's runs is {best_f1} (mean F1 {main_f1[best_f1]:.3f}; "
            + ", ".join(f"{m} {v:.3f}" for m, v in main_f1.items() if m != best_f1)
            + f"); over every variant, {best_any} (F1 {f1[best_any]:.3f})."
            + (
                " The dumb method wins here because it takes the error as zero and Region II as exactly free "
                "(P = 0): one free observation after an occupied one leaves the mean at 0.5, not occupied, so the "
                "wide arc a sonar reading marks at its range is erased by the next cone that crosses it. The "
                "probabilistic methods weigh Region II evidence (P_occ between 0 and 0.5, or above 0.5 near the "
                "beam edges with the book's formula) against Region I's P up to 0.98, so an arc voxel needs "
                "several free observations to drop below 0.5."
                if best_any == "dumb" and s != "ir"
                else ""
            )
        )
    dmb = results.dumb_minus_bayes
    if dmb:
        pos = sum(1 for r in dmb if r.abs_error_mean > 0)
        f1_neg = sum(1 for r in dmb if r.f1 > 0)
        text.append(
            f"Dumb minus Bayesian: the Bayesian test map lies closer to its reference in {pos} of {len(dmb)} "
            f"position × sensor cells, so by the thesis's own statistic "
            + (
                "we agree with its conclusion (Bayesian better than dumb). "
                if pos > len(dmb) / 2
                else "we do not reproduce its conclusion (Bayesian better than dumb). "
            )
            + f"Against the true geometry the dumb map has the higher F1 in {f1_neg} of {len(dmb)} cells. "
            "The reason is the thesis's prior: with P₋₁ = max_occupied = 0.98 for a voxel never seen, a voxel that "
            f"few readings touch{_few_readings(results)} stays near 0.98 in both the test map and the reference, so "
            "their difference is "
            "small whatever the noise: the statistic rewards maps that the prior dominates, and most voxels of "
            "such a map are 'occupied' (see the occupied counts and the precision). A small |ΔP| means the noise "
            "changed the map little, not that the map is right."
        )
    f_prior = {v: _mean([_f1(r) for r in allr if r.variant == v and r.sensor != "ir"]) for v in
               ("bayes", "bayes_prior0.5", "logodds")}  # fmt: skip
    if all(math.isfinite(v) for v in f_prior.values()):
        text.append(
            "The prior, sonar and both maps: Bayes with the thesis's prior 0.98 reaches a mean F1 of "
            f"{f_prior['bayes']:.3f}, "
            f"with Murphy's 0.5 {f_prior['bayes_prior0.5']:.3f} (log-odds, prior 0.5 and clamped: "
            f"{f_prior['logodds']:.3f}). A prior of 0.5 lets free-space evidence win, but with the thesis's sensor "
            "model the maps stay poor: see the sensor model below."
        )
    for book, bounded in [("logodds", "logodds_bounded")]:
        fb = [_f1(r) for r in allr if r.variant == book and r.sensor != "ir"]
        fd = [_f1(r) for r in allr if r.variant == bounded and r.sensor != "ir"]
        pb = [r.noisy.truth.precision for r in allr if r.variant == book and r.sensor != "ir"]
        pd = [r.noisy.truth.precision for r in allr if r.variant == bounded and r.sensor != "ir"]
        if fb and fd:
            text.append(
                f"Sensor model, sonar and both maps ({book} vs {bounded}): mean F1 {_mean(fb):.3f} with the thesis's "
                f"(Murphy's) Region II formula against {_mean(fd):.3f} with the bounded one (precision "
                f"{_mean(pb):.3f} vs {_mean(pd):.3f}). The book's Region II gives P_occ = 1 − mean(terms), above "
                "0.5 near the range and beam edges, so evidence of free space marks voxels occupied; the bounded "
                "form keeps each region on its own side of 0.5."
            )
    return text


def _cpu_section(config: ExperimentConfig, doc: _Doc) -> None:
    doc.h(2, "The embedded CPU (worst case)")
    try:
        cases = worst_case(config.map.resolution_m, (5.0,))
    except MachineError as err:
        doc.p(f"The worst case could not be run at {config.map.resolution_m} m: {err}")
        return
    doc.p(
        "Figures of the emulated 32-bit integer CPU (rescuemap cpu), measured now at the experiment's resolution "
        "and 5 readings per second: instructions of the worst-case reading, and the minimum clock."
    )
    doc.table(
        ["sensor", "instructions / reading", "voxels", "data words", "min clock (MHz)", "worst case"],
        [
            [
                c.sensor,
                _f(c.instructions_per_reading),
                _f(c.points),
                _f(c.data_words),
                f"{c.min_clock_hz / 1e6:.2f}",
                c.case,
            ]
            for c in cases
        ],
    )


def write_report(
    out: str | Path, results: Results, config: ExperimentConfig, *, cpu: bool = True, hero: bool = True
) -> Path:
    """Write ``out/report.md``, ``out/report.html`` and ``out/figures/*.png``; returns the HTML's path.

    ``cpu`` adds the embedded CPU's worst case (about 5 s); ``hero`` a picture from the map viewer in
    headless Chromium (about 6 s; skipped with a note when no browser is there).

    Raises:
        MapFormatError: a map file the results name is there but corrupt (a missing one leaves its picture out).
    """
    out = Path(out)
    doc = _Doc()
    doc.h(1, f"rescuemap experiment: the {config.arena} arena, {len(config.positions)} positions")
    doc.p(
        "Each position: one raster of the pan-tilt unit "
        f"(pan {config.scan.pan_min_rad:.3f}…{config.scan.pan_max_rad:.3f} rad, "
        f"tilt {config.scan.tilt_min_rad:.3f}…{config.scan.tilt_max_rad:.3f} rad, step ≤ "
        f"{config.scan.step_rad:.4f} rad), both sensors read at every stop. The reference maps use the ideal "
        "readings of the same rays with the ideal sensor model; the test maps the noisy readings (uniform noise "
        f"within the error curve). Voxels of {config.map.resolution_m} m."
    )
    doc.h(2, "Conclusion")
    for t in conclusions(results, config):
        doc.p(t)
    doc.h(2, "The arena and the positions")
    from rescuemap.arenas import get_arena

    arena = get_arena(config.arena, config.arena_seed)
    scans = {sc.position: sc for sc in results.scans}
    rows = []
    for p in config.positions:
        pos, sc = arena.position(p), scans.get(p)
        rows.append([
            p, f"{pos.x:.2f}", f"{pos.y:.2f}", f"{pos.yaw:.2f}", "place" if sc is None else sc.moved_by,
            "–" if sc is None else f"{sc.pose_error_m:.3f}", pos.description,
        ])  # fmt: skip
    doc.table(["position", "x (m)", "y (m)", "yaw (rad)", "robot", "off by (m)", "what it looks at"], rows)
    doc.p(
        "'robot': put down at the position (place) or driven there by wheel commands from the previous one "
        "(drive); 'off by': how far from the named position it scanned (the maps use the true pose)."
    )
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    for path in arena_pictures(config.arena, config.arena_seed, config.positions, fig_dir):
        doc.img(f"figures/{path.name}", path.stem)
    doc.h(2, "The thesis's statistics")
    _thesis_tables(results, config, doc)
    doc.h(2, "Against the true geometry")
    _truth_table(results, doc)
    doc.h(2, "Maps")
    if hero:
        _hero(out, results, config, doc)
    _figures(out, results, config, doc)
    doc.h(2, "Counts")
    _counts_table(results, doc, out / "figures")
    if cpu:
        _cpu_section(config, doc)
    doc.h(2, "Configuration")
    n_thesis = sum(1 for v in PROVENANCE.values() if v[0] == "thesis")
    doc.p(f"{n_thesis} values are the thesis's, the others ours; each is marked.")
    doc.pre(_default_toml(config))
    write_text_atomic(out / "report.md", doc.markdown())
    path = out / "report.html"
    write_text_atomic(path, doc.html(f"rescuemap experiment ({config.arena})"))
    return path
