"""Before/after in one run: the same bench modules of an earlier commit, run beside today's.

``make bench`` measures each bench module twice, interleaved: first the module as it was at the baseline commit
(its own ``benchmarks/`` and ``src/``, extracted with ``git archive`` into a temporary folder and run in a child
process), then today's module in this process. Interleaving keeps both halves of a row under the same machine
load, which matters more on a shared machine than the number of repeats. The comparison table pairs every
numeric figure the two ``bench.json`` sections share (dotted paths), with the ratio today / before and, where the
figure's name says which way is better, whether it is faster or slower.

The baseline is named in ``benchmarks/baseline.rev`` (the last release's commit) or by ``--against REV``;
``--against none`` skips it. A baseline the clone does not hold (a shallow clone) is reported and skipped.

``--rounds K`` alternates the two K times (before, after, before, after, ...); each side's figures are then the
medians over its rounds (:func:`median_section`), so that one burst of load on a shared machine moves one round,
not the verdict.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
BASELINE_FILE = Path(__file__).with_name("baseline.rev")

#: Suffixes of figures where more is better / less is better; others get no verdict.
_HIGHER = ("_per_s", "per_second", "ratio")
_HIGHER_INSIDE = ("speedup", "_per_s_")
_LOWER = ("_s", "_seconds", "seconds", "_bytes", "bytes_per_voxel", "_ms", "latency", "_mb")
#: Figures that are setup, not results.
_SKIP = ("bench_seconds",)
#: Within this factor a change is noise on a shared machine.
NOISE = 0.10


def default_baseline() -> str | None:
    """The baseline commit of ``benchmarks/baseline.rev``, or None when the file is absent or empty."""
    if not BASELINE_FILE.is_file():
        return None
    text = BASELINE_FILE.read_text().split("#", 1)[0].strip()
    return text or None


class Baseline:
    """An earlier commit's ``src/`` and ``benchmarks/`` in a temporary folder; a context manager.

    Raises:
        RuntimeError: ``rev`` is not a commit of this clone (a shallow clone, a typo) or git is missing.
    """

    def __init__(self, rev: str) -> None:
        self.rev = rev
        self._tmp = tempfile.TemporaryDirectory(prefix="rescuemap-baseline-")
        self.root = Path(self._tmp.name)
        try:
            sha = subprocess.run(
                ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                capture_output=True, text=True, check=True,
            ).stdout.strip()  # fmt: skip
            archive = subprocess.run(
                ["git", "-C", str(ROOT), "archive", "--format=tar", sha, "src", "benchmarks"],
                capture_output=True, check=True,
            ).stdout  # fmt: skip
        except (OSError, subprocess.CalledProcessError) as exc:
            self._tmp.cleanup()
            raise RuntimeError(f"baseline {rev!r} is not a commit of this clone ({exc})") from None
        self.sha = sha
        tar_path = self.root / "baseline.tar"
        tar_path.write_bytes(archive)
        with tarfile.open(tar_path) as tar:
            tar.extractall(self.root, filter="data")
        tar_path.unlink()

    def modules(self) -> set[str]:
        """The bench module names the baseline has (``bench_core``, ...)."""
        return {p.stem for p in (self.root / "benchmarks").glob("bench_*.py")}

    def run(self, module: str, quick: bool) -> dict[str, Any] | None:
        """Run one bench module of the baseline in a child process; its ``bench.json`` section, or None.

        The child's output goes to this process's stderr, prefixed, so that a failing baseline is visible but
        does not stop today's run.
        """
        out = self.root / f"{module}.json"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(self.root / "src"), str(self.root)]))
        cmd = [sys.executable, "-m", "benchmarks.run", "--out", str(out), "--only", module, "--against", "none"]
        if quick:
            cmd.append("--quick")
        proc = subprocess.run(cmd, cwd=self.root, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0 and "--against" in proc.stderr:
            # A baseline older than this option: run it without.
            cmd = [c for c in cmd if c not in ("--against", "none")]
            proc = subprocess.run(cmd, cwd=self.root, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            print(f"   baseline {module} failed (exit {proc.returncode}): {' / '.join(tail)}", file=sys.stderr)
            return None
        data = json.loads(out.read_text())
        sections = {k: v for k, v in data.items() if k not in ("machine", "started", "records")}
        return next(iter(sections.values()), None) if len(sections) == 1 else sections

    def close(self) -> None:
        self._tmp.cleanup()

    def __enter__(self) -> Baseline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def numeric_leaves(obj: Any, prefix: str = "") -> Iterator[tuple[str, float]]:
    """Every finite number under ``obj`` as (dotted path, value); lists are indexed (a record with a
    ``resolution_m`` by it), booleans skipped.

    >>> dict(numeric_leaves({"a": {"b": 2, "c": [1.5, True]}, "bench_seconds": 3}))
    {'a.b': 2.0, 'a.c.0': 1.5}
    >>> dict(numeric_leaves({"records": [{"resolution_m": 0.02, "ir_rays_per_s": 5e4}]}))
    {'records.0.02 m.resolution_m': 0.02, 'records.0.02 m.ir_rays_per_s': 50000.0}
    """
    if isinstance(obj, bool):
        return
    if isinstance(obj, int | float):
        if math.isfinite(obj):
            yield prefix, float(obj)
        return
    if isinstance(obj, dict):
        for key, value in obj.items():
            if key in _SKIP:
                continue
            yield from numeric_leaves(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            # A record of one resolution is named by it, so that runs of other resolutions still pair up.
            res = value.get("resolution_m") if isinstance(value, dict) else None
            label = f"{res:g} m" if isinstance(res, int | float) and not isinstance(res, bool) else str(i)
            yield from numeric_leaves(value, f"{prefix}.{label}" if prefix else label)


def median_section(sections: list[Any]) -> Any:
    """One section from the same section measured in several rounds: every number the median of its rounds'
    values, everything else (text, flags, structure) as in the first round; a number missing from some rounds
    is the median of those that have it.

    >>> median_section([{"a": 1.0, "b": [3, "x"]}, {"a": 5.0, "b": [1, "y"]}, {"a": 2.0, "b": [2, "z"]}])
    {'a': 2.0, 'b': [2, 'x']}
    """
    first = sections[0]
    if isinstance(first, bool) or not isinstance(first, int | float | dict | list):
        return first
    if isinstance(first, int | float):
        values = [s for s in sections if isinstance(s, int | float) and not isinstance(s, bool)]
        finite = [float(v) for v in values if math.isfinite(v)]
        if not finite:
            return first
        m = statistics.median(finite)
        return int(m) if isinstance(first, int) and m.is_integer() else m
    if isinstance(first, dict):
        return {key: median_section([s[key] for s in sections if isinstance(s, dict) and key in s]) for key in first}
    same = [s for s in sections if isinstance(s, list) and len(s) == len(first)]
    return [median_section([s[i] for s in same]) for i in range(len(first))]


def direction(path: str) -> int:
    """+1 when a larger figure is better, -1 when a smaller one is, 0 when the name does not say.

    >>> direction("ir.rays_per_s"), direction("viewer.load_s"), direction("cpu.instructions")
    (1, -1, 0)
    >>> direction("ir_rays_per_s_2_threads"), direction("duration"), direction("min_clock_hz")
    (1, 0, 0)
    >>> direction("bags.seconds_map_bag.0"), direction("core.runs.2.ir_rays_per_s")
    (-1, 1)
    """
    # The figure's own name: the last part of the path that is not a list index.
    name = next((p for p in reversed(path.lower().split(".")) if not p.isdigit()), "")
    if name.startswith("seconds"):
        return -1
    if name.endswith(_HIGHER) or any(s in name for s in _HIGHER_INSIDE):
        return 1
    if name.endswith(_LOWER):
        return -1
    return 0


def compare(before: dict[str, Any], after: dict[str, Any]) -> list[list[str]]:
    """Rows (figure, before, after, ratio and verdict) for every numeric figure both sections hold."""
    old = dict(numeric_leaves(before))
    rows: list[list[str]] = []
    for path, new in numeric_leaves(after):
        if path not in old:
            continue
        was = old[path]
        if was == new:
            verdict = "same"
            ratio = "1"
        elif was == 0:
            ratio, verdict = "-", "was 0"
        else:
            r = new / was
            ratio = f"{r:.2f}x"
            d = direction(path)
            if d == 0 or abs(r - 1.0) <= NOISE:
                verdict = "within noise" if d else ""
            else:
                verdict = "better" if (r > 1) == (d > 0) else "WORSE"
        rows.append([path, f"{was:.4g}", f"{new:.4g}", f"{ratio} {verdict}".strip()])
    return rows
