"""``make bench``: run every ``benchmarks/bench_*.py``, print one table, write ``bench.json``.

Each bench module defines ``NAME`` and ``run(quick: bool) -> dict`` returning::

    {"rows": [[metric, ours, baseline, ratio_or_note], ...],   # printed
     "data": {...}}                                              # written under bench.json[NAME]

Every figure is measured in this run, beside a baseline measured in the same run (the machines are shared
and noisy, so modules report medians of repeats and ratios). The core module also provides
``data["records"]``: one record per resolution, copied to ``bench.json["records"]``.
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


def _write_atomic(path: Path, obj: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def _print_table(title: str, rows: list[list[str]]) -> None:
    header = ["metric", "ours", "baseline", "ratio / note"]
    table = [header, *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in table) for i in range(4)]
    print(f"\n== {title}")
    for n, r in enumerate(table):
        print("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
        if n == 0:
            print("  " + "  ".join("-" * w for w in widths))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="bench.json")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--only", nargs="*", default=None, help="bench module names to run")
    args = parser.parse_args()
    result: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "records": [],
    }
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        title = getattr(module, "NAME", name)
        if args.only and title not in args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        section = module.run(args.quick)
        section["data"]["bench_seconds"] = round(time.perf_counter() - t0, 2)
        _print_table(title, section["rows"])
        result[title] = section["data"]
        if "records" in section["data"]:
            result["records"].extend(section["data"]["records"])
        _write_atomic(Path(args.out), result)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
