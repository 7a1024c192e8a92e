"""The C library's atan2 and hypot as numpy ufuncs, so that the env's geometry is the same bits on
every x86-64 CPU.

numpy picks some of its float64 functions (``arctan2``, exp, sin, ...) at import by the CPU: on one
with AVX-512 (``AVX512_SKX``) it runs SIMD code whose results differ from the C library's in the
last bit for some inputs; elsewhere it calls the C library. The env's geometry (the start heading
towards the thermal, the relative state ``psi_therm_rad``) went through ``np.arctan2``, so one
config and seed gave trajectories one ulp apart on an Intel Xeon and an AMD EPYC (the golden test
found it: the same actions, the start heading of an episode one ulp off). These ufuncs call the C
library's functions (numba's ``math.atan2`` and ``math.hypot``; hypot beside atan2 so that the
geometry takes both from one place) whatever the CPU, as the compiled glider and thermal models
do (glider.py, thermal.py); the energy weight and the expert's scalars use ``math`` alike. The
look-ahead's state tables take their exp from gp/fastexp.py (the same bits on every CPU); the
GP's kernel matrices still go through numpy's exp, and its products through OpenBLAS, both
picked by the CPU: values move by about 1e-14 between CPUs, and an action can change only at a
near-tie.
"""

from __future__ import annotations

import math

from numba import vectorize


@vectorize(["float64(float64, float64)"], cache=True)
def atan2(y: float, x: float) -> float:
    """atan2(y, x) of the C library, elementwise (a numpy ufunc, broadcasting)."""
    return math.atan2(y, x)


@vectorize(["float64(float64, float64)"], cache=True)
def hypot(x: float, y: float) -> float:
    """hypot(x, y) of the C library, elementwise (a numpy ufunc, broadcasting)."""
    return math.hypot(x, y)
