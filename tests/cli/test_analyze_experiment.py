"""Issue 17's "done when", end to end: a map as the experiment makes it (one position's full PTZ raster in
MuJoCo, noisy IR, log-odds), through ``rescuemap export --format nav2`` and ``rescuemap analyze``, read back by
independent readers (PyYAML, Pillow, nav2's rules; numpy for terrain.npz; json) and checked against the arena."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from arena_truth import true_tops
from nav2_reader import map_server_reads

from rescuemap.agent.scan import ScanConfig, build_map, raster, run_scan
from rescuemap.analysis.voxelstates import floor_height
from rescuemap.arenas import get_arena
from rescuemap.cli import main
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim import MujocoBackend, SimConfig

pytestmark = pytest.mark.slow

R = 0.05


def test_an_experiment_map_through_export_and_analyze(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arena = get_arena("orange")
    backend = MujocoBackend(arena, start="1", config=SimConfig(noise_seed=3))
    pans, tilts = raster(ScanConfig())  # the experiment's raster: 73 x 73 stops over +-90 degrees
    scan = run_scan(backend, pans, tilts, position="1")
    meta = {"arena": "orange", "arena_seed": 0, "position": "1", "sensor": "ir", "ideal": False}
    m = build_map(scan, "ir", ideal=False, fusion=LogOdds(), specs={"sonar": SONAR, "ir": IR}, resolution_m=R,
                  metadata=meta)  # fmt: skip
    path = m.save(tmp_path / "orange_1_ir_logodds_noisy.npz")

    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav2")]) == 0
    data, doc = map_server_reads(tmp_path / "nav2" / "map.yaml")
    # Cell by cell against the map's voxels in the default band: from the floor's top to 0.28 m above it.
    ijk, p = m.indices(), m.probabilities()
    cz = (ijk[:, 2] + 0.5) * R
    floor_top = floor_height(ijk, p > 0.5, R)
    band = (cz >= floor_top) & (cz < floor_top + 0.28)
    i0, j0 = round(doc["origin"][0] / R), round(doc["origin"][1] / R)
    want = np.full(data.shape, -1)
    cols, rows = ijk[band, 0] - i0, ijk[band, 1] - j0
    np.maximum.at(want, (rows, cols), np.where(p[band] > 0.5, 100, 0))
    np.testing.assert_array_equal(data, want)

    out = tmp_path / "analysis"
    assert main(["analyze", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "robot at (2.15, 2.30, 0.00) m, from position 1 of the orange arena" in text
    cost, cdoc = map_server_reads(out / "costmap.yaml")
    with np.load(out / "terrain.npz", allow_pickle=False) as z:
        header = json.loads(bytes(z["header"]).decode())
        ground, measured, terrain_cost = z["ground_m"], z["measured"], z["cost"]
    np.testing.assert_array_equal(cost, terrain_cost)
    assert header["robot"]["name"] == "mapper" and cdoc["origin"][:2] == pytest.approx(header["origin_xy_m"])
    assert (cost == 100).sum() > 100 and ((cost >= 0) & (cost < 99)).sum() > 100  # walls, step field; floor
    # The step field within one voxel, where this map measured it.
    x0, y0 = header["origin_xy_m"]
    rows, cols = np.nonzero(measured)
    x, y = x0 + (cols + 0.5) * R, y0 + (rows + 0.5) * R
    field = (x > 0.4 + R) & (x < 1.6 - R) & (y > 3.6 + R) & (y < 5.4 - R)
    assert field.sum() >= 10
    truth = true_tops(arena, np.column_stack([x[field], y[field]]), R)
    g = ground[rows[field], cols[field]]
    assert np.all((g >= truth[:, 0] - R - 1e-9) & (g <= truth[:, 1] + R + 1e-9))
    voids = json.loads((out / "voids.json").read_text())
    assert voids["format"] == "rescuemap-voids" and voids["count"] == len(voids["voids"])
    assert zipfile.is_zipfile(out / "terrain.npz")
