"""Stale evidence fades: each voxel's log-odds pulled toward the prior with a half-life of stamp time.

OctoMap keeps an obstacle that has moved until enough rays pass through where it was; with a half-life ``h`` a
voxel's evidence ``L - a`` (``a`` the prior's log-odds) is multiplied by ``0.5 ** (dt / h)`` for ``dt`` seconds
of the robot's clock, so an obstacle seen long ago yields to a few new free readings. Factors of successive
intervals multiply to the factor of their sum, so the decay is applied lazily, once before each batch of
readings is fused, for the stamp time since the last one: the map is the same as if it had decayed
continuously and each reading had been fused at its stamp. Stamps that go back in time decay nothing (the clock
keeps the latest). The map must hold log-odds (``logodds``, or ``bayes``, whose prior is its own: with the
thesis's 0.98 an unseen voxel drifts back to occupied).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rescuemap.checks import check_finite, check_positive
from rescuemap.errors import ConfigError
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["Decay", "DecayClock"]


@dataclass(frozen=True)
class Decay:
    """A half-life ``half_life_s`` (seconds of stamp time, > 0).

    Raises:
        ConfigError: the half-life is not a finite number > 0.
    """

    half_life_s: float

    def __post_init__(self) -> None:
        check_positive("decay half_life_s", self.half_life_s)

    def factor(self, dt_s: float) -> float:
        """What the evidence is multiplied by over ``dt_s`` seconds (1 for ``dt_s <= 0``)."""
        return 1.0 if dt_s <= 0.0 else math.pow(0.5, dt_s / self.half_life_s)


class DecayClock:
    """Applies ``decay`` to ``vmap`` as the stamps of its readings advance (:meth:`advance`).

    Raises:
        ConfigError: ``vmap`` does not hold log-odds.
    """

    def __init__(self, decay: Decay, vmap: VoxelMap) -> None:
        if vmap.fusion.name not in ("bayes", "logodds"):
            raise ConfigError(f"--decay-half-life needs a log-odds map (logodds or bayes), not {vmap.method}")
        self.decay = decay
        self.map = vmap
        self.stamp_s: float | None = None
        self.applied = 0

    @property
    def prior_logodds(self) -> float:
        """The log-odds the voxels are pulled toward."""
        return self.map.fusion.params[0]

    def advance(self, stamp_s: float) -> bool:
        """Decay the map from the last stamp to ``stamp_s``; returns whether anything was decayed.

        Raises:
            ConfigError: ``stamp_s`` is not finite.
        """
        t = check_finite("reading stamp_s", stamp_s)
        if self.stamp_s is None or t <= self.stamp_s:
            self.stamp_s = t if self.stamp_s is None else self.stamp_s
            return False
        self.map.decay_toward_prior(self.decay.factor(t - self.stamp_s))
        self.stamp_s = t
        self.applied += 1
        return True
