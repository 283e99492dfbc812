"""The typed records from run to report: the JSON keys of the files (format version 4), a lossless round trip,
strict reading."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from rescuemap.errors import MapFormatError
from rescuemap.experiment.aggregate import heldout_thresholds
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.records import (
    REFERENCE_ERROR_MODEL,
    Comparison,
    DumbMinusBayes,
    MapRecord,
    PriorCurve,
    Results,
    RunRecord,
    ScanRecord,
    Summary,
    Timing,
    WeightedStats,
)
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import Bayes, LogOdds

from ._records import run_record

#: A map's keys (MapRecord) in results.json, in order: its metrics against the truth and the visible-surface
#: mask, the held-out beams, the counts by range, the F1 at the held-out threshold, its counts and readings per
#: voxel (a test map only), its timings and file.
MAP_KEYS = [
    "occupied_voxels", "mask_voxels", "seen_surface_voxels", "precision", "completeness", "recall_seen", "f1",
    "pr_auc", "f1_best", "threshold_best", "map_to_truth_mean_m", "map_to_truth_p95_m", "truth_to_map_mean_m",
    "truth_to_map_p95_m", "chamfer_mean_m", "mask_own_voxels", "completeness_own", "precision_own", "f1_own",
    "pr_auc_own", "heldout_correct", "heldout_wrong", "heldout_unknown",
    "false_free_rate", "heldout_voxels", "heldout_occupied_voxels", "range_occupied", "range_correct",
    "range_mask", "range_covered", "f1_heldout_threshold", "readings", "voxels", "occupied_voxels_at_0.5",
    "memory_bytes", "bytes_per_voxel", "readings_per_voxel_histogram", "readings_per_voxel_median",
    "readings_per_voxel_mean", "readings_per_voxel_p90", "voxels_read_once_share",
    "readings_per_occupied_voxel_median", "readings_per_occupied_voxel_mean", "seconds", "evaluation_seconds", "map",
]  # fmt: skip
_PER_VOXEL = slice(MAP_KEYS.index("readings_per_voxel_histogram"), MAP_KEYS.index("seconds"))
#: The keys of a run's record in results.json, in order (a run of a method other than Bayes: a Bayesian run adds
#: ``abs_error_mean_by_prior`` at the end). The reference map has no readings-per-voxel figures.
RUN_KEYS = [
    "name", "arena_seed", "seed", "position", "sensor", "method", "variant", "sensor_model", "ir_angular_term",
    "threshold_operator", "threshold", "reference_error_model", "fusion",
    *(f"reference_{k}" for k in MAP_KEYS[: _PER_VOXEL.start] + MAP_KEYS[_PER_VOXEL.stop :]),
    *MAP_KEYS,
    "common_voxels", "abs_error_mean", "abs_error_std", "only_noisy_voxels", "only_reference_voxels",
    "abs_error_histogram", "kl_to_reference",
]  # fmt: skip
SCAN_KEYS = [
    "arena_seed", "position", "moved_by", "pose_error_m", "stops", "settle_simulated_s", "sonar_no_return",
    "ir_no_return", "scan_seconds",
]  # fmt: skip
RESULTS_KEYS = [
    "format", "version", "config", "runs", "variants", "weighted", "dumb_minus_bayes", "summaries", "comparisons",
    "prior_curves", "scans", "timing",
]  # fmt: skip


def _results() -> Results:
    config = replace(ExperimentConfig(), positions=("1", "2"), sensors=("sonar",))
    by_prior = (0.0145, 0.0131, 0.0112)
    runs = heldout_thresholds(
        (
            run_record("1", "sonar", "dumb", 0.02, 0.9, common=300, curve=True),
            replace(
                run_record("1", "sonar", "bayes", 0.01, 0.2, by_prior=by_prior, curve=True), fusion=Bayes(prior=0.98)
            ),
            run_record("2", "sonar", "dumb", 0.03, 0.8, common=0, std=math.nan, seed=1, curve=True),
        )
    )
    variant = replace(
        run_record("1", "sonar", "logodds", 0.04, 0.5, "logodds_bounded"), fusion=LogOdds(0.12, 0.97, 0.5)
    )
    scan = ScanRecord(0, "1", "drive", 0.03125, 361, 35.5, 119, 0, 0.75)
    return Results(
        config=config,
        runs=runs,
        variants=(variant,),
        weighted=(WeightedStats("sonar", "dumb", 0.02, 0.125, 300),),
        dumb_minus_bayes=(DumbMinusBayes("1", "sonar", 0.01, 0.01, 0.7),),
        summaries=(Summary("sonar", "dumb", "f1", 0.85, 0.8, 0.9, 2),),
        comparisons=(Comparison("sonar", "f1", "bayes", "dumb", 0, 1, -0.7, -0.7, -0.7, False),),
        prior_curves=(PriorCurve("sonar", (0.5, 0.7, 0.8), by_prior, 0.0119, 0.8),),
        scans=(scan,),
        timing=Timing(12.5, resumed=True),
    )


def test_the_keys_are_those_of_the_files() -> None:
    results = _results()
    d = results.to_dict()
    assert list(d) == RESULTS_KEYS and d["format"] == "rescuemap-experiment" and d["version"] == 4
    assert list(d["runs"][0]) == RUN_KEYS
    assert list(d["runs"][1]) == [*RUN_KEYS, "abs_error_mean_by_prior"]  # a Bayesian run: the statistic by prior
    # A run's own file holds its F1 curves, where results.json holds the F1 at the held-out threshold.
    own = run_record("1", "sonar", "dumb", 0.02, 0.9, curve=True).to_dict()
    assert len(own["f1_curve"]) == len(own["reference_f1_curve"]) == 401 and "f1_heldout_threshold" not in own
    # Every key a record may have: the curves of a run's file, the reference's readings-per-voxel figures.
    at = MAP_KEYS.index("f1_heldout_threshold")
    every_map_key = [*MAP_KEYS[:at], "f1_curve", *MAP_KEYS[at:]]
    assert MapRecord.keys() == every_map_key
    assert RunRecord.keys() == [
        *RUN_KEYS[:13], *(f"reference_{k}" for k in every_map_key), *every_map_key, *RUN_KEYS[-7:],
        "abs_error_mean_by_prior", "deconvolve",
    ]  # fmt: skip
    assert list(d["scans"][0]) == SCAN_KEYS
    assert list(d["weighted"][0]) == ["sensor", "variant", "abs_error_mean_w", "abs_error_std_w", "common_voxels"]
    assert list(d["dumb_minus_bayes"][0]) == ["position", "sensor", "abs_error_mean", "abs_error_std", "f1"]
    assert d["summaries"][0] == {
        "sensor": "sonar", "variant": "dumb", "metric": "f1", "mean": 0.85, "lo": 0.8, "hi": 0.9, "n": 2,
    }  # fmt: skip
    assert list(d["comparisons"][0]) == ["sensor", "metric", "a", "b", "wins", "n", "difference", "lo", "hi", "holds"]
    assert d["prior_curves"][0] == {
        "sensor": "sonar", "priors": [0.5, 0.7, 0.8], "bayes": [0.0145, 0.0131, 0.0112], "dumb": 0.0119,
        "crossover": 0.8,
    }  # fmt: skip
    assert d["timing"] == {"experiment_seconds": 12.5, "resumed": True}
    assert "timing" not in replace(results, timing=None).to_dict()  # before the experiment is timed
    run = d["runs"][1]
    assert run["position"] == 1 and run["fusion"] == {"name": "bayes", "prior": 0.98}
    assert run["reference_f1"] == 0.9 and run["f1"] == 0.2 and run["abs_error_mean"] == 0.01
    assert run["name"] == "a0_p1_sonar_bayes_s0" and (run["arena_seed"], run["seed"]) == (0, 0)
    assert run["map"] == "maps/a0_p1_sonar_bayes_s0_noisy.npz"
    assert run["reference_map"] == "maps/a0_p1_sonar_bayes_reference.npz"  # the cell's, shared by its seeds
    assert d["runs"][2]["name"] == "a0_p2_sonar_dumb_s1" and d["runs"][2]["map"] == ""  # a later seed: not kept
    assert run["abs_error_histogram"] == [100] + [0] * 19 and run["sensor_model"] == "murphy"
    # The disclosures, in every record.
    assert run["ir_angular_term"] == 1 and run["threshold_operator"] == "P > 0.5"
    assert run["reference_error_model"] == REFERENCE_ERROR_MODEL and "E = 0" in REFERENCE_ERROR_MODEL
    assert run["abs_error_mean_by_prior"] == [0.0145, 0.0131, 0.0112]
    assert d["config"] == results.config.to_dict()


def test_records_to_json_and_back_are_lossless() -> None:
    results = _results()
    text = json.dumps(results.to_dict(), indent=1, allow_nan=True)
    back = Results.from_dict(json.loads(text))
    assert json.dumps(back.to_dict(), indent=1, allow_nan=True) == text
    # Every field the same (NaN is not equal to itself: the run with no common voxel compares by its JSON).
    assert back.config == results.config and back.variants == results.variants and back.scans == results.scans
    assert back.runs[:2] == results.runs[:2] and math.isnan(back.runs[2].thesis.std)
    assert back.summaries == results.summaries and back.comparisons == results.comparisons
    assert back.prior_curves == results.prior_curves
    assert isinstance(back.runs[1].fusion, Bayes) and back.variants[0].fusion == LogOdds(0.12, 0.97, 0.5)
    assert back.runs[0].noisy.readings_per_voxel is not None and back.runs[0].reference.readings_per_voxel is None
    assert back.runs[0].noisy.f1_curve is None and back.runs[0].noisy.f1_heldout_threshold == 0.9
    assert back.runs[1].abs_error_mean_by_prior == (0.0145, 0.0131, 0.0112)
    assert back.runs[0].abs_error_mean_by_prior is None
    assert back.timing == Timing(12.5, resumed=True) and back.records == back.runs + back.variants
    # A run's own file, with its curves, reads back too.
    own = run_record("1", "sonar", "dumb", 0.02, 0.9, curve=True)
    assert RunRecord.from_dict(json.loads(json.dumps(own.to_dict()))) == own


@pytest.mark.parametrize(("name", "written"), [("1", 1), ("12", 12), ("01", "01"), ("a", "a"), ("٣", "٣")])
def test_positions_named_by_numbers_are_written_as_numbers(name: str, written: int | str) -> None:
    scan = ScanRecord(0, name, "place", 0.0, 1, 0.0, 0, 0, 0.0)
    assert scan.to_dict()["position"] == written
    assert ScanRecord.from_dict(scan.to_dict()) == scan


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"f1": None}, "missing key 'f1'"),
        ({"completeness": None}, "missing key 'completeness'"),
        ({"seed": None}, "missing key 'seed'"),
        ({"kl_to_reference": None}, "missing key 'kl_to_reference'"),
        ({"recall": 0.99}, "unknown key 'recall'"),  # the old recall, not read as recall_seen
        ({"colour": "red"}, "unknown key 'colour'"),
        ({"voxels": 1.5}, r"voxels must be a int, got 1.5"),
        ({"precision": "high"}, "precision must be a float, got 'high'"),
        ({"voxels": True}, "voxels must be a int, got True"),
        ({"arena_seed": 0.5}, "arena_seed must be a int, got 0.5"),
        ({"sensor_model": "thesis"}, "sensor_model must be one of 'murphy', 'bounded', .*got 'thesis'"),
        ({"fusion": {"name": "smart"}}, "fusion: fusion method must be one of"),
        ({"position": [1]}, r"position: a position is a name or a number, got \[1\]"),
        ({"abs_error_histogram": 3}, "abs_error_histogram must be a list, got 3"),
        ({"range_mask": [1, 0.5]}, r"range_mask\[1\] must be a int, got 0.5"),
        ({"readings_per_voxel_median": None}, "missing key 'readings_per_voxel_median'"),
    ],
)
def test_reading_is_strict(change: dict[str, object], match: str) -> None:
    d = run_record("1", "sonar", "dumb", 0.02, 0.9).to_dict()
    for k, v in change.items():
        if v is None:
            del d[k]
        else:
            d[k] = v
    with pytest.raises(MapFormatError, match=match):
        RunRecord.from_dict(d)


def test_a_whole_float_written_as_an_int_reads_back_as_written() -> None:
    d = run_record("1", "sonar", "dumb", 0.02, 0.9).to_dict()
    d["seconds"] = 3
    assert RunRecord.from_dict(d).to_dict()["seconds"] == 3


def test_a_deconvolved_runs_record_carries_its_settings_and_reads_back() -> None:
    plain = run_record("1", "sonar", "logodds", 0.04, 0.5, "default")
    assert "deconvolve" not in plain.to_dict()  # every other record stays what it was
    settings = Deconvolution(refine=3)
    record = replace(plain, deconvolve=settings)
    d = record.to_dict()
    assert list(d) == [*plain.to_dict(), "deconvolve"] and d["variant"] == "default"  # the last key
    assert d["deconvolve"] == settings.to_dict() and d["deconvolve"]["refine"] == 3
    assert RunRecord.from_dict(d) == record
    with pytest.raises(MapFormatError, match="deconvolve: unknown deconvolution setting"):
        RunRecord.from_dict({**d, "deconvolve": {"refines": 3}})
    with pytest.raises(MapFormatError, match="deconvolve: must be a table of deconvolution settings, got 3"):
        RunRecord.from_dict({**d, "deconvolve": 3})
