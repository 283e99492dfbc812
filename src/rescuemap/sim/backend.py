"""The MuJoCo implementation of the simulator interface (:class:`~rescuemap.sim.protocol.SimBackend`).

:class:`MujocoBackend` commands the pan-tilt unit, lets it settle, reads both range sensors and gives the
ground-truth pose, in MuJoCo, headless, with the Mapper in an arena; it also gives the ideal readings of the same
rays (it is a :class:`~rescuemap.sim.protocol.GroundTruthBackend`). The protocols live in
:mod:`rescuemap.sim.protocol`, which does not import MuJoCo; they are re-exported here for the callers of the
first layout.

Faults are one typed error at one place (dm_control's habit): every physics step goes through
``_advance``, which checks MuJoCo's warnings and the state; a simulation that goes unstable raises
:class:`UnstableSimulationError` naming the step (found by replaying the last chunk step by step from a saved
state, which is exact because MuJoCo is deterministic), and the backend refuses every reading until
``place()`` puts the robot down again.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from rescuemap.arenas import Arena, get_arena
from rescuemap.errors import ConfigError, PoseError, SimulationError
from rescuemap.geometry.frames import PtzGeometry, check_transform, pose_to_transform
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

from .mjcf import WORLD_GEOM_GROUP, mujoco_quat, world_mjcf
from .protocol import GroundTruthBackend, GroundTruthRanges, PlaceTarget, SettleTimeoutError, SimBackend
from .rangefinders import Rangefinder, RangeNoise, cone_directions, ray_geomgroup
from .robot import ROBOT_GEOM_GROUP, WHEEL_POSITIONS_M, WHEEL_RADIUS_M, WHEELS, is_left
from .settings import SimConfig

__all__ = [
    "GroundTruthBackend",
    "GroundTruthRanges",
    "MujocoBackend",
    "PlaceTarget",
    "SettleTimeoutError",
    "SimBackend",
    "UnstableSimulationError",
]

_F64 = NDArray[np.float64]

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_BAD = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
_STEP_CHUNK = 200
#: Height above the floor from which ``place`` looks down for the ground (above steps, below tables).
_PROBE_HEIGHT_M = 0.45
#: Deepest tolerated interpenetration of the robot and the world when it is placed.
_PLACE_TOLERANCE_M = 0.01


class UnstableSimulationError(SimulationError):
    """The physics blew up (NaN or huge state); ``step`` is the 1-based index of the step that did it."""

    def __init__(self, step: int, time_s: float, reason: str) -> None:
        self.step = step
        self.time_s = time_s
        self.reason = reason
        super().__init__(f"simulation went unstable at step {step} (t = {time_s:.3f} s): {reason}")


def _finite_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {v!r}")
    return v


class MujocoBackend(GroundTruthBackend):
    """The Mapper in an arena, simulated by MuJoCo (a :class:`GroundTruthBackend`).

    Args:
        arena: an :class:`Arena` or the name of one (built with ``arena_seed``).
        arena_seed: seed of the arena's debris when ``arena`` is a name.
        config: simulator settings (noise seed and scale, time step, sonar pattern, settling tolerances).
        sonar, ir: the sensors' specifications (thesis Table 10 by default).
        ptz: where the PTZ sits and its limits.
        start: where to put the robot first (a named position, (x, y, yaw) or a pose); ``None`` keeps the
            model's initial pose at the arena's first position without settling.

    Attributes:
        arena: the arena simulated.
        model, data: MuJoCo's ``MjModel`` and ``MjData`` (for rendering and inspection; stepping ``data``
            directly bypasses the fault checks).
        mjcf: the MJCF document the model was compiled from.

    Raises:
        ConfigError: an unknown arena name or bad seed.
        SimulationError: MuJoCo rejects the model, or ``start`` cannot be taken (see :meth:`place`).
        PoseError: a ``start`` pose that is not a pose (see :meth:`place`).

    Every method that reads or advances the state raises :class:`UnstableSimulationError` once the physics has
    blown up, until :meth:`place` puts the robot down again.
    """

    def __init__(
        self,
        arena: Arena | str = "yellow",
        *,
        arena_seed: int = 0,
        config: SimConfig | None = None,
        sonar: SensorSpec = SONAR,
        ir: SensorSpec = IR,
        ptz: PtzGeometry | None = None,
        start: PlaceTarget | None = "1",
    ) -> None:
        self.arena = get_arena(arena, arena_seed) if isinstance(arena, str) else arena
        self.config = config if config is not None else SimConfig()
        self._sonar_spec = sonar
        self._ir_spec = ir
        self._ptz = ptz if ptz is not None else PtzGeometry()
        first = next(iter(self.arena.positions.values()))
        xml = world_mjcf(
            self.arena,
            ptz=self._ptz,
            sonar=sonar,
            ir=ir,
            params=self.config.robot,
            timestep_s=self.config.timestep_s,
            robot_pos=(first.x, first.y, self.arena.floor_z + 0.01),
            robot_quat=mujoco_quat(pose_to_transform(0, 0, 0, yaw=first.yaw)[:3, :3]),
        )
        self.mjcf = xml
        try:
            self.model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as err:
            raise SimulationError(f"MuJoCo rejected the model of arena {self.arena.name!r}: {err}") from err
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._dt = float(m.opt.timestep)
        self._base = int(m.body("base_link").id)
        self._base_qpos = int(m.jnt_qposadr[m.joint("base_free").id])
        self._base_dof = int(m.jnt_dofadr[m.joint("base_free").id])
        self._q = np.array([m.jnt_qposadr[m.joint(j).id] for j in ("pan", "tilt")])
        self._v = np.array([m.jnt_dofadr[m.joint(j).id] for j in ("pan", "tilt")])
        self._act_ptz = np.array([m.actuator(j).id for j in ("pan", "tilt")])
        self._act_wheels = np.array([m.actuator(w).id for w in WHEELS])
        self._left = np.array([is_left(w) for w in WHEELS])
        self._robot_geoms = frozenset(int(i) for i in np.flatnonzero(m.geom_group == ROBOT_GEOM_GROUP))
        self._cmd = np.zeros(2)
        self._state = np.zeros(mujoco.mj_stateSize(m, _STATE))
        self._steps = 0
        self._fault: UnstableSimulationError | None = None
        self._dirty = True
        sonar_noise, ir_noise = self.config.noises(sonar, ir)
        self._sonar = self._rangefinder(sonar, sonar_noise, self.config.sonar_max_incidence_rad)
        self._ir = self._rangefinder(ir, ir_noise, None)
        self._ground_mask = ray_geomgroup(tuple(g for g in range(6) if g != WORLD_GEOM_GROUP))
        if start is not None:
            self.place(start)
        else:
            mujoco.mj_forward(m, self.data)
            self._dirty = False

    def _rangefinder(self, spec: SensorSpec, noise: RangeNoise, max_incidence_rad: float | None) -> Rangefinder:
        """The ray caster of the sensor at the model site named ``spec.name``, with its own noise stream."""
        cfg = self.config
        directions = cone_directions(spec.half_angle_rad, cfg.sonar_pattern) if spec.kind == "cone" else np.eye(3)[:1]
        mask = ray_geomgroup((ROBOT_GEOM_GROUP, 4, 5))
        return Rangefinder(
            self.model, self.data, spec.name, spec, directions, mask, noise, max_incidence_rad=max_incidence_rad
        )

    # ----------------------------------------------------------------------------------------- properties
    @property
    def sonar(self) -> SensorSpec:
        return self._sonar_spec

    @property
    def ir(self) -> SensorSpec:
        return self._ir_spec

    @property
    def ptz(self) -> PtzGeometry:
        return self._ptz

    @property
    def sonar_rangefinder(self) -> Rangefinder:
        """The sonar's ray caster (its pattern, counters, ideal readings)."""
        return self._sonar

    @property
    def ir_rangefinder(self) -> Rangefinder:
        return self._ir

    @property
    def steps(self) -> int:
        """Physics steps taken so far."""
        return self._steps

    # ---------------------------------------------------------------------------------------- PTZ, sensors
    def set_ptz(self, pan_rad: float, tilt_rad: float) -> None:
        """Command the pan-tilt unit (radians).

        Raises:
            ConfigError: an angle that is not a finite number or beyond the PTZ's limits.
        """
        pan = _finite_number("pan_rad", pan_rad)
        tilt = _finite_number("tilt_rad", tilt_rad)
        self._ptz.check_angles(pan, tilt)
        self._cmd[:] = (pan, tilt)
        self.data.ctrl[self._act_ptz] = self._cmd

    def ptz_command(self) -> tuple[float, float]:
        """The last commanded (pan, tilt)."""
        return float(self._cmd[0]), float(self._cmd[1])

    def _ptz_settled(self) -> bool:
        d, cfg = self.data, self.config
        err = np.abs(d.qpos[self._q] - self._cmd)
        vel = np.abs(d.qvel[self._v])
        return bool(
            err[0] < cfg.settle_tol_rad
            and err[1] < cfg.settle_tol_rad
            and vel[0] < cfg.settle_tol_rad_s
            and vel[1] < cfg.settle_tol_rad_s
        )

    def ptz_state(self) -> tuple[float, float, bool]:
        """Measured (pan, tilt) radians and whether the unit has settled on its command.

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._check_ok()
        q = self.data.qpos[self._q]
        return float(q[0]), float(q[1]), self._ptz_settled()

    def settle(self, timeout_s: float | None = None) -> float:
        """Step the physics until the PTZ has settled on its command; returns the simulated seconds it took.

        Raises:
            SettleTimeoutError: it did not settle within ``timeout_s`` (the config's ``settle_timeout_s`` if None).
            ConfigError: a ``timeout_s`` that is not a finite number.
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        timeout = self.config.settle_timeout_s if timeout_s is None else _finite_number("timeout_s", timeout_s)
        self._check_ok()
        chunk = self.config.settle_check_steps
        limit = math.ceil(timeout / self._dt)
        taken = 0
        while not self._ptz_settled():
            if taken >= limit:
                pan, tilt, _ = self.ptz_state()
                raise SettleTimeoutError(
                    f"the PTZ did not settle within {timeout} s: at pan {pan:.5f}, tilt {tilt:.5f} rad for a "
                    f"command of ({self._cmd[0]:.5f}, {self._cmd[1]:.5f})"
                )
            self._advance(chunk)
            taken += chunk
        return taken * self._dt

    def _sync(self) -> None:
        self._check_ok()
        if self._dirty:
            mujoco.mj_kinematics(self.model, self.data)
            self._dirty = False

    def read_sonar(self) -> float:
        """One noisy sonar reading of the current state.

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        return self._sonar.read()

    def read_ir(self) -> float:
        """One noisy IR reading of the current state.

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        return self._ir.read()

    def true_sonar(self) -> float:
        """The ideal sonar reading of the current state (draws no noise).

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        return self._sonar.true_range()

    def true_ir(self) -> float:
        """The ideal IR reading of the current state (draws no noise).

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        return self._ir.true_range()

    def site_pose(self, site: str) -> _F64:
        """``site -> world`` (4, 4) of a model site (``sonar``, ``ir``, ``ground_truth``) as MuJoCo has it.

        Raises:
            ConfigError: the model has no site ``site``.
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        sid = int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site))
        if sid < 0:
            raise ConfigError(f"the model has no site {site!r}")
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[sid]
        return T

    # ------------------------------------------------------------------------------------- body and time
    def pose(self) -> _F64:
        """Ground truth ``base_link -> world`` (4, 4).

        Raises:
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        self._sync()
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self._base].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self._base]
        return T

    def drive(self, left_mps: float, right_mps: float) -> None:
        """Set the wheel speeds (m/s) of the left and right sides.

        Raises:
            ConfigError: a speed that is not a finite number or beyond the robot's ``max_wheel_speed_mps``.
        """
        vmax = self.config.robot.max_wheel_speed_mps
        speeds = []
        for name, v in (("left_mps", left_mps), ("right_mps", right_mps)):
            x = _finite_number(name, v)
            if not (-vmax <= x <= vmax):
                raise ConfigError(f"{name} must be within [-{vmax}, {vmax}] m/s, got {x}")
            speeds.append(x / WHEEL_RADIUS_M)
        self.data.ctrl[self._act_wheels] = np.where(self._left, speeds[0], speeds[1])

    def step(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (rounded to whole physics steps).

        Raises:
            ConfigError: ``seconds`` is not a finite number within [0, 3600].
            UnstableSimulationError: the simulation went unstable (now or before, until :meth:`place`).
        """
        s = _finite_number("seconds", seconds)
        if not (0.0 <= s <= 3600.0):
            raise ConfigError(f"seconds must be within [0, 3600], got {s}")
        self._advance(round(s / self._dt))

    def time(self) -> float:
        return self._steps * self._dt

    # ------------------------------------------------------------------------------------------- faults
    def _check_ok(self) -> None:
        if self._fault is None and not self._state_finite():
            self._fault = UnstableSimulationError(
                self._steps, self._steps * self._dt, "the state is not finite (set from outside)"
            )
        if self._fault is not None:
            raise UnstableSimulationError(
                self._fault.step,
                self._fault.time_s,
                f"{self._fault.reason} (place() the robot again to go on)",
            )

    def _bad_count(self) -> int:
        w = self.data.warning
        return int(w[_BAD[0]].number) + int(w[_BAD[1]].number) + int(w[_BAD[2]].number)

    def _state_finite(self) -> bool:
        d = self.data
        return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    def _advance(self, n: int) -> None:
        """Take ``n`` physics steps, checking for instability after every chunk."""
        self._check_ok()
        m, d = self.model, self.data
        while n > 0:
            k = min(n, _STEP_CHUNK)
            mujoco.mj_getState(m, d, self._state, _STATE)
            if self._step_failed(lambda k=k: mujoco.mj_step(m, d, k), k):
                self._locate_fault(k)
            self._steps += k
            n -= k
        self._dirty = True

    def _step_failed(self, run: Any, k: int) -> bool:
        """Run ``k`` steps; whether MuJoCo warned of a bad state, reset its data (time jumps back) or left a
        non-finite state."""
        d = self.data
        before = self._bad_count()
        t_expected = d.time + k * self._dt
        run()
        return self._bad_count() != before or abs(d.time - t_expected) > 0.5 * self._dt or not self._state_finite()

    def _locate_fault(self, k: int) -> None:
        """Replay the last ``k`` steps one by one from the saved state and raise at the one that failed."""
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, self._state, _STATE)
        bad_state = not self._state_finite()
        for i in range(k):
            if bad_state or self._step_failed(lambda: mujoco.mj_step(m, d, 1), 1):
                step = self._steps + i + 1
                self._fault = UnstableSimulationError(step, step * self._dt, self._fault_reason(bad_state))
                raise self._fault
        step = self._steps + k
        self._fault = UnstableSimulationError(step, step * self._dt, "non-finite state (not reproduced on replay)")
        raise self._fault

    def _fault_reason(self, bad_before: bool) -> str:
        if bad_before:
            return "the state was not finite before the step (set from outside)"
        m, d = self.model, self.data
        for w in _BAD:
            stat = d.warning[w]
            if stat.number:
                dof = int(stat.lastinfo)
                joint = ""
                if 0 <= dof < m.nv:
                    jid = int(m.dof_jntid[dof])
                    joint = f" on joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid)!r}"
                return f"MuJoCo {w.name} (bad value at dof {dof}{joint}); MuJoCo reset its state"
        return "the state became non-finite"

    # --------------------------------------------------------------------------------------------- place
    def _ground_height(self, x: float, y: float) -> float:
        z0 = self.arena.floor_z + _PROBE_HEIGHT_M
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(
            self.model,
            self.data,
            np.array([x, y, z0]),
            np.array([0.0, 0.0, -1.0]),
            self._ground_mask,
            1,
            -1,
            geomid,
        )
        if dist < 0:
            raise SimulationError(f"place: there is no ground under ({x:.3f}, {y:.3f}) in arena {self.arena.name!r}")
        return z0 - float(dist)

    def _check_inside_extent(self, x: float, y: float, label: str) -> None:
        x0, y0, x1, y1 = self.arena.extent
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise SimulationError(f"place: {label} is outside arena {self.arena.name!r} ({x0}..{x1}, {y0}..{y1} m)")

    def _target_pose(self, where: PlaceTarget) -> tuple[_F64, str]:
        if isinstance(where, str):
            p = self.arena.position(where)
            x, y, yaw, label = p.x, p.y, p.yaw, f"position {where!r}"
        else:
            arr = np.asarray(where, dtype=np.float64)
            if arr.shape == (4, 4):
                T = check_transform(arr, name="place pose")
                self._check_inside_extent(float(T[0, 3]), float(T[1, 3]), "the given pose")
                return T, "the given pose"
            if arr.shape != (3,):
                raise PoseError(f"place: expected a position name, (x, y, yaw) or a 4x4 pose, got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise PoseError(f"place: (x, y, yaw) must be finite, got {arr.tolist()}")
            x, y, yaw = (float(v) for v in arr)
            label = f"(x={x:.3f}, y={y:.3f}, yaw={yaw:.3f})"
        self._check_inside_extent(x, y, label)
        mujoco.mj_kinematics(self.model, self.data)
        c, s = math.cos(yaw), math.sin(yaw)
        heights = [self._ground_height(x, y)]
        for wx, wy, _ in WHEEL_POSITIONS_M.values():
            heights.append(self._ground_height(x + c * wx - s * wy, y + s * wx + c * wy))
        return pose_to_transform(x, y, max(heights) + 0.002, yaw=yaw), label

    def place(self, where: PlaceTarget) -> None:
        """Put the robot down (see :class:`SimBackend`), check it is not inside anything, let it come to rest.

        Raises:
            SimulationError: the pose is outside the arena, has no ground under it, puts the robot into a solid
                or does not come to rest.
            ConfigError: an unknown position name.
            PoseError: a target that is neither a name, (x, y, yaw) nor (4, 4), one that is not finite, or a
                (4, 4) pose that is not rigid.
        """
        m, d = self.model, self.data
        T, label = self._target_pose(where)
        time_s = self._steps * self._dt
        mujoco.mj_resetData(m, d)
        d.time = time_s
        self._fault = None
        a = self._base_qpos
        d.qpos[a : a + 3] = T[:3, 3]
        d.qpos[a + 3 : a + 7] = mujoco_quat(T[:3, :3])
        d.qpos[self._q] = self._cmd
        d.ctrl[self._act_ptz] = self._cmd
        d.ctrl[self._act_wheels] = 0.0
        mujoco.mj_forward(m, d)
        self._check_penetration(label)
        self._come_to_rest(label)

    def _check_penetration(self, label: str) -> None:
        m, d = self.model, self.data
        worst: dict[str, float] = {}
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in self._robot_geoms) == (g2 in self._robot_geoms):
                continue
            if c.dist < -_PLACE_TOLERANCE_M:
                other = g2 if g1 in self._robot_geoms else g1
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other) or f"geom {other}"
                worst[name] = min(worst.get(name, 0.0), float(c.dist))
        if worst:
            items = ", ".join(f"{n} ({-v:.3f} m deep)" for n, v in sorted(worst.items(), key=lambda kv: kv[1]))
            raise SimulationError(f"place: {label} puts the robot inside {items}")

    def _come_to_rest(self, label: str) -> None:
        d, cfg = self.data, self.config
        b = self._base_dof
        limit = math.ceil(cfg.rest_timeout_s / self._dt)
        taken, calm = 0, 0
        while calm < 5:
            if taken >= limit:
                raise SimulationError(f"place: the robot did not come to rest within {cfg.rest_timeout_s} s at {label}")
            self._advance(10)
            taken += 10
            moving = max(float(np.abs(d.qvel[b : b + 6]).max()), float(np.abs(d.qvel[self._v]).max()))
            calm = calm + 1 if moving < cfg.rest_tol_mps else 0
