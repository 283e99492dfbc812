"""The agent: its raster, the main loop against a backend, scan files, map building, driving."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.agent import scan as scan_module
from rescuemap.agent.build import build_map
from rescuemap.agent.drive import drive_route, drive_to, turn_to
from rescuemap.agent.scan import GroundTruthRanges, Scan, ScanConfig, raster, run_scan
from rescuemap.arenas import Arena, Box, NamedPosition
from rescuemap.errors import ArrayError, ConfigError, SimulationError
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.geometry.grid import indices_of, pack_keys
from rescuemap.geometry.raster import raster_axis
from rescuemap.mapping.deconvolve import Deconvolution, line_poses, line_spec
from rescuemap.mapping.fusion import Dumb, LogOdds
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import GroundTruthBackend, MujocoBackend, SimBackend
from rescuemap.sim import GroundTruthRanges as SimGroundTruthRanges

WALL_X = 2.0


def wall_arena() -> Arena:
    """A floor and a wall whose face is the plane x = 2 m, before a robot at the origin heading +x."""
    shapes = [
        Box("floor", center=(0.5, 0, -0.05), half_size=(3.0, 3.0, 0.05), material="floor", kind="floor"),
        Box("wall", center=(WALL_X + 0.05, 0, 0.6), half_size=(0.05, 2.5, 0.6), kind="wall"),
    ]
    return Arena("wall", 0, "test", shapes, [NamedPosition("1", 0.0, 0.0, 0.0)], extent=(-2.0, -2.5, 3.0, 2.5))


class FakeRobot:
    """A backend whose sensors see a wall at x = 2 m analytically, with no ground truth (like a real robot or
    a bag replay); it records the commands it gets."""

    def __init__(self) -> None:
        self.commands: list[tuple[float, float]] = []
        self._cmd = (0.0, 0.0)
        self._t = 0.0
        self._ptz = PtzGeometry()

    @property
    def sonar(self):  # type: ignore[no-untyped-def]
        return SONAR

    @property
    def ir(self):  # type: ignore[no-untyped-def]
        return IR

    @property
    def ptz(self) -> PtzGeometry:
        return self._ptz

    def set_ptz(self, pan_rad: float, tilt_rad: float) -> None:
        self._ptz.check_angles(pan_rad, tilt_rad)
        self._cmd = (pan_rad, tilt_rad)
        self.commands.append(self._cmd)

    def ptz_state(self) -> tuple[float, float, bool]:
        return self._cmd[0], self._cmd[1], True

    def settle(self, timeout_s: float | None = None) -> float:
        self._t += 0.1
        return 0.1

    def _range(self, spec) -> float:  # type: ignore[no-untyped-def]
        T = sensor2world(self.pose(), *self._cmd, spec.mount_xyz_m, self._ptz)
        d = (WALL_X - T[0, 3]) / T[0, 0] if T[0, 0] > 1e-9 else math.inf
        return float(min(d, spec.max_range_m)) if d > 0 else spec.max_range_m

    def read_sonar(self) -> float:
        return self._range(SONAR) + 0.01

    def read_ir(self) -> float:
        return self._range(IR) - 0.01

    def pose(self) -> np.ndarray:
        return pose_to_transform(0.0, 0.0, 0.1)

    def drive(self, left_mps: float, right_mps: float) -> None:
        pass

    def step(self, seconds: float) -> None:
        self._t += seconds

    def time(self) -> float:
        return self._t

    def place(self, where: object) -> None:
        pass


class FakeBackend(FakeRobot):
    """:class:`FakeRobot` with the ideal readings a simulator gives."""

    def true_sonar(self) -> float:
        return self._range(SONAR)

    def true_ir(self) -> float:
        return self._range(IR)


def test_the_first_layout_import_paths_still_work() -> None:
    # The runner and the CLI import these from the scan module, where they lived before the agent was split.
    assert scan_module.build_map is build_map and scan_module.drive_route is drive_route
    assert scan_module.drive_to is drive_to and scan_module.turn_to is turn_to
    assert scan_module.raster_axis is raster_axis


def test_raster_axis_includes_both_limits_within_the_step() -> None:
    a = raster_axis(-math.pi / 2, math.pi / 2, SONAR.half_angle_rad)
    # pi / 0.04365 = 71.97 steps -> 72 intervals, 73 angles (the lead's 73 x 73 raster).
    assert a.size == 73
    assert a[0] == -math.pi / 2 and a[-1] == math.pi / 2
    assert np.all(np.diff(a) <= SONAR.half_angle_rad + 1e-12)
    assert np.allclose(np.diff(a), math.pi / 72)
    assert raster_axis(0.3, 0.3, 0.1).tolist() == [0.3]
    assert raster_axis(0.0, 1.0, 0.5).tolist() == [0.0, 0.5, 1.0]


def test_raster_axis_refuses_a_bad_step() -> None:
    with pytest.raises(ConfigError, match="step > 0"):
        raster_axis(0.0, 1.0, 0.0)
    with pytest.raises(ConfigError, match="lo <= hi"):
        raster_axis(1.0, 0.0, 0.1)


def test_raster_is_a_serpentine_of_rows() -> None:
    pans, tilts = raster(
        ScanConfig(pan_min_rad=-0.2, pan_max_rad=0.2, tilt_min_rad=0.0, tilt_max_rad=0.2, step_rad=0.1)
    )
    assert pans.size == tilts.size == 5 * 3
    assert np.allclose(pans[:5], [-0.2, -0.1, 0.0, 0.1, 0.2])
    assert np.allclose(pans[5:10], [0.2, 0.1, 0.0, -0.1, -0.2])
    assert np.allclose(tilts, np.repeat([0.0, 0.1, 0.2], 5))
    # The PTZ never swings across the pan range between rows.
    assert np.max(np.abs(np.diff(pans))) <= 0.1 + 1e-12


def test_main_loop_commands_the_raster_and_records_poses_and_readings() -> None:
    backend = FakeBackend()
    assert isinstance(backend, SimBackend) and isinstance(backend, GroundTruthRanges)
    pans, tilts = raster(
        ScanConfig(pan_min_rad=-0.3, pan_max_rad=0.3, tilt_min_rad=-0.2, tilt_max_rad=0.2, step_rad=0.1)
    )
    done: list[int] = []
    scan = run_scan(backend, pans, tilts, position="1", on_stop=done.append)
    assert backend.commands == list(zip(pans.tolist(), tilts.tolist(), strict=True))
    assert done == list(range(1, pans.size + 1))
    assert len(scan) == pans.size and scan.has_ideal
    assert scan.settle_s == pytest.approx(0.1 * pans.size)
    # Noisy and ideal readings from the same stop, with the fake's known offsets.
    assert np.allclose(scan.sonar.distance_m - scan.sonar_ideal_m, 0.01)
    assert np.allclose(scan.ir.distance_m - scan.ir_ideal_m, -0.01)
    # Each ideal IR reading ends on the wall plane x = 2.
    T = scan.ir.sensor2world
    hit = T[:, :3, 3] + T[:, :3, 0] * scan.ir_ideal_m[:, None]
    assert np.allclose(hit[:, 0], WALL_X)
    assert np.allclose(scan.ir.pan_rad, pans) and np.allclose(scan.ir.tilt_rad, tilts)


def test_main_loop_without_ground_truth_records_nan_ideal_readings() -> None:
    robot, sim = FakeRobot(), FakeBackend()
    assert isinstance(robot, SimBackend) and not isinstance(robot, GroundTruthRanges)
    assert isinstance(sim, GroundTruthBackend)
    pans, tilts = np.array([0.0, 0.1, -0.1]), np.array([0.0, 0.0, 0.1])
    scan = run_scan(robot, pans, tilts, position="1")
    assert not scan.has_ideal
    assert np.isnan(scan.sonar_ideal_m).all() and np.isnan(scan.ir_ideal_m).all()
    # The noisy readings and poses are those a backend with ground truth records.
    with_truth = run_scan(sim, pans, tilts, position="1")
    assert np.array_equal(scan.ir.distance_m, with_truth.ir.distance_m)
    assert np.array_equal(scan.sonar.sensor2world, with_truth.sonar.sensor2world)
    specs = {"sonar": SONAR, "ir": IR}
    noisy = build_map(scan, "ir", ideal=False, fusion=Dumb(), specs=specs, resolution_m=0.05)
    assert noisy == build_map(with_truth, "ir", ideal=False, fusion=Dumb(), specs=specs, resolution_m=0.05)
    with pytest.raises(ConfigError, match="holds no ideal readings"):
        build_map(scan, "ir", ideal=True, fusion=Dumb(), specs=specs, resolution_m=0.05)


def test_ground_truth_protocol_is_declared_once_in_the_sim() -> None:
    # The agent's name is the simulator's protocol, re-exported, not a second definition.
    assert GroundTruthRanges is SimGroundTruthRanges
    assert GroundTruthBackend in MujocoBackend.__mro__  # declared, so mypy checks it implements both


def test_an_ideal_reading_too_close_is_still_an_ideal_reading() -> None:
    scan = _one_stop_scan()
    close = Scan(scan.position, scan.sonar, scan.ir, np.full(1, -np.inf), scan.ir_ideal_m, 0.0)
    assert close.has_ideal


def test_main_loop_refuses_a_stop_beyond_the_limits_before_moving() -> None:
    backend = FakeBackend()
    with pytest.raises(ConfigError, match="outside the PTZ limits"):
        run_scan(backend, np.array([0.0, 2.0]), np.array([0.0, 0.0]))
    assert backend.commands == []
    with pytest.raises(ArrayError, match="as many pan as tilt"):
        run_scan(backend, np.array([0.0, 0.1]), np.array([0.0]))


def _one_stop_scan() -> Scan:
    backend = FakeBackend()
    return run_scan(backend, np.array([0.0]), np.array([0.0]), position="1")


def test_ideal_ir_map_of_one_reading_is_the_line_to_the_wall() -> None:
    scan = _one_stop_scan()
    res = 0.03  # the wall x = 2 m lies inside a voxel (2 / 0.03 = 66.7), not on a boundary
    m = build_map(scan, "ir", ideal=True, fusion=Dumb(), specs={"sonar": SONAR, "ir": IR}, resolution_m=res)
    origin = scan.ir.sensor2world[0, :3, 3]
    d = scan.ir_ideal_m[0]
    assert d == pytest.approx(WALL_X - origin[0])
    # The dumb method: the voxel of the hit is occupied (1), every voxel the ray crossed before it is free (0).
    hit_key = pack_keys(indices_of(origin + np.array([d, 0.0, 0.0]), res))[0]
    p = dict(zip(m.keys.tolist(), m.probabilities().tolist(), strict=True))
    assert p.pop(hit_key) == 1.0
    assert set(p.values()) == {0.0}
    n_before = math.floor((origin[0] + d) / res) - math.floor(origin[0] / res)
    assert len(p) == n_before
    assert m.stats.readings == 1


def test_both_fuses_sonar_then_ir_at_each_stop() -> None:
    scan = _one_stop_scan()
    specs = {"sonar": SONAR, "ir": IR}
    both = build_map(scan, "both", ideal=False, fusion=Dumb(), specs=specs, resolution_m=0.05)
    assert both.stats.readings == 2
    # The same two readings inserted by hand, sonar first, give the same map.
    ref = build_map(scan, "sonar", ideal=False, fusion=Dumb(), specs=specs, resolution_m=0.05)
    ref.insert_readings(IR, scan.ir.sensor2world, scan.ir.distance_m)
    assert both == ref
    with pytest.raises(ConfigError, match="sonar, ir or both"):
        build_map(scan, "lidar", ideal=False, fusion=LogOdds(), specs=specs, resolution_m=0.05)


def test_deconvolved_maps_lie_on_the_wall_and_fuse_each_stops_rays_then_its_ir() -> None:
    backend = FakeBackend()
    step = SONAR.half_angle_rad
    pans, tilts = raster(ScanConfig(pan_min_rad=-0.3, pan_max_rad=0.3, tilt_min_rad=-0.2, tilt_max_rad=0.2,
                                    step_rad=step))  # fmt: skip
    scan = run_scan(backend, pans, tilts, position="1")
    specs = {"sonar": SONAR, "ir": IR}
    res = 0.02
    exact = Deconvolution(grazing_voxels=0.0)  # ideal readings, E = 0: each ray's Region I is the voxel it ends in
    ideal = build_map(scan, "sonar", ideal=True, fusion=LogOdds(), specs=specs, resolution_m=res, deconvolve=exact)
    occupied = ideal.occupied(0.5)
    assert len(occupied) > 100
    # The fake reads the wall along the axis, not at the cone's nearest direction, so a reading off the wall's
    # normal lies a little beyond the cone's first echo: its plane up to 3 cm behind the wall, within two voxels.
    assert np.all(np.abs(occupied[:, 0] - WALL_X) <= 2 * res)
    # Opt-in: without the flag the map is the cone map it always was.
    cones = build_map(scan, "sonar", ideal=True, fusion=LogOdds(), specs=specs, resolution_m=res)
    assert cones == build_map(scan, "sonar", ideal=True, fusion=LogOdds(), specs=specs, resolution_m=res,
                              deconvolve=False)  # fmt: skip
    assert cones != ideal
    # Fused, stop by stop: the sonar's virtual rays (its line, the settings' errors), then the IR reading.
    settings = Deconvolution(refine=2, error_scale=1.0)
    both = build_map(scan, "both", ideal=False, fusion=LogOdds(), specs=specs, resolution_m=res,
                     deconvolve=settings)  # fmt: skip
    T = scan.sonar.sensor2world
    rays = settings.rays(T[:, :3, 3], T[:, :3, 0], scan.sonar.distance_m, SONAR, res)
    errors = settings.line_errors(rays, SONAR, res)
    by_hand = VoxelMap(res, LogOdds(), model=None)  # as build_map makes it
    for k in range(len(scan)):
        mine = rays.source == k
        by_hand.insert_readings(line_spec(SONAR), line_poses(rays.origins[mine], rays.directions[mine]),
                                rays.ranges_m[mine], error_m=errors[mine])  # fmt: skip
        by_hand.insert_readings(IR, scan.ir.sensor2world[k : k + 1], scan.ir.distance_m[k : k + 1])
    assert both == by_hand


def test_ideal_map_needs_ideal_readings() -> None:
    scan = _one_stop_scan()
    blind = Scan(scan.position, scan.sonar, scan.ir, np.full(1, np.nan), np.full(1, np.nan), 0.0)
    with pytest.raises(ConfigError, match="holds no ideal readings"):
        build_map(blind, "ir", ideal=True, fusion=Dumb(), specs={"sonar": SONAR, "ir": IR}, resolution_m=0.05)


def test_scan_in_mujoco_reads_the_wall_where_the_geometry_says() -> None:
    backend = MujocoBackend(wall_arena(), start="1")
    pans, tilts = np.array([0.0, 0.2, -0.2]), np.array([0.0, -0.1, -0.1])  # level or up: the wall, not the floor
    scan = run_scan(backend, pans, tilts, position="1")
    T = scan.ir.sensor2world
    expected = (WALL_X - T[:, 0, 3]) / T[:, 0, 0]
    assert np.allclose(scan.ir_ideal_m, expected, atol=1e-6)
    # Noise stays within the error curve E(d) = 0.05 d / 5.
    assert np.all(np.abs(scan.ir.distance_m - scan.ir_ideal_m) <= IR.error_at(scan.ir_ideal_m) + 1e-12)
    # The measured angles are the commanded ones within the settling tolerance.
    assert np.allclose(scan.ir.pan_rad, pans, atol=2e-4) and np.allclose(scan.ir.tilt_rad, tilts, atol=2e-4)


def test_drive_to_reaches_a_goal_and_reports_a_blocked_one() -> None:
    backend = MujocoBackend(wall_arena(), start="1")
    seconds = drive_to(backend, 0.6, 0.3, tolerance_m=0.05)
    T = backend.pose()
    assert math.hypot(T[0, 3] - 0.6, T[1, 3] - 0.3) <= 0.05 + 0.02
    assert 0.0 < seconds < 20.0
    with pytest.raises(SimulationError, match="did not reach"):
        drive_to(backend, 2.6, 0.3, timeout_s=8.0)


def test_turn_to_and_a_route_end_at_the_goal_heading() -> None:
    backend = MujocoBackend(wall_arena(), start="1")
    turn_to(backend, math.pi / 2, tolerance_rad=0.03)
    T = backend.pose()
    assert abs(math.atan2(T[1, 0], T[0, 0]) - math.pi / 2) <= 0.03 + 0.01
    drive_route(backend, [(0.0, 0.5), (0.5, 0.5)], yaw_rad=0.0)
    T = backend.pose()
    assert math.hypot(T[0, 3] - 0.5, T[1, 3] - 0.5) <= 0.07
    assert abs(math.atan2(T[1, 0], T[0, 0])) <= 0.04
    with pytest.raises(SimulationError, match="did not reach heading"):
        turn_to(backend, math.pi, timeout_s=0.1)
