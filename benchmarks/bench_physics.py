"""Physics benchmark: the compiled glider step, one state (the env) and batched (the look-ahead).

Usage: ``python -m benchmarks.bench_physics [OUT_DIR] [--quick]``; writes ``OUT_DIR/physics.md``.

One RL step (1 s, 20 RK4 substeps, the toroidal thermal's wind and Jacobian at every stage):
(a) of one state, the env's call, once per RL step of every agent; (b) of the 1 + 9 + 81 no-wind
states of one default look-ahead tree (the two model calls of ``rollout.full_tree``); (c) of
N = 1,000 states with random actions as one batched call and as N calls of one state each (the
same bytes, checked here; the loop's extra cost is the per-call Python overhead only). Reported:
medians over repeats measured in this one run.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pathlib  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks._common import median_time as _median_s  # noqa: E402
from soarbench.env import EnvParams  # noqa: E402
from soarbench.physics.glider import Airframe, GliderModel  # noqa: E402
from soarbench.physics.thermal import ToroidalThermal  # noqa: E402


def _states(rng: np.random.Generator, n: int) -> np.ndarray:
    deg = np.pi / 180.0
    return np.c_[
        rng.uniform(20, 280, (n, 2)),
        rng.uniform(50, 250, n),
        rng.uniform(10, 20, n),
        rng.uniform(-45, 45, n) * deg,
        rng.uniform(-20, 20, n) * deg,
        rng.uniform(0, 2 * np.pi, n),
    ]




def main(out_dir: pathlib.Path, quick: bool = False) -> dict[str, float]:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = 200 if quick else 1000
    repeats_loop = 3 if quick else 5
    repeats_batch = 5 if quick else 15
    rng = np.random.default_rng(0)
    model = GliderModel(Airframe(), EnvParams(), wind=ToroidalThermal())
    states = _states(rng, n)
    actions = rng.integers(0, 9, n)

    def batched():
        return model.step(states, actions)

    def looped():
        return np.concatenate([model.step(states[i : i + 1], actions[i : i + 1]) for i in range(n)])

    same = batched().tobytes() == looped().tobytes()
    t_batch = _median_s(batched, repeats_batch)
    t_loop = _median_s(looped, repeats_loop)

    t_one = _median_s(lambda: model.step(states[:1], actions[:1]), 20 * repeats_batch)

    look = GliderModel(Airframe(), EnvParams(), wind=None)
    root = _states(rng, 1)

    def tree():  # rollout.full_tree's two model calls: 1 state x 9 actions, then 9 x 9
        level1 = look.step(np.repeat(root, 9, axis=0), np.arange(9))
        return look.step(np.repeat(level1, 9, axis=0), np.tile(np.arange(9), 9))

    t_tree = _median_s(tree, repeats_batch)

    result = {
        "n_states": n,
        "batched_s": t_batch,
        "looped_s": t_loop,
        "ratio": t_loop / t_batch,
        "batched_steps_per_s": n / t_batch,
        "looped_steps_per_s": n / t_loop,
        "one_state_ms": 1e3 * t_one,
        "tree_ms": 1e3 * t_tree,
        "identical": float(same),
    }
    lines = [
        "# Physics benchmark",
        "",
        f"One RL step (1 s, 20 RK4 substeps, toroidal thermal) of N = {n} glider states;",
        f"medians over {repeats_batch} (batched) and {repeats_loop} (looped) repeats in one run;",
        "the equations are compiled (numba), one state at a time.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| one state, with wind (the env's step) | {1e3 * t_one:.3f} ms |",
        f"| one look-ahead tree: 9 + 81 no-wind state steps | {1e3 * t_tree:.2f} ms |",
        f"| batched step of N states | {1e3 * t_batch:.1f} ms |",
        f"| per state-step, batched | {1e6 * t_batch / n:.1f} us |",
        f"| Python loop over the N states, one call each | {1e3 * t_loop:.1f} ms |",
        f"| loop / batched (per-call overhead) | {t_loop / t_batch:.1f}x |",
        f"| batched and looped results identical | {same} |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    (out_dir / "physics.md").write_text(text)
    return result


if __name__ == "__main__":
    argv = sys.argv[1:]
    args = [a for a in argv if not a.startswith("--")]
    main(pathlib.Path(args[0] if args else "bench_results"), quick="--quick" in argv)
