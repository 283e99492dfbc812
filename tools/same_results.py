"""Whether two experiments' ``results.json`` hold the same results, timings aside.

A change that only makes the experiment faster must leave every record and table as it was: run the experiment
before and after it into two folders (``rescuemap experiment --quick --seeds 2 --out A``, then ``--out B``) and
compare them::

    python tools/same_results.py A/results.json B/results.json

Every key whose name holds ``seconds`` and the ``timing`` table are left out (a scan's ``scan_seconds``, a
map's ``seconds`` and ``evaluation_seconds``); every other value must be equal, floats exactly (NaN equal to
NaN), lists of the same length in the same order. Prints the differences found (the first 40, by their path in
the file) and exits 1 if there is one, 0 if none.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any


def strip_times(obj: Any) -> Any:
    """``obj`` without its timings: every key naming ``seconds``, and ``timing``."""
    if isinstance(obj, dict):
        return {k: strip_times(v) for k, v in obj.items() if "seconds" not in k and k != "timing"}
    if isinstance(obj, list):
        return [strip_times(v) for v in obj]
    return obj


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where ``a`` and ``b`` (parsed JSON) differ, as ``path: a-value != b-value`` lines."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in b or k not in a:
                out.append(f"{path}/{k}: only in {'the first' if k in a else 'the second'}")
            else:
                out += differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        out = [f"{path}: {len(a)} items != {len(b)}"] if len(a) != len(b) else []
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            out += differences(x, y, f"{path}[{i}]")
        return out
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return []
    if type(a) is not type(b) or a != b:
        return [f"{path}: {a!r} != {b!r}"]
    return []


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python tools/same_results.py A/results.json B/results.json", file=sys.stderr)
        return 2
    a, b = (strip_times(json.loads(Path(p).read_text(encoding="utf-8"))) for p in argv)
    found = differences(a, b)
    runs = sum(len(x.get(k, [])) for x in (a,) for k in ("runs", "variants"))
    print(f"{len(found)} differences ({runs} run records and every table compared, timings aside)")
    for line in found[:40]:
        print(line)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
