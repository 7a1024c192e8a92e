"""Dose-response of the information term (docs/tuning/fair_test_plan.md, section 3): per trial,
the override rate (the share of decisions whose action is not Qbar's arg-max, ``action !=
greedy_action`` in the step log) against the trial's successes, with Spearman's rank correlation.

    python scripts/dose_response.py RUNS_DIR [RUNS_DIR ...] [--agent egp_full]
"""

from __future__ import annotations

import argparse

import pandas as pd
from scipy import stats

from soarbench.report.tables import to_markdown
from soarbench.store import load_episodes, load_steps


def per_trial(runs_dirs: list[str], agent: str) -> pd.DataFrame:
    """One row per COMPLETED trial: run_id, override_rate, successes."""
    rows = []
    for d in runs_dirs:
        s = load_steps(d, columns=["run_id", "action", "greedy_action"], agent=agent,
                       status="COMPLETED")
        e = load_episodes(d, agent=agent, status="COMPLETED")
        over = (s["action"] != s["greedy_action"]).groupby(s["run_id"]).mean()
        succ = (e["termination"] == "success").groupby(e["run_id"]).sum()
        rows.append(pd.DataFrame({"override_rate": over, "successes": succ}))
    return pd.concat(rows).dropna()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs_dirs", nargs="+")
    p.add_argument("--agent", default="egp_full")
    args = p.parse_args(argv)
    t = per_trial(args.runs_dirs, args.agent)
    rho, pval = stats.spearmanr(t["override_rate"], t["successes"])
    q = pd.qcut(t["override_rate"], 3, labels=["lowest third", "middle third", "highest third"])
    print(f"{len(t)} {args.agent} trials: Spearman rho (override rate, successes) = {rho:+.2f}, "
          f"p = {pval:.3g}\n")
    table = t.groupby(q, observed=True).agg(
        trials=("successes", "size"), override_rate=("override_rate", "mean"),
        successes_per_trial=("successes", "mean")).reset_index(names="override rate")
    print(to_markdown(table, digits=3))


if __name__ == "__main__":
    main()
