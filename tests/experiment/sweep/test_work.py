"""A sweep's work: noise applied to a scene's ideal scan gives exactly the readings of a scan taken with that
noise; a task's record is published once, whatever runs it again."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.agent.scan import Scan, raster, run_scan
from rescuemap.errors import ConfigError
from rescuemap.experiment.sweep.config import parse_sweep_config
from rescuemap.experiment.sweep.plan import Draw, Scene, plan
from rescuemap.experiment.sweep.records import SweepFolder
from rescuemap.experiment.sweep.work import noisy_scan, run_task, scan_scene, truth_of, visibility_of, with_noise
from rescuemap.experiment.visible import heldout_stops
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim import MujocoBackend, SimConfig

SWEEP = parse_sweep_config(
    '[sweep]\narenas = ["yellow"]\npositions = ["2"]\nnoise_seeds = [0]\nnoise_scales = [1.0]\nsensors = ["ir"]\n'
    'sensor_models = ["murphy"]\nresolutions_m = [0.1]\n[scan]\nstep_rad = 0.3\n[[fusion]]\nmethod = "dumb"\n'
)
SCENE = Scene("yellow", 0, "2")


@pytest.fixture(scope="module")
def ideal() -> Scan:
    return scan_scene(SWEEP, SCENE)


def test_a_scenes_scan_is_ideal(ideal: Scan) -> None:
    assert len(ideal) == raster(SWEEP.scan)[0].size == 144
    assert np.array_equal(ideal.sonar.distance_m, ideal.sonar_ideal_m)
    assert np.array_equal(ideal.ir.distance_m, ideal.ir_ideal_m)


@pytest.mark.parametrize(("kind", "scale"), [("uniform", 1.0), ("uniform", 2.5), ("gaussian", 1.0)])
def test_noise_on_the_ideal_readings_is_the_simulators_noise(ideal: Scan, kind: str, scale: float) -> None:
    sim = SimConfig(noise_seed=987654321, error_scale=scale, noise=kind)  # type: ignore[arg-type]
    pans, tilts = raster(SWEEP.scan)
    real = run_scan(MujocoBackend("yellow", config=sim, start="2"), pans, tilts, position="2")
    ours = with_noise(ideal, sim, SONAR, IR)
    assert not np.array_equal(real.sonar.distance_m, real.sonar_ideal_m)  # there is noise to match
    for name in ("sonar", "ir"):
        assert np.array_equal(ours.batch(name, ideal=False).distance_m, real.batch(name, ideal=False).distance_m)
        assert np.array_equal(ours.batch(name, ideal=True).distance_m, real.batch(name, ideal=True).distance_m)
        assert np.array_equal(ours.batch(name, ideal=False).sensor2world, real.batch(name, ideal=False).sensor2world)


def test_a_draw_depends_on_its_seed_and_scale_only(ideal: Scan) -> None:
    a = noisy_scan(SWEEP, SCENE, Draw(0, 1.0), ideal)
    assert np.array_equal(a.sonar.distance_m, noisy_scan(SWEEP, SCENE, Draw(0, 1.0), ideal).sonar.distance_m)
    assert not np.array_equal(a.sonar.distance_m, noisy_scan(SWEEP, SCENE, Draw(1, 1.0), ideal).sonar.distance_m)
    zero = noisy_scan(SWEEP, SCENE, Draw(0, 0.0), ideal)
    assert np.array_equal(zero.sonar.distance_m, ideal.sonar_ideal_m)


def test_a_scan_without_ideal_readings_cannot_be_noised(ideal: Scan) -> None:
    blind = replace(ideal, sonar_ideal_m=np.full(len(ideal), np.nan))
    with pytest.raises(ConfigError, match="holds no ideal readings to add noise to"):
        with_noise(blind, SimConfig(), SONAR, IR)


def test_a_tasks_record_is_published_once(ideal: Scan, tmp_path: Path) -> None:
    folder = SweepFolder(tmp_path)
    folder.start(SWEEP, 1, resume=False)
    (task,) = plan(SWEEP)
    readings, truth = noisy_scan(SWEEP, SCENE, task.draw, ideal), truth_of(SWEEP, SCENE, 0.1)
    vis = visibility_of(SWEEP, SCENE, ideal, truth)
    run_task(SWEEP, task, readings, truth, vis, folder)
    first = folder.record(task.name).read_text()
    run_task(SWEEP, task, readings, truth, vis, folder)  # run again, as after a worker died: the record stays
    assert folder.record(task.name).read_text() == first
    assert [p.name for p in folder.records.iterdir()] == [f"{task.name}.json"]
    record = folder.read_record(task.name)
    mapped = 144 - int(heldout_stops(144, SWEEP.evaluation.heldout_every).sum())  # the held-out stops judge the maps
    assert record.task == task and record.metrics["readings"] == mapped and 0.0 < record.metrics["f1"] <= 1.0
    for metric in ("completeness", "precision", "pr_auc", "false_free_rate"):  # today's evaluation, in [0, 1]
        assert 0.0 <= record.metrics[metric] <= 1.0, metric
    assert record.metrics["abs_error_mean"] > 0.0  # the thesis's statistic: a noisy map differs from its reference
    assert json.loads(first)["metrics"]["voxels"] == record.metrics["voxels"] > 0
