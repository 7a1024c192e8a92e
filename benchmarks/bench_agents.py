"""Agent benchmark: decision time of eGP-SARSA(lambda) with the full look-ahead.

Usage: ``python -m benchmarks.bench_agents [OUT_DIR] [--quick]``; writes ``OUT_DIR/agents.md``.
All timings are medians measured in this one run, with one BLAS thread; ratios compare numbers
from the same run only.

One decision of ``egp_full`` (default p = 2: 819 candidate state-actions in 27 sets) at
N = 1000 to 5000 training points (the protocol reaches about 4000-5000), split into
- simulation: the no-wind model steps of the tree (1 + 9 states) and the relative states,
- kernel: Qbar of the 9 actions from the shared state part of the kernel (one row per state),
- gains: the one batched joint-gain call of the GP (inside it, the tables k and W of the 91
  tree states against the N points are timed on their own for reference),
set against the BLAS bound ``4 N^2 C`` flops (C = 819) at the float64 dgemm rate of the same
shape, measured here. Also one whole learning step (``observe``: decision plus storing the point
and moving every target).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pathlib  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from benchmarks._common import dgemm_gflops as _dgemm_gflops  # noqa: E402
from benchmarks._common import fill_exact_gp, run_from_command_line, training_set, write_report  # noqa: E402
from benchmarks._common import median_time as _median_time  # noqa: E402
from soarbench.agents.rollout import full_tree, n_candidates  # noqa: E402
from soarbench.build import make_agent  # noqa: E402
from soarbench.env import SoaringEnv  # noqa: E402
from soarbench.gp.tables import k_and_w  # noqa: E402
from tests._compose import compose  # noqa: E402


def bench_decision(N: int, reps: int, rng) -> dict:
    env = SoaringEnv(max_steps=500)
    model = env.lookahead_model()
    cfg = compose("agent=egp_full", "seed=0")
    agent = make_agent(cfg, model)
    lo, hi = model.state_box()
    X, y = training_set(rng, lo, hi, N + reps)
    fill_exact_gp(agent, X[:N], y[:N], spare=reps + 1)  # the agent's layout: grouped commands
    starts = [env.reset(seed=0, options={"episode": k}) for k in range(1, reps + 2)]
    agent._decide(*starts[0])  # warm-up
    records = [agent._decide(obs, info)[2] for obs, info in starts[1:]]
    med = {k: float(np.median([r[k] for r in records]))
           for k in ("decision_ms", "sim_ms", "kernel_ms", "gain_ms")}
    # the state tables k and W of the 91 tree states against the N points (part of the gains)
    Xc, _, _ = full_tree(model, starts[1][1]["state"], agent.depth)
    states = np.unique(Xc[:, :3], axis=0)
    k_s = agent.gp.kernel.sub([0, 1, 2], 1.0)
    out = np.empty((states.shape[0], 2, agent.gp.n))
    lo3, hi3 = agent.gp.box_lo[:3], agent.gp.box_hi[:3]
    med["tables_ms"] = 1e3 * _median_time(
        lambda: k_and_w(k_s, states, agent.gp.X[:, :3], lo3, hi3, out), reps)
    # a whole learning step: begin at a start state, then observe the first transition
    step_ts = []
    for obs, info in starts[1:]:
        agent.begin_episode(obs, info)
        obs2, r, term, trunc, info2 = env.step(4)
        t = time.perf_counter()
        agent.observe(r, obs2, info2, False, False)
        step_ts.append(time.perf_counter() - t)
        env.reset(seed=0, options={"episode": 1})
    med["observe_ms"] = 1e3 * float(np.median(step_ts))
    C = n_candidates(agent.depth)
    gflops = _dgemm_gflops(N, C, reps)
    med |= {"N": N, "C": C, "gflops": gflops, "bound_ms": 1e3 * 4.0 * N * N * C / (gflops * 1e9)}
    return med


def main(out_dir: pathlib.Path, quick: bool = False) -> str:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2015)
    sizes = (500, 1000) if quick else (1000, 2000, 3000, 4000, 5000)
    reps = 3 if quick else 7
    with threadpool_limits(limits=1):  # one BLAS thread, as each sweep job runs
        rows = [bench_decision(N, reps, rng) for N in sizes]
    lines = [
        "# Agent benchmark" + (" (quick)" if quick else ""),
        "",
        f"Medians of {reps} decisions of `egp_full` (full look-ahead, p = 2, C = 819 candidates,",
        "joint gain per level), one BLAS thread. `bound` = 4 N^2 C flops at the dgemm rate",
        "measured in this run for the (C, N) x (N, N) shape. `state tables` are k and W of the",
        "91 tree states against the N points (part of `gains`). `observe` is a whole learning",
        "step (its decision included; the GP folds its buffer every 32 adds, see floors.md).",
        "",
        "| N | decision (ms) | simulation (ms) | kernel, Qbar (ms) | gains (ms) | state tables "
        "(ms) | dgemm GFLOP/s | bound (ms) | gains / bound | decision / bound | observe (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['N']} | {r['decision_ms']:.1f} | {r['sim_ms']:.2f} | {r['kernel_ms']:.2f} | "
            f"{r['gain_ms']:.1f} | {r['tables_ms']:.1f} | {r['gflops']:.1f} | "
            f"{r['bound_ms']:.1f} | {r['gain_ms'] / r['bound_ms']:.2f} | "
            f"{r['decision_ms'] / r['bound_ms']:.2f} | {r['observe_ms']:.1f} |")
    lines.append("")
    return write_report(out_dir, "agents.md", lines)


if __name__ == "__main__":
    run_from_command_line(main)
