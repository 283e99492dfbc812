"""The typed records from run to report: the JSON keys of today's files, a lossless round trip, strict reading."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from rescuemap.errors import MapFormatError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.records import DumbMinusBayes, Results, RunRecord, ScanRecord, Timing, WeightedStats
from rescuemap.mapping.fusion import Bayes, LogOdds

from ._records import run_record

#: The keys of a run's record, in order, as the files of the first release hold them (results.json, runs/*.json).
RUN_KEYS = [
    "name", "position", "sensor", "method", "variant", "sensor_model", "fusion",
    "reference_occupied_voxels", "reference_seen_surface_voxels", "reference_precision", "reference_recall",
    "reference_f1", "reference_map_to_truth_mean_m", "reference_map_to_truth_p95_m",
    "reference_truth_to_map_mean_m", "reference_truth_to_map_p95_m", "reference_chamfer_mean_m",
    "reference_readings", "reference_voxels", "reference_occupied_voxels_at_0.5", "reference_memory_bytes",
    "reference_bytes_per_voxel", "reference_seconds", "reference_evaluation_seconds", "reference_map",
    "occupied_voxels", "seen_surface_voxels", "precision", "recall", "f1", "map_to_truth_mean_m",
    "map_to_truth_p95_m", "truth_to_map_mean_m", "truth_to_map_p95_m", "chamfer_mean_m", "readings", "voxels",
    "occupied_voxels_at_0.5", "memory_bytes", "bytes_per_voxel", "readings_per_voxel_histogram",
    "readings_per_voxel_median", "readings_per_voxel_mean", "readings_per_voxel_p90", "voxels_read_once_share",
    "readings_per_occupied_voxel_median", "readings_per_occupied_voxel_mean", "seconds", "evaluation_seconds", "map",
    "common_voxels", "abs_error_mean", "abs_error_std", "only_noisy_voxels", "only_reference_voxels",
    "abs_error_histogram",
]  # fmt: skip
SCAN_KEYS = [
    "position", "moved_by", "pose_error_m", "stops", "settle_simulated_s", "sonar_no_return", "ir_no_return",
    "scan_seconds",
]  # fmt: skip
RESULTS_KEYS = ["format", "version", "config", "runs", "variants", "weighted", "dumb_minus_bayes", "scans", "timing"]


def _results() -> Results:
    config = replace(ExperimentConfig(), positions=("1", "2"), sensors=("sonar",))
    runs = (
        run_record("1", "sonar", "dumb", 0.02, 0.9, common=300),
        replace(run_record("1", "sonar", "bayes", 0.01, 0.2), fusion=Bayes(prior=0.98)),
        run_record("2", "sonar", "dumb", 0.03, 0.8, common=0, std=math.nan),
    )
    variant = replace(
        run_record("1", "sonar", "logodds", 0.04, 0.5, "logodds_bounded"), fusion=LogOdds(0.12, 0.97, 0.5)
    )
    scan = ScanRecord("1", "drive", 0.03125, 361, 35.5, 119, 0, 0.75)
    return Results(
        config=config,
        runs=runs,
        variants=(variant,),
        weighted=(WeightedStats("sonar", "dumb", 0.02, 0.125, 300),),
        dumb_minus_bayes=(DumbMinusBayes("1", "sonar", 0.01, 0.01, 0.7),),
        scans=(scan,),
        timing=Timing(12.5, resumed=True),
    )


def test_the_keys_are_those_of_the_files() -> None:
    results = _results()
    d = results.to_dict()
    assert list(d) == RESULTS_KEYS and d["format"] == "rescuemap-experiment" and d["version"] == 1
    assert list(d["runs"][0]) == RUN_KEYS
    # The reference map has no readings-per-voxel figures: its keys are the test map's prefixed, those left out.
    assert RunRecord.keys() == RUN_KEYS[:22] + [f"reference_{k}" for k in RUN_KEYS[40:47]] + RUN_KEYS[22:]
    assert list(d["scans"][0]) == SCAN_KEYS
    assert list(d["weighted"][0]) == ["sensor", "variant", "abs_error_mean_w", "abs_error_std_w", "common_voxels"]
    assert list(d["dumb_minus_bayes"][0]) == ["position", "sensor", "abs_error_mean", "abs_error_std", "f1"]
    assert d["timing"] == {"experiment_seconds": 12.5, "resumed": True}
    assert "timing" not in replace(results, timing=None).to_dict()  # before the experiment is timed
    run = d["runs"][1]
    assert run["position"] == 1 and run["fusion"] == {"name": "bayes", "prior": 0.98}
    assert run["reference_f1"] == 0.9 and run["f1"] == 0.2 and run["abs_error_mean"] == 0.01
    assert run["map"] == "maps/p1_sonar_bayes_noisy.npz" and run["reference_map"] == "maps/p1_sonar_bayes_reference.npz"
    assert run["abs_error_histogram"] == [100] + [0] * 19 and run["sensor_model"] == "thesis"
    assert d["config"] == results.config.to_dict()


def test_records_to_json_and_back_are_lossless() -> None:
    results = _results()
    text = json.dumps(results.to_dict(), indent=1, allow_nan=True)
    back = Results.from_dict(json.loads(text))
    assert json.dumps(back.to_dict(), indent=1, allow_nan=True) == text
    # Every field the same (NaN is not equal to itself: the run with no common voxel compares by its JSON).
    assert back.config == results.config and back.variants == results.variants and back.scans == results.scans
    assert back.runs[:2] == results.runs[:2] and math.isnan(back.runs[2].thesis.std)
    assert isinstance(back.runs[1].fusion, Bayes) and back.variants[0].fusion == LogOdds(0.12, 0.97, 0.5)
    assert back.runs[0].noisy.readings_per_voxel is not None and back.runs[0].reference.readings_per_voxel is None
    assert back.timing == Timing(12.5, resumed=True) and back.records == back.runs + back.variants


@pytest.mark.parametrize(("name", "written"), [("1", 1), ("12", 12), ("01", "01"), ("a", "a"), ("٣", "٣")])
def test_positions_named_by_numbers_are_written_as_numbers(name: str, written: int | str) -> None:
    scan = ScanRecord(name, "place", 0.0, 1, 0.0, 0, 0, 0.0)
    assert scan.to_dict()["position"] == written
    assert ScanRecord.from_dict(scan.to_dict()) == scan


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"f1": None}, "missing key 'f1'"),
        ({"colour": "red"}, "unknown key 'colour'"),
        ({"voxels": 1.5}, r"voxels must be a int, got 1.5"),
        ({"precision": "high"}, "precision must be a float, got 'high'"),
        ({"voxels": True}, "voxels must be a int, got True"),
        ({"sensor_model": "book"}, "sensor_model must be one of 'thesis', 'bounded', got 'book'"),
        ({"fusion": {"name": "smart"}}, "fusion: fusion method must be one of"),
        ({"position": [1]}, r"position: a position is a name or a number, got \[1\]"),
        ({"abs_error_histogram": 3}, "abs_error_histogram must be a list, got 3"),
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
