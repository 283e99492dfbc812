"""The Mapper robot (a cut-down Pioneer P2AT, thesis Table 9) as MJCF.

Frames (REP 103): ``base_link`` is the body frame; its origin lies on the wheels' contact plane midway between
the four wheels, x forward, z up. Thesis Table 9 places the wheel axles at (+-0.132, +-0.204, 0.131) m and the
pan-tilt unit at (0.30, 0, 0.145) m; we read those z values as heights above the contact plane, so the wheel
radius is 0.131 m (project default; the P2AT's tyres are about 0.22 m across) and ``base_link`` sits on the
ground when the robot stands on a flat floor.

- Body: the chassis, four wheels on hinges driven by speed servos (skid steer), a bracket under the PTZ.
- PTZ: body ``ptz_pan`` at ``PtzGeometry.ptz_xyz_m`` with a hinge about z, body ``ptz_tilt`` at its origin
  with a hinge about y (positive tilt points the sensors down). Both hinges are unlimited in the model: as in
  the thesis, the agent (here :meth:`MujocoBackend.set_ptz`) enforces the +-90 degree limits. Position servos
  with gravity compensation (a servo's integral term does the same on the real unit) hold the commands.
- Sites named after the sensors (``sonar``, ``ir``) on ``ptz_tilt`` at their ``mount_xyz_m``, looking along
  +x; a ``ground_truth`` site at ``base_link``'s origin.

All robot geoms are in geom group :data:`ROBOT_GEOM_GROUP`, which the range sensors' rays exclude; they
collide with the world but not with each other.
"""

from __future__ import annotations

from dataclasses import dataclass

from rescuemap.geometry.frames import PtzGeometry
from rescuemap.mapping.sensors import SensorSpec

__all__ = [
    "ROBOT_GEOM_GROUP",
    "ROBOT_MASS_KG",
    "WHEELS",
    "WHEEL_POSITIONS_M",
    "WHEEL_RADIUS_M",
    "RobotParams",
    "robot_mjcf",
]

#: Geom group of every robot geom (rays use a mask that leaves it out).
ROBOT_GEOM_GROUP = 3
#: Thesis Table 9: Weight=14.
ROBOT_MASS_KG = 14.0
WHEEL_RADIUS_M = 0.131
WHEEL_WIDTH_M = 0.095
#: Wheel axle centres in ``base_link`` (thesis Table 9), by name: front/rear, left/right.
WHEEL_POSITIONS_M = {
    "wheel_fl": (0.132, 0.204, 0.131),
    "wheel_fr": (0.132, -0.204, 0.131),
    "wheel_rl": (-0.132, 0.204, 0.131),
    "wheel_rr": (-0.132, -0.204, 0.131),
}
WHEELS = tuple(WHEEL_POSITIONS_M)
#: Bound of the integrated wheel angle of the ``intvelocity`` actuators (about 1.3 km of travel).
_WHEEL_WINDUP_RAD = 1e4
_LEFT = ("wheel_fl", "wheel_rl")


@dataclass(frozen=True)
class RobotParams:
    """Servo and drive parameters (project defaults, chosen for a quick, well-damped PTZ).

    The PTZ servos are critically damped about ``sqrt(kp / armature)`` = 100 rad/s and saturate at
    ``servo_torque_nm``. The wheels are speed-controlled the way an encoder-driven motor is: MuJoCo's
    ``intvelocity`` actuator integrates the commanded speed into a wheel angle that a position servo
    (``wheel_kp``, ``wheel_kv``) tracks, limited to ``wheel_torque_nm`` (USARSim's P2AT had MotorTorque=40
    over its wheels); a stopped robot therefore holds its place on a ramp instead of creeping down.
    """

    servo_kp: float = 100.0
    servo_kv: float = 2.0
    servo_armature: float = 0.01
    servo_torque_nm: float = 8.0
    wheel_kp: float = 60.0
    wheel_kv: float = 2.0
    wheel_torque_nm: float = 20.0
    max_wheel_speed_mps: float = 1.0
    friction: float = 1.0


def _f(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def robot_mjcf(
    ptz: PtzGeometry,
    sonar: SensorSpec,
    ir: SensorSpec,
    params: RobotParams,
    *,
    pos: tuple[float, ...],
    quat: tuple[float, ...],
) -> str:
    """The ``<body name="base_link">`` element of the Mapper at ``pos`` (3,) and ``quat`` (w, x, y, z)."""
    g = f'group="{ROBOT_GEOM_GROUP}" contype="2" conaffinity="1"'
    px, py, pz = ptz.ptz_xyz_m
    wheels = []
    for name, (x, y, z) in WHEEL_POSITIONS_M.items():
        wheels.append(
            f'<body name="{name}" pos="{_f(x, y, z)}">'
            f'<joint name="{name}" type="hinge" axis="0 1 0" damping="0.05"/>'
            f'<geom name="{name}" type="cylinder" size="{_f(WHEEL_RADIUS_M, WHEEL_WIDTH_M / 2)}" '
            'zaxis="0 1 0" '
            f'mass="0.3" material="tyre" friction="{_f(params.friction, 0.01, 0.001)}" {g}/>'
            f'<geom name="{name}_hub" type="cylinder" size="{_f(0.06, WHEEL_WIDTH_M / 2 + 0.002)}" '
            'zaxis="0 1 0" '
            f'mass="0" material="hub" contype="0" conaffinity="0" group="{ROBOT_GEOM_GROUP}"/>'
            "</body>"
        )
    sx, sy, sz = sonar.mount_xyz_m
    ix, iy, iz = ir.mount_xyz_m
    return f"""
<body name="base_link" pos="{_f(*pos)}" quat="{_f(*quat)}">
  <freejoint name="base_free"/>
  <site name="ground_truth" pos="0 0 0" size="0.02" rgba="0 1 0 1" group="{ROBOT_GEOM_GROUP}"/>
  <geom name="chassis" type="box" pos="0 0 0.185" size="0.22 0.145 0.085" mass="12.2" material="chassis" {g}/>
  <geom name="deck" type="box" pos="-0.02 0 0.275" size="0.2 0.13 0.005" mass="0" material="deck"
        contype="0" conaffinity="0" group="{ROBOT_GEOM_GROUP}"/>
  <geom name="ptz_bracket" type="box" pos="{_f((0.22 + px + 0.03) / 2, 0, 0.1)}"
        size="{_f((px + 0.03 - 0.22) / 2, 0.05, 0.006)}" mass="0.2" material="chassis" {g}/>
  {"".join(wheels)}
  <body name="ptz_pan" pos="{_f(px, py, pz)}" gravcomp="1">
    <joint name="pan" type="hinge" axis="0 0 1" armature="{params.servo_armature}" damping="0.01"/>
    <geom name="ptz_pan_base" type="cylinder" pos="0 0 -0.032" size="0.03 0.012" mass="0.2"
          material="ptz" {g}/>
    <body name="ptz_tilt" pos="0 0 0" gravcomp="1">
      <joint name="tilt" type="hinge" axis="0 1 0" armature="{params.servo_armature}" damping="0.01"/>
      <geom name="ptz_tilt_link" type="box" pos="0.02 0 0" size="0.03 0.035 0.022" mass="0.18"
            material="ptz" {g}/>
      <geom name="sonar_can" type="cylinder" pos="{_f(sx - 0.007, sy, sz)}" size="0.009 0.007" zaxis="1 0 0"
            mass="0.01" material="sonar" {g}/>
      <geom name="ir_box" type="box" pos="{_f(ix - 0.006, iy, iz)}" size="0.006 0.012 0.005" mass="0.01"
            material="ir" {g}/>
      <site name="{sonar.name}" pos="{_f(sx, sy, sz)}" size="0.004" rgba="0.1 0.4 1 1" group="{ROBOT_GEOM_GROUP}"/>
      <site name="{ir.name}" pos="{_f(ix, iy, iz)}" size="0.004" rgba="1 0.1 0.1 1" group="{ROBOT_GEOM_GROUP}"/>
    </body>
  </body>
</body>"""


def robot_actuators_mjcf(params: RobotParams) -> str:
    """The ``<actuator>`` children: four wheel velocity servos, then the pan and tilt position servos."""
    w_max = params.max_wheel_speed_mps / WHEEL_RADIUS_M
    wheels = "".join(
        f'<intvelocity name="{w}" joint="{w}" kp="{params.wheel_kp}" kv="{params.wheel_kv}" '
        f'actrange="{_f(-_WHEEL_WINDUP_RAD, _WHEEL_WINDUP_RAD)}" ctrlrange="{_f(-w_max, w_max)}" '
        f'forcerange="{_f(-params.wheel_torque_nm, params.wheel_torque_nm)}"/>'
        for w in WHEELS
    )
    servos = "".join(
        f'<position name="{j}" joint="{j}" kp="{params.servo_kp}" kv="{params.servo_kv}" '
        f'forcerange="{_f(-params.servo_torque_nm, params.servo_torque_nm)}"/>'
        for j in ("pan", "tilt")
    )
    return wheels + servos


def is_left(wheel: str) -> bool:
    """Whether ``wheel`` is on the left (+y) side."""
    return wheel in _LEFT
