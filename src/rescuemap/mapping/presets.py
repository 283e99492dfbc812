"""Named settings of a map: the method a user gets by default, and the thesis's, one flag away.

* ``default``: log-odds fusion (OctoMap's clamps) with the sensor model chosen by measurement
  (:data:`~rescuemap.mapping.models.DEFAULT_MODEL`, the README's "Choosing the default sensor model");
* ``thesis``: the thesis's method, Bayes fusion by formula 4 with the prior 0.98, Murphy's model, the IR read
  on the beam's axis (our term: :attr:`~rescuemap.mapping.sensors.SensorSpec.angular_term`, the sensors'
  default): what the experiment's main runs use.
"""

from __future__ import annotations

from dataclasses import dataclass

from rescuemap.errors import ConfigError

__all__ = ["PRESETS", "Preset", "preset"]


@dataclass(frozen=True)
class Preset:
    """A fusion method's name (:func:`~rescuemap.mapping.fusion.make_fusion`) and a sensor model's name."""

    method: str
    model: str


PRESETS: dict[str, Preset] = {"default": Preset("logodds", "default"), "thesis": Preset("bayes", "murphy")}


def preset(name: str) -> Preset:
    """The preset called ``name``.

    Raises:
        ConfigError: no preset has that name.
    """
    found = PRESETS.get(name)
    if found is None:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
    return found
