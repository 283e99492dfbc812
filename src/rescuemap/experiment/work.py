"""The experiment's work, free of scheduling: scan a position, build the truth, build and evaluate one run.

For each position the agent runs one raster scan that records the noisy readings and the ideal readings of the
same rays (:func:`rescuemap.agent.scan.run_scan`). A run (:class:`~rescuemap.experiment.plan.RunKey`) builds a
reference map from the ideal readings and sensors and a test map from the noisy ones, both from that scan, and
evaluates them (:mod:`rescuemap.experiment.evaluate`) into a :class:`~rescuemap.experiment.records.RunRecord`.

Each position's scan uses its own simulator and noise stream, seeded from the noise seed and the position's
index, so the results depend neither on the order the work is done in nor on how it is spread over processes.
Progress is reported through ``on_readings(k)``, called with the readings taken or fused since the last call.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rescuemap.agent.scan import Scan, build_map, drive_route, raster, run_scan
from rescuemap.arenas import Arena, get_arena
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import (
    kl_maps,
    map_counts,
    readings_per_voxel,
    thesis_by_prior,
    thesis_statistics,
    truth_metrics,
)
from rescuemap.experiment.folder import ExperimentFolder, map_file
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.records import REFERENCE_ERROR_MODEL, MapRecord, RunRecord, ScanRecord
from rescuemap.experiment.truth import Bounds, Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.visible import heldout_stops, visibility
from rescuemap.mapping.fusion import Bayes, Count, Fusion
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig
from rescuemap.sim.rangefinders import RangeNoise

__all__ = [
    "OnReadings",
    "arena_box",
    "make_truth",
    "make_visibility",
    "map_bounds",
    "run_one",
    "scan_position",
    "scan_record",
    "seeded_scan",
]

#: Called with the number of readings taken or fused since the last call.
OnReadings = Callable[[int], None]


def arena_box(arena: Arena, margin_m: float) -> Bounds:
    """The bounds of ``arena``'s solids grown by ``margin_m`` on every side."""
    lo, hi = arena.bounds()
    g = margin_m
    return (
        (float(lo[0] - g), float(lo[1] - g), float(lo[2] - g)),
        (float(hi[0] + g), float(hi[1] + g), float(hi[2] + g)),
    )


def map_bounds(config: ExperimentConfig, arena_seed: int | None = None) -> Bounds:
    """The box every map of an arena seed covers: the arena's solids' bounds grown by ``[map] margin_m``."""
    a = config.arena_seed if arena_seed is None else arena_seed
    return arena_box(get_arena(config.arena, a), config.map.margin_m)


def _noise_seed(config: ExperimentConfig, index: int, arena_seed: int, seed: int = 0) -> int:
    """The noise stream of a position's scan (``seed`` 0) or of a later noise seed: seeded by the noise seed,
    the position's index, the arena seed (beyond the first) and the noise seed's index."""
    words = [config.noise.seed, index]
    if arena_seed != config.arena_seed or seed:
        words.append(arena_seed - config.arena_seed)
    if seed:
        words.append(seed)
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def _index(config: ExperimentConfig, position: str) -> int:
    if position not in config.positions:
        raise ConfigError(f"position {position!r} is not one of the experiment's: {', '.join(config.positions)}")
    return config.positions.index(position)


def _moved_by(config: ExperimentConfig, index: int) -> Literal["place", "drive"]:
    """How the robot gets to the position of ``index``: the first one it is always put down at."""
    return "drive" if config.move == "drive" and index > 0 else "place"


def _backend(config: ExperimentConfig, arena_seed: int, index: int, start: str | None) -> MujocoBackend:
    sim = SimConfig(
        noise_seed=_noise_seed(config, index, arena_seed), error_scale=config.noise.error_scale, noise=config.noise.kind
    )
    return MujocoBackend(config.arena, arena_seed=arena_seed, config=sim, sonar=config.sonar, ir=config.ir, start=start)


def scan_position(
    config: ExperimentConfig,
    position: str,
    path: Path | None = None,
    *,
    arena_seed: int | None = None,
    on_readings: OnReadings | None = None,
) -> Scan:
    """Run the agent's raster at ``position`` (of the arena of ``arena_seed``, by default the configured one) in
    a new simulator and save the scan to ``path``.

    With ``move = "place"`` the robot is put down at the position; with ``"drive"`` it is put down at the
    previous position and driven there by wheel commands along the configured route, then turned to the
    position's heading (the scan is taken from wherever it stopped: the agent uses the ground-truth pose).
    ``on_readings`` hears of the readings every 50 stops (two a stop, the sonar's and the IR's).

    Raises:
        ConfigError: ``position`` is not one of the configuration's, or not the arena's.
        SimulationError: the simulator failed (a pose inside a wall, an unstable state).
    """
    a = config.arena_seed if arena_seed is None else arena_seed
    index = _index(config, position)
    drive = _moved_by(config, index) == "drive"
    backend = _backend(config, a, index, config.positions[index - 1] if drive else position)
    if drive:
        goal = backend.arena.position(position)
        drive_route(backend, [*config.route_to(index), (goal.x, goal.y)], goal.yaw)
    pans, tilts = raster(config.scan)
    done = [0]

    def on_stop(k: int) -> None:
        if k % 50 == 0 or k == pans.size:
            if on_readings is not None and k > done[0]:
                on_readings(2 * (k - done[0]))
            done[0] = k

    scan = run_scan(
        backend, pans, tilts, position=position, settle_timeout_s=config.scan.settle_timeout_s, on_stop=on_stop
    )
    if path is not None:
        scan.save(path)
    return scan


def scan_record(config: ExperimentConfig, scan: Scan, seconds: float, arena_seed: int | None = None) -> ScanRecord:
    """The record of ``scan``, taken in ``seconds``: how the robot got to its position and how far from it the
    scan was taken, the stops, and the readings with no return.

    Raises:
        ConfigError: the scan's position is not the arena's, or not the configuration's.
    """
    a = config.arena_seed if arena_seed is None else arena_seed
    index = _index(config, scan.position)
    goal = get_arena(config.arena, a).position(scan.position)
    pose = scan.sonar.base2world[0]
    return ScanRecord(
        arena_seed=a,
        position=scan.position,
        moved_by=_moved_by(config, index),
        pose_error_m=float(np.hypot(pose[0, 3] - goal.x, pose[1, 3] - goal.y)),
        stops=len(scan),
        settle_simulated_s=scan.settle_s,
        sonar_no_return=int(np.count_nonzero(scan.sonar.distance_m >= config.sonar.max_range_m)),
        ir_no_return=int(np.count_nonzero(scan.ir.distance_m >= config.ir.max_range_m)),
        scan_seconds=seconds,
    )


def make_truth(config: ExperimentConfig, arena_seed: int | None = None) -> Truth:
    """The true surface voxels of the configured arena (of ``arena_seed``) on the maps' grid."""
    a = config.arena_seed if arena_seed is None else arena_seed
    return Truth.from_arena(get_arena(config.arena, a), config.map.resolution_m, map_bounds(config, a))


def make_visibility(config: ExperimentConfig, scan: Scan, truth: Truth, arena_seed: int | None = None) -> Visibility:
    """What ``scan`` could see (:func:`rescuemap.experiment.visible.visibility`), in the arena it was taken in.

    Raises:
        ConfigError: the scan's position is not the configuration's.
    """
    a = config.arena_seed if arena_seed is None else arena_seed
    backend = _backend(config, a, _index(config, scan.position), None)
    return visibility(backend, scan, truth, heldout_every=config.evaluation.heldout_every, seed=config.noise.seed)


def _redrawn(batch: ReadingBatch, ideal: np.ndarray, spec: SensorSpec, config: ExperimentConfig,
             seq: np.random.SeedSequence) -> ReadingBatch:  # fmt: skip
    noise = RangeNoise(spec, np.random.Generator(np.random.PCG64(seq)), error_scale=config.noise.error_scale,
                       kind=config.noise.kind)  # fmt: skip
    # One reading at a time, in order: the same draws, in the same order, as the simulator makes.
    distance = np.array([noise.apply(float(d)) for d in ideal])
    return replace(batch, distance_m=distance)


def seeded_scan(config: ExperimentConfig, scan: Scan, seed: int, arena_seed: int | None = None) -> Scan:
    """The scan as noise seed ``seed`` reads it, without its held-out stops: the scan itself for seed 0, new
    noise on its ideal readings for seed k > 0 (module docstring).

    Raises:
        ConfigError: a seed k > 0 of a scan that holds no ideal readings, or a position not the configuration's.
    """
    a = config.arena_seed if arena_seed is None else arena_seed
    out = scan
    if seed:
        if not scan.has_ideal:
            raise ConfigError(f"noise seed {seed} of position {scan.position!r} needs the scan's ideal readings")
        streams = np.random.SeedSequence(_noise_seed(config, _index(config, scan.position), a, seed)).spawn(2)
        out = replace(
            scan,
            sonar=_redrawn(scan.sonar, scan.sonar_ideal_m, config.sonar, config, streams[0]),
            ir=_redrawn(scan.ir, scan.ir_ideal_m, config.ir, config, streams[1]),
        )
    keep = ~heldout_stops(len(scan), config.evaluation.heldout_every)
    return replace(
        out,
        sonar=out.sonar.select(keep),
        ir=out.ir.select(keep),
        sonar_ideal_m=out.sonar_ideal_m[keep],
        ir_ideal_m=out.ir_ideal_m[keep],
    )


def run_one(
    config: ExperimentConfig,
    key: RunKey,
    scan: Scan,
    truth: Truth,
    vis: Visibility,
    folder: ExperimentFolder | None = None,
    *,
    on_readings: OnReadings | None = None,
) -> RunRecord:
    """Build (or, for a later seed of its cell, load) the reference map of run ``key``, build its test map from
    ``scan`` (the position's whole scan: :func:`seeded_scan` draws the seed's readings and leaves out the held-out
    stops), save them in ``folder`` (not saved without one; the test map for noise seed 0 only) and evaluate
    them against each other, against ``truth`` and against what the scan could see (``vis``).

    Raises:
        ConfigError: the scan holds no ideal readings, or the truth is on another grid than the maps.
    """
    fusion = key.fusion(config)
    model = key.sensor_model(config)
    choice = key.model_choice(config)
    bounds = map_bounds(config, key.arena_seed)
    specs = dict(config.specs)
    if key.ir_literal:
        specs["ir"] = replace(specs["ir"], angular_term=False)
    # Judged as its user sees it: at the threshold its preset exports (the thesis's methods at 0.5).
    threshold = config.evaluation.threshold_for(fusion.name, model)
    seeded = seeded_scan(config, scan, key.seed, key.arena_seed)

    def build(ideal: bool, fuse_with: Fusion, **extra: Any) -> VoxelMap:
        return build_map(
            seeded, key.sensor, ideal=ideal, fusion=fuse_with, specs=specs, resolution_m=config.map.resolution_m,
            max_occupied=config.map.max_occupied, model=choice, bounds_m=bounds, **extra,
        )  # fmt: skip

    def judge(m: VoxelMap, t_build: float, rel: str, tally: Any) -> MapRecord:
        t0 = time.perf_counter()
        j = truth_metrics(
            m, truth, vis, threshold=threshold, tolerance_voxels=config.evaluation.tolerance_voxels,
            max_range_m=max(config.sonar.max_range_m, config.ir.max_range_m), sensor=key.sensor,
        )  # fmt: skip
        # Kept exact, not rounded: f1_heldout_threshold is read off this curve, and a rounded value could exceed
        # f1_best or differ from f1 at the same threshold.
        curve = tuple(float(v) for v in j.curve.f1)
        return MapRecord(j.truth, j.heldout, j.ranges, curve, None, map_counts(m), tally, t_build,
                         time.perf_counter() - t0, rel)  # fmt: skip

    def meta(kind: str) -> dict[str, Any]:
        return {
            "arena": config.arena, "arena_seed": key.arena_seed, "position": key.position, "sensor": key.sensor,
            "variant": key.variant, "ideal": kind == "reference", "seed": None if kind == "reference" else key.seed,
            "heldout_every": config.evaluation.heldout_every, "readings": 0,
        }  # fmt: skip

    reference_rel = map_file(key.cell, "reference")
    reference: VoxelMap | None = None
    reference_record: MapRecord | None = None
    if folder is not None and (folder.root / reference_rel).exists() and folder.reference_record(key.cell).exists():
        try:
            reference = VoxelMap.load(folder.root / reference_rel)
            reference_record = folder.read_reference(key.cell)
        except MapFormatError:
            reference = None  # a reference cut short by an interruption: built again
    if reference is None or reference_record is None:
        t0 = time.perf_counter()
        reference = build(True, fusion, metadata=meta("reference"), on_readings=on_readings)
        reference.metadata["readings"] = int(reference.stats.readings)
        seconds = time.perf_counter() - t0
        if folder is not None:
            reference.save(folder.root / reference_rel)
        reference_record = judge(reference, seconds, reference_rel, None)
        if folder is not None:
            folder.write_reference(key.cell, reference_record)
    t0 = time.perf_counter()
    noisy = build(False, fusion, metadata=meta("noisy"), on_readings=on_readings)
    noisy.metadata["readings"] = int(noisy.stats.readings)
    seconds = time.perf_counter() - t0
    noisy_rel = map_file(key.name, "noisy") if key.seed == 0 else ""
    if folder is not None and noisy_rel:
        noisy.save(folder.root / noisy_rel)
    # The test map's readings counted per voxel (seed 0): how many readings its voxels rest on (a deconvolved
    # map's: its virtual rays).
    tally = (
        readings_per_voxel(
            noisy,
            build(False, Count(errorless=fusion.binary), deconvolve=noisy.deconvolved or False),
            threshold=threshold,
        )
        if key.seed == 0
        else None
    )
    noisy_record = judge(noisy, seconds, noisy_rel, tally)
    by_prior = thesis_by_prior(noisy, reference) if isinstance(fusion, Bayes) else None
    return RunRecord(
        name=key.name,
        arena_seed=key.arena_seed,
        seed=key.seed,
        position=key.position,
        sensor=key.sensor,
        method=key.method,
        variant=key.variant,
        sensor_model=model,  # type: ignore[arg-type]  # one of MODEL_NAMES: the config checked it
        ir_angular_term=int(specs["ir"].angular_term),
        threshold_operator=f"P > {threshold}",
        threshold=threshold,
        reference_error_model=REFERENCE_ERROR_MODEL,
        fusion=fusion,
        reference=reference_record,
        noisy=noisy_record,
        thesis=thesis_statistics(noisy, reference),
        kl_to_reference=kl_maps(noisy, reference),
        abs_error_mean_by_prior=by_prior,
        deconvolve=noisy.deconvolved,
    )
