"""End to end: ``rescuemap experiment --quick``, its results, report, ``evaluate`` and resuming after a kill.

What must hold whatever method wins: a reference map against itself has zero error, a noisy map a positive
one, every figure is finite and in range, the ideal IR maps match the true geometry, and an experiment killed
half way and resumed gives the same results.json as one run straight through (timings aside).

The bound on the ideal IR maps comes from the geometry: an ideal IR reading ends on a true surface, so its
occupied voxel is a true surface voxel or one of its neighbours, and precision is 1 (>= 0.99 leaves room for a
hit voxel that a later ray grazing the surface carves free, which the dumb mean can push to 0.5). Recall misses
only the surface voxels that rays cross at grazing incidence before their hit (the floor far from the robot,
where a ray crosses the one-voxel layer over more than one voxel of length): measured 0.79 to 0.97 over the
quick run's positions, so F1 >= 0.85 holds with precision 1 and recall >= 0.75.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from rescuemap.cli import main
from rescuemap.experiment.folder import ExperimentFolder

from .test_records import RUN_KEYS, SCAN_KEYS

pytestmark = pytest.mark.slow

REQUIRED = (
    "position", "sensor", "method", "abs_error_mean", "abs_error_std", "precision", "recall", "f1",
    "chamfer_mean_m", "voxels", "readings", "seconds",
)  # fmt: skip


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("quick") / "run"
    capture = tmp_path_factory.getbasetemp() / "quick_stderr.txt"
    with open(capture, "w") as err:
        saved = sys.stderr
        sys.stderr = err
        try:
            code = main(["experiment", "--quick", "--out", str(out)])
        finally:
            sys.stderr = saved
    assert code == 0
    return out, capture.read_text()


def _results(out: Path) -> dict[str, Any]:
    return json.loads((out / "results.json").read_text())


def test_results_have_every_run_with_finite_figures_in_range(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    r = _results(out)
    runs = r["runs"]
    assert len(runs) == 27
    assert {(x["position"], x["sensor"], x["method"]) for x in runs} == {
        (p, s, m) for p in (1, 2, 3) for s in ("sonar", "ir", "both") for m in ("dumb", "bayes", "logodds")
    }
    assert len(r["variants"]) == 18
    for x in runs + r["variants"]:
        for k in REQUIRED:
            assert k in x, k
        for k in ("abs_error_mean", "precision", "recall", "f1", "reference_f1"):
            assert 0.0 <= x[k] <= 1.0, (x["name"], k, x[k])
        assert 0.0 <= x["abs_error_std"] <= 0.5
        for k in ("chamfer_mean_m", "map_to_truth_p95_m", "truth_to_map_p95_m", "seconds"):
            assert math.isfinite(x[k]) and x[k] >= 0.0, (x["name"], k)
        assert x["chamfer_mean_m"] < 1.0
        assert isinstance(x["voxels"], int) and x["voxels"] > 0
        # 19 x 19 raster stops; 'both' fuses two readings per stop.
        assert x["readings"] == 361 * (2 if x["sensor"] == "both" else 1)
        assert x["memory_bytes"] > 0
        # Every voxel was touched by at least one reading; a raster's cones overlap, so some by many.
        assert 1.0 <= x["readings_per_voxel_median"] <= x["readings_per_voxel_p90"]
        assert 0.0 <= x["voxels_read_once_share"] <= 1.0
        # A noisy map differs from its reference.
        assert x["abs_error_mean"] > 0.0
    assert len(r["dumb_minus_bayes"]) == 9
    assert {w["sensor"] for w in r["weighted"]} == {"sonar", "ir", "both"}


def test_results_json_reads_back_into_the_records_it_was_written_from(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    text = (out / "results.json").read_text()
    results = ExperimentFolder(out).read_results()
    assert json.dumps(results.to_dict(), indent=1, allow_nan=True) + "\n" == text
    data = json.loads(text)
    assert all(list(r) == RUN_KEYS for r in data["runs"] + data["variants"])
    assert all(list(s) == SCAN_KEYS for s in data["scans"])
    assert results.records[0].name == "p1_sonar_dumb" and results.records[0].position == "1"


def test_ideal_ir_maps_match_the_true_geometry(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    for x in _results(out)["runs"]:
        if x["sensor"] == "ir" and x["method"] in ("dumb", "logodds"):
            assert x["reference_precision"] >= 0.99, x["name"]
            assert x["reference_f1"] >= 0.85, x["name"]


def test_evaluate_a_reference_against_itself_and_a_noisy_map(
    quick_run: tuple[Path, str], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = quick_run
    ref = out / "maps" / "p2_sonar_logodds_reference.npz"
    noisy = out / "maps" / "p2_sonar_logodds_noisy.npz"
    assert main(["evaluate", str(ref), "--reference", str(ref)]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["abs_error_mean"] == 0.0 and same["abs_error_std"] == 0.0
    assert same["common_voxels"] == same["voxels"] > 0
    assert main(["evaluate", str(noisy), "--reference", str(ref), "--truth", "yellow"]) == 0
    got = json.loads(capsys.readouterr().out)
    rec = next(x for x in _results(out)["runs"] if x["name"] == "p2_sonar_logodds")
    assert got["abs_error_mean"] > 0.0
    assert got["abs_error_mean"] == pytest.approx(rec["abs_error_mean"])
    assert got["f1"] == pytest.approx(rec["f1"])
    assert got["readings"] == 361


def test_report_has_its_sections_and_pictures(quick_run: tuple[Path, str]) -> None:
    out, stderr = quick_run
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    for text in (html, md):
        for heading in ("Conclusion", "The arena and the positions", "The thesis", "Dumb minus Bayesian",
                        "Against the true geometry", "Error histograms", "embedded CPU", "Configuration"):  # fmt: skip
            assert heading in text, heading
    for name in ("maps_position_1.png", "maps_position_3.png", "variants_position_2.png", "error_histograms.png",
                 "readings_per_voxel.png"):  # fmt: skip
        assert (out / "figures" / name).stat().st_size > 10_000
        assert f"figures/{name}" in html
    assert "mean_w" in md  # our weighted mean, with its formula
    # The progress bar showed readings, rate and time left.
    assert "readings" in stderr and "reading/s" in stderr


def test_a_second_run_into_the_same_folder_needs_resume(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    assert main(["experiment", "--quick", "--out", str(out), "--no-report", "--no-progress"]) == 1


def _strip_times(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_times(v) for k, v in obj.items() if "seconds" not in k and k != "timing"}
    if isinstance(obj, list):
        return [_strip_times(v) for v in obj]
    return obj


def test_resume_after_a_kill_gives_the_same_results(quick_run: tuple[Path, str], tmp_path: Path) -> None:
    straight, _ = quick_run
    out = tmp_path / "killed"
    code = (
        "import sys; from rescuemap.cli import main; "
        f"sys.exit(main(['experiment', '--quick', '--out', {str(out)!r}, '--no-report', '--no-progress']))"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            runs = out / "runs"
            if runs.exists() and len(list(runs.glob("*.json"))) >= 12:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the experiment finished before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = len(list((out / "runs").glob("*.json")))
    assert 12 <= done < 45 and not (out / "results.json").exists()
    assert main(["experiment", "--quick", "--out", str(out), "--resume", "--no-report", "--no-progress"]) == 0
    assert _strip_times(_results(out)) == _strip_times(_results(straight))


def test_ctrl_c_stops_cleanly_and_resume_finishes(quick_run: tuple[Path, str], tmp_path: Path) -> None:
    straight, _ = quick_run
    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from rescuemap.cli import main; sys.exit(main(sys.argv[1:]))",
         "experiment", "--quick", "--out", str(out), "--no-report", "--no-progress"],
        start_new_session=True, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "runs").exists() and len(list((out / "runs").glob("*.json"))) >= 3:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "rescuemap: interrupted" in err and "Traceback" not in err
    assert not list((out / "maps").glob(".*.tmp*")), "a temporary file was left behind"
    assert main(["experiment", "--quick", "--out", str(out), "--resume", "--no-report", "--no-progress"]) == 0
    assert _strip_times(_results(out)) == _strip_times(_results(straight))


def test_drive_mode_drives_the_robot_to_the_next_position(tmp_path: Path) -> None:
    config = tmp_path / "drive.toml"
    config.write_text(
        '[experiment]\npositions = ["1", "2"]\nsensors = ["ir"]\nmove = "drive"\n'
        '[fusion]\nmethods = ["dumb"]\nextra_variants = false\n'
    )
    out = tmp_path / "drive"
    assert (
        main(["experiment", "--config", str(config), "--quick", "--out", str(out), "--no-report", "--no-progress"]) == 0
    )
    scans = {s["position"]: s for s in _results(out)["scans"]}
    assert scans[1]["moved_by"] == "place" and scans[2]["moved_by"] == "drive"
    # drive_to stops within 5 cm of the goal; the robot may slide a little as it stops and turns.
    assert scans[2]["pose_error_m"] < 0.1
    assert all(0.0 < r["f1"] <= 1.0 for r in _results(out)["runs"])
