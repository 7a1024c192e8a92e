"""exp(x) of an array in place: the same bits on every x86-64 CPU, vectorised without AVX-512.

### Why not numpy's exp
numpy picks its float64 exp at import by the CPU: on one with AVX-512 (``AVX512_SKX``) a SIMD
loop (about 0.5 ns an element), elsewhere the C library's scalar exp (5-11 ns an element on an
AMD EPYC with AVX2 only, depending on the inputs). The look-ahead's state tables take some
270,000 exponentials a decision at 1,000 training points (tables.py), so on such a CPU numpy's
exp was a tenth of sparse_egp's decision; and the two implementations round differently in the
last bit, one source of the 1e-14 by which GP values move between CPUs (physics/libm.py).

### The algorithm
The reduction and rational approximation of Sun's fdlibm ``e_exp.c`` (1993), written anew for a
compiled loop: ``x = k ln2 + r`` with ``k`` the nearest integer to ``x / ln2`` (rounded by adding
1.5 * 2^52, so no float-to-integer conversion, which AVX2 lacks for 64-bit integers) and ln2
split in two parts (``k ln2_hi`` exact for ``|k| < 2^11``), ``|r| <= ln2 / 2``; then
``exp(r) = 1 + 2 r / (2 - c(r)) ... `` with ``c(r) = r - r^2 R(r^2)``, R of degree 5 (fdlibm's
Remez coefficients); the power 2^k is built from its bits. Every step is an IEEE-754 add,
multiply or divide (numba emits no fused multiply-adds without fastmath), so the result does
not depend on the CPU or the vector width; its error is below one ulp (tests/test_gp_fastexp.py
asserts it against the x87 80-bit exp; measured maxima 0.86-0.88 ulp on 0.8-2.1 million random
inputs, 0.90 on 10 million; numpy's 0.51).

### Domain
Finite x in [-708, 709] (the result normal). Any other element (NaN, inf, beyond the range)
makes ``exp_inplace`` return False with the array unchanged; the caller then takes numpy's exp.
``exp_blocks``, the compiled loop itself, checks nothing: its callers know the range.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_LN2_HI = 6.93147180369123816490e-01  # ln 2's upper 32 bits: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - _LN2_HI
_INV_LN2 = 1.44269504088896338700e00
_R1 = 1.66666666666666019037e-01  # R(t) = _R1 + _R2 t + ... + _R5 t^4 (fdlibm's P1..P5)
_R2 = -2.77777777770155933842e-03
_R3 = 6.61375632143793436117e-05
_R4 = -1.65339022054652515390e-06
_R5 = 4.13813679705723846039e-08
_ROUND = 6755399441055744.0  # 1.5 * 2^52: y + _ROUND holds round(y) in its low mantissa bits
_ROUND_BITS = 0x4338000000000000  # the bits of _ROUND
_X_MIN, _X_MAX = -708.0, 709.0
_BLOCK = 512  # elements per pass: the three passes' scratch stays in L1


@njit(cache=True, nogil=True, error_model="numpy")
def exp_blocks(flat: np.ndarray) -> None:
    """flat[:] = exp(flat) of a 1-D float64 array, block by block (module docstring), no check:
    an element outside the domain gives a wrong value, a NaN stays NaN. Callable from compiled
    code (tables.py); elsewhere ``exp_inplace``."""
    k_float = np.empty(_BLOCK)
    k_bits = k_float.view(np.int64)  # round(x / ln2) sits in the low bits of k_float
    scale_bits = np.empty(_BLOCK, dtype=np.int64)
    scale = scale_bits.view(np.float64)  # 2^k
    for start in range(0, flat.size, _BLOCK):
        m = min(_BLOCK, flat.size - start)
        x = flat[start:start + m]
        for i in range(m):
            xi = x[i]
            kf = xi * _INV_LN2 + _ROUND
            k = kf - _ROUND
            hi = xi - k * _LN2_HI
            lo = k * _LN2_LO
            r = hi - lo
            t = r * r
            c = r - t * (_R1 + t * (_R2 + t * (_R3 + t * (_R4 + t * _R5))))
            x[i] = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)  # exp(r)
            k_float[i] = kf
        for i in range(m):  # 2^k: the biased exponent k + 1023 in the exponent field
            scale_bits[i] = (k_bits[i] - (_ROUND_BITS - 1023)) << 52
        for i in range(m):
            x[i] *= scale[i]


def exp_inplace(a: np.ndarray) -> bool:
    """a[...] = exp(a) for a C-contiguous float64 array whose elements all lie in [-708, 709];
    True when done, False (a unchanged) when some element does not."""
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError("exp_inplace needs a C-contiguous float64 array")
    if a.size == 0:
        return True
    lo, hi = float(a.min()), float(a.max())  # NaN in a: both NaN, the test below fails
    if not (lo >= _X_MIN and hi <= _X_MAX):
        return False
    exp_blocks(a.reshape(-1))
    return True
