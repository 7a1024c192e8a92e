"""The coordinate search of the fair test (docs/tuning/fair_test_plan.md, section 2): the
objective of a trial, the decision rule of one coordinate, and the shared constants.

Pure functions over arrays; ``soarbench tune`` (the CLI) runs the trials and calls them.

- **Objective of a trial**: its successes over all its episodes; the mean energy gain per step
  over late episodes (41-50 of 50) is reported beside it and breaks exact ties (equal successes
  on every seed; equal means over different per-seed counts are no tie).
- **Decision rule**: a coordinate keeps its current option unless another beats it by more than
  one standard error of the per-seed paired differences (SE = sd(d, ddof=1) / sqrt(n)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


def trial_objectives(episodes: pd.DataFrame, first: int, last: int) -> pd.DataFrame:
    """Per run: ``successes`` (all episodes) and ``late_gain`` (mean energy gain per step over
    episodes first..last), indexed by run_id.

    ``episodes``: the episode table (columns run_id, episode, termination,
    mean_energy_gain_per_step). A run that has not reached ``last`` is left out.
    """
    reached = episodes.groupby("run_id")["episode"].max() >= last
    eps = episodes[episodes["run_id"].map(reached)]
    late = eps[eps["episode"].between(first, last)]
    return pd.DataFrame({
        "successes": eps.groupby("run_id")["termination"].apply(
            lambda t: int((t == "success").sum())),
        "late_gain": late.groupby("run_id")["mean_energy_gain_per_step"].mean(),
    })


def paired_difference(candidate: np.ndarray, current: np.ndarray) -> tuple[float, float]:
    """(mean, standard error) of the per-seed differences candidate - current.

    ``candidate``, ``current``: shape (n_seeds,), the same seeds in the same order, n_seeds >= 2.
    """
    d = np.asarray(candidate, dtype=float) - np.asarray(current, dtype=float)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"need per-seed values of at least 2 seeds, got shape {d.shape}")
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))


def beats(candidate: np.ndarray, current: np.ndarray) -> bool:
    """Whether ``candidate`` beats ``current`` by more than one SE of the paired differences
    (a mean difference > 0 with SE 0 beats)."""
    mean, se = paired_difference(candidate, current)
    return mean > se and mean > 0


@dataclass(frozen=True)
class Decision:
    """The outcome of one coordinate: the index of the chosen option and why."""

    chosen: int
    reason: str


# readings of the plan's "exact tie" in successes (decide), each with the words the logs use
TIES = {"every_seed": "on every seed", "mean": "in the mean"}


def decide(successes: np.ndarray, late_gain: np.ndarray, current: int,
           ties: str = "every_seed") -> Decision:
    """The coordinate's winner under the decision rule.

    ``successes``, ``late_gain``: shape (n_options, n_seeds), row ``current`` the current option.
    An option that beats the current one in successes wins (of several, the largest mean
    difference); an option whose successes tie the current one's wins if it beats it in late
    energy gain. Otherwise the current option stays. ``ties``: what ties in successes, equal
    successes on every seed (``"every_seed"``, the fair test's searches) or equal mean successes
    (``"mean"``, the plan's other reading: docs/tuning/fair_test.md section 10).
    """
    if ties not in TIES:
        raise ValueError(f"ties must be one of {tuple(TIES)}, got {ties!r}")
    s = np.asarray(successes, dtype=float)
    g = np.asarray(late_gain, dtype=float)
    if s.shape != g.shape or s.ndim != 2:
        raise ValueError(f"successes {s.shape} and late_gain {g.shape}: need one (options, seeds)")
    others = [i for i in range(len(s)) if i != current]
    by_success = [i for i in others if beats(s[i], s[current])]
    if by_success:
        best = max(by_success, key=lambda i: (paired_difference(s[i], s[current])[0],
                                              paired_difference(g[i], g[current])[0]))
        mean, se = paired_difference(s[best], s[current])
        return Decision(best, f"successes +{mean:.2f} per trial > 1 SE ({se:.2f})")

    def tie(i: int) -> bool:
        if ties == "mean":  # successes are whole numbers: their sums are exact
            return bool(s[i].sum() == s[current].sum())
        return bool(np.array_equal(s[i], s[current]))

    tied = [i for i in others if tie(i) and beats(g[i], g[current])]
    if tied:
        best = max(tied, key=lambda i: paired_difference(g[i], g[current])[0])
        mean, se = paired_difference(g[best], g[current])
        return Decision(best, f"successes tied {TIES[ties]}; late gain +{mean:.2f} J/kg per "
                              f"step > 1 SE ({se:.2f})")
    return Decision(current, "no option beats the current one by more than 1 SE")


def mean_ranks(objectives: list[np.ndarray]) -> np.ndarray:
    """Mean rank of each option over learners (rank 1 = best within a learner; ties share the
    average rank), shape (n_options,).

    ``objectives``: one array per learner, shape (n_options, 2): mean successes and mean late
    gain of each option; options are ranked by successes, then late gain.
    """
    from scipy.stats import rankdata

    ranks = []
    for obj in objectives:
        o = np.asarray(obj, dtype=float)
        # lexicographic: successes first, late gain only among equal successes
        order = np.lexsort((-o[:, 1], -o[:, 0]))
        key = np.empty(len(o))
        key[order] = np.arange(len(o))
        same = (o[order][1:] == o[order][:-1]).all(axis=1)  # exact ties share a rank
        for j in np.flatnonzero(same):
            key[order[j + 1]] = key[order[j]]
        ranks.append(rankdata(key, method="average"))
    return np.mean(ranks, axis=0)
