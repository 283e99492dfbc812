"""Issue 15, session 8: the ``spread`` model's Region II with its angular fall-off (``Spread(free_falloff=True)``,
session 7's default) against without it (``Spread(free_falloff=False)``, the default since), beside the thesis's
``dumb`` method, at the experiment's raster.

The maps and their judgement are ``tools/compare_models.py``'s (the same scans, noise seeds, masks, thresholds
and row keys, through its constants and the experiment's functions), but a variant here is a model object, not
a model name, so that a parameter the command line cannot name is measured: ``spread_flat``'s rows carry
``sensor_model`` ``spread`` (its preset's threshold, 0.7) and the model's table under ``model``.

Writes one JSON line per map to ``--out`` (resumed as compare_models resumes: the maps there are skipped, a map
of another model or fusion measured again, another raster, grid or visibility version refused);
``--share K/N`` runs every N-th arena x position from the K-th, so that two processes split the work, their
files read together by ``--summary``. The summary: each variant's means per sensor with their 95 % bootstrap
intervals over the cells, the paired differences ``spread_flat`` minus ``spread`` over the cells, and per arena x
position x sensor cell each candidate against ``dumb``, paired over the seeds.

    PYTHONPATH=src python tools/free_falloff.py --out ff.jsonl [--share 0/2] [--seeds 5] [--step-factor 1]
    PYTHONPATH=src python tools/free_falloff.py --summary ff0.jsonl ff1.jsonl
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_models import SENSORS, run_cells, scene_pairs
from variant_summary import by_cell, current_rows, paired_text, print_means, share

from rescuemap.mapping.fusion import Dumb, Fusion, LogOdds
from rescuemap.mapping.models import Murphy, SensorModel, Spread

#: variant -> (fusion, model).
VARIANTS: dict[str, tuple[Fusion, SensorModel]] = {
    "dumb": (Dumb(), Murphy()),
    "spread": (LogOdds(), Spread(free_falloff=True)),
    "spread_flat": (LogOdds(), Spread(free_falloff=False)),
}
#: The summary's figures: (row key, title, digits).
FIGURES = (("f1_own", "F1 own", 3), ("precision_own", "precision own", 3), ("completeness_own", "completeness own", 3),
           ("pr_auc_own", "pr_auc own", 3), ("false_free_rate", "false_free_rate", 4), ("f1", "F1", 3),
           ("f1_own_at_0.5", "F1 own at 0.5", 3))  # fmt: skip
ARENAS = ("yellow", "orange", "red")


def run(out: Path, *, share: tuple[int, int], seeds: int, resolution_m: float, step_factor: float) -> None:
    """The maps of :data:`VARIANTS` on every ``share[1]``-th arena x position from the ``share[0]``-th
    (:func:`compare_models.run_cells`)."""
    k, n = share
    run_cells(out, dict(VARIANTS), scene_pairs(ARENAS, None)[k::n], seeds=seeds, sensors=SENSORS,
              resolution_m=resolution_m, step_factor=step_factor)  # fmt: skip


def summarise(paths: list[Path]) -> None:
    rows = current_rows(paths, VARIANTS)
    value, scenes = by_cell(rows)
    print_means(rows, value, scenes, VARIANTS, SENSORS, FIGURES)
    print("\nspread_flat − spread, paired over the cells (95 % bootstrap interval of the mean difference):")
    print("| sensor | cells | " + " | ".join(t for _, t, _ in FIGURES) + " |")
    print("|---|---|" + "---|" * len(FIGURES))
    for sensor in SENSORS:
        both = [s for s in scenes if (*s, sensor, "spread") in value and (*s, sensor, "spread_flat") in value]
        if both:
            diffs = [paired_text([value[(*s, sensor, "spread_flat")][k] for s in both],
                           [value[(*s, sensor, "spread")][k] for s in both], d)[0] for k, _, d in FIGURES]  # fmt: skip
            print(f"| {sensor} | {len(both)} | {' | '.join(diffs)} |")
    print("\nper arena x position x sensor cell, F1 own against dumb, paired over the seeds (✓: interval above 0):")
    print("| arena | position | sensor | seeds | dumb | spread | − dumb | spread_flat | − dumb | flat − spread | "
          "flat at 0.5 − dumb |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    wins: dict[str, int] = defaultdict(int)
    cells = sorted({(a, p, se) for a, p, _, se in ((c[0], c[1], c[2], c[3]) for c in value)})
    for arena, position, sensor in cells:
        seeds = [s for a, p, s in scenes if (a, p) == (arena, position)
                 and all((a, p, s, sensor, v) in value for v in VARIANTS)]  # fmt: skip
        if not seeds:
            continue
        f1 = {v: [value[arena, position, s, sensor, v]["f1_own"] for s in seeds] for v in VARIANTS}
        out = [f"{np.mean(f1['dumb']):.3f}"]
        for v in ("spread", "spread_flat"):
            text, holds = paired_text(f1[v], f1["dumb"], 3)
            wins[v] += holds
            out += [f"{np.mean(f1[v]):.3f}", text + (" ✓" if holds else "")]
        out.append(paired_text(f1["spread_flat"], f1["spread"], 3)[0])
        # At 0.5, not the preset's 0.7: whether the threshold alone keeps the model behind dumb in this cell.
        at_half = [value[arena, position, s, sensor, "spread_flat"]["f1_own_at_0.5"] for s in seeds]
        text, holds = paired_text(at_half, f1["dumb"], 3)
        wins["spread_flat at 0.5"] += holds
        out.append(text + (" ✓" if holds else ""))
        print(f"| {arena} | {position} | {sensor} | {len(seeds)} | {' | '.join(out)} |")
    for v in ("spread", "spread_flat", "spread_flat at 0.5"):
        print(f"{v} beats dumb in F1 own with the interval above zero in {wins[v]} of {len(cells)} cells")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="JSON lines, appended to (resumed) if they exist")
    p.add_argument("--share", type=share, default=(0, 1), help="K/N: every N-th arena x position from the K-th")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--step-factor", type=float, default=1.0, help="the raster's step times this (1: the experiment's)")
    p.add_argument("--summary", type=Path, nargs="+", default=None, help="summarise these files (no run)")
    a = p.parse_args()
    if a.summary:
        summarise(a.summary)
        return
    if a.out is None:
        p.error("--out is required unless --summary is given")
    run(a.out, share=a.share, seeds=a.seeds, resolution_m=a.resolution, step_factor=a.step_factor)
    summarise([a.out])


if __name__ == "__main__":
    main()
