"""A sweep's plan: its scenes, noise draws and variants, and one task per (scene, draw, variant).

* A **scene** is where the robot scans from: an arena, the seed of its debris, a named position. The simulator
  scans each scene once, with ideal sensors; every noise draw of the scene is applied to that scan's ideal
  readings (as the simulator would have drawn it: :func:`rescuemap.experiment.sweep.work.with_noise`).
* A **draw** is a noise seed and a noise scale. Scale 0 is the ideal readings, the same for every seed, so it
  is drawn once (with the first seed).
* A **variant** is how the maps are built from the readings: sensor, fusion method with its parameters, sensor
  model (the fusions times the models, and the presets' pairs) and resolution. Its *method* is the fusion and
  the model (``bayes(prior=0.5) · bounded``).

Tasks are listed scene by scene, then draw by draw, then variant by variant: the order of ``sweep.json``.
A task's name is that of its record file and says every factor
(``yellow-0-p1-n0-x1.0-sonar-bayes-murphy-r0.05``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

from rescuemap.arenas import list_arenas
from rescuemap.checks import check_choice, check_int, check_range
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import SENSORS, ExperimentConfig, FusionConfig, NoiseConfig
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.sweep.config import SENSOR_MODELS, FusionSpec, SweepConfig
from rescuemap.mapping.presets import PRESETS

__all__ = ["Draw", "Scene", "SweepTask", "Variant", "draws", "method_name", "methods", "plan", "scenes", "variants"]


@dataclass(frozen=True)
class Scene:
    """Where a scan is taken: ``position`` of ``arena`` with the debris of ``arena_seed``.

    Raises:
        ConfigError: an unknown arena, a seed out of range, or a position that is not a name.
    """

    arena: str
    arena_seed: int
    position: str

    def __post_init__(self) -> None:
        check_choice("arena", self.arena, list_arenas())
        check_int("arena_seed", self.arena_seed, 0, 2**32 - 1)
        if not isinstance(self.position, str) or not self.position:
            raise ConfigError(f"a position is a name, got {self.position!r}")

    @property
    def name(self) -> str:
        return f"{self.arena}-{self.arena_seed}-p{self.position}"

    def noise_seed(self, draw: Draw) -> int:
        """The simulator's noise seed of ``draw`` in this scene: every scene draws its own noise from the
        sweep's seed (a digest of the scene and the seed, so that it depends on nothing else)."""
        text = f"{self.arena}\0{self.arena_seed}\0{self.position}\0{draw.noise_seed}".encode()
        return int.from_bytes(hashlib.sha256(text).digest()[:8], "little") >> 1  # SimConfig takes < 2**63


@dataclass(frozen=True)
class Draw:
    """The noise of the test maps' readings: a seed and a multiple of the error curve (0: ideal).

    Raises:
        ConfigError: a seed or a scale out of range.
    """

    noise_seed: int
    noise_scale: float

    def __post_init__(self) -> None:
        check_int("noise_seed", self.noise_seed, 0, 2**31 - 1)
        object.__setattr__(self, "noise_scale", check_range("noise_scale", self.noise_scale, 0.0, 10.0))

    @property
    def name(self) -> str:
        return f"n{self.noise_seed}-x{self.noise_scale!r}"


def method_name(fusion: FusionSpec, sensor_model: str) -> str:
    """A method's name: its fusion and its sensor model, ``bayes(prior=0.5) · bounded``."""
    return f"{fusion.label} · {sensor_model}"


@dataclass(frozen=True)
class Variant:
    """How a task's maps are built: sensor (``sonar``, ``ir``, ``both``), fusion, sensor model, resolution.

    Raises:
        ConfigError: an unknown sensor or sensor model, a fusion that is not a FusionSpec, a resolution out of
            range.
    """

    sensor: str
    fusion: FusionSpec
    sensor_model: str
    resolution_m: float

    def __post_init__(self) -> None:
        check_choice("sensor", self.sensor, SENSORS)
        check_choice("sensor_model", self.sensor_model, tuple(SENSOR_MODELS))
        if not isinstance(self.fusion, FusionSpec):
            raise ConfigError(f"a variant's fusion must be a FusionSpec, got {self.fusion!r}")
        object.__setattr__(self, "resolution_m", check_range("resolution_m", self.resolution_m, 0.005, 0.5))

    @property
    def method(self) -> str:
        """The fusion and the sensor model, as the report names a method (:func:`method_name`)."""
        return method_name(self.fusion, self.sensor_model)

    @property
    def name(self) -> str:
        return f"{self.sensor}-{self.fusion.slug}-{self.sensor_model}-r{self.resolution_m!r}"


@dataclass(frozen=True)
class SweepTask:
    """One task of the sweep: a variant's maps of one scene and draw, built, evaluated and recorded."""

    scene: Scene
    draw: Draw
    variant: Variant

    @property
    def name(self) -> str:
        """The task's name (its record's file name, without ``.json``)."""
        return f"{self.scene.name}-{self.draw.name}-{self.variant.name}"

    def params(self) -> dict[str, Any]:
        """The factors of the task, as its record holds them (the fusion with every parameter)."""
        v = self.variant
        return {
            "arena": self.scene.arena,
            "arena_seed": self.scene.arena_seed,
            "position": self.scene.position,
            "noise_seed": self.draw.noise_seed,
            "noise_scale": self.draw.noise_scale,
            "sensor": v.sensor,
            "fusion": v.fusion.to_dict(),
            "sensor_model": v.sensor_model,
            "resolution_m": v.resolution_m,
            "method": v.method,
        }

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> SweepTask:
        """The task whose :meth:`params` are ``params``.

        Raises:
            ConfigError: a factor is missing or refused.
        """
        try:
            fusion = dict(params["fusion"])
            method = str(fusion.pop("name"))
            spec = FusionSpec(method, tuple(fusion.items()))
            task = cls(
                Scene(params["arena"], params["arena_seed"], params["position"]),
                Draw(params["noise_seed"], params["noise_scale"]),
                Variant(params["sensor"], spec, params["sensor_model"], params["resolution_m"]),
            )
        except (KeyError, TypeError, AttributeError) as err:
            raise ConfigError(f"a task's factors are incomplete or malformed ({err!r})") from err
        if task.params() != params:
            raise ConfigError(f"the factors {params!r} are not those of a task (they read back differently)")
        return task

    def experiment(self, sweep: SweepConfig) -> ExperimentConfig:
        """The experiment's configuration of this task: its scene, draw and variant (one position, one sensor,
        one method), the sweep's raster, map and evaluation settings.

        Raises:
            ConfigError: the experiment's configuration refuses a value.
        """
        v = self.variant
        return ExperimentConfig(
            arena=self.scene.arena,
            arena_seed=self.scene.arena_seed,
            positions=(self.scene.position,),
            sensors=(v.sensor,),
            workers=1,
            scan=sweep.scan,
            noise=NoiseConfig(kind=sweep.noise, error_scale=self.draw.noise_scale),
            map=sweep.map_config(v.resolution_m),
            fusion=FusionConfig(methods=(v.fusion.method,), extra_variants=False),
            evaluation=sweep.evaluation,
        )

    def run_key(self) -> RunKey:
        """The experiment's run of this task: the variant's sensor, fusion (every parameter given) and model."""
        v = self.variant
        params = tuple((k, float(x)) for k, x in v.fusion.to_dict().items() if k != "name")
        model = SENSOR_MODELS[v.sensor_model]
        return RunKey(
            self.scene.position,
            v.sensor,
            v.fusion.method,
            v.name,
            arena_seed=self.scene.arena_seed,
            params=params,
            **model,
        )


def scenes(sweep: SweepConfig) -> list[Scene]:
    """Every scene of the sweep: arena, then its seed, then the position."""
    return [Scene(a, s, p) for a in sweep.arenas for s in sweep.arena_seeds for p in sweep.positions]


def draws(sweep: SweepConfig) -> list[Draw]:
    """Every noise draw: scale by scale, seed by seed; scale 0 once (ideal readings do not depend on a seed)."""
    out = []
    for scale in sweep.noise_scales:
        seeds = sweep.noise_seeds[:1] if scale == 0.0 else sweep.noise_seeds
        out += [Draw(seed, scale) for seed in seeds]
    return out


def methods(sweep: SweepConfig) -> list[tuple[FusionSpec, str]]:
    """Every (fusion, sensor model) of the sweep: the fusions times the models, then the presets' pairs that are
    not among them."""
    out = [(f, m) for f in sweep.fusions for m in sweep.sensor_models]
    for name in sweep.presets:
        pair = (FusionSpec(PRESETS[name].method), PRESETS[name].model)
        if pair not in out:
            out.append(pair)
    return out


def variants(sweep: SweepConfig) -> list[Variant]:
    """Every variant: sensor, then method (:func:`methods`), then resolution."""
    return [Variant(s, f, m, r) for s in sweep.sensors for f, m in methods(sweep) for r in sweep.resolutions_m]


def plan(sweep: SweepConfig) -> list[SweepTask]:
    """Every task of the sweep, in the order of ``sweep.json``."""
    vs = variants(sweep)
    return [SweepTask(sc, d, v) for sc in scenes(sweep) for d in draws(sweep) for v in vs]
