"""The before/after table of ``make bench``: figures paired by path, verdicts by the figure's name, baselines from
git."""

from __future__ import annotations

import subprocess

import pytest
from benchmarks.against import Baseline, compare, direction, median_section, numeric_leaves


def test_numeric_leaves_flattens_dicts_and_lists_and_skips_setup() -> None:
    data = {"a": {"b": 2, "c": [1.5, True, float("nan")]}, "bench_seconds": 3.0, "records": [{"x": 1}], "s": "t"}
    assert dict(numeric_leaves(data)) == {"a.b": 2.0, "a.c.0": 1.5, "records.0.x": 1.0}


def test_records_pair_up_by_resolution_whatever_their_order() -> None:
    before = {"records": [{"resolution_m": 0.05, "ir_rays_per_s": 100.0},
                          {"resolution_m": 0.02, "ir_rays_per_s": 10.0}]}  # fmt: skip
    after = {"records": [{"resolution_m": 0.02, "ir_rays_per_s": 20.0}]}
    rows = {r[0]: r for r in compare(before, after)}
    assert rows["records.0.02 m.ir_rays_per_s"][3] == "2.00x better"
    assert rows["records.0.02 m.resolution_m"][3] == "1 same"


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        ("core.ir_rays_per_s", 1),
        ("sweep.sweep_speedup_2_workers", 1),
        ("core.ir_rays_per_s_2_threads", 1),
        ("core.ir_vs_octomap_ratio", 1),
        ("viewer.load_s", -1),
        ("core.rss_bytes", -1),
        ("live.live_latency_p95_s", -1),
        ("cpu.instructions", 0),
        ("sweep.duration", 0),
    ],
)
def test_direction_reads_the_figures_name(path: str, expected: int) -> None:
    assert direction(path) == expected


def test_compare_pairs_shared_figures_with_ratio_and_verdict() -> None:
    before = {"rays_per_s": 100.0, "load_s": 2.0, "count": 7, "gone": 1.0, "same_per_s": 5.0, "zero_s": 0.0}
    after = {"rays_per_s": 150.0, "load_s": 2.1, "count": 9, "new": 3.0, "same_per_s": 5.0, "zero_s": 1.0}
    rows = {r[0]: r for r in compare(before, after)}
    assert set(rows) == {"rays_per_s", "load_s", "count", "same_per_s", "zero_s"}
    assert rows["rays_per_s"][1:] == ["100", "150", "1.50x better"]
    assert rows["load_s"][3] == "1.05x within noise"
    assert rows["count"][3] == "1.29x"  # no verdict: the name does not say which way is better
    assert rows["same_per_s"][3] == "1 same"
    assert rows["zero_s"][3] == "- was 0"
    slower = compare({"load_s": 1.0}, {"load_s": 2.0})
    assert slower[0][3] == "2.00x WORSE"


def test_baseline_extracts_the_commits_sources() -> None:
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    with Baseline("HEAD") as base:
        assert base.sha == head.stdout.strip()
        assert (base.root / "src" / "rescuemap" / "__init__.py").is_file()
        assert "bench_core" in base.modules()
        root = base.root
    assert not root.exists()


def test_an_unknown_baseline_is_a_clear_error() -> None:
    with pytest.raises(RuntimeError, match="not a commit of this clone"):
        Baseline("no-such-revision-anywhere")


def test_median_section_takes_each_figure_s_median_over_rounds() -> None:
    rounds = [
        {"rays_per_s": 100.0, "n": 3, "label": "a", "records": [{"resolution_m": 0.02, "load_s": 1.0}], "only": 1.0},
        {"rays_per_s": 300.0, "n": 5, "label": "b", "records": [{"resolution_m": 0.02, "load_s": 9.0}]},
        {"rays_per_s": 200.0, "n": 4, "label": "c", "records": [{"resolution_m": 0.02, "load_s": 2.0}], "only": 3.0},
    ]
    m = median_section(rounds)
    assert m == {"rays_per_s": 200.0, "n": 4, "label": "a", "records": [{"resolution_m": 0.02, "load_s": 2.0}],
                 "only": 2.0}  # fmt: skip
    assert isinstance(m["n"], int)
    # A burst of load in one round (the 9.0) does not move the verdict against a steady baseline.
    rows = {
        r[0]: r for r in compare(median_section([{"load_s": 2.2}, {"load_s": 2.1}, {"load_s": 1.9}]), m["records"][0])
    }
    assert rows["load_s"][3] == "0.95x within noise"
