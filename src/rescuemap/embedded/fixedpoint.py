"""The Q16.16 fixed-point format of the emulated CPU, and conversions to and from floats.

A real value x is held in one signed 32-bit word as ``round(x * 2**16)``: 16 integer bits (range
[-32768, 32768)) and 16 fraction bits (one unit in the last place, ulp = 2**-16 = 1.53e-5). Lengths are
metres, angles radians, probabilities plain numbers (1.0 = 65536). Conversions round to nearest and **saturate** to
the 32-bit range; they never wrap silently.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.errors import ArrayError

__all__ = ["FRAC_BITS", "INT32_MAX", "INT32_MIN", "ONE", "ULP", "from_fixed", "to_fixed"]

#: Fraction bits of the Q16.16 format.
FRAC_BITS = 16
#: The word that represents 1.0.
ONE = 1 << FRAC_BITS
#: One unit in the last place, as a float.
ULP = 1.0 / ONE
INT32_MAX = (1 << 31) - 1
INT32_MIN = -(1 << 31)


def to_fixed(x: ArrayLike) -> NDArray[np.int64]:
    """Q16.16 words (int64 array of int32 values, same shape) of real values ``x``; saturating.

    Raises:
        ArrayError: ``x`` holds NaN (a value that has no word).
    """
    a = np.asarray(x, dtype=np.float64)
    nan = np.isnan(a).reshape(-1)
    if nan.any():
        raise ArrayError(f"cannot convert NaN to a Q16.16 word (at flat index {int(np.argmax(nan))})")
    q = np.clip(np.round(a * ONE), INT32_MIN, INT32_MAX)
    return q.astype(np.int64)


def from_fixed(q: ArrayLike) -> NDArray[np.float64]:
    """Real values (float64, same shape) of Q16.16 words ``q``."""
    return np.asarray(q, dtype=np.float64) / ONE
