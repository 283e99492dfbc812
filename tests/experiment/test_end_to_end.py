"""End to end: ``rescuemap experiment --quick``, its results, report, ``evaluate`` and resuming after a kill.

What must hold whatever method wins: a reference map against itself has zero error, a noisy map a positive
one, every figure is finite and in range, every record discloses how it was made, every cell has its two
noise seeds, the ideal IR maps match the true geometry, ``rescuemap evaluate`` on a map of the folder gives
its record's figures, and an experiment killed half way and resumed gives the same results.json as one run
straight through (timings aside).

The bounds on the ideal IR maps come from the geometry: an ideal IR reading ends on a true surface, so its
occupied voxel is a true surface voxel or one of its neighbours, and precision is 1 (>= 0.99 leaves room for a
hit voxel that a later ray grazing the surface carves free, which the dumb mean can push to 0.5). The old
recall (``recall_seen``) misses only the surface voxels that rays cross at grazing incidence before their hit
(the floor far from the robot, where a ray crosses the one-voxel layer over more than one voxel of length):
measured 0.78 to 0.97 over the quick run's positions, so >= 0.75. Its completeness, against what the sonar's
first echoes could also have come from, is what the IR's single ray leaves out: 0.43 to 0.52, below the ideal
sonar map's at every position (0.84 to 0.91; 0.25 to 0.29 and 0.33 to 0.40 against the masks of every ray's
hit, before visibility format 5).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rescuemap.cli import main
from rescuemap.experiment.folder import ExperimentFolder
from rescuemap.experiment.metrics import THRESHOLDS
from rescuemap.experiment.records import REFERENCE_ERROR_MODEL
from rescuemap.experiment.visible import heldout_stops
from rescuemap.mapping.models import DEFAULT_MODEL, resolve_model
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION, occupied_threshold

from .test_records import MAP_KEYS, RUN_KEYS, SCAN_KEYS

PER_VOXEL_KEYS = MAP_KEYS[MAP_KEYS.index("readings_per_voxel_histogram") : MAP_KEYS.index("seconds")]

pytestmark = pytest.mark.slow

#: The keys every run record of results.json adds for issue 13 (item 10): all finite.
ISSUE_KEYS = (
    "seed", "arena_seed", "completeness", "recall_seen", "pr_auc", "f1_best", "threshold_best",
    "f1_heldout_threshold", "heldout_correct", "heldout_wrong", "heldout_unknown", "false_free_rate",
    "kl_to_reference", "f1", "precision",
)  # fmt: skip
#: Those of them that are shares (or thresholds), within [0, 1], for the test map and its reference.
SHARES = (
    "completeness", "recall_seen", "pr_auc", "f1_best", "threshold_best", "f1_heldout_threshold",
    "heldout_correct", "heldout_wrong", "heldout_unknown", "false_free_rate", "f1", "precision",
)  # fmt: skip
#: 19 x 19 raster stops, every 5th held out of the maps.
STOPS = 361
MAPPED = STOPS - int(heldout_stops(STOPS, 5).sum())
_RUN_FILE = re.compile(r"_s\d+\.json$")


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
    results: dict[str, Any] = json.loads((out / "results.json").read_text())
    return results


def _run_files(out: Path) -> list[Path]:
    """The finished runs' records (``runs/`` also holds the cells' reference map records)."""
    return [p for p in (out / "runs").glob("*.json") if _RUN_FILE.search(p.name)] if (out / "runs").exists() else []


def test_results_have_every_run_with_finite_figures_in_range(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    r = _results(out)
    assert r["format"] == "rescuemap-experiment" and r["version"] == 4
    runs, variants = r["runs"], r["variants"]
    # 27 cells of the thesis's runs and 24 of the variants, each with --quick's two noise seeds.
    from rescuemap.experiment.plan import EXTRA_VARIANTS

    assert len(runs) == 27 * 2 and len(variants) == sum(6 if v[-1] else 9 for v in EXTRA_VARIANTS) * 2
    assert {(x["position"], x["sensor"], x["method"], x["seed"]) for x in runs} == {
        (p, s, m, seed) for p in (1, 2, 3) for s in ("sonar", "ir", "both") for m in ("dumb", "bayes", "logodds")
        for seed in (0, 1)
    }  # fmt: skip
    seeds: dict[str, set[int]] = {}
    for x in runs + variants:
        seeds.setdefault(x["name"].rsplit("_s", 1)[0], set()).add(x["seed"])
    assert len(seeds) == 27 + sum(6 if v[-1] else 9 for v in EXTRA_VARIANTS) and all(
        v == {0, 1} for v in seeds.values()
    )
    assert {x["arena_seed"] for x in runs + variants} == {0}
    for x in runs + variants:
        for k in ISSUE_KEYS:
            assert k in x and isinstance(x[k], int | float) and math.isfinite(x[k]), (x["name"], k)
        for k in SHARES:
            assert 0.0 <= x[k] <= 1.0, (x["name"], k, x[k])
            assert 0.0 <= x[f"reference_{k}"] <= 1.0, (x["name"], k)
        assert x["name"] == f"a0_p{x['position']}_{x['sensor']}_{x['variant']}_s{x['seed']}"
        assert x["heldout_correct"] + x["heldout_wrong"] + x["heldout_unknown"] == pytest.approx(1.0)
        assert x["kl_to_reference"] >= 0.0 and x["heldout_voxels"] > x["heldout_occupied_voxels"] > 0
        # The best F1 over every threshold is at least that at 0.5 and that at the held-out threshold.
        assert x["threshold_best"] in THRESHOLDS and x["f1_best"] >= max(x["f1"], x["f1_heldout_threshold"])
        assert 0.0 <= x["abs_error_std"] <= 0.5
        for k in ("chamfer_mean_m", "map_to_truth_p95_m", "truth_to_map_p95_m", "seconds"):
            assert math.isfinite(x[k]) and x[k] >= 0.0, (x["name"], k)
        assert x["chamfer_mean_m"] < 1.0
        assert isinstance(x["voxels"], int) and x["voxels"] > 0 and x["memory_bytes"] > 0
        # The held-out stops are in no map; 'both' fuses two readings per stop. A deconvolved map (the default's
        # sonar) fuses its echoes' virtual rays in their place: its readings are those rays, its cones and its IR.
        if "deconvolve" in x:  # the IR's readings (both), then at least one ray or cone of the sonar's
            least = MAPPED if x["sensor"] == "both" else 0
            assert x["readings"] > least and x["reference_readings"] > least, x["name"]
        else:
            assert x["readings"] == x["reference_readings"] == MAPPED * (2 if x["sensor"] == "both" else 1)
        # The same visible-surface mask judges every method and sensor of a position.
        assert x["mask_voxels"] == x["reference_mask_voxels"] > 900
        # A noisy map differs from its reference.
        assert x["abs_error_mean"] > 0.0
        if x["seed"] == 0:  # the test map's readings counted per voxel, and its file kept
            # Every voxel was touched by at least one reading; a raster's cones overlap, so some by many.
            assert 1.0 <= x["readings_per_voxel_median"] <= x["readings_per_voxel_p90"]
            assert 0.0 <= x["voxels_read_once_share"] <= 1.0
            assert (out / x["map"]).is_file()
        else:
            assert x["map"] == "" and "readings_per_voxel_median" not in x
        assert (out / x["reference_map"]).is_file()
    masks: dict[str, int] = {}
    for x in runs + variants:
        assert masks.setdefault(x["position"], x["mask_voxels"]) == x["mask_voxels"]
    assert len(r["dumb_minus_bayes"]) == 9
    assert {w["sensor"] for w in r["weighted"]} == {"sonar", "ir", "both"}
    # Every summary is over the two seeds; the comparisons pair them; the statistic against the prior per sensor.
    assert r["summaries"] and all(s["n"] == 2 for s in r["summaries"] if s["metric"] != "f1_heldout_threshold")
    assert r["comparisons"] and all(c["n"] == 2 and 0 <= c["wins"] <= 2 for c in r["comparisons"])
    assert [c["sensor"] for c in r["prior_curves"]] == ["sonar", "ir", "both"]
    assert all(len(c["bayes"]) == len(c["priors"]) == 11 for c in r["prior_curves"])


def test_every_record_discloses_how_it_was_made(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    r = _results(out)
    for x in r["runs"] + r["variants"]:
        # Judged at its preset's export threshold: the thesis's methods at 0.5, the default's maps at 0.7.
        t = occupied_threshold(x["fusion"]["name"], x["sensor_model"])
        assert x["threshold"] == t and x["threshold_operator"] == f"P > {t}", x["name"]
        assert t == (0.7 if x["variant"] == "default" or x["variant"] == f"logodds_{DEFAULT_MODEL}" else 0.5)
        assert x["reference_error_model"] == REFERENCE_ERROR_MODEL, x["name"]
        # Our IR model keeps the angular term; the variant of the thesis's literal IR model sets it to 0.
        assert x["ir_angular_term"] == (0 if x["variant"] == "bayes_ir_literal" else 1), x["name"]
        models = {"logodds_bounded": "bounded", "default": resolve_model("default").name, "constant": "constant"}
        assert x["sensor_model"] == models.get(x["variant"], "murphy"), x["name"]
        # The prior is in the fusion's parameters: the thesis's 0.98, Murphy's 0.5, OctoMap's 0.5.
        want = {
            "bayes": 0.98,
            "bayes_ir_literal": 0.98,
            "bayes_prior0.5": 0.5,
            "logodds": 0.5,
            "logodds_bounded": 0.5,
            "default": 0.5,
            "constant": 0.5,
        }
        if x["method"] == "dumb":
            assert x["fusion"] == {"name": "dumb"}
        else:
            assert x["fusion"]["name"] == x["method"] and x["fusion"]["prior"] == want[x["variant"]], x["name"]
        assert ("abs_error_mean_by_prior" in x) == (x["method"] == "bayes"), x["name"]
        # The default a user gets: the default preset's deconvolution of every sonar sweep, its settings disclosed.
        deconvolved = x["variant"] == "default" and x["sensor"] != "ir"
        assert x.get("deconvolve") == (DEFAULT_DECONVOLUTION.to_dict() if deconvolved else None), x["name"]
    assert {x["sensor"] for x in r["variants"] if x["variant"] == "bayes_ir_literal"} == {"ir", "both"}


def test_results_json_reads_back_into_the_records_it_was_written_from(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    text = (out / "results.json").read_text()
    results = ExperimentFolder(out).read_results()
    assert json.dumps(results.to_dict(), indent=1, allow_nan=True) + "\n" == text
    data = json.loads(text)
    for x in data["runs"] + data["variants"]:
        want = [*RUN_KEYS, "abs_error_mean_by_prior"] if x["method"] == "bayes" else list(RUN_KEYS)
        if x["seed"] > 0:  # a later seed's test map: no readings counted per voxel
            want = [k for k in want if k not in PER_VOXEL_KEYS]
        if x["variant"] == "default" and x["sensor"] != "ir":  # the default preset deconvolves the sonar's sweep
            want.append("deconvolve")
        assert list(x) == want, x["name"]
    assert all(list(s) == SCAN_KEYS for s in data["scans"])
    assert results.records[0].name == "a0_p1_sonar_dumb_s0" and results.records[0].position == "1"
    assert results.records[1].name == "a0_p1_sonar_dumb_s1"


def test_ideal_ir_maps_match_the_true_geometry(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    runs = _results(out)["runs"]
    sonar = {
        x["position"]: x["reference_completeness"] for x in runs if (x["sensor"], x["method"]) == ("sonar", "dumb")
    }
    for x in runs:
        if x["sensor"] == "ir" and x["method"] in ("dumb", "logodds"):
            assert x["reference_precision"] >= 0.99, x["name"]
            assert x["reference_recall_seen"] >= 0.75, x["name"]
            # One ray a stop sees less of the surface than the sonar's cone: IR coverage is not hidden.
            assert 0.2 < x["reference_completeness"] < sonar[x["position"]], x["name"]


def test_evaluate_a_map_of_the_folder_gives_its_records_figures(
    quick_run: tuple[Path, str], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = quick_run
    ref = out / "maps" / "a0_p2_sonar_logodds_reference.npz"
    noisy = out / "maps" / "a0_p2_sonar_logodds_s0_noisy.npz"
    assert main(["evaluate", str(ref), "--reference", str(ref), "--json"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["abs_error_mean"] == 0.0 and same["abs_error_std"] == 0.0 and same["kl_to_reference"] == 0.0
    assert same["common_voxels"] == same["voxels"] > 0
    # No --truth, no --position: the arena, its seed and the position come from the map, the mask from the folder.
    assert main(["evaluate", str(noisy), "--reference", str(ref), "--json"]) == 0
    captured = capsys.readouterr()
    assert "anew" not in captured.err  # the folder's visible-surface mask, not a new scan
    got = json.loads(captured.out)
    rec = next(x for x in _results(out)["runs"] if x["name"] == "a0_p2_sonar_logodds_s0")
    assert got["truth"] == {"arena": "yellow", "seed": 0, "position": "2"}
    assert got["completeness"] == rec["completeness"] and got["mask_voxels"] == rec["mask_voxels"]
    for k in ("precision", "f1", "recall_seen", "pr_auc", "f1_best", "threshold_best", "heldout_correct",
              "heldout_wrong", "heldout_unknown", "false_free_rate", "abs_error_mean", "kl_to_reference"):  # fmt: skip
        assert got[k] == pytest.approx(rec[k]), k
    assert got["abs_error_mean"] > 0.0 and got["readings"] == MAPPED and got["threshold_operator"] == "P > 0.5"
    assert "heldout_note" not in got  # the experiment's maps say the held-out stops were left out
    # By range, from the sensor the map says it is of (the sonar's stops), as the run's record has it.
    assert got["range_from"] == "sonar"
    for k in ("range_occupied", "range_correct", "range_mask", "range_covered"):
        assert got[k] == rec[k], k
    # The reference map is judged the same way.
    assert main(["evaluate", str(ref), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completeness"] == rec["reference_completeness"]


def test_report_has_its_sections_and_pictures(quick_run: tuple[Path, str]) -> None:
    out, stderr = quick_run
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    for text in (html, md):
        for heading in ("Conclusion", "The arena and the positions", "The thesis", "Dumb minus Bayesian",
                        "Against the true geometry", "Error histograms", "embedded CPU", "Configuration"):  # fmt: skip
            assert heading in text, heading
    assert "Where the robot can drive, and the voids" in md
    for name in ("maps_position_1.png", "maps_position_3.png", "variants_position_2.png", "error_histograms.png",
                 "readings_per_voxel.png", "analysis_position_1_traversability.png",
                 "analysis_position_3_voids.png"):  # fmt: skip
        assert (out / "figures" / name).stat().st_size > 10_000
        assert f"figures/{name}" in html
    assert "mean_w" in md  # our weighted mean, with its formula
    # The progress bar showed readings, rate and time left.
    assert "readings" in stderr and "reading/s" in stderr


def test_the_report_analyses_a_fused_map_with_the_ir_readings_it_was_built_from(quick_run: tuple[Path, str]) -> None:
    # The report's terrain rests on the voxels the IR placed (as `analyze --scan`): the readings must be the
    # noise-seed-0 test map's own, the scan without its held-out stops, and a missing scan leaves the map alone.
    from rescuemap.agent.scan import Scan
    from rescuemap.experiment.config import ExperimentConfig
    from rescuemap.experiment.report.writer import _ir_readings

    out, _ = quick_run
    config = ExperimentConfig().quick()
    (batch,) = _ir_readings(out, config, 0, "1")
    scan = Scan.load(ExperimentFolder(out).scan(0, "1"))
    keep = ~heldout_stops(len(scan), config.evaluation.heldout_every)
    assert 0 < len(batch) == int(keep.sum()) < len(scan.ir)
    assert (batch.distance_m == scan.ir.distance_m[keep]).all()
    assert _ir_readings(out, config, 0, "9") == ()
    assert "as `rescuemap analyze --scan` does" in (out / "report.md").read_text()


def test_a_second_run_into_the_same_folder_needs_resume(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    assert main(["experiment", "--quick", "--out", str(out), "--no-report", "--no-progress"]) == 1


def test_resume_refuses_a_folder_of_older_masks_before_any_work(
    quick_run: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A visibility of version 4 (sonar masks beyond the first echoes) judged the folder's runs against other masks:
    # a resume is refused at the header check, naming the file and what it lacks, and changes nothing.
    straight, _ = quick_run
    out = tmp_path / "old"
    shutil.copytree(straight, out)
    path = ExperimentFolder(out).visibility(0, "2")
    with np.load(path) as z:
        parts = {k: z[k] for k in z.files}
    parts["version"] = np.array(4)
    np.savez(path, **parts)
    before = sorted(p.name for p in (out / "runs").iterdir())
    assert main(["experiment", "--quick", "--out", str(out), "--resume", "--no-report", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "a0_position_2_visible.npz: visibility version 4 lacks first-echo masks" in err
    assert sorted(p.name for p in (out / "runs").iterdir()) == before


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
            if len(_run_files(out)) >= 12:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the experiment finished before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = len(_run_files(out))
    assert 12 <= done < 102 and not (out / "results.json").exists()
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
        if len(_run_files(out)) >= 3:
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
