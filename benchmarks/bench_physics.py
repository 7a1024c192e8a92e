"""Physics benchmark: one batched glider step against a Python loop over the same states.

Usage: ``python -m benchmarks.bench_physics [OUT_DIR] [--quick]``; writes ``OUT_DIR/physics.md``.

One RL step (1 s, 20 RK4 substeps, the toroidal thermal's wind and Jacobian at every stage) of
N = 1,000 glider states with random actions, taken (a) as one batched call and (b) as N calls of one
state each. Both give the same bytes (checked here too). Reported: medians over repeats measured in
this one run, the speed-up ratio (target >= 30x) and glider-steps per second of each. Also the
no-wind look-ahead model on the 819 states of one default look-ahead decision.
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

    look = GliderModel(Airframe(), EnvParams(), wind=None)
    tree = _states(rng, 819)
    tree_actions = rng.integers(0, 9, 819)
    t_look = _median_s(lambda: look.step(tree, tree_actions), repeats_batch)

    result = {
        "n_states": n,
        "batched_s": t_batch,
        "looped_s": t_loop,
        "ratio": t_loop / t_batch,
        "batched_steps_per_s": n / t_batch,
        "looped_steps_per_s": n / t_loop,
        "lookahead_819_ms": 1e3 * t_look,
        "identical": float(same),
    }
    lines = [
        "# Physics benchmark",
        "",
        f"One RL step (1 s, 20 RK4 substeps, toroidal thermal) of N = {n} glider states;",
        f"medians over {repeats_batch} (batched) and {repeats_loop} (looped) repeats in one run.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| batched step of N states | {1e3 * t_batch:.1f} ms |",
        f"| Python loop over the N states | {1e3 * t_loop:.1f} ms |",
        f"| speed-up (target >= 30x) | {t_loop / t_batch:.0f}x |",
        f"| glider-steps per second, batched | {n / t_batch:,.0f} |",
        f"| glider-steps per second, looped | {n / t_loop:,.0f} |",
        f"| no-wind look-ahead step of 819 states | {1e3 * t_look:.1f} ms |",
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
