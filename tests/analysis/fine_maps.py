"""Maps like the experiment's at its 0.02 m voxels, for the fine checks of the analysis against the arenas'
truth (``test_arena_checks_fine.py``, ``test_slab_voids_fine.py``): scans, maps built as the experiment's best
variant builds them (log-odds, the default model, IR alone or sonar and IR fused), the terrain as
``analyze_map`` builds it, and the error band of a column."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan, ScanConfig, build_map, raster, run_scan
from rescuemap.analysis.evidence import error_band_m, surface_states
from rescuemap.analysis.terrain import Terrain, terrain
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.arenas import Arena
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig

R = 0.02
SEEDS = (7, 8)
SPECS = {"sonar": SONAR, "ir": IR}

_F64 = NDArray[np.float64]


def scan(arena: Arena, position: str, pan_deg: tuple[float, float], tilt_deg: tuple[float, float], seed: int) -> Scan:
    """One raster from a named position over the given pan and tilt ranges (degrees, tilt down positive)."""
    cfg = ScanConfig(
        pan_min_rad=math.radians(pan_deg[0]), pan_max_rad=math.radians(pan_deg[1]),
        tilt_min_rad=math.radians(tilt_deg[0]), tilt_max_rad=math.radians(tilt_deg[1]),
    )  # fmt: skip
    pans, tilts = raster(cfg)
    backend = MujocoBackend(arena, start=position, config=SimConfig(noise_seed=seed))
    return run_scan(backend, pans, tilts, position=position)


def fuse(scans: list[Scan], sensor: str) -> VoxelMap:
    """The map of ``sensor`` (``ir`` or ``both``) over the scans, as the experiment builds one."""
    out: VoxelMap | None = None
    for s in scans:
        part = build_map(s, sensor, ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=R, model="default")
        if out is None:
            out = part
            continue
        for name in ("sonar", "ir") if sensor == "both" else ("ir",):
            b = s.batch(name, ideal=False)
            out.insert_readings(SPECS[name], b.sensor2world, b.distance_m)
    assert out is not None
    return out


def robot_xyz(arena: Arena, position: str) -> tuple[float, float, float]:
    p = arena.position(position)
    return (p.x, p.y, arena.floor_z)


def ground_layer(m: VoxelMap, where: tuple[float, float, float], *, evidence: bool = True) -> Terrain:
    """The terrain of ``m`` as ``analyze_map`` builds it (on the surface evidence, from the robot at ``where``)."""
    states = voxel_states(m)
    if evidence:
        states = surface_states(states, m, sensor_xyz_m=where)[0]
    return terrain(states)


def in_box(
    t: Terrain, box: tuple[float, float, float, float], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], _F64]:
    c = t.cell_centers()
    x0, x1, y0, y1 = box
    return mask & (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1), c


def band_of(xy: _F64, where: tuple[float, float, float]) -> _F64:
    """The error band 2E (n,) at the columns ``xy`` (n, 2), from the robot at ``where``."""
    return error_band_m(np.hypot(xy[:, 0] - where[0], xy[:, 1] - where[1]), (IR,))
