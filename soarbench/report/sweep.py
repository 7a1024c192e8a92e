"""A hyperparameter sweep's table: the objective of each swept setting, over trials and agents.

The tuning protocol of the reproduction (docs/design.md section 9): the objective of one run is
its mean specific energy gain per step over a window of late episodes (41-50 of 50); a setting's
objective is the mean over its runs (agents x tuning seeds), and settings are ranked by it.
"""

from __future__ import annotations

import pandas as pd

from soarbench.report.data import ReportError
from soarbench.store import chosen_copies, damaged_runs, load_episodes, load_runs


def run_objectives(episodes: pd.DataFrame, first: int, last: int) -> pd.Series:
    """Mean energy gain per step over episodes first..last of each run (run_id -> value).

    ``episodes``: the episode table (columns run_id, episode, mean_energy_gain_per_step). A run
    that has not reached ``last`` has no objective.
    """
    reached = episodes.groupby("run_id")["episode"].max() >= last
    window = episodes[episodes["episode"].between(first, last)
                      & episodes["run_id"].map(reached)]
    return window.groupby("run_id")["mean_energy_gain_per_step"].mean()


def sweep_table(runs_dir: str, keys: list[str], first: int = 41, last: int = 50) -> pd.DataFrame:
    """One row per setting of ``keys`` (dotted config names): objective overall and per agent,
    runs counted, successes and mean steps per episode over all episodes, best first.

    A damaged run (the store's checked loader) stops it with a ReportError: the table would
    leave it out, or count the rows of another run, without a word."""
    damaged = damaged_runs(runs_dir)
    if damaged:
        raise ReportError(f"{len(damaged)} damaged run(s) under {runs_dir}: "
                          + "; ".join(damaged.values())
                          + " (soarbench verify lists them; the table is not made without them)")
    runs = chosen_copies(load_runs(runs_dir, status="COMPLETED"))  # a run in two folders: once
    missing = [k for k in keys if k not in runs.columns]
    if missing:
        raise KeyError(f"not config columns of these runs: {', '.join(missing)}")
    eps = load_episodes(runs_dir, status="COMPLETED")
    runs = runs.set_index("run_id")
    runs["objective"] = run_objectives(eps, first, last)
    runs = runs.dropna(subset=["objective"])
    eps = eps[eps["run_id"].isin(runs.index)]
    per_run = eps.groupby("run_id").agg(
        successes=("termination", lambda t: int((t == "success").sum())),
        steps_per_episode=("steps", "mean"))
    runs = runs.join(per_run)
    # a null value is a setting too (agent.beta_tol's default, sigma_n^2): groupby and
    # pivot_table would drop its runs from the table without a word
    by = runs.groupby(keys, dropna=False)
    table = by.agg(objective=("objective", "mean"), runs=("objective", "size"),
                   successes=("successes", "sum"), steps_per_episode=("steps_per_episode", "mean"))
    if "agent" not in keys:  # by agent, its rows are the per-agent objectives already
        per_agent = runs.groupby([*keys, "agent"], dropna=False)["objective"].mean()
        per_agent = per_agent.unstack("agent")
        per_agent.columns = [f"objective_{a}" for a in per_agent.columns]
        table = table.join(per_agent)
    return table.sort_values("objective", ascending=False).reset_index()
