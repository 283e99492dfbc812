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
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rescuemap.agent.scan import Scan, build_map, drive_route, raster, run_scan
from rescuemap.arenas import Arena, get_arena
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import map_counts, readings_per_voxel, thesis_statistics, truth_metrics
from rescuemap.experiment.folder import ExperimentFolder, map_file
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.records import MapRecord, RunRecord, ScanRecord
from rescuemap.experiment.truth import Bounds, Truth
from rescuemap.mapping.fusion import Count, Fusion
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig

__all__ = ["OnReadings", "arena_box", "make_truth", "map_bounds", "run_one", "scan_position", "scan_record"]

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


def map_bounds(config: ExperimentConfig) -> Bounds:
    """The box every map covers: the arena's solids' bounds grown by ``[map] margin_m``."""
    return arena_box(get_arena(config.arena, config.arena_seed), config.map.margin_m)


def _noise_seed(config: ExperimentConfig, index: int) -> int:
    return int(np.random.SeedSequence([config.noise.seed, index]).generate_state(1)[0])


def _index(config: ExperimentConfig, position: str) -> int:
    if position not in config.positions:
        raise ConfigError(f"position {position!r} is not one of the experiment's: {', '.join(config.positions)}")
    return config.positions.index(position)


def _moved_by(config: ExperimentConfig, index: int) -> Literal["place", "drive"]:
    """How the robot gets to the position of ``index``: the first one it is always put down at."""
    return "drive" if config.move == "drive" and index > 0 else "place"


def scan_position(
    config: ExperimentConfig, position: str, path: Path | None = None, *, on_readings: OnReadings | None = None
) -> Scan:
    """Run the agent's raster at ``position`` in a new simulator and save the scan to ``path``.

    With ``move = "place"`` the robot is put down at the position; with ``"drive"`` it is put down at the
    previous position and driven there by wheel commands along the configured route, then turned to the
    position's heading (the scan is taken from wherever it stopped: the agent uses the ground-truth pose).
    ``on_readings`` hears of the readings every 50 stops (two a stop, the sonar's and the IR's).

    Raises:
        ConfigError: ``position`` is not one of the configuration's, or not the arena's.
        SimulationError: the simulator failed (a pose inside a wall, an unstable state).
    """
    index = _index(config, position)
    sim = SimConfig(
        noise_seed=_noise_seed(config, index), error_scale=config.noise.error_scale, noise=config.noise.kind
    )
    drive = _moved_by(config, index) == "drive"
    backend = MujocoBackend(
        config.arena, arena_seed=config.arena_seed, config=sim, sonar=config.sonar, ir=config.ir,
        start=config.positions[index - 1] if drive else position,
    )  # fmt: skip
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


def scan_record(config: ExperimentConfig, scan: Scan, seconds: float) -> ScanRecord:
    """The record of ``scan``, taken in ``seconds``: how the robot got to its position and how far from it the
    scan was taken, the stops, and the readings with no return.

    Raises:
        ConfigError: the scan's position is not the arena's, or not the configuration's.
    """
    index = _index(config, scan.position)
    goal = get_arena(config.arena, config.arena_seed).position(scan.position)
    pose = scan.sonar.base2world[0]
    return ScanRecord(
        position=scan.position,
        moved_by=_moved_by(config, index),
        pose_error_m=float(np.hypot(pose[0, 3] - goal.x, pose[1, 3] - goal.y)),
        stops=len(scan),
        settle_simulated_s=scan.settle_s,
        sonar_no_return=int(np.count_nonzero(scan.sonar.distance_m >= config.sonar.max_range_m)),
        ir_no_return=int(np.count_nonzero(scan.ir.distance_m >= config.ir.max_range_m)),
        scan_seconds=seconds,
    )


def make_truth(config: ExperimentConfig) -> Truth:
    """The true surface voxels of the configured arena on the maps' grid (:func:`map_bounds`)."""
    arena = get_arena(config.arena, config.arena_seed)
    return Truth.from_arena(arena, config.map.resolution_m, map_bounds(config))


def run_one(
    config: ExperimentConfig,
    key: RunKey,
    scan: Scan,
    truth: Truth,
    folder: ExperimentFolder | None = None,
    *,
    on_readings: OnReadings | None = None,
) -> RunRecord:
    """Build the reference and the test map of run ``key`` from ``scan``, save them in ``folder`` (not saved
    without one) and evaluate them against each other and against ``truth``.

    Raises:
        ConfigError: the scan holds no ideal readings, or the truth is on another grid than the maps.
    """
    fusion = key.fusion(config)
    bounds = map_bounds(config)

    def build(ideal: bool, fuse_with: Fusion, **extra: Any) -> VoxelMap:
        return build_map(
            scan, key.sensor, ideal=ideal, fusion=fuse_with, specs=config.specs, resolution_m=config.map.resolution_m,
            max_occupied=config.map.max_occupied, bounded_model=key.bounded, bounds_m=bounds, **extra,
        )  # fmt: skip

    def one(kind: Literal["reference", "noisy"]) -> tuple[VoxelMap, MapRecord]:
        t0 = time.perf_counter()
        meta = {
            "arena": config.arena, "arena_seed": config.arena_seed, "position": key.position, "sensor": key.sensor,
            "variant": key.variant, "ideal": kind == "reference", "readings": 0,
        }  # fmt: skip
        m = build(kind == "reference", fusion, metadata=meta, on_readings=on_readings)
        m.metadata["readings"] = int(m.stats.readings)
        seconds = time.perf_counter() - t0
        rel = map_file(key.name, kind)
        if folder is not None:
            m.save(folder.root / rel)
        t0 = time.perf_counter()
        threshold = config.evaluation.threshold
        metrics = truth_metrics(m, truth, threshold=threshold, tolerance_voxels=config.evaluation.tolerance_voxels)
        counts = map_counts(m)
        # The test map's readings counted per voxel: how many readings its voxels rest on.
        tally = readings_per_voxel(m, build(False, Count(errorless=fusion.binary)), threshold=threshold) if (
            kind == "noisy"
        ) else None  # fmt: skip
        return m, MapRecord(metrics, counts, tally, seconds, time.perf_counter() - t0, rel)

    reference, reference_record = one("reference")
    noisy, noisy_record = one("noisy")
    return RunRecord(
        name=key.name,
        position=key.position,
        sensor=key.sensor,
        method=key.method,
        variant=key.variant,
        sensor_model="bounded" if key.bounded else "thesis",
        fusion=fusion,
        reference=reference_record,
        noisy=noisy_record,
        thesis=thesis_statistics(noisy, reference),
    )
