"""Maps like the experiment's at its 0.02 m voxels, for the fine checks of the analysis against the arenas'
truth (``test_arena_checks_fine.py``, ``test_slab_voids_fine.py``): scans, maps built as a user gets them (the
default preset, :mod:`rescuemap.mapping.presets`: log-odds, the default model, whose line readings mark their end
voxel alone, the sonar's sweep deconvolved with the preset's settings; IR alone or sonar and IR fused), the
terrain as ``analyze_map`` builds it (at the map's own threshold, 0.7), the error band of a column, and the
columns the IR's readings ended in. Scans and maps are made once per test session (:func:`scan` and
:func:`fuse` are cached: the two modules' fixtures and tests share them).

Until session 11 the default's line readings marked their whole band (``|r - A| <= E``): 2E of voxels along the
ray, two to four columns of one reading on a post's top seen at grazing incidence. The checks counted those
columns (at least 30 measured columns, 20 steps between measured neighbours, most of them two voxels of one
reading's band); on the default's maps each measured column is one reading's (the IR maps measure exactly the
columns their readings ended in), so the checks count readings (:func:`ir_end_columns`) and the steps between
measured columns within the terrain's fill radius."""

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
from rescuemap.mapping.fusion import make_fusion
from rescuemap.mapping.presets import preset
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, classify_readings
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
    p = preset("default")
    for s in scans:
        if out is None:
            # The preset's fusion and model; deconvolve="default": the map's, the preset's for its fusion and model.
            out = build_map(s, sensor, ideal=False, fusion=make_fusion(p.method), specs=SPECS, resolution_m=R,
                            model=p.model, deconvolve="default")  # fmt: skip
            assert out.deconvolve == p.deconvolve
            continue
        for name in ("sonar", "ir") if sensor == "both" else ("ir",):
            b = s.batch(name, ideal=False)
            out.insert_sweep(SPECS[name], b.sensor2world, b.distance_m)  # a sonar sweep deconvolved, as build_map
    assert out is not None
    return out


def ir_end_columns(t: Terrain, s: Scan, box: tuple[float, float, float, float]) -> NDArray[np.int64]:
    """(row, col) (n, 2) of the terrain's columns within ``box`` (x0, x1, y0, y1) that a valid IR reading of ``s``
    ended in (each once): the columns the IR measured, a column a reading."""
    b = s.batch("ir", ideal=False)
    ok = classify_readings(b.distance_m, IR) == int(ReadingStatus.VALID)
    end = b.sensor2world[ok, :3, 3] + b.sensor2world[ok, :3, 0] * b.distance_m[ok, None]
    x0, x1, y0, y1 = box
    end = end[(end[:, 0] > x0) & (end[:, 0] < x1) & (end[:, 1] > y0) & (end[:, 1] < y1)]
    col_row = np.floor((end[:, :2] - np.asarray(t.origin_xy_m)) / t.resolution_m).astype(np.int64)
    return np.unique(col_row[:, ::-1], axis=0)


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
