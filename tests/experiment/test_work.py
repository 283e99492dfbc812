"""One scan's record and one run's maps and record, from a hand-made scan of one PTZ stop (the simulator only
casts what that stop could see); the noise seeds and the held-out stops of a scan."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.agent.scan import Scan
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, MapConfig
from rescuemap.experiment.evaluate import PRIORS
from rescuemap.experiment.folder import ExperimentFolder
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.records import REFERENCE_ERROR_MODEL
from rescuemap.experiment.visible import heldout_stops
from rescuemap.experiment.work import make_truth, make_visibility, run_one, scan_position, scan_record, seeded_scan
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.models import DEFAULT_MODEL
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION, occupied_threshold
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
    vis = make_visibility(CONFIG, scan, truth)
    # One stop: nothing held out (stops 4, 9, ... are). The mask is what the two readings' first echoes could
    # have come from: the sonar's bundle hits a surface 0.95 to 1.03 m ahead (2 voxels), the IR ray 1; the 21
    # voxels its rays hit past that surface's edge, 1.15 to 4.3 m away, are beyond the reading (Region III).
    assert vis.free.size == vis.occupied.size == 0 and vis.mask.size == 3
    assert (vis.mask_sonar.size, vis.mask_ir.size) == (2, 1)
    # Each sensor's frame at the stop, the ranges' origin: both at the head, looking along +x.
    np.testing.assert_allclose(vis.stop_origins_m, [[(2.9, 1.25, 0.3)]] * 2)
    np.testing.assert_allclose(vis.stop_axes, [[(1.0, 0.0, 0.0)]] * 2)
    readings: list[int] = []
    record = run_one(CONFIG, RunKey("1", "ir", "dumb", "dumb"), scan, truth, vis, folder, on_readings=readings.append)
    assert record.name == "a0_p1_ir_dumb_s0" and (record.arena_seed, record.seed) == (0, 0)
    assert record.sensor_model == "murphy" and record.fusion.name == "dumb"
    # The disclosures: our IR model keeps the angular term, occupied means P > 0.5, the references are ideal.
    assert record.ir_angular_term == 1 and record.threshold_operator == "P > 0.5"
    assert record.reference_error_model == REFERENCE_ERROR_MODEL
    assert sum(readings) == 2  # one reading for the reference map, one for the test map
    assert record.reference.map == "maps/a0_p1_ir_dumb_reference.npz"
    assert record.noisy.map == "maps/a0_p1_ir_dumb_s0_noisy.npz"
    for kind, part in (("reference", record.reference), ("noisy", record.noisy)):
        saved = VoxelMap.load(tmp_path / part.map)
        assert len(saved) == part.counts.voxels > 0 and part.counts.readings == 1
        # The map says where it comes from: `rescuemap evaluate` takes its defaults from it.
        assert saved.metadata == {
            "arena": "yellow", "arena_seed": 0, "position": "1", "sensor": "ir", "variant": "dumb",
            "ideal": kind == "reference", "seed": None if kind == "reference" else 0, "heldout_every": 5,
            "readings": 1,
        }  # fmt: skip
    assert folder.read_reference("a0_p1_ir_dumb") == record.reference
    # A ray of 0.9 m at 0.1 m voxels: its voxels up to the hit, the hit occupied, within a voxel of the wall.
    t = record.noisy.truth
    assert t.occupied == 1 and t.precision == 1.0 and t.mask == 3
    # The ray ends on the wall's face (x = 3.8 m), its hit voxel just in front of it: it covers the one mask
    # voxel beside it of the 3 the two first echoes could have come from. Precision 1, completeness 1 / 3.
    assert t.completeness == pytest.approx(1 / 3) and t.f1 == pytest.approx(2 * (1 / 3) / (1 + 1 / 3))
    assert record.noisy.readings_per_voxel is not None and record.reference.readings_per_voxel is None
    assert record.noisy.readings_per_voxel.median == 1.0
    assert record.noisy.f1_curve is not None and len(record.noisy.f1_curve) == 401
    assert record.noisy.f1_curve[200] == t.f1  # the curve at 0.5, exactly
    # The same readings, ideal and noisy: the two maps are the same, the thesis's error is 0 over all voxels.
    assert record.thesis.common == record.noisy.counts.voxels and record.thesis.mean == 0.0
    assert record.kl_to_reference == 0.0 and record.abs_error_mean_by_prior is None  # not a Bayesian run
    # Seed 1 of the cell: the cell's reference map is read back, not built again; its test map is not kept.
    readings.clear()
    again = run_one(CONFIG, RunKey("1", "ir", "dumb", "dumb", seed=1), scan, truth, vis, folder,
                    on_readings=readings.append)  # fmt: skip
    assert again.name == "a0_p1_ir_dumb_s1" and again.seed == 1 and sum(readings) == 1
    assert again.reference == record.reference and again.noisy.map == "" and again.noisy.readings_per_voxel is None
    assert not (tmp_path / "maps" / "a0_p1_ir_dumb_s1_noisy.npz").exists()
    bounded = run_one(CONFIG, RunKey("1", "ir", "logodds", "logodds_bounded", model="bounded"), scan, truth, vis)
    assert bounded.sensor_model == "bounded"
    # Each map is judged at the threshold its preset exports: the thesis's methods at 0.5, the default's map
    # (log-odds with the default model) at 0.7, its F1 the curve's at 0.7 (index 280 of 0.0025 steps); a
    # threshold in the configuration judges every map at it.
    assert record.threshold == 0.5 and bounded.threshold == occupied_threshold("logodds", "bounded")
    default = run_one(CONFIG, RunKey("1", "ir", "logodds", "default", "default"), scan, truth, vis)
    assert default.sensor_model == DEFAULT_MODEL and default.threshold == 0.7
    assert default.threshold_operator == "P > 0.7"
    for part in (default.noisy, default.reference):  # both maps of the run, at the one threshold
        assert part.f1_curve is not None and part.truth.f1 == part.f1_curve[280]
    # The default preset deconvolves a sonar sweep and says so in the record; the IR alone has none to deconvolve,
    # and the spread model (its whole line band) is no preset that deconvolves.
    assert default.deconvolve is None and "deconvolve" not in default.to_dict()
    sonar = run_one(CONFIG, RunKey("1", "sonar", "logodds", "default", "default"), scan, truth, vis)
    assert sonar.variant == "default" and sonar.sensor_model == DEFAULT_MODEL
    assert (
        sonar.deconvolve == DEFAULT_DECONVOLUTION and sonar.to_dict()["deconvolve"] == DEFAULT_DECONVOLUTION.to_dict()
    )
    spread = run_one(CONFIG, RunKey("1", "sonar", "logodds", "spread", "spread"), scan, truth, vis)
    assert spread.sensor_model == "spread" and spread.deconvolve is None
    fixed = replace(CONFIG, evaluation=replace(CONFIG.evaluation, threshold=0.6))
    at = run_one(fixed, RunKey("1", "ir", "logodds", "default", "default"), scan, truth, vis)
    assert at.threshold == 0.6 and at.threshold_operator == "P > 0.6" and at.noisy.f1_curve is not None
    assert at.noisy.truth.f1 == at.noisy.f1_curve[240]
    assert not (tmp_path / bounded.noisy.map).exists()  # no folder: not saved
    assert math.isfinite(bounded.noisy.truth.chamfer_mean_m)
    # The thesis's literal IR model (angular term 0) is disclosed in its record; a Bayesian run carries its
    # statistic at every prior.
    literal = run_one(CONFIG, RunKey("1", "ir", "bayes", "bayes_ir_literal", ir_literal=True), scan, truth, vis)
    assert literal.ir_angular_term == 0 and literal.fusion == Bayes(prior=0.98)
    assert literal.abs_error_mean_by_prior is not None and len(literal.abs_error_mean_by_prior) == len(PRIORS)


def test_a_reference_cut_short_is_built_again(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    scan = _scan("1", 2.9, 1.25, 5.0, 0.9)
    truth = make_truth(CONFIG)
    vis = make_visibility(CONFIG, scan, truth)
    first = run_one(CONFIG, RunKey("1", "ir", "dumb", "dumb"), scan, truth, vis, folder)
    (tmp_path / first.reference.map).write_bytes(b"cut short")
    readings: list[int] = []
    again = run_one(CONFIG, RunKey("1", "ir", "dumb", "dumb", seed=1), scan, truth, vis, folder,
                    on_readings=readings.append)  # fmt: skip
    assert sum(readings) == 2 and VoxelMap.load(tmp_path / first.reference.map).metadata["ideal"] is True
    assert again.reference.truth == first.reference.truth


def _stops(n: int) -> Scan:
    """``n`` stops, the sonar and IR ideal readings 1 m + 0.01 m per stop, the noisy ones equal to them."""
    pose = np.eye(4)
    ideal = 1.0 + 0.01 * np.arange(n, dtype=np.float64)

    def batch(name: str) -> ReadingBatch:
        return ReadingBatch(name, np.zeros(n), ideal.copy(), np.repeat(pose[None], n, 0), np.repeat(pose[None], n, 0),
                            np.zeros(n), np.zeros(n))  # fmt: skip

    return Scan("1", batch("sonar"), batch("ir"), ideal.copy(), ideal.copy(), 0.0)


def test_seeded_scans_redraw_the_noise_and_leave_out_the_heldout_stops() -> None:
    scan = _stops(12)
    held = heldout_stops(12, 5)
    assert np.flatnonzero(held).tolist() == [4, 9]
    s0 = seeded_scan(CONFIG, scan, 0)
    # Seed 0 is the scan's own readings; the held-out stops 4 and 9 are not in any seed's scan.
    assert len(s0) == 10 and np.array_equal(s0.ir.distance_m, np.delete(scan.ir.distance_m, [4, 9]))
    np.testing.assert_array_equal(s0.sonar_ideal_m, np.delete(scan.sonar_ideal_m, [4, 9]))
    s1, s1_again, s2 = seeded_scan(CONFIG, scan, 1), seeded_scan(CONFIG, scan, 1), seeded_scan(CONFIG, scan, 2)
    # A new draw on the same ideal readings: reproducible, different for each seed, within the error curve.
    np.testing.assert_array_equal(s1.sonar.distance_m, s1_again.sonar.distance_m)
    assert not np.array_equal(s1.sonar.distance_m, s0.sonar.distance_m)
    assert not np.array_equal(s1.sonar.distance_m, s2.sonar.distance_m)
    np.testing.assert_array_equal(s1.sonar_ideal_m, s0.sonar_ideal_m)
    assert np.all(np.abs(s1.sonar.distance_m - s1.sonar_ideal_m) <= CONFIG.sonar.max_error_m)
    assert np.all(np.abs(s1.ir.distance_m - s1.ir_ideal_m) <= CONFIG.ir.max_error_m)
    # Another arena seed draws other noise for the same seed index.
    assert not np.array_equal(seeded_scan(CONFIG, scan, 1, arena_seed=1).sonar.distance_m, s1.sonar.distance_m)
    with pytest.raises(ConfigError, match="noise seed 1 of position '1' needs the scan's ideal readings"):
        seeded_scan(CONFIG, replace(scan, sonar_ideal_m=np.full(12, np.nan), ir_ideal_m=np.full(12, np.nan)), 1)
