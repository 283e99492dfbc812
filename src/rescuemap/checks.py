"""Validation at the boundary: helpers shared by the frozen configuration dataclasses and the array-taking API.

Each helper returns the value in canonical form or raises :class:`~rescuemap.errors.ConfigError` (for
:func:`check_array`, :class:`~rescuemap.errors.ArrayError`) with the field name and the offending value.
Range checks are written ``lo <= v <= hi`` so that NaN never passes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.errors import ArrayError, ConfigError

__all__ = ["check_array", "check_choice", "check_finite", "check_int", "check_positive", "check_range"]


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a number (a bool is not one) or is NaN or infinite.
    """
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {v!r}")
    return v


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a finite number, or not > 0 (>= 0 with ``allow_zero``).
    """
    v = check_finite(name, value)
    if not (v >= 0.0 if allow_zero else v > 0.0):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be {bound}, got {v!r}")
    return v


def check_range(name: str, value: Any, lo: float, hi: float) -> float:
    """Return ``value`` as a float.

    Raises:
        ConfigError: ``value`` is not a number, or not ``lo <= value <= hi`` (NaN never is).
    """
    v = _as_float(name, value)
    if not (lo <= v <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {v!r}")
    return v


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """Return ``value`` as an int.

    Raises:
        ConfigError: ``value`` is not an integer (a bool or a float is not one), or not ``lo <= value <= hi``.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not (lo <= value <= hi):
        raise ConfigError(f"{name} must be within [{lo}, {hi}], got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` as a str.

    Raises:
        ConfigError: ``value`` is not one of ``choices``.
    """
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)


def check_array(
    name: str,
    value: ArrayLike,
    shape: tuple[int | None, ...],
    *,
    dtype: type[np.generic] | np.dtype[Any] = np.float64,
    finite: bool = True,
) -> NDArray[Any]:
    """``value`` as a C-contiguous array of ``dtype`` with ``shape`` (``None`` matches any length on that axis).

    Raises:
        ArrayError: the value is not numeric, has another number of dimensions or another length on a fixed axis,
            or (``finite=True``) holds NaN or an infinity; the message names ``name`` and what was found.
    """
    try:
        arr = np.ascontiguousarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise ArrayError(f"{name} must be an array of {np.dtype(dtype).name}: {err}") from err
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    if arr.ndim != len(shape) or any(s is not None and s != got for s, got in zip(shape, arr.shape, strict=False)):
        raise ArrayError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind in "fc" and arr.size and not np.isfinite(arr).all():
        bad = int(np.argmin(np.isfinite(arr).reshape(-1)))
        raise ArrayError(f"{name} must be finite, got {float(arr.reshape(-1)[bad])} at flat index {bad}")
    return arr
