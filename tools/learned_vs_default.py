"""The learned model against the default and the thesis's ``dumb`` method on the scenes it was not fitted on, from
``compare_models.py``'s lines.

For each sensor, the mean of each metric over the held-out arena x position x seed cells that hold the variants,
and the paired differences learned − default and learned − dumb with their 95 % bootstrap intervals
(:func:`~rescuemap.experiment.stats.paired`; the difference is learned − rival for every metric, so for
``false_free_rate`` a negative one is the better); then, from ``compare_models.py`` itself, the learned model
against the default, ``dumb`` and ``constant`` per arena x position x sensor cell (paired over the seeds, ✓ where
the interval lies above zero) and against issue 15's targets per arena (its false-free rate per arena too)::

    python tools/compare_models.py --out models.jsonl --step-factor 1 --seeds 5 \\
        --variants logodds_learned,default,dumb,constant --arenas red   # and yellow,orange --positions 3
    python tools/learned_vs_default.py models.jsonl
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from compare_models import SENSORS, _cell, _current, _per_cell, _read, _targets  # the one reader of the tool's lines

from rescuemap.experiment.stats import paired

LEARNED = "logodds_learned"
RIVALS = ("default", "dumb")
#: Those it is checked against cell by cell: the issue's rivals of a default, and the default it would replace.
CELL_RIVALS = ("default", "dumb", "constant")
METRICS = ("f1_own", "precision_own", "completeness_own", "pr_auc_own", "f1", "precision", "completeness", "pr_auc",
           "false_free_rate")  # fmt: skip


def main(path: Path) -> None:
    rows = [r for r in _read(path) if _current(r) and r["heldout_for_learned"]]
    value = {_cell(r): r for r in rows}
    print(f"| sensor | cells | metric | {LEARNED} | " + " | ".join(RIVALS) + " | "
          + " | ".join(f"learned − {r} [95 %]" for r in RIVALS) + " |")  # fmt: skip
    print("|---|---|---|---|" + "---|" * 2 * len(RIVALS))
    for sensor in SENSORS:
        mine = [r for r in rows if r["sensor"] == sensor and r["variant"] == LEARNED]
        # the cells that hold every rival, so that each column is over the same cells
        pairs = [(r, [value.get((*_cell(r)[:4], v)) for v in RIVALS]) for r in mine]
        full = [(r, [o for o in others if o is not None]) for r, others in pairs if None not in others]
        if not full:
            continue
        for k in METRICS:
            a = np.array([r[k] for r, _ in full], np.float64)
            means, diffs = [], []
            for i in range(len(RIVALS)):
                b = np.array([others[i][k] for _, others in full], np.float64)
                d = paired(a, b).difference
                means.append(f"{np.nanmean(b):.4f}")
                diffs.append(f"{d.mean:+.4f} [{d.lo:+.4f}, {d.hi:+.4f}]")
            print(f"| {sensor} | {len(full)} | {k} | {np.nanmean(a):.4f} | {' | '.join(means)} | {' | '.join(diffs)} |")
    _per_cell(rows, value, LEARNED, CELL_RIVALS)
    _targets(rows, LEARNED)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
