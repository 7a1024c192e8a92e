"""Helpers shared by the benchmarks: medians of repeated timings, the dgemm rate, the report
file and the command line of each benchmark script."""

from __future__ import annotations

import pathlib
import sys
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


def training_set(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int):
    """n random GP inputs in the state box with integer commands, and targets."""
    x = lo + (hi - lo) * rng.random((n, 5))
    x[:, 3:] = rng.integers(-1, 2, (n, 2))
    return x, 100.0 * rng.standard_normal(n)


def fill_exact_gp(agent, X: np.ndarray, y: np.ndarray, spare: int = 64) -> None:
    """Give ``agent`` an ExactGP on (X, y) built at once (ExactGP.fit), in the layout the agent
    chose for its own GP (command grouping, fold interval), and an all-zero trace."""
    from soarbench.gp import ExactGP

    g = agent.gp
    agent.gp = ExactGP.fit(g.kernel, g.noise_var, g.box_lo, g.box_hi, X, y,
                           capacity=X.shape[0] + spare, flush_every=g.flush_every,
                           group_dims=g.group_dims)
    agent.trace = np.zeros(X.shape[0])



def write_report(out_dir: pathlib.Path, name: str, lines: list[str]) -> str:
    """Join ``lines`` into the Markdown report ``out_dir/name``, print it and return it."""
    text = "\n".join(lines)
    (out_dir / name).write_text(text)
    print(text)
    return text


def run_from_command_line(main, flags: tuple[str, ...] = ()) -> None:
    """``python benchmarks/bench_X.py [OUT_DIR] [--quick] [--FLAG ...]``: call
    ``main(out_dir, quick=..., flag=...)``, each of ``flags`` (``"--sparse-only"``) a keyword
    (``sparse_only``) set when present."""
    argv = sys.argv[1:]
    args = [a for a in argv if not a.startswith("--")]
    extra = {f.lstrip("-").replace("-", "_"): f in argv for f in flags}
    main(pathlib.Path(args[0] if args else "bench_results"), quick="--quick" in argv, **extra)
