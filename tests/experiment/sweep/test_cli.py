"""``rescuemap sweep``: the default configuration, the dry run, one-line errors, and a small sweep end to end
with its report and --resume."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from rescuemap.cli import main
from rescuemap.experiment.sweep.config import SweepConfig, parse_sweep_config


def test_the_default_config_prints_a_sweep_that_reads_back(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--default-config"]) == 0
    assert parse_sweep_config(capsys.readouterr().out) == SweepConfig()


def test_errors_are_one_line_and_usage_is_exit_2(
    small_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nsensors = ["radar"]\n')
    assert main(["sweep", "--config", str(bad), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "bad.toml:2: [sweep] sensors must be one of sonar, ir, both" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as usage:
        main(["sweep", "--config", str(small_sweep)])
    assert usage.value.code == 2 and "--out DIR is needed" in capsys.readouterr().err
    assert main(["sweep", "--config", str(small_sweep), "--out", "o", "--scheduler", "nowhere"]) == 1
    assert "--scheduler must be an address like tcp://host:8786" in capsys.readouterr().err


def test_the_dry_run_counts_the_tasks_and_estimates_their_time(
    small_sweep: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", "--config", str(small_sweep), "--dry-run", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "48 tasks: 2 scenes × 3 noise draws × 8 variants (2 scans, 1 truth)" in out
    assert "min on 2 local workers" in out and "calibrated in" in out


@pytest.mark.slow
def test_a_small_sweep_end_to_end(small_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    args = ["sweep", "--config", str(small_sweep), "--out", str(out), "--workers", "2"]
    capture = tmp_path / "stderr.txt"
    with open(capture, "w") as err:
        saved, sys.stderr = sys.stderr, err
        try:
            assert main(args) == 0
        finally:
            sys.stderr = saved
    printed = capsys.readouterr().out
    assert "48 tasks in" in printed and "on 2 workers" in printed and "report:" in printed
    bar = capture.read_text()
    assert "48/48" in bar and "task/s" in bar and "2 workers" in bar  # tasks done, rate and workers
    data = json.loads((out / "sweep.json").read_text())
    assert data["format"] == "rescuemap-sweep" and data["tasks"] == len(data["records"]) == 48
    assert {r["task"] for r in data["records"]} == {p.stem for p in (out / "records").glob("*.json")}
    wanted = {"f1", "completeness", "precision", "pr_auc", "false_free_rate", "abs_error_mean"}  # today's evaluation
    assert {m["name"] for m in data["metrics"] if m["better"]} >= wanted
    assert all(0.0 <= r["metrics"]["f1"] <= 1.0 for r in data["records"])
    for name in ("sweep.md", "sweep.html", "figures/noise_f1_r0.1.png"):
        assert (out / name).stat().st_size > 1000, name
    assert main([*args, "--no-progress"]) == 1
    assert "already holds a sweep: pass --resume" in capsys.readouterr().err
    assert main([*args, "--resume", "--no-progress", "--no-report"]) == 0  # nothing left: no task runs again
    again = json.loads((out / "sweep.json").read_text())
    assert again["timing"]["resumed"] and again["records"] == data["records"]
