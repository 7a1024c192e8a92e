"""GP core benchmarks: learning step, look-ahead information gain, closed-form volume.

Usage: ``python -m benchmarks.bench_gp [OUT_DIR] [--quick]``; writes ``OUT_DIR/gp.md``.
All timings are medians measured in this one run, with one BLAS thread; ratios compare numbers
from the same run only.

1. Learning step (add a point, move all targets, refresh alpha) at N = 1000 to 5000, against
   a from-scratch Cholesky refit and scikit-learn's ``GaussianProcessRegressor(optimizer=None)``.
   The step is timed over whole flush cycles, so the amortised rank-m updates of K_y^-1 and B
   are included.
2. Information gain of one default look-ahead decision (9 singles + 9 sets of 9 + 9 sets of 81 =
   819 candidates, joint gain per set) against the BLAS bound ``4 N^2 C`` flops at the float64
   dgemm rate of the same shape, measured here.
3. Closed-form variance volume against a Monte Carlo estimate with 1e5 points: error and speed.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pathlib  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from benchmarks._common import dgemm_gflops as bench_dgemm  # noqa: E402
from benchmarks._common import median_time as _median_time  # noqa: E402
from benchmarks._common import run_from_command_line, write_report  # noqa: E402
from soarbench.gp import ExactGP, SquaredExponential, box_measure  # noqa: E402

# the GP input box of the glider task (docs/design.md section 2):
# r_therm, psi_therm, V_a, roll, pitch
LO = np.array([0.0, -np.pi, 9.54, -1.0, -1.0])
HI = np.array([150.0 * np.sqrt(2.0), np.pi, 36.6, 1.0, 1.0])
LS = np.array([25.0, 0.8, 3.0, 0.8, 0.8])
SF2, SN2 = 1.0e6, 900.0
PERIODS = [None, 2.0 * np.pi, None, None, None]
CMDS = np.array([(r, p) for r in (-1.0, 0.0, 1.0) for p in (-1.0, 0.0, 1.0)])






def _draw(rng, n):
    x = LO + (HI - LO) * rng.random((n, 5))
    x[:, 3:] = rng.integers(-1, 2, (n, 2))
    return x


def _kernel():
    return SquaredExponential(LS, SF2, PERIODS)


def _lookahead_batch(rng):
    """819 candidates as the full look-ahead sends them: 91 states x 9 actions, 27 sets."""
    states = _draw(rng, 91)[:, :3]
    Xs = np.column_stack([np.repeat(states, 9, axis=0), np.tile(CMDS, (91, 1))])
    ids = np.concatenate([np.arange(9), 9 + np.repeat(np.arange(9), 9),
                          18 + np.repeat(np.arange(9), 81)])
    return Xs, ids


def _refit(kernel, X, y):
    K = kernel.k(X, X)
    K[np.diag_indices(len(X))] += SN2
    cf = sla.cho_factor(K, lower=True, check_finite=False)
    return sla.cho_solve(cf, y, check_finite=False)


LAYOUTS = {  # the GP layouts the learners run (agents/sarsa.py)
    "look-ahead": {"group_dims": (3, 4), "flush_every": 32},  # B kept, commands grouped
    "epsilon-greedy": {"flush_every": 128},  # no B: no information query ever
}


def bench_step(N: int, rng, reps_refit: int, layout: str) -> dict:
    kernel = _kernel()
    cycle = 2 * LAYOUTS[layout]["flush_every"]
    pool = N + 2 * cycle
    X = _draw(rng, pool)
    y = 100.0 * rng.standard_normal(pool)
    gp = ExactGP.fit(kernel, SN2, LO, HI, X[:N], y[:N], capacity=pool, **LAYOUTS[layout])
    if layout == "look-ahead":
        gp.information_gain(X[:1])  # from the first query on, B is kept
    ts = []
    for i in range(cycle):  # whole flush cycles: amortised updates included
        v = rng.standard_normal(gp.n + 1)
        t = time.perf_counter()
        gp.learn(X[N + i], y[N + i], v)
        _ = gp.alpha
        ts.append(time.perf_counter() - t)
    step_med, step_mean = float(np.median(ts)), float(np.mean(ts))
    ts2 = []
    for i in range(cycle):
        v = rng.standard_normal(gp.n + 1)
        t = time.perf_counter()
        gp.add(X[N + cycle + i], y[N + cycle + i])
        gp.update_targets(v)
        ts2.append(time.perf_counter() - t)
    t_refit = _median_time(lambda: _refit(kernel, X[:N], y[:N]), reps_refit)
    out = {"N": N, "layout": layout, "step_med": step_med, "step_mean": step_mean,
           "add_upd_mean": float(np.mean(ts2)), "refit": t_refit}
    try:
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel

        skk = ConstantKernel(SF2, "fixed") * RBF(LS, "fixed")  # no wrap: timing only
        sk = GaussianProcessRegressor(skk, alpha=SN2, optimizer=None)
        out["sklearn"] = _median_time(lambda: sk.fit(X[:N], y[:N]), reps_refit)
    except ImportError:
        out["sklearn"] = float("nan")
    return out




def bench_gain(N: int, rng, reps: int) -> dict:
    gp = ExactGP.fit(_kernel(), SN2, LO, HI, _draw(rng, N), 100.0 * rng.standard_normal(N),
                     **LAYOUTS["look-ahead"])
    Xs, ids = _lookahead_batch(rng)
    C = Xs.shape[0]
    gp.joint_information_gain(Xs, ids, 27)  # warm-up
    t_joint = _median_time(lambda: gp.joint_information_gain(Xs, ids, 27), reps)
    t_single = _median_time(lambda: gp.information_gain(Xs), reps)
    gp.factorize = False  # the plain path: two (C, N) @ (N, N) GEMMs
    t_plain = _median_time(lambda: gp.joint_information_gain(Xs, ids, 27), reps)
    Xr = _draw(rng, C)  # no product structure: 819 distinct continuous candidates
    Xr[:, 3:] = 2.0 * rng.random((C, 2)) - 1.0
    t_unstruct = _median_time(lambda: gp.joint_information_gain(Xr, ids, 27), reps)
    gflops = bench_dgemm(N, C, reps)
    bound = 4.0 * N * N * C / (gflops * 1e9)
    return {"N": N, "C": C, "joint": t_joint, "single": t_single, "plain": t_plain,
            "unstruct": t_unstruct, "gflops": gflops, "bound": bound}


def bench_volume(rng, n_train: int, n_mc: int, reps: int) -> dict:
    X = _draw(rng, n_train)
    gp = ExactGP.fit(_kernel(), SN2, LO, HI, X, np.zeros(n_train))
    t_cf = _median_time(gp.variance_volume, reps)
    vol = gp.variance_volume()
    box = box_measure(gp.kernel, LO, HI)

    def mc():
        P = LO + (HI - LO) * rng.random((n_mc, 5))
        return gp.predict(P)[1]

    t_mc = _median_time(mc, reps)
    var = mc()
    est = box * var.mean()
    se = box * var.std() / np.sqrt(n_mc)
    return {"n_train": n_train, "n_mc": n_mc, "closed": vol, "mc": est, "se": se,
            "t_closed": t_cf, "t_mc": t_mc}


def main(out_dir: pathlib.Path, quick: bool = False) -> str:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(12345)
    sizes = (500, 1000) if quick else (1000, 2000, 3000, 4000, 5000)
    reps = 3 if quick else 5
    with threadpool_limits(limits=1):  # one BLAS thread, as each sweep job runs
        steps = [bench_step(N, rng, reps, lay) for lay in LAYOUTS for N in sizes]
        gains = [bench_gain(N, rng, reps) for N in sizes]
        vol = bench_volume(rng, 300, 100_000, 3)
    lines = [
        "# GP core benchmark" + (" (quick)" if quick else ""),
        "",
        "Medians of one run, one BLAS thread. Step = `learn(x, y, v)`: add a point, move all",
        "targets, refresh alpha; timed over two whole flush cycles (amortised rank-m updates",
        "included; 'mean' is the amortised cost). Layouts: look-ahead = the full and greedy",
        "learners' GP (commands grouped, B kept, buffer folded every 32 adds); epsilon-greedy =",
        "no B (it never asks for a gain), folded every 128 adds.",
        "",
        "## Learning step",
        "",
        "| layout | N | step median (ms) | step mean (ms) | add + update_targets mean (ms) | "
        "Cholesky refit (ms) | refit / step | sklearn fit (ms) | sklearn / step |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in steps:
        lines.append(
            f"| {s['layout']} | {s['N']} | {1e3 * s['step_med']:.2f} | "
            f"{1e3 * s['step_mean']:.2f} | "
            f"{1e3 * s['add_upd_mean']:.2f} | {1e3 * s['refit']:.1f} | "
            f"{s['refit'] / s['step_mean']:.0f}x | {1e3 * s['sklearn']:.1f} | "
            f"{s['sklearn'] / s['step_mean']:.0f}x |")
    lines += [
        "",
        "## Information gain of one look-ahead decision (819 candidates, 27 sets, joint gain)",
        "",
        "Look-ahead batch = 91 states x 9 actions on the learners' GP layout (commands grouped:",
        "the products over the 91 states, factored.py); plain = the same batch through the two",
        "(C, N) @ (N, N) GEMMs; unstructured = 819 distinct continuous candidates (plain path,",
        "no structure).",
        "The bound is 4 N^2 C flops at the dgemm rate of the (C, N) @ (N, N) shape measured here.",
        "",
        "| N | C | look-ahead joint (ms) | look-ahead singles (ms) | plain joint (ms) | "
        "unstructured joint (ms) | dgemm GFLOP/s | bound 4N^2C (ms) | look-ahead / bound | "
        "plain / bound | unstructured / bound |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in gains:
        b = g["bound"]
        lines.append(
            f"| {g['N']} | {g['C']} | {1e3 * g['joint']:.1f} | {1e3 * g['single']:.1f} | "
            f"{1e3 * g['plain']:.1f} | {1e3 * g['unstruct']:.1f} | {g['gflops']:.1f} | "
            f"{1e3 * b:.1f} | {g['joint'] / b:.2f} | {g['plain'] / b:.2f} | "
            f"{g['unstruct'] / b:.2f} |")
    lines += [
        "",
        "## Variance volume: closed form (eq. 11) against Monte Carlo",
        "",
        "| N train | MC points | closed form | MC estimate | MC std error | error / SE | "
        "closed (ms) | MC (ms) |",
        "|---|---|---|---|---|---|---|---|",
        f"| {vol['n_train']} | {vol['n_mc']} | {vol['closed']:.6e} | {vol['mc']:.6e} | "
        f"{vol['se']:.2e} | {(vol['mc'] - vol['closed']) / vol['se']:+.2f} | "
        f"{1e3 * vol['t_closed']:.2f} | {1e3 * vol['t_mc']:.1f} |",
        "",
    ]
    return write_report(out_dir, "gp.md", lines)


if __name__ == "__main__":
    run_from_command_line(main)
