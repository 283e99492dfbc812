"""The learned model against the default on the scenes it was not fitted on, from ``compare_models.py``'s lines.

For each sensor, the mean of each metric over the held-out arena x position x seed cells that hold both variants,
and the paired difference learned − default with its 95 % bootstrap interval
(:func:`~rescuemap.experiment.stats.paired`; for ``false_free_rate`` lower is better)::

    python tools/compare_models.py --out models.jsonl --step-factor 2 --seeds 3 \\
        --variants logodds_learned,default,dumb,constant --arenas red   # and yellow,orange --positions 3
    python tools/learned_vs_default.py models.jsonl
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from compare_models import SENSORS, _cell, _current, _read  # the one reader of the tool's lines

from rescuemap.experiment.stats import paired

METRICS = ("f1", "f1_own", "precision", "completeness", "pr_auc", "false_free_rate")


def main(path: Path) -> None:
    rows = [r for r in _read(path) if _current(r) and r["heldout_for_learned"]]
    value = {_cell(r): r for r in rows}
    print("| sensor | cells | metric | logodds_learned | default | learned − default [95 %] |")
    print("|---|---|---|---|---|---|")
    for sensor in SENSORS:
        mine = [r for r in rows if r["sensor"] == sensor and r["variant"] == "logodds_learned"]
        pairs = [(r, value[(*_cell(r)[:4], "default")]) for r in mine if (*_cell(r)[:4], "default") in value]
        if not pairs:
            continue
        for k in METRICS:
            a = np.array([r[k] for r, _ in pairs], np.float64)
            b = np.array([o[k] for _, o in pairs], np.float64)
            d = paired(a, b).difference
            print(f"| {sensor} | {len(pairs)} | {k} | {np.nanmean(a):.4f} | {np.nanmean(b):.4f} | "
                  f"{d.mean:+.4f} [{d.lo:+.4f}, {d.hi:+.4f}] |")  # fmt: skip


if __name__ == "__main__":
    main(Path(sys.argv[1]))
