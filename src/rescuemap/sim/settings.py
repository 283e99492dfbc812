"""Settings of the MuJoCo simulator: a frozen dataclass validated at construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rescuemap.checks import check_choice, check_int, check_positive, check_range
from rescuemap.errors import ConfigError
from rescuemap.mapping.sensors import SensorSpec

from .rangefinders import RangeNoise, SonarPattern
from .robot import RobotParams

__all__ = ["SimConfig"]


@dataclass(frozen=True)
class SimConfig:
    """How the simulator runs (every value is a project default unless marked otherwise).

    Attributes:
        noise_seed: seeds the sensors' noise generators (one stream per sensor, spawned from it).
        error_scale: multiplies each sensor's error curve; 0 gives ideal sensors.
        noise: ``uniform`` (U(-E, E), SPEC §2) or ``gaussian`` (N(0, E/3) clipped to +-E).
        timestep_s: the physics step (2 ms).
        sonar_pattern: rings and rays of the sonar's cone (USARSim's 10 x 16 + 1).
        sonar_max_incidence_rad: if set, sonar rays hitting a surface more obliquely than this give no echo.
        settle_tol_rad, settle_tol_rad_s: the PTZ has settled when both joints are within ``settle_tol_rad``
            of their commands and turn slower than ``settle_tol_rad_s``.
        settle_timeout_s: how long ``settle()`` waits by default before it raises.
        settle_check_steps: physics steps between two checks of the settling condition.
        rest_tol_mps: after ``place()``, the body is at rest when its speed is below this (and its turn rate
            below ``rest_tol_mps`` rad/s).
        robot: servo and drive parameters.

    Raises:
        ConfigError: a value out of its range or of the wrong type (the message names the field).
    """

    noise_seed: int = 0
    error_scale: float = 1.0
    noise: Literal["uniform", "gaussian"] = "uniform"
    timestep_s: float = 0.002
    sonar_pattern: SonarPattern = field(default_factory=SonarPattern)
    sonar_max_incidence_rad: float | None = None
    settle_tol_rad: float = 2e-4
    settle_tol_rad_s: float = 5e-3
    settle_timeout_s: float = 3.0
    settle_check_steps: int = 5
    rest_tol_mps: float = 2e-3
    rest_timeout_s: float = 5.0
    robot: RobotParams = field(default_factory=RobotParams)

    def __post_init__(self) -> None:
        check_int("noise_seed", self.noise_seed, 0, 2**63 - 1)
        check_positive("error_scale", self.error_scale, allow_zero=True)
        check_choice("noise", self.noise, ("uniform", "gaussian"))
        check_range("timestep_s", self.timestep_s, 1e-4, 0.01)
        if self.sonar_max_incidence_rad is not None:
            check_range("sonar_max_incidence_rad", self.sonar_max_incidence_rad, 0.0, math.pi / 2)
        check_positive("settle_tol_rad", self.settle_tol_rad)
        check_positive("settle_tol_rad_s", self.settle_tol_rad_s)
        check_positive("settle_timeout_s", self.settle_timeout_s)
        check_int("settle_check_steps", self.settle_check_steps, 1, 1000)
        check_positive("rest_tol_mps", self.rest_tol_mps)
        check_positive("rest_timeout_s", self.rest_timeout_s)
        if not isinstance(self.sonar_pattern, SonarPattern):
            raise ConfigError(f"sonar_pattern must be a SonarPattern, got {self.sonar_pattern!r}")
        if not isinstance(self.robot, RobotParams):
            raise ConfigError(f"robot must be RobotParams, got {self.robot!r}")

    def noises(self, sonar: SensorSpec, ir: SensorSpec) -> tuple[RangeNoise, RangeNoise]:
        """The noise of the robot's sonar and IR: one stream each, spawned from ``noise_seed`` in that order.

        The simulator draws a sensor's noise from its stream one reading after the other, so the same streams
        applied to the ideal readings of a scan, in order, give its noisy readings exactly.
        """
        sonar_seed, ir_seed = np.random.SeedSequence(self.noise_seed).spawn(2)

        def noise(spec: SensorSpec, seed: np.random.SeedSequence) -> RangeNoise:
            rng = np.random.Generator(np.random.PCG64(seed))
            return RangeNoise(spec, rng, error_scale=self.error_scale, kind=self.noise)

        return noise(sonar, sonar_seed), noise(ir, ir_seed)
