"""The paper's claims (section 8), checked against a reproduction's aggregated tables.

Each check is a small pure function of the report's tables; :func:`check_claims` runs them all and
returns one row per claim: the claim, whether it holds ("yes", "no", or "n/a" when an agent it
names is missing), and the numbers it was decided on.

Inputs (as built by :mod:`soarbench.report.tables`, Student-t curves: the paper's statistic):
- ``t1``: Table 1 rows, columns ``agent``, ``role``, ``n_obs_mean``.
- ``t2``: Table 2 rows, columns ``agent``, ``role``, ``success``, ``crash`` (totals over the
  trials) and optionally ``trials``.
- ``reward``, ``energy``: curve tables, one row per (agent, episode), columns ``agent``,
  ``role``, ``episode``, ``centre``, ``ci_lo``, ``ci_hi`` and optionally ``n_trials``.

- ``trials`` (optional): :func:`per_trial` of the episode tables, for the paired headline rows.

The report's tables carry an ``algorithm`` column (the group's display label); the claims are keyed
by it, so one agent run under two configurations (two groups, labelled ``egp_full [hash]``) is
never pooled, and a claim naming such an agent is "n/a" with the labels in its evidence. A claim
whose numbers are undefined (NaN: a single trial's interval, a NaN in the logs) is "n/a" too,
never "no".

Interval widths are compared episode by episode (the width ``ci_hi - ci_lo`` across trials at each
episode); "larger" means a larger mean width over the episodes, and "significantly smaller" a
one-sided Wilcoxon signed-rank test on the paired per-episode widths at the 5 % level.

Agents with different numbers of trials (a report over the protocol's 10 and the headline's 20)
are compared per trial: Table 2's totals are divided by each agent's trials, and a Student-t
interval's width, ``2 t(n - 1) s / sqrt(n)``, is rescaled to the smallest trial count n_ref of
the agents compared, ``w t(n_ref - 1) / t(n - 1) sqrt(n / n_ref)`` (the width the same spread s
would give on n_ref trials). With equal counts nothing is rescaled; the evidence says when it is.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from soarbench.report.stats import CONFIDENCE as CURVE_CONFIDENCE  # the curves' interval level

SIGNIFICANCE = 0.05  # level of the one-sided Wilcoxon test on paired interval widths
CONFIDENCE = 0.95  # level of the paired per-trial difference's Student-t interval
LATE_EPISODES = 10  # energy gain of a trial: mean over its last 10 episodes (41-50 in the paper)
# The paper's headline difference, egp_full minus epsilon_greedy in successes per trial: Table 2
# counts 256 and 82 successes over 10 trials each.
PAPER_SUCCESS_DIFF = (256 - 82) / 10


def _learners(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["role"] == "learner"] if "role" in df else df


def _argmax_claim(df: pd.DataFrame, column: str, agent: str, what: str,
                  totals: bool = False) -> tuple[str, str]:
    """Does ``agent`` have the largest ``column`` among the learners?

    ``totals``: the column sums over each agent's trials (Table 2's counts); when the agents ran
    different numbers of trials (column ``trials``) they are compared per trial.
    """
    learners = _learners(df).set_index("agent")
    rows = learners[column].astype(float)
    if agent not in rows.index:
        return "n/a", f"no {agent} runs"
    fmt = ".0f"
    if totals and "trials" in learners and learners["trials"].nunique() > 1:
        rows = rows / learners["trials"].astype(float)
        counts = ", ".join(f"{a} {int(n)}" for a, n in learners["trials"].items())
        what, fmt = f"{what} per trial (trials: {counts})", ".2f"
    listing = ", ".join(f"{a} {v:{fmt}}" for a, v in rows.sort_values(ascending=False).items())
    if rows.isna().any():
        return "n/a", f"{what}: {listing} (undefined for {', '.join(rows.index[rows.isna()])})"
    top = list(rows.index[rows == rows.max()])
    holds = top == [agent]
    most = top[0] if len(top) == 1 else "tie of " + ", ".join(top)
    return ("yes" if holds else "no"), f"{what}: {listing} (most: {most})"


def _final(curves: pd.DataFrame) -> pd.Series:
    """Centre of each agent's curve at its last episode."""
    last = curves.loc[curves.groupby("agent")["episode"].idxmax()]
    return last.set_index("agent")["centre"].astype(float)


def _trial_counts(curves: pd.DataFrame, agents: list[str]) -> tuple[int | None, str]:
    """(n_ref, note): the smallest trial count of ``agents`` when their counts differ, with a
    note for the evidence; (None, "") when they are equal or the table does not give them."""
    if "n_trials" not in curves:
        return None, ""
    counts = {a: int(curves.loc[curves["agent"] == a, "n_trials"].max()) for a in agents}
    if len(set(counts.values())) < 2:
        return None, ""
    n_ref = min(counts.values())
    listing = ", ".join(f"{a} {n}" for a, n in counts.items())
    return n_ref, f" (Student-t widths rescaled to {n_ref} trials; trials: {listing})"


def _widths(curves: pd.DataFrame, agent: str, n_ref: int | None = None) -> pd.Series:
    """Interval width per episode; with ``n_ref``, rescaled to n_ref trials (module docstring)."""
    rows = curves[curves["agent"] == agent].set_index("episode")
    width = (rows["ci_hi"] - rows["ci_lo"]).astype(float)
    if n_ref is None:
        return width
    n = rows["n_trials"].astype(float)
    q = 0.5 + CURVE_CONFIDENCE / 2.0
    return width * (stats.t.ppf(q, n_ref - 1) / stats.t.ppf(q, n - 1)) * np.sqrt(n / n_ref)


def lowest_final_energy(energy: pd.DataFrame, agent: str) -> tuple[str, str]:
    """Is ``agent``'s final-episode energy gain per step the lowest of the learners?"""
    final = _final(_learners(energy))
    if agent not in final.index:
        return "n/a", f"no {agent} runs"
    listing = ", ".join(f"{a} {v:+.1f}" for a, v in final.sort_values().items())
    if final.isna().any():
        return "n/a", f"final episode, J/kg per step: {listing} (undefined)"
    return ("yes" if final.idxmin() == agent else "no"), f"final episode, J/kg per step: {listing}"


def only_below_zero(energy: pd.DataFrame, agent: str) -> tuple[str, str]:
    """Is ``agent`` the only learner whose final-episode energy gain per step is below zero?"""
    final = _final(_learners(energy))
    if agent not in final.index:
        return "n/a", f"no {agent} runs"
    if final.isna().any():
        return "n/a", ("final episode energy gain undefined for "
                       + ", ".join(sorted(final.index[final.isna()])))
    below = sorted(final[final < 0].index)
    return ("yes" if below == [agent] else "no"), f"below zero: {', '.join(below) or 'none'}"


def wider_interval(curves: pd.DataFrame, agent: str, others: list[str]) -> tuple[str, str]:
    """Is ``agent``'s mean interval width larger than each of ``others``'?"""
    present = set(curves["agent"])
    if agent not in present or not set(others) <= present:
        return "n/a", f"needs {agent} and {', '.join(others)}"
    n_ref, note = _trial_counts(curves, [agent, *others])
    widths = {a: _widths(curves, a, n_ref) for a in [agent, *others]}
    w = {a: float(v.mean()) if v.notna().any() else np.nan for a, v in widths.items()}
    if not all(np.isfinite(v) for v in w.values()):
        none = ", ".join(a for a, v in w.items() if not np.isfinite(v))
        return "n/a", f"no interval for {none} (a single trial?){note}"
    holds = all(w[agent] > w[o] for o in others)
    listing = ", ".join(f"{a} {v:.1f}" for a, v in w.items())
    return ("yes" if holds else "no"), f"mean 95 % interval width: {listing}{note}"


def significantly_narrower(curves: pd.DataFrame, agent: str, others: list[str]) -> tuple[str, str]:
    """Is ``agent``'s interval narrower than each of ``others``' (paired one-sided Wilcoxon)?"""
    present = set(curves["agent"])
    if agent not in present or not set(others) <= present:
        return "n/a", f"needs {agent} and {', '.join(others)}"
    n_ref, note = _trial_counts(curves, [agent, *others])
    mine = _widths(curves, agent, n_ref)
    parts, holds = [], True
    for o in others:
        pair = pd.concat([mine, _widths(curves, o, n_ref)], axis=1, keys=["a", "b"]).dropna()
        if len(pair) < 2:
            return "n/a", "fewer than 2 episodes with intervals (a single trial?)"
        p = stats.wilcoxon(pair["a"], pair["b"], alternative="less").pvalue
        holds &= bool(p < SIGNIFICANCE)
        parts.append(f"vs {o}: mean width {pair['a'].mean():.1f} vs {pair['b'].mean():.1f}, "
                     f"p = {p:.3g}")
    return ("yes" if holds else "no"), "; ".join(parts) + note


def per_trial(episodes: pd.DataFrame, late: int = LATE_EPISODES) -> pd.DataFrame:
    """One row per (agent, seed): successes and the late-episode energy gain per step.

    episodes: episode-table rows with ``agent``, ``seed``, ``episode``, ``termination`` and
    ``mean_energy_gain_per_step``. ``energy_late`` is the mean of the last ``late`` episodes'
    ``mean_energy_gain_per_step`` of the trial (episodes 41-50 of a 50-episode trial).
    """
    e = episodes
    last = e.groupby(["agent", "seed"])["episode"].transform("max")
    late_rows = e[e["episode"] > last - late]
    out = e.groupby(["agent", "seed"]).agg(
        successes=("termination", lambda t: int((t == "success").sum())))
    out["energy_late"] = late_rows.groupby(["agent", "seed"])["mean_energy_gain_per_step"].mean()
    return out.reset_index()


def paired_differences(trials: pd.DataFrame, a: str, b: str, column: str) -> pd.Series:
    """``column`` of ``a`` minus that of ``b``, one value per seed both agents ran, by seed."""
    wide = trials[trials["agent"].isin([a, b])].pivot(index="seed", columns="agent",
                                                          values=column)
    if a not in wide or b not in wide:
        return pd.Series(dtype=float, name=column)
    pairs = wide[[a, b]].dropna()
    return (pairs[a] - pairs[b]).astype(float).rename(column)


def paired_claim(trials: pd.DataFrame, a: str, b: str, column: str, what: str,
                 paper: float | None = None) -> tuple[str, str]:
    """Does ``a`` beat ``b`` in ``column``, paired by seed? Holds when the 95 % Student-t interval
    of the per-trial differences lies above zero; the evidence says whether it excludes zero and
    the paper's difference, and lists the per-trial differences."""
    d = paired_differences(trials, a, b, column)
    if len(d) < 2:
        return "n/a", f"needs at least 2 seeds run by both {a} and {b} (have {len(d)})"
    n = len(d)
    half = stats.t.ppf(0.5 + CONFIDENCE / 2.0, n - 1) * stats.sem(d.to_numpy(), ddof=1)
    lo, hi = d.mean() - half, d.mean() + half
    excludes_zero = "yes" if lo > 0 or hi < 0 else "no"
    parts = [f"{n} trials paired by seed; {what} {a} - {b}: mean {d.mean():+.2f}, "
             f"95 % t interval [{lo:+.2f}, {hi:+.2f}], excludes 0: {excludes_zero}"]
    if paper is not None:
        excl = "yes" if paper < lo or paper > hi else "no"
        parts.append(f"excludes the paper's {paper:+.1f}: {excl}")
    parts.append("per trial: " + ", ".join(f"{v:+.3g}" for v in d.to_numpy()))
    return ("yes" if lo > 0 else "no"), "; ".join(parts)


def check_claims(t1: pd.DataFrame, t2: pd.DataFrame, reward: pd.DataFrame,
                 energy: pd.DataFrame, trials: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per claim of the paper's section 8: claim, holds, evidence.

    ``trials`` (:func:`per_trial`) adds the headline comparison paired by seed.
    """
    several = _several_configs(t2)
    t1, t2, reward, energy = (_by_label(df) for df in (t1, t2, reward, energy))
    # (claim, the agents it names, its check)
    checks = [
        ("egp_full has the most successful episodes (Table 2)", ["egp_full"],
         lambda: _argmax_claim(t2, "success", "egp_full", "successes", totals=True)),
        ("egp_full has the most observations (Table 1)", ["egp_full"],
         lambda: _argmax_claim(t1, "n_obs_mean", "egp_full", "mean observations per trial")),
        ("igp_full has the most crashes (Table 2)", ["igp_full"],
         lambda: _argmax_claim(t2, "crash", "igp_full", "crashes", totals=True)),
        ("sparse_egp has the lowest specific energy gain per step by the last episode (Fig. 5)",
         ["sparse_egp"], lambda: lowest_final_energy(energy, "sparse_egp")),
        ("sparse_egp is the only agent below zero there (Fig. 5)", ["sparse_egp"],
         lambda: only_below_zero(energy, "sparse_egp")),
        ("epsilon_greedy has a larger reward interval than either eGP agent (Fig. 4)",
         ["epsilon_greedy", "egp_full", "egp_greedy"],
         lambda: wider_interval(reward, "epsilon_greedy", ["egp_full", "egp_greedy"])),
        ("egp_full has significantly smaller energy-gain intervals than egp_greedy and "
         "epsilon_greedy (Fig. 5)", ["egp_full", "egp_greedy", "epsilon_greedy"],
         lambda: significantly_narrower(energy, "egp_full", ["egp_greedy", "epsilon_greedy"])),
    ]
    if trials is not None:
        checks += [
            ("egp_full has more successes per trial than epsilon_greedy, paired by seed "
             f"(paper: {PAPER_SUCCESS_DIFF:+.1f})", ["egp_full", "epsilon_greedy"],
             lambda: paired_claim(trials, "egp_full", "epsilon_greedy", "successes",
                                  "successes", paper=PAPER_SUCCESS_DIFF)),
            (f"egp_full gains more energy per step than epsilon_greedy over a trial's last "
             f"{LATE_EPISODES} episodes, paired by seed", ["egp_full", "epsilon_greedy"],
             lambda: paired_claim(trials, "egp_full", "epsilon_greedy", "energy_late",
                                  "J/kg per step")),
        ]
    rows = []
    for claim, named, check in checks:
        ambiguous = [a for a in named if a in several]
        if ambiguous:  # which configuration the paper's agent is, is the user's call
            rows.append((claim, "n/a", "; ".join(
                f"{a} ran under {len(several[a])} configurations ({', '.join(several[a])}): "
                "the claims compare one configuration per agent" for a in ambiguous)))
        else:
            rows.append((claim, *check()))
    return pd.DataFrame(rows, columns=["claim", "holds", "evidence"])


def _several_configs(t2: pd.DataFrame) -> dict[str, list[str]]:
    """Learner agents with more than one group (configuration) in the tables: agent -> labels."""
    if "algorithm" not in t2:
        return {}
    learners = _learners(t2)
    counts = learners["agent"].value_counts()
    return {str(a): sorted(learners.loc[learners["agent"] == a, "algorithm"].astype(str))
            for a in counts.index[counts > 1]}


def _by_label(df: pd.DataFrame) -> pd.DataFrame:
    """The table keyed by its groups' labels (``algorithm``; a learner's label is its agent name
    unless the agent has several groups), so that two groups of one agent are never pooled."""
    if "algorithm" not in df:
        return df
    return df.assign(agent=df["algorithm"].astype(str))
