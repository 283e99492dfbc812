"""Compare the inverse sensor models on the simulator's arenas: the measurement behind the default model.

For each arena (yellow, orange, red) and position (1, 2, 3) the agent scans once (the experiment's raster, made
coarser by ``--step-factor``); each noise seed redraws the readings (:func:`~rescuemap.experiment.work.
seeded_scan`, held-out stops left out) and each variant builds the sonar, IR and fused maps, judged by the
experiment's :func:`~rescuemap.experiment.evaluate.truth_metrics` (coverage-aware F1 against the visible-surface
mask, ``pr_auc``, the held-out beams' ``false_free_rate``). Writes one JSON line per map to ``--out`` and prints
the table of means, with the paired 95 % interval of each model's F1 minus the dumb method's and OctoMap's
(``constant``) over every arena x position x seed cell.

    python tools/compare_models.py --out models.jsonl [--seeds 5] [--resolution 0.02] [--step-factor 4]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from rescuemap.agent.scan import build_map
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import truth_metrics
from rescuemap.experiment.work import make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.mapping.fusion import Bayes, Dumb, LogOdds

#: (variant, fusion, sensor model): the thesis's methods beside log-odds with each model.
VARIANTS = (
    ("dumb", Dumb(), "murphy"),
    ("thesis", Bayes(prior=0.98), "murphy"),
    ("logodds_murphy", LogOdds(), "murphy"),
    ("logodds_bounded", LogOdds(), "bounded"),
    ("constant", LogOdds(), "constant"),
    ("logodds_elfes", LogOdds(), "elfes"),
    ("logodds_learned", LogOdds(), "learned"),
)
#: The scenes the shipped learned model was fitted on (its file's ``fit.train``): its scores there are not
#: held out.
TRAINED = {("yellow", "1"), ("yellow", "2"), ("orange", "1"), ("orange", "2")}


def run(out: Path, seeds: int, resolution_m: float, step_factor: float) -> None:
    with out.open("w") as f:
        for arena in ("yellow", "orange", "red"):
            base = ExperimentConfig(arena=arena)
            cfg = replace(base, scan=replace(base.scan, step_rad=base.scan.step_rad * step_factor),
                          map=replace(base.map, resolution_m=resolution_m),
                          noise=replace(base.noise, seeds=seeds))  # fmt: skip
            truth = make_truth(cfg)
            bounds = map_bounds(cfg)
            for position in cfg.positions:
                t0 = time.time()
                scan = scan_position(cfg, position)
                vis = make_visibility(cfg, scan, truth)
                for seed in range(seeds):
                    seeded = seeded_scan(cfg, scan, seed)
                    for sensor in ("sonar", "ir", "both"):
                        for variant, fusion, model in VARIANTS:
                            m = build_map(seeded, sensor, ideal=False, fusion=fusion, specs=dict(cfg.specs),
                                          resolution_m=resolution_m, model=model, bounds_m=bounds)  # fmt: skip
                            j = truth_metrics(m, truth, vis, tolerance_voxels=cfg.evaluation.tolerance_voxels)
                            row = {"arena": arena, "position": position, "seed": seed, "sensor": sensor,
                                   "variant": variant, "sensor_model": model, "f1": j.truth.f1,
                                   "precision": j.truth.precision, "completeness": j.truth.completeness,
                                   "pr_auc": j.truth.pr_auc, "false_free_rate": j.heldout.false_free_rate,
                                   "heldout_for_learned": (arena, position) not in TRAINED}  # fmt: skip
                            f.write(json.dumps(row) + "\n")
                f.flush()
                print(f"{arena} {position}: {time.time() - t0:.0f} s", flush=True)


def _ci(d: np.ndarray) -> str:
    half = 1.96 * float(np.std(d, ddof=1)) / math.sqrt(d.size) if d.size > 1 else math.nan
    return f"{float(np.mean(d)):+.3f} ± {half:.3f}"


def summarise(path: Path, heldout_only: bool) -> None:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    if heldout_only:
        rows = [r for r in rows if r["heldout_for_learned"]]
    by = defaultdict(list)
    cell = {}
    for r in rows:
        by[r["variant"], r["sensor"]].append(r)
        cell[r["variant"], r["sensor"], r["arena"], r["position"], r["seed"]] = r["f1"]
    print("| variant | sensor | F1 | precision | completeness | pr_auc | false_free_rate | F1 − dumb | F1 − constant |")
    print("|---|---|---|---|---|---|---|---|---|")
    for variant, _, _ in VARIANTS:
        for sensor in ("sonar", "ir", "both"):
            rs = by[variant, sensor]
            if not rs:
                continue
            mean = {k: float(np.nanmean([r[k] for r in rs])) for k in
                    ("f1", "precision", "completeness", "pr_auc", "false_free_rate")}  # fmt: skip
            keys = [(r["arena"], r["position"], r["seed"]) for r in rs]
            diffs = [np.array([cell[variant, sensor, *k] - cell[other, sensor, *k] for k in keys])
                     for other in ("dumb", "constant")]  # fmt: skip
            print(f"| {variant} | {sensor} | {mean['f1']:.3f} | {mean['precision']:.3f} | "
                  f"{mean['completeness']:.3f} | {mean['pr_auc']:.3f} | {mean['false_free_rate']:.4f} | "
                  f"{_ci(diffs[0])} | {_ci(diffs[1])} |")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--step-factor", type=float, default=4.0)
    p.add_argument("--summary-only", action="store_true")
    p.add_argument("--heldout-only", action="store_true", help="only the scenes the learned model was not fit on")
    a = p.parse_args()
    if not a.summary_only:
        run(a.out, a.seeds, a.resolution, a.step_factor)
    summarise(a.out, a.heldout_only)


if __name__ == "__main__":
    main()
