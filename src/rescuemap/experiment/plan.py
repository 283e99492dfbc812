"""The experiment's plan: every run it makes, named and in a fixed order.

A *cell* is one (arena seed, position, sensor, variant): a reference map from the ideal readings and sensors.
A *run* is a cell and a noise seed: a test map from the readings of that seed's noise, judged against the cell's
reference and the true geometry (an extra variant's cell runs the first ``[fusion] extra_seeds`` seeds only).
The variants are the configured methods with the thesis's sensor model (the thesis's runs, ``runs`` of
``results.json``) and, with ``[fusion] extra_variants``, more (``variants``): Bayes with Murphy's prior 0.5
instead of the thesis's 0.98 (the prior's effect), log-odds with the bounded sensor model (the model's effect),
Bayes with the thesis's literal IR model (angular term 0, for the maps that use the IR: what the thesis's words
give, beside our reading of them), the default a user gets (``default``: the default preset, log-odds with the
model chosen by measurement and the sonar's deconvolution, its records naming that model in ``sensor_model`` and
the deconvolution's settings in ``deconvolve``) and OctoMap's model with log-odds (``constant``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.mapping.fusion import Fusion, make_fusion
from rescuemap.mapping.models import DEFAULT_MODEL

__all__ = ["EXTRA_VARIANTS", "RunKey", "cells", "plan", "scenes"]


@dataclass(frozen=True)
class RunKey:
    """One run: a position, a sensor (``sonar``, ``ir``, ``both``) and a variant.

    ``method`` is the fusion method's name; ``variant`` names the variant (the method's name for the thesis's
    runs, ``bayes_prior0.5``, ``logodds_bounded`` or ``bayes_ir_literal`` for an extra one); ``model`` names the
    inverse sensor model (None: the configured ``[fusion] sensor_model``); ``prior`` overrides the Bayes prior
    (None: the configured one); ``ir_literal`` sets the IR's angular term to 0; ``arena_seed`` and ``seed`` (the
    noise seed's index, 0 to ``[noise] seeds`` - 1) say which scene and which noise draw; ``params`` override
    any other of the method's parameters, as ``(name, value)`` pairs (a sweep's fusion axis).
    """

    position: str
    sensor: str
    method: str
    variant: str
    model: str | None = None
    prior: float | None = None
    ir_literal: bool = False
    arena_seed: int = 0
    seed: int = 0
    params: tuple[tuple[str, float], ...] = ()

    @property
    def bounded(self) -> bool:
        """Whether this run uses the bounded sensor model."""
        return self.model == "bounded"

    def model_choice(self, config: ExperimentConfig) -> str:
        """This run's inverse sensor model as configured (``default`` as it is: the map resolves it, with the
        default model's own parameters, :func:`~rescuemap.mapping.models.resolve_model`)."""
        return config.fusion.sensor_model if self.model is None else self.model

    def sensor_model(self, config: ExperimentConfig) -> str:
        """The name of this run's inverse sensor model (``default`` resolved to the model it names)."""
        name = self.model_choice(config)
        return DEFAULT_MODEL if name == "default" else name

    @property
    def main(self) -> bool:
        """Whether this is one of the thesis's runs (``runs`` of results.json) rather than an extra variant."""
        return self.variant == self.method

    @property
    def cell(self) -> str:
        """The cell's name (its reference map's): ``a<arena seed>_p<position>_<sensor>_<variant>``."""
        return f"a{self.arena_seed}_p{self.position}_{self.sensor}_{self.variant}"

    @property
    def name(self) -> str:
        """The run's name, that of its files: ``<cell>_s<seed>``."""
        return f"{self.cell}_s{self.seed}"

    @property
    def scene(self) -> tuple[int, str]:
        """(arena seed, position): the scan this run is built from."""
        return self.arena_seed, self.position

    def fusion(self, config: ExperimentConfig) -> Fusion:
        """The fusion method of this run, with the configured parameters but for an overridden prior.

        Raises:
            ConfigError: the method is unknown, a parameter is not the method's, or a value is out of range.
        """
        base = config.fusion.fusion(self.method)
        over = dict(self.params) | ({} if self.prior is None else {"prior": self.prior})
        return make_fusion({**base.to_dict(), **over}) if over else base


#: The extra variants: (method, variant, sensor model (None: the configured one), Bayes prior, the IR's literal
#: angular term).
EXTRA_VARIANTS: tuple[tuple[str, str, str | None, float | None, bool], ...] = (
    ("bayes", "bayes_prior0.5", None, 0.5, False),
    ("logodds", "logodds_bounded", "bounded", None, False),
    ("bayes", "bayes_ir_literal", None, None, True),
    # The default a user gets (log-odds with the model chosen by measurement) and OctoMap's own model.
    ("logodds", "default", "default", None, False),
    ("logodds", "constant", "constant", None, False),
)


def cells(config: ExperimentConfig) -> list[RunKey]:
    """Every cell of the experiment (as the key of its seed 0): the thesis's runs, then the extra variants
    (the IR-literal one only for the maps that use the IR); each by arena seed, position, sensor, method."""
    out = []
    for a in config.arena_seed_list:
        out += [RunKey(p, s, m, m, arena_seed=a) for p in config.positions for s in config.sensors
                for m in config.fusion.methods]  # fmt: skip
    if config.fusion.extra_variants:
        for a in config.arena_seed_list:
            out += [
                RunKey(p, s, m, v, b, pr, lit, arena_seed=a)
                for p in config.positions for s in config.sensors for m, v, b, pr, lit in EXTRA_VARIANTS
                if not (lit and s == "sonar")
            ]  # fmt: skip
    return out


def plan(config: ExperimentConfig) -> list[RunKey]:
    """Every run of the experiment: each cell of :func:`cells` with each noise seed, seed by seed within a cell;
    the extra variants with the first ``[fusion] extra_seeds`` of them only (they are 42 of the 69 cells: at every
    seed they take the full run past its 10-minute budget; comparisons are over the draws both sides have)."""
    extra = min(config.noise.seeds, config.fusion.extra_seeds)
    return [replace(k, seed=s) for k in cells(config) for s in range(config.noise.seeds if k.main else extra)]


def scenes(config: ExperimentConfig) -> list[tuple[int, str]]:
    """Every (arena seed, position) the experiment scans, in order."""
    return [(a, p) for a in config.arena_seed_list for p in config.positions]
