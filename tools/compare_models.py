"""Compare the inverse sensor models on the simulator's arenas: the measurement behind the default model.

For each arena and position the agent scans once (the experiment's raster, made coarser by ``--step-factor``;
1 is the experiment's own); each noise seed redraws the readings (:func:`~rescuemap.experiment.work.
seeded_scan`, held-out stops left out) and each variant builds the sonar, IR and fused maps, judged by the
experiment's :func:`~rescuemap.experiment.evaluate.truth_metrics`: coverage-aware F1 against the
visible-surface mask of both sensors (``f1``, ``precision``, ``completeness``, ``pr_auc``) and against the
map's own sensor's mask (``f1_own``, ``precision_own``, ``completeness_own``, ``pr_auc_own``: what the issue's
per-sensor targets are judged on), and the held-out beams' ``false_free_rate``. Each map is judged at the
occupied threshold its preset exports (``threshold``: 0.7 for ``default`` and ``spread``,
:func:`variant_threshold`; 0.5 for the rest), as the experiment judges it; F1 at
0.5 is kept beside it for comparison (``f1_at_0.5``, ``f1_own_at_0.5``). The false-free rate calls a voxel free
at P <= 0.5 whatever the threshold (:func:`~rescuemap.experiment.metrics.heldout_beams`), so it is the same at
0.5 and at 0.7.

Writes one JSON line per map to ``--out`` as it goes, each with what it was measured with: the map's sensor
model and fusion as tables (``model``, ``fusion``: every parameter), the raster (``raster``), the grid and the
visibility version. A run given an ``--out`` that holds lines already goes on with it, skipping the maps there,
so an interrupted run, or one with more ``--variants`` or seeds, redoes nothing; a line whose model or fusion
differs from what the run would build is measured again (and left out of the summary), the first such named
with the difference; lines of another raster, grid or visibility version are refused, naming one. A line
written before lines carried the tables is read as a map file of then is: its model the one its name made then
(:func:`~rescuemap.mapping.models.model_from_dict` with the name alone: a ``spread`` line is the fall-off's,
``free_falloff`` true), so it counts only where that is today's model (``murphy``, ``bounded``, ``constant``,
``elfes``; not ``spread``, ``default`` or ``learned``); its fusion the variant's (whose parameters have not
changed), its raster unchecked beyond ``--step-factor``. Then prints the table of means over the arena x
position x seed cells, each with its 95 % bootstrap interval over the cells (:func:`~rescuemap.experiment.
stats.mean_ci`), the paired difference of each variant's F1 (both masks, and own) minus the dumb method's and
OctoMap's (``constant``) and its interval (:func:`~rescuemap.experiment.stats.paired`), the per-cell check of the
issue's target: in how many arena x position x sensor cells each candidate (``default``, ``spread``) beats
``dumb`` and ``constant`` with the interval over the seeds above zero (a cell of one seed claims nothing), and
the issue's accuracy targets per arena.

``default`` is the default preset (:data:`DEFAULT_PRESET`, :mod:`rescuemap.mapping.presets`): its fusion, its
model (the name ``default``: since session 11 the spread model with a line's Region I its end voxel alone), its
sonar deconvolved with the preset's settings and its threshold; a row records the model's table and the
deconvolution, so that rows of an older default (session 10's whole band and cones) are measured again.
``deconv`` is session 10's deconvolved sonar (the whole band, ``Deconvolution()``; ``tools/sonar_deconvolve.py``).
A deconvolved variant's rows record the settings (``deconvolve``), and a row of other settings is measured again.

    python tools/compare_models.py --out models.jsonl [--seeds 5] [--resolution 0.02] [--step-factor 1]
        [--arenas yellow,orange,red] [--positions 1,2,3] [--variants dumb,default,spread,constant]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rescuemap.agent.scan import build_map
from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import truth_metrics
from rescuemap.experiment.stats import mean_ci, paired
from rescuemap.experiment.visibility import VISIBILITY_VERSION
from rescuemap.experiment.work import make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import Bayes, Carve, Dumb, Fusion, LogOdds, make_fusion
from rescuemap.mapping.models import (
    ModelLike,
    choice_name,
    model_from_dict,
    models_from_json,
    models_to_json,
    resolve_model,
)
from rescuemap.mapping.presets import PRESETS, map_threshold, preset

#: The default preset (:mod:`rescuemap.mapping.presets`): what a user gets, its fusion, model, deconvolution and
#: occupied threshold; the ``default`` variant is built from it, so it follows the preset when the preset changes.
DEFAULT_PRESET = preset("default")

#: variant -> (fusion, sensor model name): the thesis's methods beside log-odds with each model; ``default`` is
#: the default preset's fusion and model (:data:`DEFAULT_PRESET`: the name ``default``, which
#: :func:`~rescuemap.mapping.models.resolve_model` reads at each call), its sonar deconvolved as the preset does
#: (:data:`DECONVOLVED`) and judged at the preset's threshold (:func:`variant_threshold`).
VARIANTS: dict[str, tuple[Fusion, str]] = {
    "dumb": (Dumb(), "murphy"),
    "thesis": (Bayes(prior=0.98), "murphy"),
    "default": (make_fusion(DEFAULT_PRESET.method), DEFAULT_PRESET.model),
    "logodds_murphy": (LogOdds(), "murphy"),
    "logodds_bounded": (LogOdds(), "bounded"),
    "constant": (LogOdds(), "constant"),
    "logodds_elfes": (LogOdds(), "elfes"),
    "logodds_learned": (LogOdds(), "learned"),
    "spread": (LogOdds(), "spread"),
    # The carving of the readings (issue 15, session 9: README "What one viewpoint can show"), a cone's regions
    # bounded by a quarter of its error; the constant model's values only say which region a voxel is in.
    "carve": (Carve(cone_error_scale=0.25), "constant"),
    # The same with half the error: fewer walls carved by noise, thicker shells.
    "carve_half": (Carve(cone_error_scale=0.5), "constant"),
    # The sonar deconvolved with local planes (session 10: tools/sonar_deconvolve.py): its valid readings fused
    # as virtual line readings, log-odds with the spread model of the whole line band (session 10's default;
    # DECONVOLVED holds its settings). The default preset's deconvolution is the ``default`` variant's.
    "deconv": (LogOdds(), "spread"),
}
#: The variants whose sonar is deconvolved (``build_map(..., deconvolve=...)``), with their settings; a row of
#: one records them (``deconvolve``) and is stale when they differ. ``default``'s are the default preset's
#: (none if the preset fuses the sonar's cones).
DECONVOLVED: dict[str, Deconvolution] = {
    "deconv": Deconvolution(),
    **({} if DEFAULT_PRESET.deconvolve is None else {"default": DEFAULT_PRESET.deconvolve}),
}
SENSORS = ("sonar", "ir", "both")
#: The variants the default is compared with, cell by cell (the issue's target).
RIVALS = ("dumb", "constant")
#: The variants that may become the default, each checked against the rivals and the targets (a summary prints
#: the checks of those its rows hold).
CANDIDATES = ("default", "spread", "carve", "carve_half", "deconv")
#: The issue's targets: the F1 (against the own mask) each sensor's maps must reach, and the false-free rate
#: no map may exceed.
F1_TARGET = {"ir": 0.95, "sonar": 0.85, "both": 0.90}
FALSE_FREE_TARGET = 0.01
#: The fewest seeds a cell's claim rests on (one seed's "interval" is its one difference).
MIN_SEEDS = 2
#: The scenes the shipped learned model was fitted on (its file's ``fit.train``): its scores there are not
#: held out.
TRAINED = {("yellow", "1"), ("yellow", "2"), ("orange", "1"), ("orange", "2")}
#: What a row holds of a map's judgement (:class:`~rescuemap.experiment.evaluate.TruthMetrics`), by key.
TRUTH_KEYS = ("f1", "precision", "completeness", "pr_auc", "f1_own", "precision_own", "completeness_own",
              "pr_auc_own", "mask_voxels", "mask_own_voxels", "occupied_voxels")  # fmt: skip


def variant_threshold(fusion: Fusion, model: ModelLike) -> float:
    """The occupied threshold a map of ``fusion`` and ``model`` (a name or a model) is judged at: that of the
    preset of this fusion and model name (``default``'s for the name ``default``: 0.7), else that of the preset
    whose fusion and model the built map has (:func:`~rescuemap.mapping.presets.map_threshold`: 0.7 for any
    log-odds spread model, 0.5 for a map of no preset)."""
    if isinstance(model, str):
        for p in PRESETS.values():
            if (p.method, p.model) == (fusion.name, model):
                return p.occupied_threshold
    return map_threshold(fusion.name, resolve_model(model))


def model_name(model: ModelLike) -> str:
    """A row's ``sensor_model``: the name of the model ``model`` resolves to (``spread`` for ``default``: the
    model's own name; its parameters are in the row's ``model`` table)."""
    return choice_name(resolve_model(model))


def _cell(row: dict[str, Any]) -> tuple[str, str, int, str, str]:
    return row["arena"], str(row["position"]), int(row["seed"]), row["sensor"], row["variant"]


def _changed(was: dict[str, Any], now: dict[str, Any]) -> str:
    """The keys of two tables that differ, as ``key old -> new``."""
    keys = [k for k in {**was, **now} if was.get(k) != now.get(k)]
    return ", ".join(f"{k} {was.get(k, '(none)')!r} -> {now.get(k, '(none)')!r}" for k in keys)


def built_with(fusion: Fusion, model: ModelLike) -> dict[str, Any]:
    """The ``model`` and ``fusion`` tables of a row whose map is built now with ``fusion`` and ``model`` (a name
    or a model)."""
    return {"model": models_to_json(resolve_model(model)), "fusion": fusion.to_dict()}


def stale(row: dict[str, Any], fusion: Fusion, model: ModelLike, deconvolve: Deconvolution | None = None) -> str:
    """How the map of ``row`` differs from one built now with ``fusion`` and ``model`` (a name or a model) and the
    sonar deconvolved with ``deconvolve`` (None: not): its sensor model's parameters, its fusion's or its
    deconvolution's, or ``""`` when it is the same map (module doc: a row without the tables)."""
    was_deconvolved = row.get("deconvolve")
    now_deconvolved = None if deconvolve is None else deconvolve.to_dict()
    if was_deconvolved != now_deconvolved:
        return f"deconvolution: {_changed(was_deconvolved or {}, now_deconvolved or {})}"
    want = built_with(fusion, model)
    try:
        was = models_to_json(
            models_from_json(row["model"]) if "model" in row else model_from_dict({"name": row["sensor_model"]})
        )
    except ConfigError as err:
        return f"its sensor model {row.get('model', row['sensor_model'])!r} is not one this version reads ({err})"
    if was != want["model"]:
        return f"sensor model {row['sensor_model']}: {_changed(was, want['model'])}" + (
            "" if "model" in row else " (a row without its model's table)"
        )
    fusion_was = row.get("fusion", want["fusion"])
    if fusion_was != want["fusion"]:
        return f"fusion: {_changed(fusion_was, want['fusion'])}"
    return ""


def _current(row: dict[str, Any]) -> bool:
    """Whether a row is of its variant as defined now (``default`` follows the shipped model, every parameter:
    rows of an older default are neither skipped nor summarised)."""
    v = row["variant"]
    return v in VARIANTS and not stale(row, *VARIANTS[v], DECONVOLVED.get(v))


def _read(out: Path) -> list[dict[str, Any]]:
    """The rows already in ``out`` (none if it does not exist), each with its line number under ``"_line"``; a
    last line cut short by a kill is dropped."""
    if not out.exists():
        return []
    lines = out.read_text().splitlines()
    rows = []
    for i, line in enumerate(lines):
        try:
            rows.append({**json.loads(line), "_line": i + 1})
        except json.JSONDecodeError:
            if i != len(lines) - 1:
                raise SystemExit(f"{out}: line {i + 1} is not JSON") from None
    return rows


def _where(out: Path, row: dict[str, Any]) -> str:
    return (f"{out} line {row.get('_line', '?')} ({row.get('variant')} {row.get('arena')} {row.get('position')} "
            f"seed {row.get('seed')} {row.get('sensor')})")  # fmt: skip


def raster_of(cfg: ExperimentConfig) -> dict[str, float]:
    """A row's ``raster``: the limits and step of the PTZ raster the scan took (radians)."""
    return {k: v for k, v in asdict(cfg.scan).items() if k != "settle_timeout_s"}


def refuse_foreign(out: Path, done: list[dict[str, Any]], *, step_factor: float, resolution_m: float) -> None:
    """Refuse to go on with ``out`` if one of its rows ``done`` was measured on another raster, grid or
    visibility version than a run with these arguments (naming the first such row and what differs)."""
    grids = {(r["step_factor"], r["resolution_m"]) for r in done}
    if grids - {(step_factor, resolution_m)}:
        raise SystemExit(f"{out} holds rows of another raster or grid {sorted(grids)}: use another --out")
    # Rows judged against older masks (or at 0.5 whatever the preset) measure something else: not mixed in.
    versions = {r.get("visibility_version") for r in done}
    if versions - {VISIBILITY_VERSION}:
        raise SystemExit(f"{out} holds rows judged against visibility versions {sorted(map(str, versions))}, "
                         f"not {VISIBILITY_VERSION}: use another --out")  # fmt: skip
    rasters: dict[str, dict[str, float]] = {}
    for r in done:
        if "raster" not in r:
            continue
        if r["arena"] not in rasters:
            rasters[r["arena"]] = raster_of(raster_config(r["arena"], step_factor=step_factor,
                                                          resolution_m=resolution_m, seeds=1))  # fmt: skip
        if r["raster"] != rasters[r["arena"]]:
            raise SystemExit(f"{_where(out, r)} was measured on another raster than this run's: "
                             f"{_changed(r['raster'], rasters[r['arena']])}; use another --out")  # fmt: skip


def current_cells(
    out: Path,
    done: list[dict[str, Any]],
    variants: dict[str, tuple[Fusion, ModelLike]],
    *,
    then: str = "measured again",
) -> set[Any]:
    """The cells of ``done`` measured as a run would measure them now; the rest are ``then`` (measured again by
    a run, left out by a summary), the first of them named with its difference."""
    have, again = set(), []
    for r in done:
        if r["variant"] not in variants:  # a variant this tool no longer has: neither skipped nor measured
            continue
        why = stale(r, *variants[r["variant"]], DECONVOLVED.get(r["variant"]))
        if why:
            again.append((r, why))
        else:
            have.add(_cell(r))
    if again:
        r, why = again[0]
        print(f"{len(again)} rows of {out} measured another map than this run builds are {then}; the first, "
              f"{_where(out, r)}: {why}", flush=True)  # fmt: skip
    return have


def raster_config(arena: str, *, step_factor: float, resolution_m: float, seeds: int) -> ExperimentConfig:
    """The experiment's configuration of ``arena`` with its raster's step times ``step_factor``, the grid and seeds."""
    base = ExperimentConfig(arena=arena)
    return replace(base, scan=replace(base.scan, step_rad=base.scan.step_rad * step_factor),
                   map=replace(base.map, resolution_m=resolution_m),
                   noise=replace(base.noise, seeds=seeds))  # fmt: skip


def judge(cfg: ExperimentConfig, seeded: Any, sensor: str, fusion: Fusion, model: Any, *, truth: Any, vis: Any,
          bounds: Any, deconvolve: Deconvolution | None = None) -> dict[str, Any]:  # fmt: skip
    """One map of ``sensor`` built from the seeded scan with ``fusion`` and ``model`` (a name or a model), the sonar
    deconvolved with ``deconvolve`` (None: not), judged at its preset's threshold against ``truth`` and the
    visibility ``vis``: a row's figures."""
    m = raster_map(cfg, seeded, sensor, fusion, model, bounds=bounds, deconvolve=deconvolve)
    return judge_map(cfg, m, sensor, variant_threshold(fusion, model), truth=truth, vis=vis)


def raster_map(cfg: ExperimentConfig, seeded: Any, sensor: str, fusion: Fusion, model: Any, *, bounds: Any,
               ideal: bool = False, deconvolve: Deconvolution | None = None) -> Any:  # fmt: skip
    """The map of ``sensor`` that :func:`judge` judges (``ideal``: of the scan's ideal readings, with E = 0;
    ``deconvolve``: the sonar deconvolved with these settings)."""
    return build_map(seeded, sensor, ideal=ideal, fusion=fusion, specs=dict(cfg.specs),
                     resolution_m=cfg.map.resolution_m, model=model, bounds_m=bounds,
                     deconvolve=False if deconvolve is None else deconvolve)  # fmt: skip


def judge_map(cfg: ExperimentConfig, m: Any, sensor: str, threshold: float, *, truth: Any, vis: Any) -> dict[str, Any]:
    """A built map of ``sensor`` judged at ``threshold`` as :func:`judge` judges it: a row's figures."""
    j = truth_metrics(m, truth, vis, threshold=threshold,
                      tolerance_voxels=cfg.evaluation.tolerance_voxels, sensor=sensor)  # fmt: skip
    t = j.truth.to_dict()
    return {"model": models_to_json(m.model), "fusion": m.fusion.to_dict(), "raster": raster_of(cfg),
            "visibility_version": VISIBILITY_VERSION, "threshold": threshold, **{k: t[k] for k in TRUTH_KEYS},
            "false_free_rate": j.heldout.false_free_rate, "f1_at_0.5": j.curve.at(0.5)["f1"],
            "f1_own_at_0.5": j.own_curve.at(0.5)["f1"]}  # fmt: skip


@dataclass
class Scene:
    """One arena x position of a run: its configuration, truth, map bounds, scan and visibility; ``seeded``
    gives a noise seed's readings (the last one kept: cells come seed by seed)."""

    arena: str
    position: str
    cfg: ExperimentConfig
    truth: Any
    bounds: Any
    scan: Any
    vis: Any
    _seeds: dict[int, Any] = field(default_factory=dict)

    def seeded(self, seed: int) -> Any:
        if seed not in self._seeds:
            self._seeds = {seed: seeded_scan(self.cfg, self.scan, seed)}
        return self._seeds[seed]


def scenes(
    pairs: list[tuple[str, str]],
    todo: Callable[[str, str], list[Any]],
    *,
    seeds: int,
    step_factor: float,
    resolution_m: float,
) -> Iterator[tuple[Scene, list[Any]]]:
    """Each arena x position of ``pairs`` with cells left (``todo(arena, position)``, none: skipped before its
    scan) as a :class:`Scene` and its cells, the arena's truth made once; after a scene's cells are done, prints
    how many and the CPU and wall-clock seconds they took (scan and visibility included)."""
    truths: dict[str, tuple[ExperimentConfig, Any, Any]] = {}
    for arena, position in pairs:
        cells = todo(arena, position)
        if not cells:
            continue
        c0, t0 = time.process_time(), time.time()
        if arena not in truths:
            cfg = raster_config(arena, step_factor=step_factor, resolution_m=resolution_m, seeds=seeds)
            truths = {arena: (cfg, make_truth(cfg), map_bounds(cfg))}
        cfg, truth, bounds = truths[arena]
        scan = scan_position(cfg, position)
        yield Scene(arena, position, cfg, truth, bounds, scan, make_visibility(cfg, scan, truth)), cells
        print(f"{arena} {position}: {len(cells)} cells, {time.process_time() - c0:.0f} CPU s, "
              f"{time.time() - t0:.0f} s", flush=True)  # fmt: skip


def scene_pairs(arenas: Sequence[str], positions: Sequence[str] | None) -> list[tuple[str, str]]:
    """The arena x position pairs of ``arenas`` (each at ``positions``, or at all of its own)."""
    return [(a, p) for a in arenas for p in positions or ExperimentConfig(arena=a).positions]


def run_cells(
    out: Path,
    variants: Mapping[str, tuple[Fusion, ModelLike]],
    pairs: list[tuple[str, str]],
    *,
    seeds: int,
    sensors: Sequence[str],
    resolution_m: float,
    step_factor: float,
    extra: Callable[[Scene, str, ModelLike], dict[str, Any]] | None = None,
) -> None:
    """Build and judge (:func:`judge`) each map of ``variants`` (name -> fusion, model) x ``sensors`` x seeds
    ``0 .. seeds - 1`` over the arena x position ``pairs``, one JSON line a map appended to ``out`` as it goes:
    the rows there of another raster, grid or visibility are refused (:func:`refuse_foreign`), those measured as
    this run would measure them skipped (:func:`current_cells`), a last line cut short by a kill dropped. A row
    holds its cell, the variant's sensor model's name, the grid and the judgement, the deconvolution's settings for
    a variant of :data:`DECONVOLVED`, and what ``extra(scene, variant, model)`` adds (the tools' own columns)."""
    done = _read(out)
    refuse_foreign(out, done, step_factor=step_factor, resolution_m=resolution_m)
    have = current_cells(out, done, dict(variants))
    if done and not out.read_text().endswith("\n"):  # a line cut short: start the next one on its own
        write_text_atomic(out, "".join(_line(r) for r in done))
    with out.open("a") as f:

        def todo(arena: str, position: str) -> list[tuple[int, str, str]]:
            return [(s, sensor, v) for s in range(seeds) for sensor in sensors for v in variants
                    if (arena, position, s, sensor, v) not in have]  # fmt: skip

        for sc, cells in scenes(pairs, todo, seeds=seeds, step_factor=step_factor, resolution_m=resolution_m):
            for seed, sensor, variant in cells:
                fusion, model = variants[variant]
                settings = DECONVOLVED.get(variant)
                figures = judge(sc.cfg, sc.seeded(seed), sensor, fusion, model, truth=sc.truth, vis=sc.vis,
                                bounds=sc.bounds, deconvolve=settings)  # fmt: skip
                row = {"arena": sc.arena, "position": sc.position, "seed": seed, "sensor": sensor,
                       "variant": variant, "sensor_model": model_name(model),
                       "step_factor": step_factor, "resolution_m": resolution_m, **figures,
                       **({} if settings is None else {"deconvolve": settings.to_dict()}),
                       **({} if extra is None else extra(sc, variant, model))}  # fmt: skip
                f.write(_line(row))
                f.flush()


def run(out: Path, *, arenas: list[str], positions: list[str] | None, variants: list[str], seeds: int,
        resolution_m: float, step_factor: float) -> None:  # fmt: skip
    """The table's maps (:func:`run_cells` of ``variants`` of :data:`VARIANTS`, every sensor), each row saying
    whether its scene is held out of the learned model's fit."""
    run_cells(out, {v: VARIANTS[v] for v in variants}, scene_pairs(arenas, positions), seeds=seeds, sensors=SENSORS,
              resolution_m=resolution_m, step_factor=step_factor,
              extra=lambda sc, _v, _m: {"heldout_for_learned": (sc.arena, sc.position) not in TRAINED})  # fmt: skip


def _line(row: dict[str, Any]) -> str:
    """A row as its JSON line (without the line number :func:`_read` adds)."""
    return json.dumps({k: v for k, v in row.items() if k != "_line"}) + "\n"


def _diff(p: Any, digits: int = 3) -> str:
    d = p.difference
    return f"{d.mean:+.{digits}f} [{d.lo:+.{digits}f}, {d.hi:+.{digits}f}]"


#: The summary's figures, each a mean with its interval over the cells: (row key, column title, digits).
FIGURES = (("f1_own", "F1 own", 3), ("f1", "F1", 3), ("precision_own", "precision own", 3),
           ("completeness_own", "completeness own", 3), ("pr_auc_own", "pr_auc own", 3),
           ("false_free_rate", "false_free_rate", 4), ("f1_own_at_0.5", "F1 own at 0.5", 3),
           ("f1_at_0.5", "F1 at 0.5", 3))  # fmt: skip
Value = dict[tuple[str, str, int, str, str], dict[str, Any]]


def summarise(path: Path, heldout_only: bool, variants: list[str]) -> None:
    current_cells(path, _read(path), {v: VARIANTS[v] for v in variants if v in VARIANTS}, then="left out")
    rows = [r for r in _read(path) if _current(r) and r["variant"] in variants]
    if heldout_only:
        rows = [r for r in rows if r["heldout_for_learned"]]
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    value: Value = {}
    for r in rows:
        by[r["variant"], r["sensor"]].append(r)
        value[_cell(r)] = r
    n_cells = len({(r["arena"], r["position"], r["seed"]) for r in rows})
    print(f"means over {n_cells} arena x position x seed cells (step factor "
          f"{sorted({r['step_factor'] for r in rows})}, {sorted({r['resolution_m'] for r in rows})} m), "
          "each with its 95 % bootstrap interval over the cells; differences paired over the cells")  # fmt: skip
    diff_cols = [f"{name} − {rival}" for rival in RIVALS for name in ("F1 own", "F1")]
    titles = [t for _, t, _ in FIGURES] + diff_cols
    print("| variant | sensor | threshold | " + " | ".join(titles) + " |")
    print("|---|---|---|" + "---|" * len(titles))
    for variant in [v for v in VARIANTS if v in variants]:
        for sensor in SENSORS:
            rs = by[variant, sensor]
            if not rs:
                continue
            # Rows of a run before a figure was recorded lack it: the figure's mean is over the rows that have it.
            figures = [mean_ci([r.get(k, math.nan) for r in rs]).text(digits) for k, _, digits in FIGURES]
            diffs = []
            for rival in RIVALS:
                found = [(r, value.get((*_cell(r)[:4], rival))) for r in rs]
                pairs = [(r, o) for r, o in found if o is not None]
                diffs += [_diff(paired([r[k] for r, _ in pairs], [o[k] for _, o in pairs])) if pairs else ""
                          for k in ("f1_own", "f1")]  # fmt: skip
            thresholds = "/".join(f"{t:g}" for t in sorted({r["threshold"] for r in rs}))
            print(f"| {variant} | {sensor} | {thresholds} | {' | '.join(figures)} | {' | '.join(diffs)} |")
    for candidate in CANDIDATES:
        _per_cell(rows, value, candidate)
        _targets(rows, candidate)


def _per_cell(rows: list[dict[str, Any]], value: Value, candidate: str, rivals: tuple[str, ...] = RIVALS) -> None:
    """The issue's target, cell by cell: ``candidate`` against each of ``rivals`` in every arena x position x
    sensor cell, paired over the seeds, the claim holding where the interval lies above zero."""
    cells = sorted({(r["arena"], r["position"], r["sensor"]) for r in rows if r["variant"] == candidate})
    if not cells:
        return
    print(f"\n{candidate} against its rivals per arena x position x sensor cell (paired over seeds, 95 % bootstrap):")
    print(f"| arena | position | sensor | seeds | {candidate} F1 own | " + " | ".join(
        f"F1 own − {r} | F1 − {r}" for r in rivals) + " |")  # fmt: skip
    print("|---|---|---|---|---|" + "---|---|" * len(rivals))
    held = {(rival, k): 0 for rival in rivals for k in ("f1_own", "f1")}
    for arena, position, sensor in cells:
        seeds = sorted(s for (a, p, s, se, v) in value if (a, p, se, v) == (arena, position, sensor, candidate))
        mine = [value[arena, position, s, sensor, candidate] for s in seeds]
        out = []
        for rival in rivals:
            theirs = [value.get((arena, position, s, sensor, rival)) for s in seeds]
            for k in ("f1_own", "f1"):
                if any(t is None for t in theirs):
                    out.append("")
                    continue
                p = paired([m[k] for m in mine], [t[k] for t in theirs if t is not None])
                holds = p.holds and p.n >= MIN_SEEDS
                held[rival, k] += holds
                out.append(_diff(p, 4) + (" ✓" if holds else ""))
        f1_own = float(np.mean([m["f1_own"] for m in mine]))
        print(f"| {arena} | {position} | {sensor} | {len(seeds)} | {f1_own:.3f} | {' | '.join(out)} |")
    for (rival, k), n in held.items():
        print(f"{candidate} beats {rival} in {k} with the interval above zero in {n} of {len(cells)} cells")


def _targets(rows: list[dict[str, Any]], candidate: str) -> None:
    """The issue's accuracy targets for ``candidate``, arena by arena (the issue asks them of every arena): the
    mean F1 against the own mask with its interval over the arena's position x seed cells, and the false-free
    rate."""
    mine = [r for r in rows if r["variant"] == candidate]
    if not mine:
        return
    print(f"\n{candidate} against the issue's targets (F1 own: ir >= {F1_TARGET['ir']}, sonar >= "
          f"{F1_TARGET['sonar']}, both >= {F1_TARGET['both']}; false_free_rate <= {FALSE_FREE_TARGET}):")  # fmt: skip
    print("| arena | sensor | cells | F1 own | F1 target | false_free_rate | false-free target |")
    print("|---|---|---|---|---|---|---|")
    for arena in sorted({r["arena"] for r in mine}):
        for sensor in SENSORS:
            rs = [r for r in mine if (r["arena"], r["sensor"]) == (arena, sensor)]
            if not rs:
                continue
            f1 = mean_ci([r["f1_own"] for r in rs])
            ffr = mean_ci([r["false_free_rate"] for r in rs])
            f1_met = "met" if f1.mean >= F1_TARGET[sensor] else "not met"
            ffr_met = "met" if ffr.mean <= FALSE_FREE_TARGET else "not met"
            print(f"| {arena} | {sensor} | {len(rs)} | {f1.text()} | {f1_met} | {ffr.text(4)} | {ffr_met} |")


def _names(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="JSON lines, appended to (resumed) if they exist")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--step-factor", type=float, default=1.0, help="the raster's step times this (1: the experiment's)")
    p.add_argument("--arenas", type=_names, default=["yellow", "orange", "red"])
    p.add_argument("--positions", type=_names, default=None, help="default: each arena's positions")
    p.add_argument("--variants", type=_names, default=list(VARIANTS), help=f"of {', '.join(VARIANTS)}")
    p.add_argument("--summary-only", action="store_true")
    p.add_argument("--heldout-only", action="store_true", help="only the scenes the learned model was not fit on")
    a = p.parse_args()
    unknown = [v for v in a.variants if v not in VARIANTS]
    if unknown:
        p.error(f"unknown variant(s) {', '.join(unknown)}: choose from {', '.join(VARIANTS)}")
    if not a.summary_only:
        run(a.out, arenas=a.arenas, positions=a.positions, variants=a.variants, seeds=a.seeds,
            resolution_m=a.resolution, step_factor=a.step_factor)  # fmt: skip
    summarise(a.out, a.heldout_only, a.variants)


if __name__ == "__main__":
    main()
