"""The experiment's report: ``report.md`` and ``report.html`` from the results and the saved maps.

The document is built once (:class:`~rescuemap.experiment.report.document.Document`) and written in both forms,
so the two always say the same. Every number in the text comes from the results
(:class:`~rescuemap.experiment.records.Results`, what ``results.json`` holds) or from the mapping core's own
sensor model; the conclusion (:mod:`.conclusions`) is worded from those numbers, as intervals over the draws
and paired comparisons, not written in advance.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Literal

import numpy as np

from rescuemap.atomic import write_text_atomic
from rescuemap.embedded.report import worst_case
from rescuemap.errors import MachineError
from rescuemap.experiment.config import PROVENANCE, ExperimentConfig
from rescuemap.experiment.config import default_toml as _default_toml
from rescuemap.experiment.records import Results
from rescuemap.experiment.report.conclusions import conclusions, prior_sentence, thresholds_text
from rescuemap.experiment.report.document import Document
from rescuemap.experiment.report.figures import (
    arena_pictures,
    error_histograms,
    map_grid,
    prior_figure,
    range_figure,
    readings_histograms,
)
from rescuemap.experiment.report.inversion import MIN_BIN_VOXELS, cone_shares, pool_ranges
from rescuemap.experiment.report.tables import (
    counts_table,
    first_draw,
    model_table,
    provenance_table,
    scans_table,
    summary_tables,
    thesis_tables,
    truth_table,
)
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["write_report"]


def _load(out: Path, rel: str) -> VoxelMap | None:
    path = out / rel
    return VoxelMap.load(path) if rel and path.is_file() else None


def _hero(out: Path, results: Results, config: ExperimentConfig, doc: Document) -> None:
    """One picture from the map viewer (headless Chromium): the first position's 'both' maps of the dumb
    method and of the best variant by F1, occupied voxels only, side by side."""
    p = config.positions[0]
    cands = [r for r in first_draw(results) if r.position == p and r.sensor == "both"]
    dumb = next((r for r in cands if r.variant == "dumb"), None)
    other = max((r for r in cands if r.variant != "dumb"), key=lambda r: r.noisy.truth.f1, default=None)
    if dumb is None or other is None:
        return
    path = out / "figures" / f"viewer_position_{p}.png"
    # One band for the two maps: the lower threshold, so that neither map's occupied voxels are hidden (the
    # other's between the two show in the lowest band).
    t = min(dumb.threshold, other.threshold)
    try:
        from rescuemap.viewer.snapshot import snapshot
        from rescuemap.viewer.view_state import ViewState

        # The viewer's band is inclusive; the next float above the threshold makes it 'P > threshold'.
        snapshot(
            [out / dumb.noisy.map, out / other.noisy.map], path, view="iso", width=1400, height=600,
            state=ViewState(p_min=float(np.nextafter(t, 1.0)), layout="beside"), timeout_s=60.0,
        )  # fmt: skip
    except Exception as err:  # a missing or failing browser must not cost the report
        doc.p(f"(The map viewer's picture could not be made here: {type(err).__name__}: {err})")
        return
    doc.p(
        f"The map viewer (rescuemap view), position {p}, sensors fused ('both'), voxels of P > {t:g}, coloured by "
        f"probability band: {dumb.variant} (left, occupied above {dumb.threshold:g}) and {other.variant} (right, "
        f"occupied above {other.threshold:g})."
    )
    doc.img(f"figures/{path.name}", "map viewer picture")


def _maps(out: Path, results: Results, config: ExperimentConfig, doc: Document) -> None:
    from rescuemap.arenas import get_arena

    arena = get_arena(config.arena, config.arena_seed)
    fig_dir = out / "figures"
    methods = list(config.fusion.methods)
    sensors = list(config.sensors)
    drawn = first_draw(results)
    names = list(dict.fromkeys(r.variant for r in results.variants))
    for p in config.positions:
        pos = arena.position(p)
        doc.h(3, f"Position {p}: {pos.description}")
        by = {(r.sensor, r.variant): r for r in drawn if r.position == p}
        for cols, stem, title in (
            (methods, "maps", "test maps (noisy sensors)"),
            (names, "variants", "extra variants (noisy sensors)"),
        ):
            if not cols:
                continue
            grid = [[_load(out, by[(s, m)].noisy.map) if (s, m) in by else None for m in cols] for s in sensors]
            # Each column at the threshold its maps were judged at (a variant's is the same for every sensor).
            ts = [next((by[s, m].threshold for s in sensors if (s, m) in by), 0.5) for m in cols]
            shown = [r for (_, m), r in by.items() if m in cols]
            path = map_grid(
                grid, sensors, cols, fig_dir / f"{stem}_position_{p}.png",
                title=f"Position {p}: {title}, occupied voxels (P > {thresholds_text(shown)}) coloured by P",
                robot_xy=(pos.x, pos.y), threshold=ts,
            )  # fmt: skip
            doc.img(f"figures/{path.name}", f"{stem} of position {p}")
    path = error_histograms(results.records, sensors, fig_dir / "error_histograms.png")
    doc.h(3, "Error histograms")
    doc.p(
        "The distribution of |P_noisy − P_reference| over the common voxels, pooled over the positions and the "
        "draws (log scale)."
    )
    doc.img(f"figures/{path.name}", "error histograms")


def _analysis(out: Path, results: Results, config: ExperimentConfig, doc: Document, fig_dir: Path) -> None:
    """Where the Mapper could drive and the voids, for each position's best fused map (issue 17's analysis).

    The map is the 'both' test map of the variant with the best F1 at that position (the `default` variant
    when it ties), the same choice as the viewer's picture; a map the analysis refuses (too small, no ground)
    gets a line saying why instead of its figures.
    """
    from rescuemap.analysis.figures import analysis_figures
    from rescuemap.arenas import get_arena
    from rescuemap.errors import RescuemapError

    arena = get_arena(config.arena, config.arena_seed)
    drawn = first_draw(results)
    t = thresholds_text([r for r in drawn if r.sensor == "both"])
    doc.p(
        "For each position, the 'both' test map of the best variant by F1 analysed as `rescuemap analyze` does "
        "(the Mapper robot's footprint and step; occupied is P > "
        f"{t}; the terrain resting on the voxels the IR's readings of that map placed, as `rescuemap analyze "
        "--scan` does): where the ground is flat and low enough to drive, the nav2-style costmap, and the enclosed "
        "unknown volumes (voids), biggest first."
    )
    for p in config.positions:
        cands = [r for r in drawn if r.position == p and r.sensor == "both"]
        best = max(cands, key=lambda r: (r.noisy.truth.f1, r.variant == "default"), default=None)
        if best is None:
            continue
        m = _load(out, best.noisy.map)
        if m is None:
            continue
        pos = arena.position(p)
        try:
            paths = analysis_figures(
                m, fig_dir, prefix=f"analysis_position_{p}", title=f"position {p}, {best.variant}, both sensors",
                threshold=best.threshold, robot_xyz_m=(pos.x, pos.y, arena.floor_z), robot_yaw_rad=pos.yaw,
                line_readings=_ir_readings(out, config, best.arena_seed, p),
            )  # fmt: skip
        except RescuemapError as err:
            doc.p(f"Position {p} ({best.variant}): no analysis ({err}).")
            continue
        doc.h(3, f"Position {p}: traversability and voids ({best.variant})")
        for path in paths:
            doc.img(f"figures/{path.name}", path.stem.replace("_", " "))


def _ir_readings(out: Path, config: ExperimentConfig, arena_seed: int, position: str) -> tuple[ReadingBatch, ...]:
    """The IR readings the position's noise-seed-0 test maps were built from (the scan without its held-out
    stops): with them the analysis rests a fused map's terrain on the voxels the IR placed, not on the sonar's
    arcs over a top (``rescuemap analyze --scan``). None (an empty tuple) when the scan is missing or
    unreadable: the analysis then reads the map alone."""
    from rescuemap.agent.scan import Scan
    from rescuemap.errors import RescuemapError
    from rescuemap.experiment.folder import ExperimentFolder
    from rescuemap.experiment.work import seeded_scan

    path = ExperimentFolder(out).scan(arena_seed, position)
    if not path.exists():
        return ()
    try:
        return (seeded_scan(config, Scan.load(path), 0, arena_seed).batch("ir", ideal=False),)
    except RescuemapError:
        return ()


def _by_range(results: Results, config: ExperimentConfig, doc: Document, fig_dir: Path) -> None:
    sensors = list(config.sensors)
    variants = list(dict.fromkeys(r.variant for r in results.records))
    pooled = {(s, v): p for s in sensors for v in variants if (p := pool_ranges(results.records, s, v)) is not None}
    if not pooled:
        return
    R = config.sonar.max_range_m
    marks = {s: R / 3 for s in sensors if s != "ir"}  # the IR's ray has no cross-section to invert over
    path = range_figure(
        pooled, sensors, variants, fig_dir / "by_range.png", marks=marks, threshold=thresholds_text(results.records)
    )
    near = cone_shares(config.sonar, [0.5, 1.0], max_occupied=config.map.max_occupied).free_marked_occupied
    doc.p(
        "Precision and completeness of the test maps per 0.5 m range bin (distance from the position's sensor "
        "origin), counts pooled over every position and draw, and the falsely occupied voxels per map (occupied, "
        f"not within the tolerance of a true surface). The dotted line is r = R/3 = {R / 3:.2f} m, beyond which "
        "Murphy's Region II marks the average voxel of a cone occupied when a reading saw through it; the share "
        f"grows from the sensor on ({100 * near[0]:.0f} % of a cone's free voxels at 0.5 m, {100 * near[1]:.0f} % "
        "at 1 m), so the Murphy-model maps (bayes, logodds, bayes_prior0.5) lose precision from the first bins, "
        "while dumb and the bounded model (dashed) do not invert. Bins with fewer than "
        f"{MIN_BIN_VOXELS} pooled voxels are left out of the shares."
    )
    doc.img(f"figures/{path.name}", "precision and completeness by range")


def _against_prior(results: Results, config: ExperimentConfig, doc: Document, fig_dir: Path) -> None:
    curves = [c for s in config.sensors for c in results.prior_curves if c.sensor == s]
    if not curves:
        return
    path = prior_figure(curves, fig_dir / "prior_curve.png", prior=config.fusion.bayes_prior)
    doc.p(
        "The thesis's statistic (mean |ΔP| between a test map and its reference, weighted by common voxels over "
        "every position and draw) of the Bayesian maps as if both had been built with each prior (formula 4 adds "
        "the prior's log-odds once, so one pair of maps gives every prior), dumb's as the dashed line. "
        + "; ".join(prior_sentence(c) for c in curves)
        + "."
    )
    doc.img(f"figures/{path.name}", "the thesis's statistic against the prior")
    doc.table(
        ["prior", *(f"{c.sensor}: Bayes" for c in curves)],
        [[f"{p:g}", *(f"{c.bayes[i]:.4f}" for c in curves)] for i, p in enumerate(curves[0].priors)]
        + [["dumb", *(f"{c.dumb:.4f}" for c in curves)]],
    )


def _arena(results: Results, config: ExperimentConfig, doc: Document, fig_dir: Path) -> None:
    from rescuemap.arenas import get_arena

    arena = get_arena(config.arena, config.arena_seed)
    scans = {sc.position: sc for sc in results.scans if sc.arena_seed == config.arena_seed}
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
        "(drive); 'off by': how far from the named position it scanned (the maps use the true pose). The arena "
        f"of seed {config.arena_seed}; other arena seeds move its loose debris."
    )
    for path in arena_pictures(config.arena, config.arena_seed, config.positions, fig_dir):
        doc.img(f"figures/{path.name}", path.stem)


def _cpu_section(config: ExperimentConfig, doc: Document) -> None:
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
                f"{c.instructions_per_reading:,}",
                f"{c.points:,}",
                f"{c.data_words:,}",
                f"{c.min_clock_hz / 1e6:.2f}",
                c.case,
            ]
            for c in cases
        ],
    )


#: The sections that draw the most, drawn apart (:func:`_drawn`).
_Section = Literal["hero", "maps", "analysis", "cpu"]


def _drawn(section: _Section, out: Path, results: Results, config: ExperimentConfig) -> Document:
    """One of the sections that cost the most, written into a document of its own (in a process of its own)."""
    doc = Document()
    if section == "hero":
        _hero(out, results, config, doc)
    elif section == "maps":
        _maps(out, results, config, doc)
    elif section == "analysis":
        _analysis(out, results, config, doc, out / "figures")
    else:
        _cpu_section(config, doc)
    return doc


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
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    # The report is the experiment's serial tail, and most of it is drawing (at --quick 50 CPU s, 33 of them in
    # matplotlib's savefig, one figure after another): the map pictures, the analysis, the viewer's picture and
    # the CPU's worst case are written in two processes of their own while this one writes the rest. A fresh
    # interpreter each (spawn): this process may hold threads that a fork would copy mid-step.
    wanted: dict[_Section, bool] = {"hero": hero, "maps": True, "analysis": True, "cpu": cpu}
    sections = [s for s, on in wanted.items() if on]
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        drawn = {s: pool.submit(_drawn, s, out, results, config) for s in sections}
        return _write(out, results, config, drawn)


def _write(out: Path, results: Results, config: ExperimentConfig, drawn: dict[_Section, Future[Document]]) -> Path:
    """The report, with the sections of ``drawn`` taken from their processes where they belong."""
    fig_dir = out / "figures"
    doc = Document()
    doc.h(1, f"rescuemap experiment: the {config.arena} arena, {len(config.positions)} positions")
    doc.p(
        "Each position: one raster of the pan-tilt unit "
        f"(pan {config.scan.pan_min_rad:.3f}…{config.scan.pan_max_rad:.3f} rad, "
        f"tilt {config.scan.tilt_min_rad:.3f}…{config.scan.tilt_max_rad:.3f} rad, step ≤ "
        f"{config.scan.step_rad:.4f} rad), both sensors read at every stop but every "
        f"{config.evaluation.heldout_every}th, which is held out to judge the maps. The reference maps use the "
        "ideal readings of the same rays with the ideal sensor model; the test maps the noisy readings (uniform "
        f"noise within the error curve). Voxels of {config.map.resolution_m} m."
    )
    doc.h(2, "Conclusion")
    for t in conclusions(results, config):
        doc.p(t)
    doc.h(2, "Summary over the draws")
    summary_tables(results, config, doc)
    doc.h(2, "Provenance: what was run")
    provenance_table(results, config, doc)
    doc.h(2, "The sensor model, by range")
    model_table(config, doc)
    _by_range(results, config, doc, fig_dir)
    doc.h(2, "The thesis's statistic against the prior")
    _against_prior(results, config, doc, fig_dir)
    doc.h(2, "The arena and the positions")
    _arena(results, config, doc, fig_dir)
    doc.h(2, "The thesis's statistics")
    thesis_tables(results, config, doc)
    doc.h(2, "Against the true geometry")
    truth_table(results, doc)
    doc.h(2, "Maps")
    if "hero" in drawn:
        doc.extend(drawn["hero"].result())
    doc.extend(drawn["maps"].result())
    doc.h(2, "Where the robot can drive, and the voids")
    doc.extend(drawn["analysis"].result())
    doc.h(2, "Counts")
    counts_table(results, doc)
    counted = [r for r in results.runs if r.noisy.readings_per_voxel is not None]
    if counted:
        sensors = list(dict.fromkeys(r.sensor for r in counted))
        path = readings_histograms(counted, sensors, fig_dir / "readings_per_voxel.png")
        doc.p(
            "How many readings touched each voxel of the test maps, pooled over the positions and the draws "
            "(log scale)."
        )
        doc.img(f"figures/{path.name}", "readings per voxel")
    scans_table(results, doc)
    if "cpu" in drawn:
        doc.extend(drawn["cpu"].result())
    doc.h(2, "Configuration")
    n_thesis = sum(1 for v in PROVENANCE.values() if v[0] == "thesis")
    doc.p(f"{n_thesis} values are the thesis's, the others ours; each is marked.")
    doc.pre(_default_toml(config))
    write_text_atomic(out / "report.md", doc.markdown())
    path = out / "report.html"
    write_text_atomic(path, doc.html(f"rescuemap experiment ({config.arena})"))
    return path
