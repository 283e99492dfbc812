"""Validation helpers shared by the frozen configuration dataclasses.

Each helper returns the value in canonical form or raises :class:`~rescuemap.errors.ConfigError` with the
field name and the offending value. Range checks are written ``lo <= v <= hi`` so that NaN never passes.
"""

from __future__ import annotations

import math
from typing import Any

from rescuemap.errors import ConfigError

__all__ = ["check_choice", "check_finite", "check_int", "check_positive", "check_range"]


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise if it is not a finite number."""
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {v!r}")
    return v


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0 (>= 0 with ``allow_zero``)."""
    v = check_finite(name, value)
    if not (v >= 0.0 if allow_zero else v > 0.0):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be {bound}, got {v!r}")
    return v


def check_range(name: str, value: Any, lo: float, hi: float) -> float:
    """Return ``value`` as a float, or raise unless ``lo <= value <= hi``."""
    v = _as_float(name, value)
    if not (lo <= v <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {v!r}")
    return v


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """Return ``value`` as an int, or raise unless it is an integer with ``lo <= value <= hi``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not (lo <= value <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` unchanged, or raise unless it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)
