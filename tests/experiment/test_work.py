"""One scan's record and one run's maps and record, from a hand-made scan of one PTZ stop (no simulator)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.agent.scan import Scan
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, MapConfig
from rescuemap.experiment.folder import ExperimentFolder
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.work import make_truth, run_one, scan_position, scan_record
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.voxelmap import VoxelMap

CONFIG = replace(ExperimentConfig(), positions=("1", "2"), sensors=("ir",), map=MapConfig(resolution_m=0.1))


def _scan(position: str, x: float, y: float, sonar_m: float, ir_m: float) -> Scan:
    """One stop at (x, y), both sensors 0.3 m up looking along +x, ideal readings equal to the noisy ones."""
    pose = np.eye(4)
    pose[:3, 3] = (x, y, 0.0)
    head = pose.copy()
    head[2, 3] = 0.3

    def batch(name: str, d: float) -> ReadingBatch:
        return ReadingBatch(name, np.zeros(1), np.array([d]), head[None], pose[None], np.zeros(1), np.zeros(1))

    return Scan(position, batch("sonar", sonar_m), batch("ir", ir_m), np.array([sonar_m]), np.array([ir_m]), 1.5)


def test_a_scans_record_says_how_far_from_its_position_it_was_taken() -> None:
    # Yellow's position 1 is at (2.9, 1.25): the scan stood 0.3 m east and 0.4 m north of it.
    record = scan_record(CONFIG, _scan("1", 3.2, 1.65, 5.0, 2.0), seconds=0.5)
    assert record.position == "1" and record.moved_by == "place" and record.pose_error_m == pytest.approx(0.5)
    assert (record.stops, record.settle_simulated_s, record.scan_seconds) == (1, 1.5, 0.5)
    assert (record.sonar_no_return, record.ir_no_return) == (1, 0)  # the sonar read its max range, 5 m
    driven = replace(CONFIG, move="drive")
    assert scan_record(driven, _scan("2", 4.35, 2.7, 1.0, 1.0), 0.0).moved_by == "drive"
    assert scan_record(driven, _scan("1", 2.9, 1.25, 1.0, 1.0), 0.0).moved_by == "place"  # the first is placed


def test_positions_outside_the_experiment_are_refused() -> None:
    with pytest.raises(ConfigError, match="position '3' is not one of the experiment's: 1, 2"):
        scan_position(CONFIG, "3")
    with pytest.raises(ConfigError, match="position '3' is not one of the experiment's: 1, 2"):
        scan_record(CONFIG, _scan("3", 4.55, 4.35, 1.0, 1.0), 0.0)


def test_one_run_builds_saves_and_evaluates_its_two_maps(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    scan = _scan("1", 2.9, 1.25, 5.0, 0.9)
    truth = make_truth(CONFIG)
    readings: list[int] = []
    record = run_one(CONFIG, RunKey("1", "ir", "dumb", "dumb"), scan, truth, folder, on_readings=readings.append)
    assert record.name == "p1_ir_dumb" and record.sensor_model == "thesis" and record.fusion.name == "dumb"
    assert sum(readings) == 2  # one reading for the reference map, one for the test map
    for kind, part in (("reference", record.reference), ("noisy", record.noisy)):
        assert part.map == f"maps/p1_ir_dumb_{kind}.npz"
        saved = VoxelMap.load(tmp_path / part.map)
        assert len(saved) == part.counts.voxels > 0 and part.counts.readings == 1
        assert saved.metadata["ideal"] == (kind == "reference") and saved.metadata["readings"] == 1
    # A ray of 0.9 m at 0.1 m voxels: its voxels up to the hit, the hit occupied.
    assert record.noisy.truth.occupied == 1 and record.noisy.readings_per_voxel is not None
    assert record.noisy.readings_per_voxel.median == 1.0 and record.reference.readings_per_voxel is None
    # The same readings, ideal and noisy: the two maps are the same, the thesis's error is 0 over all voxels.
    assert record.thesis.common == record.noisy.counts.voxels and record.thesis.mean == 0.0
    bounded = run_one(CONFIG, RunKey("1", "ir", "logodds", "logodds_bounded", bounded=True), scan, truth)
    assert bounded.sensor_model == "bounded" and not (tmp_path / bounded.noisy.map).exists()  # no folder: not saved
    assert math.isfinite(bounded.noisy.truth.chamfer_mean_m)
