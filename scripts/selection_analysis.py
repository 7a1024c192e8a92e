"""Why the information term steers egp_full: Qhat and w * Ihat of the 9 actions at flown states.

Usage: ``python scripts/selection_analysis.py RUNS_DIR [AGENT] [--episodes 41..50]``.

For every trial of AGENT (default egp_full) under RUNS_DIR, the final agent (its last checkpoint)
evaluates, at each state the trial flew in the chosen episodes, the 9 actions' Qbar and total
information values (the agent's own ``evaluate``, no decision taken). It prints, pooled over the
trials: the spread (max - min over the actions) of Qhat = Qbar / max|Qbar| and of w * Ihat, how
often the arg-max of J = Qhat + w * Ihat is that of Qhat alone and that of Ihat alone, and which
actions maximise Ihat. The final GP is used for states of earlier episodes: the numbers describe
the learned agent, not each past decision exactly.
"""

from __future__ import annotations

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # beside a running sweep, threaded BLAS only contends

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from soarbench import store  # noqa: E402
from soarbench.agents.selection import normalise  # noqa: E402
from soarbench.build import load_agent, make_env  # noqa: E402
from soarbench.runner import STATE_COLUMNS  # noqa: E402

CORNER_ACTIONS = (0, 2, 6, 8)  # full roll and full pitch command together


def analyse(runs_dir: str, agent_name: str, first: int, last: int) -> pd.DataFrame:
    runs = store.load_runs(runs_dir, agent=agent_name)
    runs = runs[runs["status"] == store.COMPLETED]
    rows = []
    for run in runs.itertuples():
        agent = load_agent(run.path)
        env = make_env(store.load_config(run.path)).unwrapped
        steps = store.load_steps(runs_dir, run_id=run.run_id)
        steps = steps[(steps["episode"] >= first) & (steps["episode"] <= last)
                      & (steps["termination"] == "")]
        for state in steps[list(STATE_COLUMNS)].to_numpy(dtype=float):
            q, info_values, weight, _ = agent.evaluate(*env.observe_state(state))
            qh, ih = normalise(q), normalise(info_values)
            j = qh + weight * ih
            rows.append({"seed": run.seed, "q_spread": np.ptp(qh), "wi_spread": np.ptp(weight * ih),
                         "omega": weight, "argmax_j": int(j.argmax()), "argmax_q": int(qh.argmax()),
                         "argmax_i": int(ih.argmax())})
    return pd.DataFrame(rows)


def main(argv: list[str]) -> None:
    args = [a for a in argv if not a.startswith("--")]
    runs_dir, agent_name = args[0], (args[1] if len(args) > 1 else "egp_full")
    first, last = 41, 50
    for a in argv:
        if a.startswith("--episodes="):
            first, last = (int(v) for v in a.split("=", 1)[1].split(".."))
    df = analyse(runs_dir, agent_name, first, last)
    print(f"{agent_name}: {len(df)} states of episodes {first}-{last}, {df.seed.nunique()} trials")
    print(df[["q_spread", "wi_spread", "omega"]].describe(percentiles=[0.5]).round(3).to_string())
    print(f"arg-max J = arg-max Qhat: {np.mean(df.argmax_j == df.argmax_q):.3f}; "
          f"= arg-max Ihat: {np.mean(df.argmax_j == df.argmax_i):.3f}")
    for col, what in (("argmax_q", "Qhat"), ("argmax_i", "Ihat"), ("argmax_j", "J")):
        corners = df[col].isin(CORNER_ACTIONS).mean()
        share = df[col].value_counts(normalize=True).sort_index().round(3).to_dict()
        print(f"arg-max {what}: a corner action {corners:.3f}; by action {share}")


if __name__ == "__main__":
    main(sys.argv[1:])
