"""Floors benchmark: each hot path of the learners against its own floor, measured in one run.

Usage: ``python -m benchmarks.bench_floors [OUT_DIR] [--quick] [--sparse-only] [--sparse-sizes]``;
writes ``OUT_DIR/floors.md`` (``--sparse-only``: the two sparse_egp rows alone, no memory
section; ``--sparse-sizes``: those rows and the decision's parts at BV = 1000, 2000 and 3000, to
``OUT_DIR/floors_sparse_sizes.md``: how the ratios move as the products grow with BV^2 and the
rest with BV or not at all).
One BLAS thread, medians, every floor timed in the same run as what it bounds (ratios are the
numbers to read on a loaded machine; absolute times move with the load).

Rows, at N = 3000 and 5000 training points (quick: 500 and 1000):
- ``egp_full`` / ``igp_full`` decision (``agent._decide`` on a GP of N points, nothing left to
  fold): floor = its own BLAS-3 products, the GEMMs ``k_S(91 tree states, X_c) M[I_c, :]`` for
  M = K_y^-1 and B over the 9 command groups (of B only the columns of groups c' <= c, about
  half: factored.py), timed alone on the same GP.
- ``egp_greedy`` decision: floor = its products, of 10 states (levels 0 and 1) and of 9 states.
- learning step (``observe`` minus the decision inside it), the mean over whole fold cycles of
  the GP's buffer (the fold every 32 adds included): floor = reading and writing K_y^-1 and B
  once, the time of copying 2 N^2 doubles (a copy reads and writes, timed here on an array of
  that size).
- ``sparse_egp`` at its budget (BV = 1000 points): decision against its products; an admission
  that deletes (add, fold, deletion, target move) against reading and writing K_y^-1, B and the
  noise-free inverse Q once for the admission and once for the deletion (6 BV^2 doubles copied);
  and the decision's parts timed alone (simulation, state tables, pair terms, the rest), each
  against the products, and the pair terms' flops at the products' flop rate (their least
  time) added to the products, simulation and tables: the algorithm's own floor.
Beside each: the naive bound 4 N^2 C flops (C = 819 candidates) at the dgemm rate of the
(C, N) x (N, N) shape, measured here, and ``/ bound``.

Memory (N = 5000 for egp_full): the peak resident memory during a decision and a learning step
(Linux: the peak counter reset after the GP is built), the GP's own arrays, and the checkpoint of
each learner (``agent.state_dict`` and the store's ``save_checkpoint``: its size and write time).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gc  # noqa: E402
import pathlib  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from benchmarks._common import dgemm_gflops as _dgemm_gflops  # noqa: E402
from benchmarks._common import fill_exact_gp, run_from_command_line, training_set, write_report  # noqa: E402
from soarbench import store as st  # noqa: E402
from soarbench.agents.rollout import full_tree, n_candidates  # noqa: E402
from soarbench.agents.sarsa import LOOKAHEAD_FOLD_EVERY  # noqa: E402
from soarbench.build import make_env_and_agent  # noqa: E402
from soarbench.gp import factored  # noqa: E402
from soarbench.gp.tables import k_and_w  # noqa: E402
from tests._compose import compose  # noqa: E402


def _agent(name: str):
    env, agent = make_env_and_agent(compose(f"agent={name}", "seed=0"))
    return env.unwrapped, agent


def _starts(env, k: int):
    return [env.reset(seed=0, options={"episode": e}) for e in range(1, k + 1)]


def products_fn(gp, n_states: int):
    """The decision's BLAS-3 products for ``n_states`` distinct states as a function: the GEMMs
    of factored._Batch on the GP's own grouped (folded) K_y^-1 and B (of B the columns of the
    groups up to the row group only: factored.py, "Symmetry"), nothing else."""
    gp = getattr(gp, "gp", gp)  # the exact GP inside a sparse one
    gp._ensure_information()
    _, bounds, _, Ki, B, _ = gp._slot_view()  # the folded K_y^-1 and B, as a decision uses
    n = Ki.shape[0]
    KS = np.random.default_rng(3).random((n_states, n))
    P = np.empty((2, n_states, len(bounds) - 1, n))

    def run():
        for c in range(len(bounds) - 1):
            a, b = bounds[c], bounds[c + 1]
            np.matmul(KS[:, a:b], Ki[a:b], out=P[0, :, c, :])
            np.matmul(KS[:, a:b], B[a:b, :b], out=P[1, :, c, :b])  # B: groups c' <= c only

    run()
    return run


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def paired(floor_fn, measured_fn, reps: int) -> tuple[float, float, float, tuple[float, float]]:
    """(floor, measured, ratio, (q25, q75)): medians over ``reps`` pairs of one floor and one
    measured call each, the ratio taken pair by pair (robust to a load that changes during the
    run), and the quartiles of the per-pair ratios (how far one run's ratio can be trusted: on
    a shared virtual machine they spread by a tenth or more)."""
    pairs = [(_timed(floor_fn), measured_fn()) for _ in range(reps)]
    f, m = np.array(pairs).T
    q25, q75 = np.percentile(m / f, [25, 75])
    return float(np.median(f)), float(np.median(m)), float(np.median(m / f)), (q25, q75)


def decisions(agent, starts):
    """A function giving one decision time (s), cycling over the start states."""
    agent._decide(*starts[0])  # warm-up
    it = iter(range(10**9))

    def one() -> float:
        obs, info = starts[1 + next(it) % (len(starts) - 1)]
        return agent._decide(obs, info)[2]["decision_ms"] / 1e3

    return one


def learning_time(agent, rng, cycles: int = 2) -> float:
    """Mean time (s) of the learning step (``observe`` minus its decision: store the point,
    move every target, decay the trace) over whole fold cycles of the GP's buffer, so the
    fold every ``flush_every`` adds is included (amortised)."""
    gp = getattr(agent.gp, "gp", agent.gp)
    lo, hi = agent.model.state_box()
    steps = cycles * gp.flush_every
    X, _ = training_set(rng, lo, hi, steps)
    t0 = time.perf_counter()
    for x in X:
        agent._store_and_update(x, 0.0, 1.0)
        agent.trace *= agent.gamma * agent.lam
    return (time.perf_counter() - t0) / steps


def exact_rows(N: int, reps: int, rng) -> list[dict]:
    """Decision and learning rows of the exact-GP learners at N points."""
    C = n_candidates(2)
    gflops = _dgemm_gflops(N, C, reps)
    bound = 4.0 * N * N * C / (gflops * 1e9)
    rows = []
    env, agent = _agent("egp_full")
    lo, hi = agent.model.state_box()
    X, y = training_set(rng, lo, hi, N)
    fill_exact_gp(agent, X, y, spare=4 * LOOKAHEAD_FOLD_EVERY)
    starts = _starts(env, reps + 1)
    prods = products_fn(agent.gp, 91)
    for name in ("egp_full", "igp_full"):
        _, other = _agent(name)
        other.gp, other.trace = agent.gp, agent.trace
        f, m, r, sp = paired(prods, decisions(other, starts), reps)
        rows.append({"what": f"{name} decision", "N": N, "floor": "own products (91 states)",
                     "floor_s": f, "time_s": m, "ratio": r, "spread": sp, "bound_s": bound})
    _, greedy = _agent("egp_greedy")
    greedy.gp, greedy.trace = agent.gp, agent.trace
    p10, p9 = products_fn(agent.gp, 10), products_fn(agent.gp, 9)
    f, m, r, sp = paired(lambda: (p10(), p9()), decisions(greedy, starts), reps)
    rows.append({"what": "egp_greedy decision", "N": N, "floor": "own products (10 + 9 states)",
                 "floor_s": f, "time_s": m, "ratio": r, "spread": sp, "bound_s": bound})
    src = np.random.default_rng(1).random(2 * N * N)  # K_y^-1 and B: 2 N^2 doubles
    dst = src.copy()  # touched: no page faults inside the timing
    f, m, r, sp = paired(lambda: np.copyto(dst, src), lambda: learning_time(agent, rng, 1),
                     max(3, reps // 2))
    rows.append({"what": "learning step (observe - decision), amortised", "N": N,
                 "floor": "copy K_y^-1 and B once", "floor_s": f, "time_s": m, "ratio": r,
                 "spread": sp, "bound_s": bound})
    return rows


def sparse_rows(budget: int, reps: int, rng) -> list[dict]:
    """Decision and basis-vector update rows of sparse_egp with a full basis-vector set."""
    env, agent = _agent("sparse_egp")
    gp = agent.gp
    # random points cover the box at about 650 basis vectors under the agent's novelty threshold
    # (sigma_n^2); a lower threshold fills the set to its budget (costs do not depend on it)
    gp.beta_tol = 1e-6 * gp.kernel.signal_var
    gp.budget = budget
    lo, hi = agent.model.state_box()
    X, y = training_set(rng, lo, hi, budget)
    for x, t in zip(X, y, strict=True):
        gp.add(x, t)
    agent.trace = np.zeros(gp.n)
    N = gp.n
    starts = _starts(env, reps + 1)
    C = n_candidates(2)
    gflops = _dgemm_gflops(N, C, reps)
    bound = 4.0 * N * N * C / (gflops * 1e9)
    # three times the pairs: a decision is ~20 ms, and its ratio the one furthest from 1
    f, m, r, sp = paired(products_fn(gp, 91), decisions(agent, starts), 3 * reps)
    rows = [{"what": "sparse_egp decision", "N": N, "floor": "own products (91 states)",
             "floor_s": f, "time_s": m, "ratio": r, "spread": sp, "bound_s": bound,
             "parts": sparse_decision_parts(agent, starts, 3 * reps)}]
    src = np.random.default_rng(1).random(3 * N * N)  # K_y^-1, B and Q: 3 N^2 doubles
    dst = src.copy()
    X, y = training_set(rng, lo, hi, 24 * reps)
    pool = iter(zip(X, y, strict=True))

    def admission() -> float:  # an admission that deletes (the set is full)
        for x, t in pool:
            t0 = time.perf_counter()
            admitted, removed = gp.learn(x, t, np.ones(gp.n + 1))  # as sparse_egp learns
            if admitted and removed is not None:
                return time.perf_counter() - t0
        return float("nan")

    f, m, r, sp = paired(lambda: (np.copyto(dst, src), np.copyto(dst, src)), admission, 3 * reps)
    rows.append({"what": "sparse_egp admission with deletion", "N": N,
                 "floor": "copy K_y^-1, B, Q twice", "floor_s": f, "time_s": m, "ratio": r,
                 "spread": sp, "bound_s": bound})
    return rows


def sparse_decision_parts(agent, starts, reps: int) -> list[dict]:
    """The sparse_egp decision's parts beyond its products, each timed alone on the same GP
    and the same tree (medians over ``reps`` rounds of all of them, the decision included):
    what a decision must do besides its GEMMs, at the GP size where the products are small."""
    gp = getattr(agent.gp, "gp", agent.gp)
    obs, info = starts[1]
    state = np.asarray(info["state"], dtype=float)
    X, set_ids, _ = full_tree(agent.model, state, agent.depth)
    view = gp._factored_view(X)
    ws = factored.Workspace()  # the parts' own buffers (warm after the first round)
    fb = factored._Batch(gp.kernel, gp.box_lo, gp.box_hi, X, view, ws)
    layout = factored._SetLayout(set_ids, int(set_ids.max()) + 1, fb.s_inv, fb.a_inv, fb.u,
                                 fb.a_uq.shape[0])
    sd, Xt = list(view[0]), view[2]
    tables_out = np.empty((fb.u, 2, fb.n))
    parts = {
        "decision": lambda: agent._decide(obs, info),
        "its products (the floor)": products_fn(gp, fb.u),
        "look-ahead simulation (1 + 9 + 81 states, RK4)": lambda: full_tree(
            agent.model, state, agent.depth),
        f"state tables k, W ({fb.u} states x N)": lambda: k_and_w(
            fb.k_s, fb.s_uq, Xt[:, sd], fb.lo_s, fb.hi_s, tables_out),
        "pair terms (tables x products inside each set)": lambda: [
            fb.pair_terms(sigma) for _, sigma in layout.sigmas],
    }
    times: dict[str, list[float]] = {name: [] for name in parts}
    for _ in range(reps + 1):  # the first round warms every part up, not counted
        for name, fn in parts.items():
            times[name].append(_timed(fn))
    med = {name: float(np.median(t[1:])) for name, t in times.items()}
    floor = med["its products (the floor)"]
    rows = [{"part": name, "s": t, "of_floor": t / floor, "of_decision": t / med["decision"]}
            for name, t in med.items()]
    named = sum(med[name] for name in list(parts)[1:])
    rows.append({"part": "the rest (action-table contractions, set systems and solves, Qbar, "
                         "index work)", "s": med["decision"] - named,
                 "of_floor": (med["decision"] - named) / floor,
                 "of_decision": (med["decision"] - named) / med["decision"]})
    # the products, the simulation, the tables and the pair terms: what this algorithm must
    # do with these kernels, the rest set to zero (a decision's lower bound without new ones)
    rows.append({"part": "products + simulation + tables + pair terms (the rest at zero)",
                 "s": named, "of_floor": named / floor, "of_decision": named / med["decision"]})
    # the pair terms' flops at the products' own flop rate: the least time their GEMMs could
    # take (they are smaller GEMMs than the products'), so the sum below is this algorithm's
    # floor with every other part as timed and nothing else
    pair_floor = med["its products (the floor)"] * pair_flops(fb, layout) / product_flops(fb)
    least = named - med["pair terms (tables x products inside each set)"] + pair_floor
    rows.append({"part": "pair terms at the products' flop rate", "s": pair_floor,
                 "of_floor": pair_floor / floor, "of_decision": pair_floor / med["decision"]})
    rows.append({"part": "products + simulation + tables + pair terms at that rate (the rest "
                         "at zero)", "s": least, "of_floor": least / floor,
                 "of_decision": least / med["decision"]})
    return rows


def _group_sizes(fb) -> np.ndarray:
    return np.diff(np.asarray(fb.bounds))


def product_flops(fb) -> float:
    """Flops of the decision's products (``products_fn``): per group c of n_c points, u n_c n
    multiply-adds with K_y^-1 and u n_c b_c with B's first b_c columns."""
    ends = np.asarray(fb.bounds)[1:]  # the folded points: the products' width n0 = ends[-1]
    return float(sum(2.0 * fb.u * nc * (ends[-1] + b)
                     for nc, b in zip(_group_sizes(fb), ends, strict=True)))


def pair_flops(fb, layout) -> float:
    """Flops of ``_Batch.pair_terms`` over the layout's state lists: per list of ut states
    and group c, (2 ut) x n_c x (g ut) multiply-adds for the K_y^-1 terms and ut x n_c x
    (g ut) for B's."""
    n0 = float(_group_sizes(fb).sum())
    return float(sum(2.0 * sigma.shape[0] * 3 * ut * fb.g * ut * n0
                     for ut, sigma in layout.sigmas))


def _peak_reset() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets the peak resident set size (VmHWM) of this process
        return True
    except OSError:
        return False


def _status_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0
    return float("nan")


def checkpoint_cost(agent) -> tuple[float, float]:
    """(size MB, seconds) of agent.state_dict plus the store's save_checkpoint."""
    with tempfile.TemporaryDirectory() as tmp:
        store = st.RunStore(tmp)
        t0 = time.perf_counter()
        arrays, meta = agent.state_dict()
        store.save_checkpoint(arrays, meta, {"episodes_done": 1})
        dt = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in (pathlib.Path(tmp) / st.CHECKPOINT).iterdir())
    return size / 1e6, dt


def memory_rows(N: int, budget: int, rng) -> list[dict]:
    """Peak resident memory of an egp_full decision + learning step, and checkpoint costs."""
    rows = []
    env, agent = _agent("egp_full")
    lo, hi = agent.model.state_box()
    X, y = training_set(rng, lo, hi, N)
    fill_exact_gp(agent, X, y)
    starts = _starts(env, 3)
    agent._decide(*starts[0])  # warm-up: compiled code, workspace buffers
    gc.collect()
    gp = agent.gp
    own = (gp._Ki.nbytes + gp._B.nbytes) / 1e6
    rss0 = _status_mb("VmRSS")
    if _peak_reset():
        agent._decide(*starts[1])
        learning_time(agent, rng, cycles=1)  # a whole fold cycle: its fold included
        peak = _status_mb("VmHWM")
    else:
        peak = float("nan")
    size, dt = checkpoint_cost(agent)
    rows.append({"agent": "egp_full", "N": gp.n, "rss_mb": rss0, "peak_mb": peak,
                 "gp_mb": own, "ckpt_mb": size, "ckpt_s": dt})
    del agent, gp
    gc.collect()
    env, eps = _agent("epsilon_greedy")
    fill_exact_gp(eps, X, y)  # its own layout: no grouping, no B
    size, dt = checkpoint_cost(eps)
    rows.append({"agent": "epsilon_greedy", "N": eps.gp.n, "rss_mb": float("nan"),
                 "peak_mb": float("nan"), "gp_mb": eps.gp._Ki.nbytes / 1e6, "ckpt_mb": size,
                 "ckpt_s": dt})
    return rows


SPARSE_SIZES = (1000, 2000, 3000)  # --sparse-sizes: basis-vector budgets (the protocol's: 1000)


def main(out_dir: pathlib.Path, quick: bool = False, sparse_only: bool = False,
         sparse_sizes: bool = False) -> str:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2015)
    sizes = (500, 1000) if quick else (3000, 5000)
    budget = 300 if quick else 1000
    budgets = tuple(b // 4 for b in SPARSE_SIZES) if quick else SPARSE_SIZES
    sparse_only = sparse_only or sparse_sizes
    reps = 3 if quick else 7
    with threadpool_limits(limits=1):  # one BLAS thread, as each sweep job runs
        rows = [] if sparse_only else [r for N in sizes for r in exact_rows(N, reps, rng)]
        for b in (budgets if sparse_sizes else (budget,)):
            rows += sparse_rows(b, reps, rng)
        mem = [] if sparse_only else memory_rows(sizes[-1], budget, rng)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        "# Floors benchmark" + (" (quick)" if quick else "") + (
            " (sparse_egp at several budgets)" if sparse_sizes
            else " (sparse_egp rows only)" if sparse_only else ""),
        "",
        f"Medians of {reps} pairs (one floor call, one measured call; the sparse_egp rows "
        f"{3 * reps}), one BLAS thread; `measured / floor` is the median of the",
        f"per-pair ratios (load average {load:.1f} at the end of the run, on "
        f"{os.cpu_count()} cores).",
        "Floors: a decision's own BLAS-3 products (the per-state GEMMs with K_y^-1 and B on the",
        "grouped layout, timed alone); an update's memory traffic (reading and writing each",
        "matrix it must update once, timed as a copy of that many doubles). `bound` is the naive",
        "4 N^2 C flops (C = 819) at the dgemm rate of the (C, N) x (N, N) shape measured here.",
        "",
        "| what | N | floor | floor (ms) | measured (ms) | measured / floor | middle half of the "
        "per-pair ratios | bound 4N^2C (ms) | measured / bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['what']} | {r['N']} | {r['floor']} | {1e3 * r['floor_s']:.1f} | "
            f"{1e3 * r['time_s']:.1f} | {r['ratio']:.2f} | "
            f"{r['spread'][0]:.2f}-{r['spread'][1]:.2f} | "
            f"{1e3 * r['bound_s']:.1f} | {r['time_s'] / r['bound_s']:.2f} |")
    for r in (r for r in rows if "parts" in r):
        lines += [
            "",
            "## The sparse_egp decision, part by part" + (
                f" (BV = {r['N']})" if sparse_sizes else ""),
            "",
            f"Each part timed alone on the same GP and tree (medians of {3 * reps} rounds, the "
            "decision in each round). The products, the",
            "simulation of the look-ahead tree, the state tables and the pair terms are work "
            "every decision must do (below the",
            "rest: their sum, the decision's time if all the rest took none; then the pair "
            "terms' flops at the products' own",
            "flop rate, the least time their smaller GEMMs could take, and the sum with them: "
            "this algorithm's floor with",
            "the simulation and tables as timed); `x floor` is a part's time over the products'.",
            "",
            "| part | ms | x floor | share of the decision |",
            "|---|---|---|---|",
        ]
        for p in r["parts"]:
            lines.append(f"| {p['part']} | {1e3 * p['s']:.2f} | {p['of_floor']:.2f} | "
                         f"{100 * p['of_decision']:.0f} % |")
    if not mem:  # --sparse-only
        lines.append("")
        return write_report(out_dir, "floors_sparse_sizes.md" if sparse_sizes else "floors.md",
                            lines)
    lines += [
        "",
        "## Memory and checkpoints",
        "",
        "`resident` after the GP is built; `peak` the highest resident memory during one decision",
        "and one learning step (the peak counter reset before them); `GP arrays` K_y^-1 and B at",
        "their allocated capacity (untouched capacity is not resident); the checkpoint is",
        "`agent.state_dict()` written by the store's `save_checkpoint`, as after every episode.",
        "",
        "| agent | N | resident (MB) | peak, decision + learning (MB) | GP arrays (MB) | "
        "checkpoint (MB) | checkpoint write (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in mem:
        lines.append(
            f"| {m['agent']} | {m['N']} | {m['rss_mb']:.0f} | {m['peak_mb']:.0f} | "
            f"{m['gp_mb']:.0f} | {m['ckpt_mb']:.0f} | {m['ckpt_s']:.2f} |")
    lines.append("")
    return write_report(out_dir, "floors.md", lines)


if __name__ == "__main__":
    run_from_command_line(main, flags=("--sparse-only", "--sparse-sizes"))
