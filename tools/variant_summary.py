"""What the summaries of ``free_falloff.py`` and ``ir_precision.py`` share: the rows of their variants read back
from ``compare_models.py``'s JSON lines, those rows by cell, the table of each variant's means over the arena x
position x seed cells, a difference paired over the seeds, and ``--share K/N``.

Not a tool of its own: the two import it (``tools/`` is on their path, as for ``compare_models``).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from compare_models import _cell as cell
from compare_models import _read as read_rows
from compare_models import current_cells, stale

from rescuemap.experiment.stats import mean_ci, paired
from rescuemap.mapping.fusion import Fusion
from rescuemap.mapping.models import SensorModel

#: A map's cell: arena, position, seed, sensor, variant.
Cell = tuple[str, str, int, str, str]
#: An arena x position x seed cell of the scenes (its maps one a sensor and variant).
Scene = tuple[str, str, int]
#: The fewest seeds a cell's claim rests on (one seed's "interval" is its one difference).
MIN_SEEDS = 2


def current_rows(paths: list[Path], variants: Mapping[str, tuple[Fusion, SensorModel]]) -> list[dict[str, Any]]:
    """The rows of ``paths`` (missing files hold none; a last line cut short by a kill is dropped) whose map is one
    of ``variants`` as built now; a file's stale maps are said first (:func:`compare_models.current_cells`)."""
    for path in paths:
        current_cells(path, read_rows(path), dict(variants), then="left out")
    rows = [r for path in paths for r in read_rows(path)]
    return [r for r in rows if r["variant"] in variants and not stale(r, *variants[r["variant"]])]


def by_cell(rows: list[dict[str, Any]]) -> tuple[dict[Cell, dict[str, Any]], list[Scene]]:
    """``rows`` by their cell, and the arena x position x seed scenes they cover, sorted."""
    return {cell(r): r for r in rows}, sorted({(r["arena"], r["position"], r["seed"]) for r in rows})


def print_means(
    rows: list[dict[str, Any]],
    value: dict[Cell, dict[str, Any]],
    scenes: list[Scene],
    variants: Iterable[str],
    sensors: Sequence[str],
    figures: Sequence[tuple[str, str, int]],
) -> None:
    """The table of each variant's mean of each of ``figures`` (row key, title, digits) per sensor, with its 95 %
    bootstrap interval over the scenes that have the map (``value``, ``scenes``: :func:`by_cell` of ``rows``)."""
    print(f"means over {len(scenes)} arena x position x seed cells (step factor "
          f"{sorted({r['step_factor'] for r in rows})}, {sorted({r['resolution_m'] for r in rows})} m), 95 % "
          "bootstrap intervals over the cells")  # fmt: skip
    print("| variant | sensor | threshold | " + " | ".join(t for _, t, _ in figures) + " |")
    print("|---|---|---|" + "---|" * len(figures))
    for variant in variants:
        for sensor in sensors:
            rs = [value[(*s, sensor, variant)] for s in scenes if (*s, sensor, variant) in value]
            if rs:
                texts = [mean_ci([r[k] for r in rs]).text(d) for k, _, d in figures]
                print(f"| {variant} | {sensor} | {rs[0]['threshold']:g} | {' | '.join(texts)} |")


def paired_text(a: list[float], b: list[float], digits: int) -> tuple[str, bool]:
    """``a`` minus ``b`` paired, as ``mean [lo, hi]``, and whether it holds (its interval above zero) on at least
    :data:`MIN_SEEDS` pairs."""
    p = paired(a, b)
    d = p.difference
    return f"{d.mean:+.{digits}f} [{d.lo:+.{digits}f}, {d.hi:+.{digits}f}]", p.holds and p.n >= MIN_SEEDS


def share(text: str) -> tuple[int, int]:
    """``--share K/N`` (every N-th arena x position from the K-th) as (K, N)."""
    k, _, n = text.partition("/")
    if not (k.isdigit() and n.isdigit() and 0 <= int(k) < int(n)):
        raise argparse.ArgumentTypeError(f"--share must be K/N with 0 <= K < N, got {text!r}")
    return int(k), int(n)
