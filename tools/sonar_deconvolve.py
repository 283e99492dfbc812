"""Deconvolving the sonar's beam with local planes, beside the fusions that judge each voxel on its own.

Issue 15's sonar target (F1 own >= 0.85) lies beyond the carving ceiling of session 9 (README "What one viewpoint
can show": 0.697 for the ideal readings' carving), which binds any method that judges each voxel on its own. A
method that uses the surface's continuity across neighbouring readings is not bound by it:
:mod:`rescuemap.mapping.deconvolve` fits each reading's local plane from its neighbours and fuses the plane's
virtual line readings within the echo band (``build_map(..., deconvolve=True)``: log-odds, ``DEFAULT_MODEL``, the
sonar's error curve; no-returns stay cones).

For each arena x position x seed cell (:func:`compare_models.scenes`, the experiment's raster) and sensor
(``--sensors``, default sonar and both) it writes rows of:

* ``deconv``: the seed's noisy readings deconvolved (``--options``: settings of
  :class:`~rescuemap.mapping.deconvolve.Deconvolution` as JSON, the rest default; each row records them all under
  ``deconvolve``, and a summary names those that differ from today's defaults);
* ``deconv_ideal``: the scan's ideal readings deconvolved with E = 0 (``Scan.sonar_ideal_m``, as the carving
  ceiling takes them): the method's own ceiling, the same for every seed;
* ``default``, ``dumb`` and ``carve_half``: compare_models' variants on the same readings (``--rivals``).

Every map is judged as compare_models judges it (:func:`compare_models.judge_map`, at its preset's threshold:
0.7 for the deconvolved maps, log-odds with the default model), with where its false positives lie
(:func:`sonar_ceiling.decompose`: on a true surface but off the own mask, or more than three voxels from any),
the CPU and wall seconds its build took (``build_cpu_s``, ``build_wall_s``), the readings it fused (virtual rays
counted one by one, a plane cone as one: ``readings_fused``) and its voxel updates (``voxel_updates``).
``--options '{"grazing_voxels": 2.0, "form": "plane_cone"}'`` fuses each echo as its plane cone
(:mod:`rescuemap.mapping.planecone`) instead of its virtual rays. ``--maps DIR`` also saves the
deconvolved maps. Writes one JSON line per map to ``--out``, resumed: a map there with the same method, options
and (for the rivals) model and fusion is skipped; ``--summary`` prints the means over the cells with 95 %
bootstrap intervals (:func:`~rescuemap.experiment.stats.mean_ci`) and the paired differences of ``deconv``'s F1
own minus each rival's, over all cells and cell by cell (paired over the seeds).

    PYTHONPATH=src python tools/sonar_deconvolve.py --out deconv.jsonl [--arenas yellow,orange,red]
        [--positions 1,2,3] [--seeds 1] [--sensors sonar,both] [--options '{"refine": 0}'] [--maps DIR]
        [--line-band-share 0]
    PYTHONPATH=src python tools/sonar_deconvolve.py --summary deconv.jsonl [more.jsonl ...] [--arenas orange,red]
        [--min-seed 1]
    PYTHONPATH=src python tools/sonar_deconvolve.py --cost [--arenas yellow --positions 1,2,3] [--min-seed 0]
        [--options '{"grazing_voxels": 2.0}']
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_models import DECONVOLVED, VARIANTS, judge_map, raster_map, scene_pairs, scenes, stale
from compare_models import _read as read_rows
from sonar_ceiling import decompose

from rescuemap.agent.build import build_map
from rescuemap.errors import ConfigError
from rescuemap.experiment.metrics import dilate_keys
from rescuemap.experiment.stats import mean_ci, paired
from rescuemap.experiment.visibility import VISIBILITY_VERSION
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.models import DEFAULT_MODEL, Spread, resolve_model
from rescuemap.mapping.presets import occupied_threshold

#: The deconvolved maps' methods (noisy readings, ideal readings with E = 0).
DECONV = ("deconv", "deconv_ideal")
#: compare_models' variants built beside them by default.
RIVALS = ("default", "dumb", "carve_half")
FIGURES = (("f1_own", "F1 own", 3), ("precision_own", "precision own", 3), ("completeness_own", "completeness own", 3),
           ("pr_auc_own", "pr_auc own", 3), ("false_free_rate", "false_free_rate", 4),
           ("f1_own_at_0.5", "F1 own at 0.5", 3),
           ("fp_on_surface_share", "FP on a surface", 3), ("fp_in_air_share", "FP > 3 voxels off", 3),
           ("build_cpu_s", "build CPU s", 1))  # fmt: skip


def _tag(options: dict[str, Any], line_band_share: float) -> str:
    """The options of a deconvolved map as one key: its settings and its model's line band share (1, today's
    model, adds nothing, so rows of before the share are of share 1)."""
    return json.dumps({**options, **({} if line_band_share == 1.0 else {"line_band_share": line_band_share})},
                      sort_keys=True)  # fmt: skip


def _options(row: dict[str, Any]) -> dict[str, Any]:
    """A deconvolved row's settings; a row of before ``form`` existed is of the rays form (its maps are built bit
    for bit as they were)."""
    options = dict(row.get("deconvolve") or {})
    if row["method"] in DECONV and options:
        options.setdefault("form", "rays")
    return options


def _key(row: dict[str, Any]) -> tuple[str, str, int, str, str, str]:
    """A row's cell, method and options (as sorted JSON; rivals have none)."""
    options = _options(row)
    tag = (
        _tag(options, float(row.get("line_band_share", 1.0)))
        if row["method"] in DECONV
        else json.dumps(options, sort_keys=True)
    )
    return row["arena"], str(row["position"]), int(row["seed"]), row["sensor"], row["method"], tag


def _current(row: dict[str, Any]) -> bool:
    """Whether a rival's row is of its variant as compare_models defines it now (a deconvolved row always is: its
    options are part of its key)."""
    if row["method"] in DECONV:
        return True
    return row["method"] in VARIANTS and not stale(row, *VARIANTS[row["method"]], DECONVOLVED.get(row["method"]))


def deconvolved(sc: Any, seed: int, sensor: str, settings: Deconvolution, *, ideal: bool,
                line_band_share: float = 1.0) -> tuple[Any, float, float]:  # fmt: skip
    """The deconvolved map of ``sensor`` from the scene's seeded (or ideal) readings and its build's CPU and wall
    seconds:
    log-odds with the default model, its lines' band at ``line_band_share`` (the virtual rays' and the IR's)."""
    default = resolve_model(DEFAULT_MODEL)
    if not isinstance(default, Spread):  # the share is the spread model's
        raise SystemExit(f"--line-band-share needs the spread model as the default, not {default.name!r}")
    model = replace(default, line_band_share=line_band_share)
    c0, w0 = time.process_time(), time.perf_counter()
    m = build_map(sc.seeded(seed), sensor, ideal=ideal, fusion=LogOdds(), specs=dict(sc.cfg.specs),
                  resolution_m=sc.cfg.map.resolution_m, model=model, bounds_m=sc.bounds,
                  deconvolve=settings)  # fmt: skip
    return m, time.process_time() - c0, time.perf_counter() - w0


def run(out: Path, *, arenas: list[str], positions: list[str] | None, seeds: int, sensors: list[str],
        rivals: list[str], settings: Deconvolution, resolution_m: float, maps: Path | None,
        line_band_share: float = 1.0) -> None:  # fmt: skip
    done = read_rows(out)
    if {(r["resolution_m"], r["visibility_version"]) for r in done} - {(resolution_m, VISIBILITY_VERSION)}:
        raise SystemExit(f"{out} holds rows of another grid or visibility version: use another --out")
    have = {_key(r) for r in done if _current(r)}
    options = settings.to_dict()
    tag = _tag(options, line_band_share)
    methods = [*DECONV, *rivals]
    if done and not out.read_text().endswith("\n"):  # a line cut short by a kill: dropped, the rest kept
        out.write_text("".join(json.dumps({k: v for k, v in r.items() if k != "_line"}) + "\n" for r in done))
    if maps is not None:
        maps.mkdir(parents=True, exist_ok=True)

    def key(arena: str, position: str, seed: int, sensor: str, method: str) -> tuple[str, str, int, str, str, str]:
        return arena, position, seed, sensor, method, tag if method in DECONV else "{}"

    with out.open("a") as f:

        def todo(arena: str, position: str) -> list[tuple[int, str]]:
            return [(s, se) for s in range(seeds) for se in sensors
                    if any(key(arena, position, s, se, m) not in have for m in methods)]  # fmt: skip

        for sc, cells in scenes(scene_pairs(arenas, positions), todo, seeds=seeds, step_factor=1.0,
                                resolution_m=resolution_m):  # fmt: skip
            ideal: dict[str, tuple[Any, float, float]] = {}
            for seed, sensor in cells:
                base = {"arena": sc.arena, "position": sc.position, "seed": seed, "sensor": sensor,
                        "step_factor": 1.0, "resolution_m": resolution_m}  # fmt: skip
                near_own = dilate_keys(sc.vis.mask_of(sensor), sc.cfg.evaluation.tolerance_voxels)
                for method in methods:
                    if key(sc.arena, sc.position, seed, sensor, method) in have:
                        continue
                    extra: dict[str, Any] = {}
                    if method in DECONV:
                        if method == "deconv_ideal":
                            if sensor not in ideal:  # the ideal readings are every seed's
                                ideal[sensor] = deconvolved(sc, seed, sensor, settings, ideal=True,
                                                            line_band_share=line_band_share)  # fmt: skip
                            m, cpu, wall = ideal[sensor]
                        else:
                            m, cpu, wall = deconvolved(sc, seed, sensor, settings, ideal=False,
                                                 line_band_share=line_band_share)  # fmt: skip
                        threshold = occupied_threshold("logodds", DEFAULT_MODEL)
                        extra = {
                            "deconvolve": options,
                            "readings_fused": int(m.stats.readings),
                            "voxel_updates": int(m.stats.voxel_updates),
                            "build_wall_s": wall,
                            **({} if line_band_share == 1.0 else {"line_band_share": line_band_share}),
                        }
                        if maps is not None:
                            m.save(maps / f"{sc.arena}_{sc.position}_{seed}_{sensor}_{method}.npz")
                    else:
                        fusion, model = VARIANTS[method]
                        c0 = time.process_time()
                        m = raster_map(sc.cfg, sc.seeded(seed), sensor, fusion, model, bounds=sc.bounds,
                                       deconvolve=DECONVOLVED.get(method))  # fmt: skip
                        cpu = time.process_time() - c0
                        threshold = occupied_threshold(fusion.name, model)
                        extra = {"sensor_model": model}
                        if method in DECONVOLVED:
                            extra["deconvolve"] = DECONVOLVED[method].to_dict()
                    judged = judge_map(sc.cfg, m, sensor, threshold, truth=sc.truth, vis=sc.vis)
                    empty = np.empty(0, np.int64)  # no carving decomposition here: sonar_ceiling's
                    where = decompose(m, threshold, near_own, empty, sc.truth)
                    row = {**base, "method": method, **extra, "build_cpu_s": cpu, **judged,
                           "false_positive": where["false_positive"],
                           "fp_on_surface_share": where["fp_on_surface_share"],
                           "fp_in_air_share": where["fp_in_air_share"]}  # fmt: skip
                    f.write(json.dumps(row) + "\n")
                    f.flush()


def cost(*, arenas: list[str], positions: list[str] | None, seed: int, settings: Deconvolution,
         resolution_m: float, repeats: int = 3) -> list[dict[str, Any]]:  # fmt: skip
    """The cost of each form of ``settings`` on the sonar sweep of each arena x position (seed ``seed``): one row
    per form with the echoes deconvolved, their voxel updates per echo (the plane cone's own count; the rays' the
    map's updates less those of the same sweep's other readings alone) and the median wall seconds of the sweep's
    insertion (planes included, ``repeats`` runs, after one that compiles); log-odds, the default model."""
    from rescuemap.mapping.planecone import insert_deconvolved
    from rescuemap.mapping.voxelmap import VoxelMap

    model = resolve_model("default")
    rows = []
    for sc, _ in scenes(scene_pairs(arenas, positions), lambda a, p: [seed], seeds=seed + 1, step_factor=1.0,
                        resolution_m=resolution_m):  # fmt: skip
        spec = sc.cfg.specs["sonar"]
        b = sc.seeded(seed).batch("sonar", ideal=False)
        poses, dist = b.sensor2world, b.distance_m
        which = np.zeros(dist.size, np.int64)
        for form in ("rays", "plane_cone"):
            chosen = replace(settings, form=form)
            walls, done, m = [], None, None
            for _ in range(repeats + 1):
                m = VoxelMap(resolution_m, LogOdds(), model=model, bounds_m=sc.bounds, deconvolve=None)
                w0 = time.perf_counter()
                done = insert_deconvolved(m, [spec], which, poses, dist, chosen)
                walls.append(time.perf_counter() - w0)
            assert done is not None and m is not None
            echoes = int(done.deconvolved.sum())
            if form == "plane_cone":
                updates = int(done.echo_voxels.sum())
            else:
                rest = VoxelMap(resolution_m, LogOdds(), model=model, bounds_m=sc.bounds, deconvolve=None)
                keep = ~done.deconvolved
                rest.insert_mixed([spec], which[keep], poses[keep], dist[keep])
                updates = int(m.stats.voxel_updates - rest.stats.voxel_updates)
            rows.append({"arena": sc.arena, "position": sc.position, "seed": seed, "form": form,
                         "readings": int(dist.size), "echoes_deconvolved": echoes,
                         "updates_per_echo": updates / max(echoes, 1), "map_updates": int(m.stats.voxel_updates),
                         "wall_s": float(np.median(walls[1:]))})  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    return rows


def _label(row: dict[str, Any]) -> str:
    """A row's method, with the deconvolution settings that differ from today's defaults."""
    if row["method"] not in DECONV:
        return str(row["method"])
    base = Deconvolution().to_dict()
    mine = _options(row)
    # A setting the row lacks (measured before it existed) shows as null: that map was built without it.
    diff = {k: mine.get(k) for k in sorted({*base, *mine}) if base.get(k) != mine.get(k)}
    share = float(row.get("line_band_share", 1.0))
    return (str(row["method"]) + (f" {json.dumps(diff, sort_keys=True)}" if diff else "")
            + ("" if share == 1.0 else f" line_band_share {share:g}"))  # fmt: skip


def _diff(p: Any, digits: int = 3) -> str:
    d = p.difference
    return f"{d.mean:+.{digits}f} [{d.lo:+.{digits}f}, {d.hi:+.{digits}f}]" + (" ✓" if p.holds else "")


def summarise(paths: list[Path], *, arenas: list[str] | None = None, min_seed: int = 0) -> None:
    """The tables of the rows of ``paths`` (of ``arenas`` only, and seeds from ``min_seed``: the cells held out of
    a fit on the others)."""
    # A map measured in two files (a copy resumed by two processes) counts once: the last line of its key.
    rows = [r for r in {_key(r): r for path in paths for r in read_rows(path) if _current(r)}.values()
            if (arenas is None or r["arena"] in arenas) and int(r["seed"]) >= min_seed]  # fmt: skip
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    value: dict[tuple[str, str, int, str, str], dict[str, Any]] = {}
    for r in rows:
        by[r["sensor"], _label(r)].append(r)
        value[(r["arena"], str(r["position"]), int(r["seed"]), r["sensor"], _label(r))] = r
    cells = sorted({(r["arena"], str(r["position"]), int(r["seed"])) for r in rows})
    print(f"means over {len(cells)} arena x position x seed cells, each with its 95 % bootstrap interval")
    present = {r["method"] for r in rows if r["method"] not in DECONV}
    rivals = [m for m in RIVALS if m in present] + sorted(present - set(RIVALS))
    cols = [t for _, t, _ in FIGURES] + [f"F1 own − {m}" for m in rivals]
    print("| sensor | method | cells | " + " | ".join(cols) + " |")
    print("|---|---|---|" + "---|" * len(cols))
    for (sensor, label), rs in sorted(by.items()):
        figures = [mean_ci([float(r.get(k, math.nan)) for r in rs]).text(d) for k, _, d in FIGURES]
        diffs = []
        for rival in rivals:
            pairs = [(r, value.get((r["arena"], str(r["position"]), int(r["seed"]), sensor, rival))) for r in rs]
            got = [(a, b) for a, b in pairs if b is not None]
            diffs.append(_diff(paired([a["f1_own"] for a, _ in got], [b["f1_own"] for _, b in got])) if got else "")
        print(f"| {sensor} | {label} | {len(rs)} | {' | '.join(figures)} | {' | '.join(diffs)} |")
    for label in sorted({_label(r) for r in rows if r["method"] == "deconv"}):
        _per_cell(rows, value, label, rivals)


def _per_cell(rows: list[dict[str, Any]], value: dict[Any, dict[str, Any]], label: str, rivals: list[str]) -> None:
    """``label``'s F1 own and false-free rate per arena x position x sensor cell (means over the seeds) and its F1
    own minus each rival's, paired over the seeds (✓: the 95 % interval above zero, two seeds or more); then per
    sensor the lowest cell's F1 own, the highest cell's false-free rate and the cells each rival is beaten in."""
    cells = sorted({(r["arena"], str(r["position"]), r["sensor"]) for r in rows if _label(r) == label})
    print(f"\n{label} per arena x position x sensor cell, F1 own (paired over seeds, 95 % bootstrap):")
    print("| arena | position | sensor | seeds | F1 own | false_free_rate | " + " | ".join(f"− {m}" for m in rivals)
          + " |")  # fmt: skip
    print("|---|---|---|---|---|---|" + "---|" * len(rivals))
    worst: dict[str, list[tuple[float, float]]] = defaultdict(list)
    beaten: dict[tuple[str, str], int] = defaultdict(int)
    for arena, position, sensor in cells:
        seeds = sorted(s for (a, p, s, se, lab) in value if (a, p, se, lab) == (arena, position, sensor, label))
        mine = [value[arena, position, s, sensor, label] for s in seeds]
        out = []
        for rival in rivals:
            theirs = [value.get((arena, position, s, sensor, rival)) for s in seeds]
            if any(t is None for t in theirs):
                out.append("")
                continue
            p = paired([m["f1_own"] for m in mine], [t["f1_own"] for t in theirs if t is not None])
            out.append(_diff(p, 4) if len(seeds) > 1 else f"{p.difference.mean:+.4f}")
            beaten[sensor, rival] += int(len(seeds) > 1 and p.holds)
        f1 = float(np.mean([m["f1_own"] for m in mine]))
        ffr = float(np.mean([m["false_free_rate"] for m in mine]))
        worst[sensor].append((f1, ffr))
        print(f"| {arena} | {position} | {sensor} | {len(seeds)} | {f1:.3f} | {ffr:.4f} | {' | '.join(out)} |")
    for sensor, got in sorted(worst.items()):
        wins = ", ".join(f"{m} in {beaten[sensor, m]} of {len(got)}" for m in rivals)
        print(f"{sensor}: lowest cell F1 own {min(f for f, _ in got):.3f}, highest cell false_free_rate "
              f"{max(x for _, x in got):.4f} ({sum(x <= 0.01 for _, x in got)} of {len(got)} cells <= 0.01); "
              f"beats {wins} with the interval above zero")  # fmt: skip


def _names(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="JSON lines, appended to (resumed) if they exist")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--arenas", type=_names, default=["yellow", "orange", "red"])
    p.add_argument("--positions", type=_names, default=None, help="default: each arena's positions")
    p.add_argument("--sensors", type=_names, default=["sonar", "both"])
    p.add_argument("--rivals", type=_names, default=list(RIVALS), help="compare_models variants built beside")
    p.add_argument("--options", type=json.loads, default={},
                   help="Deconvolution settings as JSON (the rest default)")  # fmt: skip
    p.add_argument(
        "--line-band-share",
        type=float,
        default=1.0,
        help="the default model's line band share for the deconvolved maps (rays and IR; 1: today's)",
    )
    p.add_argument("--maps", type=Path, default=None, help="save the deconvolved maps in this folder")
    p.add_argument("--summary", type=Path, nargs="+", default=None, help="summarise these files (no run)")
    p.add_argument("--min-seed", type=int, default=0,
                   help="with --summary: only seeds from this one (a fit on seed 0 held the rest out)")  # fmt: skip
    p.add_argument("--cost", action="store_true",
                   help="measure each form's voxel updates per echo and insertion time on the sonar sweeps "
                        "(seed --min-seed) instead of building maps")  # fmt: skip
    a = p.parse_args()
    if a.cost:
        try:
            settings = Deconvolution.from_dict(a.options)
        except (TypeError, ConfigError) as err:
            p.error(f"--options: {err}")
        cost(arenas=a.arenas, positions=a.positions, seed=a.min_seed, settings=settings, resolution_m=a.resolution)
        return
    if a.summary:
        summarise(a.summary, arenas=a.arenas, min_seed=a.min_seed)
        return
    if a.out is None:
        p.error("--out is required unless --summary is given")
    bad = [s for s in a.sensors if s not in ("sonar", "both")]
    if bad:
        p.error(f"unknown sensor(s) {', '.join(bad)}: choose from sonar, both (the IR alone has no cone)")
    unknown = [v for v in a.rivals if v not in VARIANTS]
    if unknown:
        p.error(f"unknown rival(s) {', '.join(unknown)}: choose from {', '.join(VARIANTS)}")
    if not isinstance(a.options, dict):
        p.error(f"--options must be a JSON object, got {a.options!r}")
    try:  # a misspelt setting is refused now, not after the first scan
        settings = Deconvolution.from_dict(a.options)
    except (TypeError, ConfigError) as err:
        p.error(f"--options: {err}")
    if not 0.0 <= a.line_band_share <= 1.0:
        p.error(f"--line-band-share must be in [0, 1], got {a.line_band_share}")
    run(a.out, arenas=a.arenas, positions=a.positions, seeds=a.seeds, sensors=a.sensors, rivals=a.rivals,
        settings=settings, resolution_m=a.resolution, maps=a.maps, line_band_share=a.line_band_share)  # fmt: skip
    summarise([a.out])


if __name__ == "__main__":
    main()
