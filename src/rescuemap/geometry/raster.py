"""The PTZ raster: where a pan-tilt scan stops, as pan and tilt angles (radians).

One generator for every scan: the agent's (:func:`rescuemap.agent.scan.raster` over a
:class:`~rescuemap.agent.scan.ScanConfig`) and the synthetic box room's (:mod:`rescuemap.arenas.synthetic`). It
lives below both, in the geometry, because the synthetic scenes sit below the agent in the package's layers.

**End points.** Along each axis the stops run from ``lo`` to ``hi``, by one of two rules:

* ``spacing="fit"`` (the default; the agent and the experiment): both limits are stops, and the stops are
  evenly spaced, as few as keep them at most ``step`` apart: ``k = ceil(span / step)`` intervals of
  ``span / k``. A span that ``step`` divides gives exactly ``step`` (the thesis's 73 stops over 180 degrees).
* ``spacing="step"`` (the synthetic scenes of the tests and benchmarks): stops exactly ``step`` apart from
  ``lo``, the last one the last not beyond ``hi``, so ``hi`` is a stop only when ``step`` divides the span.

Both forgive rounding (1e-9 of a step for ``fit``, 1e-9 rad for ``step``), so a span that is a whole number of
steps up to rounding counts as one.

**Order.** Tilt rows from the lowest tilt to the highest; pan sweeps alternate direction from row to row (a
serpentine), so that the PTZ never swings back across the whole pan range between rows.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import ConfigError

__all__ = ["SPACINGS", "Spacing", "raster_axis", "raster_stops"]

Spacing = Literal["fit", "step"]
SPACINGS: tuple[Spacing, ...] = ("fit", "step")
#: Rounding forgiven when deciding whether ``hi`` is a whole number of steps from ``lo`` (radians for
#: ``step``, a fraction of a step for ``fit``: the values the two generators had before they were one).
_SLACK = 1e-9
_F64 = NDArray[np.float64]


def raster_axis(lo: float, hi: float, step: float, *, spacing: Spacing = "fit") -> _F64:
    """Stops (k,) radians along one axis from ``lo`` to ``hi``, at most ``step`` apart (see the end-point rules
    of the module docstring for ``spacing``).

    Raises:
        ConfigError: ``step`` is not > 0, ``lo > hi`` (or either is NaN), or ``spacing`` is not a rule.
    """
    if not (step > 0.0) or not (lo <= hi):
        raise ConfigError(f"raster axis needs lo <= hi and step > 0, got ({lo}, {hi}, {step})")
    if spacing == "step":
        return np.arange(lo, hi + _SLACK, step)
    if spacing != "fit":
        raise ConfigError(f"raster spacing must be one of {', '.join(SPACINGS)}, got {spacing!r}")
    k = max(math.ceil((hi - lo) / step - _SLACK), 0) + 1
    return np.linspace(lo, hi, k) if k > 1 else np.array([lo])


def raster_stops(
    pan_limits_rad: tuple[float, float],
    tilt_limits_rad: tuple[float, float],
    step_rad: float,
    *,
    spacing: Spacing = "fit",
) -> tuple[_F64, _F64]:
    """The stops of a raster over ``[pan_lo, pan_hi] x [tilt_lo, tilt_hi]``: pan (n,) and tilt (n,) radians,
    tilt row by row, pan serpentine; ``spacing`` as in :func:`raster_axis`, the same on both axes.

    Raises:
        ConfigError: as :func:`raster_axis`, for either axis.
    """
    pans = raster_axis(*pan_limits_rad, step_rad, spacing=spacing)
    tilts = raster_axis(*tilt_limits_rad, step_rad, spacing=spacing)
    rows = [pans if i % 2 == 0 else pans[::-1] for i in range(tilts.size)]
    return np.concatenate(rows), np.repeat(tilts, pans.size)
