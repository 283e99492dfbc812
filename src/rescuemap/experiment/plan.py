"""The experiment's plan: every run it makes, named and in a fixed order.

A *run* is one (position, sensor, variant): a reference map from the ideal readings and sensors and a test map
from the noisy ones. The variants are the configured methods with the thesis's sensor model (the thesis's runs,
``runs`` of ``results.json``) and, with ``[fusion] extra_variants``, two more (``variants``): Bayes with
Murphy's prior 0.5 instead of the thesis's 0.98 (the prior's effect), and log-odds with the bounded sensor
model (the model's effect).
"""

from __future__ import annotations

from dataclasses import dataclass

from rescuemap.experiment.config import ExperimentConfig
from rescuemap.mapping.fusion import Fusion, make_fusion

__all__ = ["EXTRA_VARIANTS", "RunKey", "plan"]


@dataclass(frozen=True)
class RunKey:
    """One run: a position, a sensor (``sonar``, ``ir``, ``both``) and a variant.

    ``method`` is the fusion method's name; ``variant`` names the variant (the method's name for the thesis's
    runs, ``bayes_prior0.5`` or ``logodds_bounded`` for an extra one); ``bounded`` picks the bounded sensor
    model; ``prior`` overrides the Bayes prior (None: the configured one); ``params`` override any other of
    the method's parameters, as ``(name, value)`` pairs (a sweep's fusion axis).
    """

    position: str
    sensor: str
    method: str
    variant: str
    bounded: bool = False
    prior: float | None = None
    params: tuple[tuple[str, float], ...] = ()

    @property
    def main(self) -> bool:
        """Whether this is one of the thesis's runs (``runs`` of results.json) rather than an extra variant."""
        return self.variant == self.method

    @property
    def name(self) -> str:
        """The run's name, that of its files: ``p<position>_<sensor>_<variant>``."""
        return f"p{self.position}_{self.sensor}_{self.variant}"

    def fusion(self, config: ExperimentConfig) -> Fusion:
        """The fusion method of this run, with the configured parameters but for an overridden prior.

        Raises:
            ConfigError: the method is unknown, a parameter is not the method's, or a value is out of range.
        """
        base = config.fusion.fusion(self.method)
        over = dict(self.params) | ({} if self.prior is None else {"prior": self.prior})
        return make_fusion({**base.to_dict(), **over}) if over else base


#: The extra variants: (method, variant, bounded sensor model, Bayes prior).
EXTRA_VARIANTS: tuple[tuple[str, str, bool, float | None], ...] = (
    ("bayes", "bayes_prior0.5", False, 0.5),
    ("logodds", "logodds_bounded", True, None),
)


def plan(config: ExperimentConfig) -> list[RunKey]:
    """Every run of the experiment: the thesis's runs, then the extra variants; each by position, sensor,
    method."""
    keys = [RunKey(p, s, m, m) for p in config.positions for s in config.sensors for m in config.fusion.methods]
    if config.fusion.extra_variants:
        extra = EXTRA_VARIANTS
        keys += [RunKey(p, s, m, v, b, pr) for p in config.positions for s in config.sensors for m, v, b, pr in extra]
    return keys
