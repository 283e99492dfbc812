"""A sweep's work, free of scheduling: a scene's scan, a draw's noisy readings, the truth and what the scan could
see, one task's record.

The simulator scans a scene once, with ideal sensors (:func:`scan_scene`); a noise draw is then applied to
the scan's ideal readings (:func:`noisy_scan`), reading by reading from the same noise streams the simulator
would have used (:meth:`rescuemap.sim.SimConfig.noises`), so a draw's readings are exactly those of a scan taken
with that noise (a tested property) and a scene costs one simulation whatever the number of draws. What the
scan could see (:func:`visibility_of`: the visible-surface mask and the held-out beams, from the ideal rays) is
cast once per scene and resolution. A task (:func:`run_task`) builds and evaluates its variant's maps from its
draw's readings (:mod:`.evaluation`) and publishes its record once.

Every function here depends on its arguments only: the engine may run it twice (a worker died) or anywhere.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, NoiseConfig
from rescuemap.experiment.sweep.config import SweepConfig
from rescuemap.experiment.sweep.evaluation import evaluate
from rescuemap.experiment.sweep.plan import Draw, Scene, SweepTask
from rescuemap.experiment.sweep.records import SweepFolder, SweepRecord
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.work import make_truth, make_visibility, scan_position
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.sim.rangefinders import RangeNoise
from rescuemap.sim.settings import SimConfig

__all__ = ["noisy_scan", "run_task", "scan_scene", "truth_of", "visibility_of", "with_noise"]


def _scene_config(sweep: SweepConfig, scene: Scene, resolution_m: float) -> ExperimentConfig:
    """The experiment's configuration of a scene's ideal scan (and of its truth at ``resolution_m``)."""
    return ExperimentConfig(
        arena=scene.arena,
        arena_seed=scene.arena_seed,
        positions=(scene.position,),
        workers=1,
        scan=sweep.scan,
        noise=NoiseConfig(kind=sweep.noise, error_scale=0.0),
        map=sweep.map_config(resolution_m),
        evaluation=sweep.evaluation,
    )


def scan_scene(sweep: SweepConfig, scene: Scene) -> Scan:
    """The raster at the scene's position with ideal sensors: its noisy readings are its ideal ones.

    Raises:
        SimulationError: the simulator failed.
    """
    return scan_position(_scene_config(sweep, scene, sweep.resolutions_m[0]), scene.position)


def truth_of(sweep: SweepConfig, scene: Scene, resolution_m: float) -> Truth:
    """The true surface voxels of the scene's arena on the maps' grid at ``resolution_m`` (the same for every
    position of the arena)."""
    return make_truth(_scene_config(sweep, scene, resolution_m))


def visibility_of(sweep: SweepConfig, scene: Scene, scan: Scan, truth: Truth) -> Visibility:
    """What the scene's ideal ``scan`` could see on ``truth``'s grid (its resolution): the visible-surface mask
    every variant's completeness is measured against, and the held-out beams."""
    return make_visibility(_scene_config(sweep, scene, truth.resolution_m), scan, truth, scene.arena_seed)


def _noised(batch: ReadingBatch, ideal_m: NDArray[np.float64], noise: RangeNoise) -> ReadingBatch:
    # Through the simulator's own RangeNoise, one reading at a time as it draws them, so that the noise model is
    # written once; the ~10,000 readings of a full raster take a few milliseconds.
    d = np.array([noise.apply(float(t)) for t in ideal_m], dtype=np.float64)
    return replace(batch, distance_m=d)


def with_noise(scan: Scan, sim: SimConfig, sonar: SensorSpec, ir: SensorSpec) -> Scan:
    """``scan`` read again with the noise of ``sim`` (its seed, scale and kind): each sensor's ideal readings,
    in order, through the noise stream the simulator gives that sensor, as :meth:`MujocoBackend.read_sonar
    <rescuemap.sim.MujocoBackend.read_sonar>` does (one draw a reading within range, none otherwise).

    Raises:
        ConfigError: the scan holds no ideal readings.
    """
    if not scan.has_ideal:
        raise ConfigError(f"the scan of position {scan.position!r} holds no ideal readings to add noise to")
    sonar_noise, ir_noise = sim.noises(sonar, ir)
    return replace(
        scan,
        sonar=_noised(scan.sonar, scan.sonar_ideal_m, sonar_noise),
        ir=_noised(scan.ir, scan.ir_ideal_m, ir_noise),
    )


def noisy_scan(sweep: SweepConfig, scene: Scene, draw: Draw, scan: Scan) -> Scan:
    """The readings of ``draw`` in ``scene``: the ideal ``scan`` with the draw's noise (the sensors of the
    experiment's configuration, the scene's own noise seed)."""
    config = _scene_config(sweep, scene, sweep.resolutions_m[0])
    sim = SimConfig(noise_seed=scene.noise_seed(draw), error_scale=draw.noise_scale, noise=sweep.noise)
    return with_noise(scan, sim, config.sonar, config.ir)


def run_task(
    sweep: SweepConfig, task: SweepTask, scan: Scan, truth: Truth, vis: Visibility, folder: SweepFolder
) -> None:
    """Build and evaluate ``task``'s maps from its draw's readings ``scan`` against ``truth`` and what the scene
    could see (``vis``), and publish its record in ``folder`` (unless an earlier run of the same task did).

    Raises:
        ConfigError: the task's configuration is refused, or the truth is on another grid than the maps.
    """
    t0 = time.perf_counter()
    metrics = evaluate(task.experiment(sweep), task.run_key(), scan, truth, vis)
    folder.write_record(SweepRecord(task, metrics, time.perf_counter() - t0))
