"""Maps like the experiment's at its 0.02 m voxels, for the fine checks of the analysis against the arenas'
truth (``test_arena_checks_fine.py``, ``test_slab_voids_fine.py``): scans, maps built as the experiment's best
variant of session 10 built them (log-odds, the ``spread`` model with its whole line band, no deconvolution:
``--preset spread``, the default until session 11; IR alone or sonar and IR fused), the terrain as
``analyze_map`` builds it, and the error band of a column. Scans and maps are made once per test session
(:func:`scan` and :func:`fuse` are cached: the two modules' fixtures and tests share them).

The default since session 11 (a line's Region I its end voxel alone) is not what these checks hold: measured on
the same scans, its IR maps give the step fields 4 to 21 measured columns and steps where these tests ask for
20 to 30, the analysis's evidence built on the whole band."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan, ScanConfig, build_map, raster, run_scan
from rescuemap.analysis.evidence import error_band_m, line_hits, surface_states
from rescuemap.analysis.robot import MAPPER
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


_SCANS: dict[tuple[object, ...], Scan] = {}


def scan(arena: Arena, position: str, pan_deg: tuple[float, float], tilt_deg: tuple[float, float], seed: int) -> Scan:
    """One raster from a named position over the given pan and tilt ranges (degrees, tilt down positive); made
    once per session for each arena (by name and seed) and arguments."""
    key = (arena.name, arena.seed, position, pan_deg, tilt_deg, seed)
    if key not in _SCANS:
        _SCANS[key] = _scan(arena, position, pan_deg, tilt_deg, seed)
    return _SCANS[key]


def _scan(arena: Arena, position: str, pan_deg: tuple[float, float], tilt_deg: tuple[float, float], seed: int) -> Scan:
    cfg = ScanConfig(
        pan_min_rad=math.radians(pan_deg[0]), pan_max_rad=math.radians(pan_deg[1]),
        tilt_min_rad=math.radians(tilt_deg[0]), tilt_max_rad=math.radians(tilt_deg[1]),
    )  # fmt: skip
    pans, tilts = raster(cfg)
    backend = MujocoBackend(arena, start=position, config=SimConfig(noise_seed=seed))
    return run_scan(backend, pans, tilts, position=position)


@functools.cache
def fuse(scans: tuple[Scan, ...], sensor: str) -> VoxelMap:
    """The map of ``sensor`` (``ir`` or ``both``) over the scans, as the experiment builds one; made once per
    session (no test changes a map)."""
    out: VoxelMap | None = None
    for s in scans:
        part = build_map(s, sensor, ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=R, model="spread")
        if out is None:
            out = part
            continue
        for name in ("sonar", "ir") if sensor == "both" else ("ir",):
            b = s.batch(name, ideal=False)
            out.insert_readings(SPECS[name], b.sensor2world, b.distance_m)
    assert out is not None
    return out


_CROPS: dict[tuple[int, tuple[float, float, float, float]], VoxelMap] = {}


def crop(m: VoxelMap, box: tuple[float, float, float, float]) -> VoxelMap:
    """The voxels of ``m`` whose centres lie within ``box`` (x0, x1, y0, y1) on x and y, at every height, in a map
    of its resolution, fusion and model (fused from its prior 0.5: the values themselves): the place a check looks
    at, with room around it, so that the dense boxes of the analysis are no larger than needed. Once per map."""
    key = (id(m), box)
    if key not in _CROPS:
        c = m.centers()
        inside = (c[:, 0] >= box[0]) & (c[:, 0] <= box[1]) & (c[:, 1] >= box[2]) & (c[:, 1] <= box[3])
        out = VoxelMap(m.resolution_m, m.fusion, max_occupied=m.max_occupied, model=m.model, threads=1)
        out.update_voxels(m.keys[inside], m.probabilities()[inside])  # the keys ascend, as update_voxels wants
        _CROPS[key] = out
    return _CROPS[key]


def sensor_xyz(arena: Arena, position: str) -> tuple[float, float, float]:
    """Where the sensors look from at a named position (the pan-tilt unit, as ``analyze`` takes it)."""
    p = arena.position(position)
    return MAPPER.sensor_origin((p.x, p.y, arena.floor_z), p.yaw)


def ground_layer(
    m: VoxelMap, where: tuple[float, float, float], *, evidence: bool = True, scans: Sequence[Scan] = ()
) -> Terrain:
    """The terrain of ``m`` as ``analyze_map`` builds it: on the surface evidence (unless not ``evidence``),
    the sensors at ``where``, placed by the IR readings of ``scans`` when given (``analyze --scan``)."""
    states = voxel_states(m)
    if evidence:
        placed = None
        if scans:
            placed = np.zeros(states.state.shape, dtype=bool)
            for s in scans:
                placed |= line_hits(states, IR, s.ir.sensor2world, s.ir.distance_m)
        states = surface_states(states, m, sensor_xyz_m=where, placed=placed)[0]
    return terrain(states)


def in_box(
    t: Terrain, box: tuple[float, float, float, float], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], _F64]:
    c = t.cell_centers()
    x0, x1, y0, y1 = box
    return mask & (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1), c


def band_of(xy: _F64, where: tuple[float, float, float]) -> _F64:
    """The error band 2E (n,) at the columns ``xy`` (n, 2), from the sensors at ``where`` (horizontal distance:
    a column's height is what is being judged)."""
    return error_band_m(np.hypot(xy[:, 0] - where[0], xy[:, 1] - where[1]), (IR,))
