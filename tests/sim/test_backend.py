"""The MuJoCo backend: placing, driving, settling, bad input, faults, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ConfigError, PoseError, SimulationError
from rescuemap.sim import (
    GroundTruthBackend,
    GroundTruthRanges,
    MujocoBackend,
    SettleTimeoutError,
    SimBackend,
    SimConfig,
    UnstableSimulationError,
)
from rescuemap.sim.robot import ROBOT_MASS_KG


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def test_it_is_a_sim_backend() -> None:
    b = MujocoBackend("yellow")
    assert isinstance(b, SimBackend) and isinstance(b, GroundTruthRanges) and isinstance(b, GroundTruthBackend)
    # The ideal readings are the noisy ones' rays without noise: within the error curve of each other.
    assert abs(b.read_ir() - b.true_ir()) <= b.ir.error_at(b.true_ir()) + 1e-12
    assert b.sonar.name == "sonar"
    assert b.ir.name == "ir"


def test_the_model_is_the_thesis_robot() -> None:
    b = MujocoBackend("yellow", start=None)
    m = b.model
    robot = [i for i in range(m.nbody) if i and m.body(m.body_rootid[i]).name == "base_link"]
    assert sum(m.body_mass[i] for i in robot) == pytest.approx(ROBOT_MASS_KG, abs=1e-6)
    assert not m.jnt_limited[m.joint("pan").id]
    assert not m.jnt_limited[m.joint("tilt").id]
    np.testing.assert_allclose(m.body("ptz_pan").pos, (0.30, 0.0, 0.145))
    np.testing.assert_allclose(m.site("sonar").pos, (0.06, 0.0, 0.01))
    np.testing.assert_allclose(m.site("ir").pos, (0.06, 0.0, -0.01))
    np.testing.assert_allclose(m.joint("tilt").axis, (0, 1, 0))
    np.testing.assert_allclose(m.joint("pan").axis, (0, 0, 1))
    np.testing.assert_allclose(m.body("wheel_fl").pos, (0.132, 0.204, 0.131))


@pytest.mark.parametrize("name", ["yellow", "orange", "red"])
def test_every_named_position_settles_on_the_floor(name: str) -> None:
    b = MujocoBackend(name)
    for p in b.arena.positions.values():
        b.place(p.name)
        T = b.pose()
        assert T[:2, 3] == pytest.approx((p.x, p.y), abs=0.01)
        assert abs(T[2, 3]) < 0.005
        assert abs((_yaw(T) - p.yaw + math.pi) % (2 * math.pi) - math.pi) < 0.01
        assert T[2, 2] > 0.9999  # level
        _, _, settled = b.ptz_state()
        assert settled


def test_it_settles_on_a_ramp_and_stays() -> None:
    b = MujocoBackend("yellow", start=(5.2, 0.9, 0.0))  # on the 14 degree ramp up to the platform
    T = b.pose()
    pitch = math.asin(-T[2, 0])
    assert pitch == pytest.approx(-math.atan2(0.3, 1.2), abs=math.radians(1.5))  # nose up
    p0 = T[:3, 3].copy()
    b.step(2.0)
    assert np.linalg.norm(b.pose()[:3, 3] - p0) < 0.002


def test_teleoperation_drives_and_turns() -> None:
    b = MujocoBackend("yellow", start="5")  # the corridor, heading north
    T0 = b.pose()
    b.drive(0.3, 0.3)
    b.step(1.5)
    T1 = b.pose()
    moved = T1[:3, 3] - T0[:3, 3]
    heading = T0[:3, 0]
    assert moved @ heading > 0.3
    assert abs(moved @ T0[:3, 1]) < 0.05
    b.drive(-0.2, 0.2)
    b.step(1.0)
    turned = (_yaw(b.pose()) - _yaw(T1) + math.pi) % (2 * math.pi) - math.pi
    assert turned > 0.1  # left wheels back, right wheels forward: counter-clockwise
    b.drive(0.0, 0.0)
    b.step(0.5)
    p = b.pose()[:3, 3].copy()
    b.step(1.0)
    assert np.linalg.norm(b.pose()[:3, 3] - p) < 0.002


def test_settle_returns_the_simulated_time_and_times_out() -> None:
    b = MujocoBackend("yellow")
    t0 = b.time()
    b.set_ptz(1.0, -0.5)
    taken = b.settle()
    assert 0.05 < taken < 2.0
    assert b.time() == pytest.approx(t0 + taken)
    b.set_ptz(-1.5, 1.5)
    with pytest.raises(SettleTimeoutError, match=r"did not settle within 0\.02 s"):
        b.settle(timeout_s=0.02)
    assert b.settle() > 0


@pytest.mark.parametrize(
    ("pan", "tilt", "match"),
    [
        (1.6, 0.0, "pan 1.6 rad is outside the PTZ limits"),
        (0.0, -1.58, "tilt -1.58 rad is outside the PTZ limits"),
        (math.nan, 0.0, "pan_rad must be finite"),
        (0.0, math.inf, "tilt_rad must be finite"),
        ("0.1", 0.0, "pan_rad must be a number"),
    ],
)
def test_bad_ptz_commands(pan: float | str, tilt: float, match: str) -> None:
    b = MujocoBackend("yellow")
    with pytest.raises(ConfigError, match=match):
        b.set_ptz(pan, tilt)  # type: ignore[arg-type]  # a string pan on purpose
    assert b.ptz_command() == (0.0, 0.0)


def test_bad_input_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="unknown arena 'blue'"):
        MujocoBackend("blue")
    b = MujocoBackend("yellow")
    with pytest.raises(ConfigError, match="no position 'kitchen'; known positions: 1, 2, 3"):
        b.place("kitchen")
    with pytest.raises(SimulationError, match=r"puts the robot inside wall_\d+"):
        b.place((3.6, 2.5, 0.0))  # on the wall between rooms A and C
    with pytest.raises(SimulationError, match="puts the robot inside shelf"):
        b.place((2.9, 5.6, 0.0))  # in the shelf of room B
    with pytest.raises(SimulationError, match="outside arena 'yellow'"):
        b.place((9.0, 1.0, 0.0))
    with pytest.raises(PoseError, match="4x4 pose"):
        b.place((1.0, 2.0))
    with pytest.raises(PoseError, match=r"\(x, y, yaw\) must be finite"):
        b.place((1.0, math.nan, 0.0))
    with pytest.raises(ConfigError, match=r"left_mps must be within \[-1.0, 1.0\]"):
        b.drive(2.0, 0.0)
    with pytest.raises(ConfigError, match="right_mps must be finite"):
        b.drive(0.0, math.nan)
    with pytest.raises(ConfigError, match="seconds must be within"):
        b.step(-1.0)
    with pytest.raises(ConfigError, match="timestep_s"):
        SimConfig(timestep_s=0.5)
    b.place("2")  # still usable after refused places
    assert b.read_ir() > 0


def test_place_takes_a_pose_matrix() -> None:
    b = MujocoBackend("yellow")
    b.place("3")
    T = b.pose()
    other = MujocoBackend("yellow", start=T)
    np.testing.assert_allclose(other.pose()[:3, 3], T[:3, 3], atol=2e-3)
    far = T.copy()
    far[0, 3] = 20.0
    with pytest.raises(SimulationError, match="the given pose is outside arena 'yellow'"):
        other.place(far)
    skew = T.copy()
    skew[0, 0] = 2.0
    with pytest.raises(PoseError, match="place pose rotation is not orthonormal"):
        other.place(skew)


def test_an_unstable_simulation_raises_naming_the_step(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to MUJOCO_LOG.TXT in the working directory
    b = MujocoBackend("yellow")
    b.step(0.1)
    done = b.steps
    b.data.qvel[b.model.jnt_dofadr[b.model.joint("tilt").id]] = 1e12  # a blow-up
    with pytest.raises(UnstableSimulationError, match=rf"step {done + 1} .*mjWARN_BADQVEL.*joint 'tilt'") as err:
        b.step(0.5)
    assert err.value.step == done + 1
    for call in (b.read_sonar, b.read_ir, b.ptz_state, b.pose, lambda: b.step(0.1)):
        with pytest.raises(UnstableSimulationError, match="place\\(\\) the robot again"):
            call()
    b.place("1")
    assert 0 < b.read_ir() <= 5.0


def test_a_nan_state_is_caught_and_never_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    b = MujocoBackend("yellow")
    b.data.qpos[0] = math.nan
    with pytest.raises(UnstableSimulationError, match="not finite"):
        b.read_sonar()
    b.place("1")
    b.data.qvel[3] = math.nan
    with pytest.raises(UnstableSimulationError, match="not finite"):
        b.step(0.01)


def _readings(noise_seed: int, arena_seed: int = 0) -> np.ndarray:
    b = MujocoBackend("orange", arena_seed=arena_seed, config=SimConfig(noise_seed=noise_seed))
    out = []
    for pan, tilt in np.random.default_rng(0).uniform(-1.5, 1.5, (25, 2)):
        b.set_ptz(float(pan), float(tilt))
        b.settle()
        out += [b.read_sonar(), b.read_ir(), *b.pose().ravel(), *b.ptz_state()[:2]]
    b.drive(0.2, 0.1)
    b.step(0.5)
    out += [*b.pose().ravel(), b.read_sonar()]
    return np.array(out)


def test_same_seed_gives_bit_identical_readings() -> None:
    a, b = _readings(3), _readings(3)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != _readings(4).tobytes()


def test_place_needs_ground_and_rest() -> None:
    from rescuemap.arenas import Arena, Box, NamedPosition

    floor = Box("floor", center=(0, 0, -0.05), half_size=(1.0, 1.0, 0.05), material="floor", kind="floor")
    arena = Arena(
        "island",
        0,
        "a floor smaller than its extent",
        [floor],
        [NamedPosition("1", 0, 0, 0)],
        extent=(-3.0, -3.0, 3.0, 3.0),
    )
    b = MujocoBackend(arena)
    with pytest.raises(SimulationError, match=r"no ground under \(2\.500, 2\.500\)"):
        b.place((2.5, 2.5, 0.0))
    with pytest.raises(SimulationError, match=r"did not come to rest within 0\.001 s"):
        MujocoBackend(arena, config=SimConfig(rest_timeout_s=0.001))


def test_unknown_site_and_bad_model(monkeypatch: pytest.MonkeyPatch) -> None:
    b = MujocoBackend("yellow")
    with pytest.raises(ConfigError, match="no site 'lidar'"):
        b.site_pose("lidar")
    import rescuemap.sim.backend as backend_module

    monkeypatch.setattr(backend_module, "world_mjcf", lambda *a, **k: "<mujoco><worldbody><bad/></worldbody></mujoco>")
    with pytest.raises(SimulationError, match="MuJoCo rejected the model of arena 'yellow'"):
        MujocoBackend("yellow")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("error_scale", -1.0, "error_scale must be >= 0"),
        ("noise", "pink", "noise must be one of uniform, gaussian"),
        ("sonar_max_incidence_rad", 2.0, "sonar_max_incidence_rad must be within"),
        ("settle_check_steps", 0, "settle_check_steps must be within"),
        ("noise_seed", -3, "noise_seed must be within"),
    ],
)
def test_bad_sim_config(field: str, value: float | str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SimConfig(**{field: value})  # type: ignore[arg-type]  # one field by name, some of the wrong type
