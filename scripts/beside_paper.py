"""The protocol's headline numbers beside the paper's Tables 1-2, one row per agent, from the runs.

Usage: ``python scripts/beside_paper.py RUNS_DIR [MAX_SEED]``; prints a Markdown table (the one
at the top of docs/results/README.md) and, for each learner, its successes per trial.

Per agent, over its COMPLETED trials: terminations summed over trials and episodes (paper's
Table 2 in brackets), the mean final number of observations (Table 1), steps per episode (the
paper's from Table 1: observations / 50 episodes), and the mean specific energy gain per step of
episodes 41-50 (the tuning objective) with a 95 % Student-t interval over trials.
"""

from __future__ import annotations

import sys

import pandas as pd

from soarbench import store
from soarbench.report.stats import mean_t_interval
from soarbench.report.tables import load_reference, to_markdown

ORDER = ("egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy", "expert", "random")


def summary(runs_dir: str, max_seed: int | None = None
            ) -> tuple[pd.DataFrame, dict[str, list[int]]]:
    """The table and the successes per trial; only seeds up to ``max_seed`` when it is given
    (the protocol's 0-9 beside the 20-trial headline's runs in the same folder)."""
    eps = store.load_episodes(runs_dir)
    eps = eps[eps["status"] == store.COMPLETED]
    if max_seed is not None:
        eps = eps[eps["seed"] <= max_seed]
    t1, t2 = load_reference()  # indexed by agent
    rows, per_trial = [], {}
    for agent in [a for a in ORDER if a in set(eps["agent"])]:
        e = eps[eps["agent"] == agent]
        term = e["termination"].value_counts()
        last = e.loc[e.groupby("run_id")["episode"].idxmax()]
        late = e[e["episode"] >= 41].groupby("run_id")["mean_energy_gain_per_step"].mean()
        mean, lo, hi = (float(v[0]) for v in mean_t_interval(late.to_numpy()[:, None]))
        paper = agent in t2.index

        def cell(ours, key, table=t2, agent=agent, paper=paper):
            return f"{ours} ({table.loc[agent, key]:.0f})" if paper else f"{ours}"

        steps = f"{e['steps'].mean():.1f}"
        if paper:
            steps += f" ({t1.loc[agent, 'avg_observations'] / 50:.1f})"
        rows.append({
            "agent": agent, "trials": e["run_id"].nunique(),
            "successes": cell(int(term.get("success", 0)), "successes"),
            "crashes": cell(int(term.get("crash", 0)), "crashes"),
            "lateral": cell(int(term.get("lateral", 0)), "lateral_boundary"),
            "timeouts": int(term.get("timeout", 0)),
            "observations per trial": cell(f"{last['n_obs'].mean():.0f}", "avg_observations", t1),
            "steps per episode": steps,
            "energy gain per step, episodes 41-50": f"{mean:+.1f} [{lo:+.1f}, {hi:+.1f}]",
        })
        succ = e[e["termination"] == "success"].groupby("seed").size()
        per_trial[agent] = [int(succ.get(s, 0)) for s in sorted(e["seed"].unique())]
    return pd.DataFrame(rows), per_trial


def main(argv: list[str]) -> None:
    table, per_trial = summary(argv[0], int(argv[1]) if len(argv) > 1 else None)
    print(to_markdown(table))
    print()
    for agent, counts in per_trial.items():
        print(f"{agent}: successes per trial (seeds in order) {counts}")


if __name__ == "__main__":
    main(sys.argv[1:])
