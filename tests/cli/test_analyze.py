"""``rescuemap analyze`` end to end on a map of known voxels: the files, what they hold, and its errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from nav2_reader import map_server_reads
from voxel_scenes import Scene, box_room

from rescuemap.analysis.traversability import CLEARANCE, Traversability
from rescuemap.analysis.voids import read_voids
from rescuemap.cli import main
from rescuemap.io.analysis_folder import FILES, read_analysis_folder

R = 0.05


def scene() -> Scene:
    return box_room(R)


def test_analyze_writes_the_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = {"name": "1", "x": 0.5, "y": 1.0, "z": 0.0, "yaw": 0.0}
    path = scene().map(robot_positions=[robot]).save(tmp_path / "box.npz")
    out = tmp_path / "analysis"
    assert main(["analyze", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "robot at (0.50, 1.00, 0.00) m, from the map's robot_positions" in text
    assert "1 void(s) of at least 0.02 m^3" in text and "1. 0.056 m^3 at (0.75, 0.75, 0.23) m" in text
    names = {p.name for p in out.iterdir()}
    assert names == {*FILES.values(), "map.pgm", "costmap.png"}
    # Distances from the sensors: the pan-tilt unit 0.30 m ahead of the base (heading +x) and 0.145 m up; to the
    # void's centroid (0.75, 0.75, 0.225): sqrt(0.05^2 + 0.25^2 + 0.08^2) = 0.267 m (0.419 m from the base).
    assert "distances from its sensors at (0.800, 1.000, 0.145) m" in text and "0.27 m from the robot" in text
    (v,), about = read_voids(out / "voids.json")
    assert v.voxels == 448 and v.centroid_m == pytest.approx((0.75, 0.75, 0.225))
    assert v.robot_distance_m == pytest.approx(math.sqrt(0.05**2 + 0.25**2 + 0.08**2))
    assert about["map"] == "box.npz" and about["robot"]["name"] == "mapper" and about["closing_m"] == 0.1
    summary = json.loads((out / "analysis.json").read_text())
    assert summary["voids"] == 1 and summary["files"]["costmap_image"] == "costmap.png"
    trav = Traversability.load(out / "terrain.npz")
    assert summary["columns"] == trav.counts()
    # The costmap nav2 loads is the cost of terrain.npz, cell by cell; the box and the post are obstacles.
    cost, doc = map_server_reads(out / "costmap.yaml")
    assert doc["mode"] == "scale"
    np.testing.assert_array_equal(cost, trav.cost)
    assert trav.obstacle.any() and (cost == 100).sum() == (trav.obstacle != 0).sum()
    folder = read_analysis_folder(out)
    assert folder.voids == (v,) and np.array_equal(folder.costmap.data, trav.cost)
    # The 2D map is the one `export --format nav2` writes.
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav2")]) == 0
    assert (tmp_path / "nav2" / "map.pgm").read_bytes() == (out / "map.pgm").read_bytes()


def test_options_and_the_robot_position(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = scene().map(arena="red", position="1").save(tmp_path / "m.npz")
    out = tmp_path / "a"
    assert main(["analyze", str(path), "--out", str(out), "--max-step", "0.4", "--max-slope", "60",
                 "--min-void", "0.06", "--mode", "scale"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "robot at (2.60, 0.65, 0.00) m, from position 1 of the red arena" in text
    assert "0 void(s) of at least 0.06 m^3" in text
    trav = Traversability.load(out / "terrain.npz")
    assert trav.robot.max_step_m == 0.4 and math.degrees(trav.robot.max_slope_rad) == pytest.approx(60.0)
    assert main(["analyze", str(path), "--out", str(out), "--robot-at", "0", "0", "0"]) == 0
    text = capsys.readouterr().out
    assert "from --robot-at" in text and "sensors at (0.000, 0.000, 0.145) m (heading unknown: above the base)" in text
    assert main(["analyze", str(path), "--out", str(out), "--robot-at", "0", "0", "0", "--robot-yaw", "90"]) == 0
    assert "sensors at (0.000, 0.300, 0.145) m\n" in capsys.readouterr().out
    assert main(["analyze", str(path), "--out", str(out), "--robot-yaw", "90"]) == 1
    assert "--robot-yaw gives the heading of --robot-at" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("voxels", "args", "message"),
    [
        (Scene(R).occupied((0, 0, 0), (2, 2, 1)), [], "the map is too small to analyse"),
        (Scene(R).free((0, 0, 0), (5, 5, 5)), [], "no occupied voxel: there is no ground"),
        (scene(), ["--z-min", "-3"], "z_min_m -3.0 m lies outside the map's extent: x [0.000, 2.000] m"),
        (scene(), ["--max-slope", "95"], "max_slope_rad must be within"),
        (scene(), ["--out", "FILE"], "is a file: the analysis is written into a folder"),
    ],
)
def test_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], voxels: Scene, args: list[str], message: str
) -> None:
    path = voxels.map().save(tmp_path / "m.npz")
    (tmp_path / "FILE").write_text("")
    args = [str(tmp_path / a) if a == "FILE" else a for a in args]
    assert main(["analyze", str(path), "--out", str(tmp_path / "out"), *args]) == 1
    err = capsys.readouterr().err
    assert err.startswith("rescuemap: error: ") and err.count("\n") == 1 and message in err
    assert not (tmp_path / "out" / "analysis.json").exists()


def test_surface_evidence_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A voxel hanging in the air 0.25 m over the floor, free space on both sides of it (a band, not a surface):
    on the surface evidence (the default, or --surface-evidence) the terrain drops it and its column is open;
    with --no-surface-evidence it is an overhead 0.25 m up, under the Mapper's 0.30 m of clearance: an obstacle."""
    s = scene().occupied((25, 20, 4), (26, 21, 5))
    robot = {"name": "1", "x": 0.5, "y": 1.0, "z": 0.0, "yaw": 0.0}
    path = s.map(robot_positions=[robot]).save(tmp_path / "m.npz")
    got = {}
    for flag in ("", "--surface-evidence", "--no-surface-evidence"):
        out = tmp_path / (flag or "default")
        assert main(["analyze", str(path), "--out", str(out), *([flag] if flag else [])]) == 0
        trav = Traversability.load(out / "terrain.npz")
        row, col = 20 - round(trav.terrain.origin_xy_m[1] / R), 25 - round(trav.terrain.origin_xy_m[0] / R)
        summary = json.loads((out / "analysis.json").read_text())
        got[flag] = (summary["parameters"]["surface_evidence"], trav.terrain.clearance_m[row, col],
                     int(trav.obstacle[row, col]), trav.counts()["obstacle_clearance"])  # fmt: skip
    capsys.readouterr()
    assert got[""] == got["--surface-evidence"] == (True, math.inf, 0, 0)
    on, clearance, why, n = got["--no-surface-evidence"]
    assert not on and clearance == pytest.approx(0.25) and why == CLEARANCE and n == 1


def test_scan_places_the_surfaces(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--scan: the terrain rests only on the occupied voxels the scan's IR readings placed. One IR reading
    straight down from 0.5 m over column (5, 5) reading 0.5 m places the floor's voxel there: that column alone
    is measured (the rest of the floor is filled from it), where without the scan every floor column is."""
    from rescuemap.agent.scan import Scan
    from rescuemap.geometry.frames import pose_to_transform
    from rescuemap.mapping.readings import ReadingBatch

    down = pose_to_transform(0.275, 0.275, 0.5, pitch=math.pi / 2)[None]
    one = {"stamp_s": np.zeros(1), "sensor2world": down, "base2world": np.eye(4)[None], "pan_rad": np.zeros(1),
           "tilt_rad": np.zeros(1)}  # fmt: skip
    sonar, ir = (ReadingBatch(name, distance_m=np.array([d]), **one) for name, d in (("sonar", 5.0), ("ir", 0.5)))
    s = Scan("1", sonar, ir, np.full(1, np.nan), np.full(1, np.nan), 0.0)
    scan_path = s.save(tmp_path / "scan.npz")
    path = scene().map().save(tmp_path / "m.npz")
    assert main(["analyze", str(path), "--out", str(tmp_path / "a"), "--scan", str(scan_path)]) == 0
    assert "the terrain rests on the voxels placed by 1 IR readings of 1 scan(s)" in capsys.readouterr().out
    assert main(["analyze", str(path), "--out", str(tmp_path / "b")]) == 0
    with_scan, alone = (Traversability.load(tmp_path / d / "terrain.npz").terrain for d in ("a", "b"))
    x0, y0 = with_scan.origin_xy_m
    ((row, col),) = np.argwhere(with_scan.measured)
    assert (col, row) == (5 - round(x0 / R), 5 - round(y0 / R)) and with_scan.ground_m[row, col] == pytest.approx(
        -0.025
    )
    assert alone.measured.sum() > 1000
    assert json.loads((tmp_path / "a" / "analysis.json").read_text())["parameters"]["line_readings"] == 1
    assert main(["analyze", str(path), "--out", str(tmp_path / "c"), "--scan", str(scan_path),
                 "--no-surface-evidence"]) == 1  # fmt: skip
    assert "--scan places the surface evidence" in capsys.readouterr().err
