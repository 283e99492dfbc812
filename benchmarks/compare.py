"""Every figure before and after a change, in the same run: ``python -m benchmarks.compare [--base REV] [--quick]``.

The bench modules of the base revision (default ``main``, read with ``git archive`` into a temporary folder,
nothing checked out) and of the working tree run one after the other, ``--rounds`` times, alternating, each in a
fresh process; every numeric figure of their ``records`` (and of each module's data) is printed as the median of
its rounds, before and after, with the ratio. A shared machine is noisy: the ratios of one run are what to read,
and ``--rounds 3`` steadies them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _flatten(result: dict[str, Any]) -> dict[str, float]:
    """``{"<resolution> m <key>": value}`` of every numeric figure of the records, and ``"<module>.<key>"`` of the
    modules' other numbers."""
    out: dict[str, float] = {}
    for rec in result.get("records", []):
        for k, v in rec.items():
            if isinstance(v, int | float) and not isinstance(v, bool) and k != "resolution_m":
                out[f"{rec['resolution_m']:g} m {k}"] = float(v)
    for name, data in result.items():
        if isinstance(data, dict) and name not in ("machine",):
            for k, v in data.items():
                if isinstance(v, int | float) and not isinstance(v, bool):
                    out[f"{name}.{k}"] = float(v)
    return out


def _run(tree: Path, only: list[str], quick: bool, out: Path) -> dict[str, float]:
    cmd = [sys.executable, "-m", "benchmarks.run", "--out", str(out), *(["--quick"] if quick else [])]
    if only:
        cmd += ["--only", *only]
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return _flatten(json.loads(out.read_text()))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--base", default="main", help="the git revision to compare with (default: main)")
    parser.add_argument("--only", nargs="*", default=["core"], help="bench modules (default: core)")
    parser.add_argument("--quick", action="store_true", help="the modules' quick runs")
    parser.add_argument("--rounds", type=int, default=1, help="alternating runs of each tree (medians)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-base-") as tmp:
        base = Path(tmp) / "tree"
        base.mkdir()
        archive = Path(tmp) / "base.tar"
        with archive.open("wb") as f:
            subprocess.run(["git", "-C", str(ROOT), "archive", args.base, "src", "benchmarks"], stdout=f, check=True)
        with tarfile.open(archive) as t:
            t.extractall(base, filter="data")
        runs: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
        for _ in range(args.rounds):
            runs["before"].append(_run(base, args.only, args.quick, Path(tmp) / "before.json"))
            runs["after"].append(_run(ROOT, args.only, args.quick, Path(tmp) / "after.json"))
    med = {
        side: {k: statistics.median(r[k] for r in rs if k in r) for k in set().union(*rs)} for side, rs in runs.items()
    }
    print(f"{'figure':<60} {'before (' + args.base + ')':>18} {'after':>18} {'after/before':>12}")
    for k in sorted(set(med["before"]) | set(med["after"])):
        b, a = med["before"].get(k), med["after"].get(k)
        ratio = f"x{a / b:.2f}" if a is not None and b else ("new" if b is None else "gone")
        fb = "" if b is None else f"{b:,.4g}"
        fa = "" if a is None else f"{a:,.4g}"
        print(f"{k:<60} {fb:>18} {fa:>18} {ratio:>12}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
