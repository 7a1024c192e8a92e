"""Helpers shared by the benchmarks: medians of repeated timings, the dgemm rate."""

from __future__ import annotations

import time

import numpy as np


def median_time(fn, reps: int) -> float:
    """Median wall time (s) of ``reps`` calls of ``fn``."""
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def dgemm_gflops(N: int, C: int, reps: int) -> float:
    """float64 GFLOP/s of (C, N) @ (N, N), the shape of the look-ahead gain's two products."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((C, N))
    B = rng.standard_normal((N, N))
    A @ B  # warm up
    return 2.0 * N * N * C / median_time(lambda: A @ B, reps) / 1e9
