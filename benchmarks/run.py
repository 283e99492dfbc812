"""``make bench``: run every ``benchmarks/bench_*.py``, print one table, write ``bench.json``.

Each bench module defines ``NAME`` and ``run(quick: bool) -> dict`` returning::

    {"rows": [[metric, ours, baseline, ratio_or_note], ...],   # printed
     "data": {...}}                                              # written under bench.json[NAME]

Every figure is measured in this run, beside a baseline measured in the same run (the machines are shared
and noisy, so modules report medians of repeats and ratios). The core module also provides
``data["records"]``: one record per resolution, copied to ``bench.json["records"]``.

Before/after: each module also runs as it was at a baseline commit (``benchmarks/baseline.rev``, or
``--against REV``; ``--against none`` skips it), interleaved with today's, and a second table pairs the figures
both runs share (see :mod:`benchmarks.against`); ``bench.json["before_after"]`` keeps those rows. With
``--rounds K`` the two alternate K times and both sides' figures are medians over their rounds (the module's own
table above it is of its last round).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import benchmarks
from benchmarks.against import Baseline, compare, default_baseline, median_section


def _write_atomic(path: Path, obj: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def _print_table(
    title: str, rows: list[list[str]], header: tuple[str, ...] = ("metric", "ours", "baseline", "ratio / note")
) -> None:
    table = [list(header), *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in table) for i in range(4)]
    print(f"\n== {title}")
    for n, r in enumerate(table):
        print("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
        if n == 0:
            print("  " + "  ".join("-" * w for w in widths))


def _rounds(n: int) -> str:
    return f" (medians of {n} alternating rounds)" if n > 1 else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="bench.json")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--only", nargs="*", default=None, help="bench module names to run")
    parser.add_argument(
        "--against",
        default=default_baseline(),
        help="a commit to measure beside today's code in the same run (default: benchmarks/baseline.rev; none)",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="with a baseline: alternate before/after this many times, figures the medians (default 1)",
    )
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    baseline: Baseline | None = None
    if args.against and args.against != "none":
        try:
            baseline = Baseline(args.against)
            print(f"baseline: {args.against} ({baseline.sha[:12]}), each module run before today's")
        except RuntimeError as exc:
            print(f"no before/after table: {exc}", file=sys.stderr)
    result: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "records": [],
    }
    if baseline is not None:
        result["before_after"] = {"baseline": baseline.sha}
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        title = getattr(module, "NAME", name)
        if args.only and title not in args.only and name not in args.only:
            continue
        paired = baseline is not None and name in baseline.modules()
        befores: list[Any] = []
        afters: list[dict[str, Any]] = []
        t0 = time.perf_counter()
        for _ in range(args.rounds if paired else 1):
            if baseline is not None and paired:
                old = baseline.run(name, args.quick)
                if old is not None:
                    befores.append(old)
            afters.append(module.run(args.quick))
        section = afters[-1]
        if len(afters) > 1:
            section["data"] = median_section([a["data"] for a in afters])
            section["data"]["rounds"] = len(afters)
        section["data"]["bench_seconds"] = round(time.perf_counter() - t0, 2)
        _print_table(title, section["rows"])
        before = median_section(befores) if befores else None
        if before is not None:
            rows = compare(before, section["data"])
            result["before_after"][title] = rows
            moved = [r for r in rows if not r[3].endswith("same")]
            _print_table(
                f"{title}: before ({args.against}) / after{_rounds(len(afters))}, "
                f"{len(rows) - len(moved)} of {len(rows)} figures identical",
                moved,
                ("figure", "before", "after", "ratio"),
            )
        result[title] = section["data"]
        if "records" in section["data"]:
            result["records"].extend(section["data"]["records"])
        _write_atomic(Path(args.out), result)
    if baseline is not None:
        baseline.close()
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
