"""The log-odds of a reading's P, vectorised, and a fusion that stores the same float32 as :func:`fusion.fuse`.

A Bayes or log-odds update is ``v = prev + log(p / (1 - p))``, clamped, stored as float32. The C library's
``log`` is a call per update that no loop vectorises: in the sonar's raster build it was 20 of the store's 39
CPU ms. :func:`logits` computes the log-odds of a reading's P in one vector loop instead (fdlibm's ``log``,
``e_log.c``: the same reduction and polynomial, written branch-free for positive normal numbers, which is all a
clipped ``p / (1 - p)`` can be), and :func:`fuse_fast` fuses with it.

Both ``log``\\ s are within one ulp of the true logarithm (fdlibm's bound, and glibc's; measured: they differ by
at most one ulp over 2 x 10^7 samples, ``tests/mapping/test_fastlog.py``), so the two values ``v`` differ by
far less than :data:`SLACK` times their size. That moves the stored float32 only where ``v`` lies within that
much of a point halfway between two float32 (or of 0): there :func:`fuse_fast` takes :func:`fusion.fuse` itself,
the C library's ``log`` and all. Everywhere else the two round to the same float32, so a map is the same bit for
bit (the digests of ``tests/mapping/test_voxelmap.py``) and the library is called for a few updates in 10^5.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from rescuemap._jitcache import kernel
from rescuemap.mapping.fusion import BAYES, LOGODDS, P_EPS, fuse

__all__ = ["SLACK", "fuse_fast", "log_fast", "logit_fast", "logits"]

#: How far apart, relative to their size, the value of the fast log and the library's may be taken to lie (about
#: 2^11 times the bound of two ulps): within this of a float32 rounding point the library decides.
SLACK = 2.0**-40


def _bits_of(typingctx: Any, x: Any) -> Any:
    """A float64's bits as an int64 (a bitcast: no instruction, and it vectorises)."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(x), codegen


def _float_of(typingctx: Any, x: Any) -> Any:
    """The float64 of an int64's bits."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(x), codegen


def _to_float32(typingctx: Any, x: Any) -> Any:
    """A float64 rounded to float32 and back (as a store into a float32 array rounds it): two instructions."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fpext(builder.fptrunc(args[0], ir.FloatType()), ir.DoubleType())

    return types.float64(x), codegen


def _opaque(typingctx: Any, x: Any) -> Any:
    """``x`` through an empty volatile asm: LLVM cannot compute what follows from it ahead of the branch it is in.

    LLVM takes ``log`` for free of side effects and computes it ahead of a rare branch that needs it, which
    would make the fallback of :func:`fuse_fast` cost every update a library ``log`` again.
    """
    if not isinstance(x, types.Float):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        return builder.asm(fnty, "", "=x,0", [args[0]], side_effect=True)

    return types.float64(x), codegen


_bits = cast(Callable[[float], int], intrinsic(_bits_of))
_float = cast(Callable[[int], float], intrinsic(_float_of))
_barrier = cast(Callable[[float], float], intrinsic(_opaque))
_round32 = cast(Callable[[float], float], intrinsic(_to_float32))

# fdlibm e_log.c: the polynomial's coefficients and ln 2 in two parts.
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10


@kernel(inline="always", error_model="numpy")
def log_fast(x: float) -> float:
    """``log(x)`` for a positive normal ``x``, within one ulp (fdlibm's algorithm, without its branches)."""
    hx = _bits(x)
    k = (hx >> 52) - 1023
    mant = hx & 0x000FFFFFFFFFFFFF
    # x = 2^k * m with m in [sqrt(2)/2, sqrt(2)): fdlibm's normalisation, on the whole word.
    i = (mant + 0x95F6400000000) & 0x10000000000000
    m = _float(mant | (i ^ 0x3FF0000000000000))
    k += i >> 52
    f = m - 1.0
    s = f / (2.0 + f)
    dk = float(k)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)


@kernel(inline="always", error_model="numpy")
def logit_fast(p: float) -> float:
    """:func:`fusion._logit` with :func:`log_fast`: ``p`` clipped the same way, the same quotient."""
    if p < P_EPS:
        p = P_EPS
    elif p > 1.0 - P_EPS:
        p = 1.0 - P_EPS
    return log_fast(p / (1.0 - p))


@kernel(error_model="numpy")
def logits(p: NDArray[np.float64], out: NDArray[np.float64], n: int) -> None:
    """``out[:n]`` = :func:`logit_fast` of ``p[:n]``: one vector loop."""
    for m in range(n):
        out[m] = logit_fast(p[m])


@kernel(inline="always")
def fuse_fast(method: int, prev: float, seen: bool, p: float, lg: float, a: float, lo: float, hi: float) -> float:
    """:func:`fusion.fuse` of ``p``, given ``lg`` = :func:`logit_fast` of ``p``: a value that rounds to the same
    float32 as ``fuse``'s (module doc). Methods without a log-odds go to ``fuse`` as they are."""
    if method != BAYES and method != LOGODDS:
        return fuse(method, prev, seen, p, a, lo, hi)
    base = prev if seen else a
    v = base + lg
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    f = _round32(v)
    # Half the spacing of float32 around f: 2^(e - 24) for f in [2^e, 2^(e+1)), half that below a power of two
    # (0 for f = 0, so that 0 and float32's subnormals always go to the library).
    hb = _bits(f)
    half = _float(hb & 0x7FF0000000000000) * 2.0**-24
    if hb & 0x000FFFFFFFFFFFFF == 0:
        half *= 0.5
    if abs(v - f) + SLACK * (abs(base) + abs(lg)) < half:
        return v
    return fuse(method, prev, seen, _barrier(p), a, lo, hi)
