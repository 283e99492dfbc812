"""Issue 15, session 10: why the default's IR maps lose to the dumb method's in F1 against the IR's own mask, and
the spread model's ``line_band_share`` that closes the gap, measured at the experiment's raster.

A line's Region I is ``|r - A| <= E`` (E = 1 % of the reading: 2-5 voxels thick at 2-5 m at 0.02 m), while the
dumb method takes E as 0 (one voxel a ray, the reading's own) and the own mask is one voxel a ray with a
tolerance of one voxel. The readings scatter by up to E around the surface already (uniform noise), so under
log-odds every voxel of the band that no other ray's free part reaches (those behind the surface above all)
ends above the export threshold: a shell up to 2E thick. ``Spread(line_band_share=s)`` keeps Region I to
``|r - A| <= s E`` and leaves the rest of the band untouched (Region II still ends at ``A - E``, so a thinner
band carves no more than the whole one).

The maps and their judgement are ``tools/compare_models.py``'s (the same scans, noise seeds, masks, thresholds
and row keys, through its functions): each variant is a fusion and a model object, ``band_S`` the default model
with ``line_band_share`` S (its preset's threshold, 0.7, as the default's). Writes one JSON line per map to
``--out`` as it goes, resumed as compare_models resumes (the maps there skipped, one of another model or fusion
measured again, another raster, grid or visibility version refused); ``--share K/N`` runs every N-th arena x
position from the K-th, so that two processes split the work, their files read together by ``--summary``.

The summary: each variant's means per sensor with their 95 % bootstrap intervals over the arena x position x
seed cells (:func:`~rescuemap.experiment.stats.mean_ci`), and per arena x position x sensor cell each variant
minus ``dumb`` (and minus ``constant``) in F1 own, paired over the seeds (:func:`~rescuemap.experiment.stats.
paired`; a cell holds where the interval lies above zero, on at least two seeds), with the false-free rate.
``--fit-arenas`` names the arenas a share was chosen on: their cells are marked ``fit``, the rest ``held out``,
and the count of cells won is given over the held-out ones apart.

    PYTHONPATH=src python tools/ir_precision.py --out irp.jsonl [--share 0/2] [--seeds 5] [--shares 1,0.5,0.25,0]
    PYTHONPATH=src python tools/ir_precision.py --summary irp0.jsonl irp1.jsonl [--fit-arenas yellow]
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_models import run_cells, scene_pairs
from variant_summary import Cell, Scene, by_cell, current_rows, paired_text, print_means, share

from rescuemap.mapping.fusion import Dumb, Fusion, LogOdds
from rescuemap.mapping.models import Constant, Murphy, SensorModel, Spread, resolve_model

#: The shares measured unless told otherwise: the whole band (today's default), half, a quarter, none (the end
#: point's voxel alone, as the dumb method and OctoMap have it).
SHARES = (1.0, 0.5, 0.25, 0.0)
#: The sensors whose maps hold a line: the IR's and the fused ones (a sonar map has no line to change).
SENSORS = ("ir", "both")
ARENAS = ("yellow", "orange", "red")
RIVALS = ("dumb", "constant")
#: The summary's figures: (row key, title, digits).
FIGURES = (("f1_own", "F1 own", 3), ("precision_own", "precision own", 3), ("completeness_own", "completeness own", 3),
           ("pr_auc_own", "pr_auc own", 3), ("f1", "F1", 3), ("pr_auc", "pr_auc", 3),
           ("false_free_rate", "false_free_rate", 4))  # fmt: skip


def band_name(share: float) -> str:
    """The variant of the default model with ``line_band_share`` ``share``: ``band_0.5``."""
    return f"band_{share:g}"


def variants(shares: list[float] | tuple[float, ...]) -> dict[str, tuple[Fusion, SensorModel]]:
    """variant -> (fusion, model): the rivals, and the default model (``DEFAULT_MODEL``, whichever it is, which
    must be the spread model) with each share of the band."""
    default = resolve_model("default")
    if not isinstance(default, Spread):
        raise SystemExit(f"the default model is {default.name!r}, not the spread model whose band this measures")
    out: dict[str, tuple[Fusion, SensorModel]] = {"dumb": (Dumb(), Murphy()), "constant": (LogOdds(), Constant())}
    for s in shares:
        out[band_name(s)] = (LogOdds(), replace(default, line_band_share=s))
    return out


def run(out: Path, *, shares: list[float], share: tuple[int, int], seeds: int, resolution_m: float,
        step_factor: float, arenas: list[str], positions: list[str] | None,
        sensors: list[str] | tuple[str, ...] = SENSORS) -> None:  # fmt: skip
    """The maps of the shares' variants (:func:`variants`) on every ``share[1]``-th arena x position from the
    ``share[0]``-th (:func:`compare_models.run_cells`), each row with its model's ``line_band_share``."""
    k, n = share

    def band(_sc: Any, _variant: str, model: Any) -> dict[str, Any]:
        return {"line_band_share": model.line_band_share} if isinstance(model, Spread) else {}

    run_cells(out, variants(shares), scene_pairs(arenas, positions)[k::n], seeds=seeds, sensors=sensors,
              resolution_m=resolution_m, step_factor=step_factor, extra=band)  # fmt: skip


def summarise(
    paths: list[Path], *, shares: list[float], fit_arenas: set[str], sensors: list[str] | tuple[str, ...] = SENSORS
) -> None:
    chosen = variants(shares)
    rows = [r for r in current_rows(paths, chosen) if r["sensor"] in sensors]
    value, scene_keys = by_cell(rows)
    names = [v for v in chosen if any(c[4] == v for c in value)]
    print_means(rows, value, scene_keys, names, sensors, FIGURES)
    candidates = [v for v in names if v not in RIVALS]
    for rival in [r for r in RIVALS if r in names]:
        _per_cell(value, scene_keys, candidates, rival, fit_arenas)


def _per_cell(value: dict[Cell, dict[str, Any]], scene_keys: list[Scene], candidates: list[str],
              rival: str, fit_arenas: set[str]) -> None:  # fmt: skip
    """Each candidate minus ``rival`` in F1 own per arena x position x sensor cell, paired over the seeds that
    have all of them, with the candidates' false-free rates; and the count of cells each wins, held out apart."""
    print(f"\nper arena x position x sensor cell, F1 own minus {rival}, paired over the seeds (95 % bootstrap; ✓: "
          "the interval above 0), and each candidate's mean false_free_rate:")  # fmt: skip
    print(f"| arena | position | sensor | fit or held out | seeds | {rival} F1 own | "
          + " | ".join(f"{v} − {rival} | {v} ffr" for v in candidates) + " |")  # fmt: skip
    print("|---|---|---|---|---|---|" + "---|---|" * len(candidates))
    wins: dict[tuple[str, bool], int] = defaultdict(int)
    count: dict[bool, int] = defaultdict(int)
    cells = sorted({(c[0], c[1], c[3]) for c in value})
    for arena, position, sensor in cells:
        seeds = [s for a, p, s in scene_keys if (a, p) == (arena, position)
                 and all((a, p, s, sensor, v) in value for v in (rival, *candidates))]  # fmt: skip
        if not seeds:
            continue
        held = arena not in fit_arenas
        count[held] += 1
        theirs = [value[arena, position, s, sensor, rival]["f1_own"] for s in seeds]
        out = [f"{np.mean(theirs):.3f}"]
        for v in candidates:
            mine = [value[arena, position, s, sensor, v] for s in seeds]
            text, holds = paired_text([m["f1_own"] for m in mine], theirs, 4)
            wins[v, held] += holds
            out += [text + (" ✓" if holds else ""), f"{np.mean([m['false_free_rate'] for m in mine]):.4f}"]
        kind = "held out" if held else "fit"
        print(f"| {arena} | {position} | {sensor} | {kind} | {len(seeds)} | {' | '.join(out)} |")
    for v in candidates:
        parts = [f"{wins[v, h]} of {count[h]} {'held-out' if h else 'fit'} cells" for h in (True, False) if count[h]]
        print(f"{v} beats {rival} in F1 own with the interval above zero in {', '.join(parts)}")


def _shares(text: str) -> list[float]:
    try:
        out = [float(t) for t in text.split(",") if t]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shares must be numbers in [0, 1] joined by commas, got {text!r}") from None
    if not out or not all(0.0 <= s <= 1.0 for s in out):
        raise argparse.ArgumentTypeError(f"--shares must be numbers in [0, 1] joined by commas, got {text!r}")
    return out


def _names(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="JSON lines, appended to (resumed) if they exist")
    p.add_argument("--share", type=share, default=(0, 1), help="K/N: every N-th arena x position from the K-th")
    p.add_argument("--shares", type=_shares, default=list(SHARES), help="line_band_share values, joined by commas")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--step-factor", type=float, default=1.0, help="the raster's step times this (1: the experiment's)")
    p.add_argument("--arenas", type=_names, default=list(ARENAS))
    p.add_argument("--positions", type=_names, default=None, help="default: each arena's positions")
    p.add_argument("--sensors", type=_names, default=list(SENSORS), help=f"of {', '.join(SENSORS)}")
    p.add_argument("--fit-arenas", type=_names, default=[], help="arenas a share was chosen on (marked fit)")
    p.add_argument("--summary", type=Path, nargs="+", default=None, help="summarise these files (no run)")
    a = p.parse_args()
    unknown = [s for s in a.sensors if s not in SENSORS]
    if unknown:
        p.error(f"unknown sensor(s) {', '.join(unknown)}: choose from {', '.join(SENSORS)}")
    if a.summary:
        summarise(a.summary, shares=a.shares, fit_arenas=set(a.fit_arenas), sensors=a.sensors)
        return
    if a.out is None:
        p.error("--out is required unless --summary is given")
    run(a.out, shares=a.shares, share=a.share, seeds=a.seeds, resolution_m=a.resolution, step_factor=a.step_factor,
        arenas=a.arenas, positions=a.positions, sensors=a.sensors)  # fmt: skip
    summarise([a.out], shares=a.shares, fit_arenas=set(a.fit_arenas), sensors=a.sensors)


if __name__ == "__main__":
    main()
