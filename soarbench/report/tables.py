"""The report's tables: aggregated numbers as DataFrames, written as Markdown, CSV and LaTeX.

### Description
- Table 1 (paper Table 1): mean over trials of the observations (``n_obs``) and training-set size
  (``bv_size``) in each trial's last episode row, with the Student-t interval, beside the paper.
- Table 2 (paper Table 2): episode terminations summed over trials (success, crash, lateral, and
  the timeout column the paper does not have), beside the paper.
- Curves (Figures 4-6): per group and episode, the centre line and interval that the figures draw;
  the figures plot these tables and nothing else.
- Final episode (robustness view): each curve's last episode with both the paper's statistic
  (mean, Student-t) and the interquartile mean with a bootstrap interval.
- Compute: what each agent cost, from the run records' wall time and the step log's decision
  time, beside the training-set size it reached (the cost of a GP decision grows with N^2).

Reference policies (random, expert) appear as reference rows, marked "(not learning)"; the paper has
no value for them. Paper values come from ``soarbench/paper_values/`` (Chung, Lawrance & Sukkarieh,
IJRR 2015, section 8).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from soarbench.env import TERMINATIONS
from soarbench.report import stats
from soarbench.report.data import Group, RunSet

CITATION = "Chung, Lawrance & Sukkarieh (IJRR 2015), section 8"
NOT_LEARNING = "(not learning)"
CI_METHODS = ("t", "bootstrap")

# metric key -> (episode-table column, y label, cumulative over episodes?)
METRICS = {
    "reward": ("mean_reward_per_step", "mean reward per step (J/kg)", False),
    "energy": ("mean_energy_gain_per_step", "mean specific energy gain per step (J/kg)", False),
    "cumsteps": ("steps", "cumulative steps", True),
    # not in the paper: the fraction of trials whose episode k climbed out (data.py derives it)
    "success": ("success", "success rate (fraction of trials)", False),
}


def load_reference() -> tuple[pd.DataFrame, pd.DataFrame]:
    """The paper's Table 1 and Table 2 as DataFrames indexed by agent config name."""
    ref = resources.files("soarbench.paper_values")
    t1 = pd.read_csv(ref / "paper_table1_observations.csv").set_index("agent")
    t2 = pd.read_csv(ref / "paper_table2_terminations.csv").set_index("agent")
    return t1, t2


def display_label(group: Group) -> str:
    """The label used in tables and legends."""
    return f"{group.label} {NOT_LEARNING}" if group.reference else group.label


def _role(group: Group) -> str:
    return "reference" if group.reference else "learner"


def table1(runset: RunSet) -> pd.DataFrame:
    """Observations and training-set size at the end of a trial, mean over trials +- t interval."""
    ref1, _ = load_reference()
    rows = []
    for g in runset.groups:
        last = g.episodes.loc[g.episodes.groupby("run_id")["episode"].idxmax()]
        last = last.set_index("run_id").loc[list(g.runs["run_id"])]
        row = {"algorithm": display_label(g), "agent": g.agent, "role": _role(g),
               "trials": g.n_trials}
        for col in ("n_obs", "bv_size"):
            m, lo, hi = stats.mean_t_interval(last[[col]].to_numpy(dtype=float))
            row[f"{col}_mean"], row[f"{col}_ci_lo"], row[f"{col}_ci_hi"] = m[0], lo[0], hi[0]
        in_paper = g.agent in ref1.index and not g.reference
        row["paper_label"] = ref1.loc[g.agent, "paper_label"] if in_paper else ""
        row["paper_n_obs"] = ref1.loc[g.agent, "avg_observations"] if in_paper else np.nan
        row["paper_bv_size"] = ref1.loc[g.agent, "avg_bv_size"] if in_paper else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def table2(runset: RunSet) -> pd.DataFrame:
    """Terminations summed over trials, with the timeout column the paper does not have."""
    _, ref2 = load_reference()
    rows = []
    for g in runset.groups:
        counts = stats.count_labels(g.episodes["termination"].to_numpy(), TERMINATIONS)
        row = {"algorithm": display_label(g), "agent": g.agent, "role": _role(g),
               "trials": g.n_trials, "episodes": len(g.episodes), **counts}
        in_paper = g.agent in ref2.index and not g.reference
        for ours, theirs in (("success", "successes"), ("crash", "crashes"),
                             ("lateral", "lateral_boundary")):
            row[f"paper_{ours}"] = ref2.loc[g.agent, theirs] if in_paper else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def metric_matrix(group: Group, metric: str) -> np.ndarray:
    """(n_trials, n_episodes) array of a metric of METRICS."""
    column, _, cumulative = METRICS[metric]
    x = group.matrix(column).astype(float)
    return stats.cumulative(x) if cumulative else x


def curve_table(runset: RunSet, metric: str, ci: str = "t", every: int = 5,
                n_resamples: int = stats.BOOTSTRAP_RESAMPLES) -> pd.DataFrame:
    """What Figures 4-6 draw: one row per (group, episode).

    ci "t": centre = mean over trials, interval = Student-t (the paper's); ci "bootstrap":
    centre = interquartile mean, interval = BCa bootstrap. ``show_interval`` marks the episodes
    at which the figure draws the interval (every ``every`` episodes, offset per group, and the
    last).
    """
    if ci not in CI_METHODS:
        raise ValueError(f"ci must be one of {CI_METHODS}, got {ci!r}")
    frames = []
    for i, g in enumerate(runset.groups):
        x = metric_matrix(g, metric)
        if ci == "t":
            centre, lo, hi = stats.mean_t_interval(x)
        else:
            centre, lo, hi = stats.bootstrap_interval(x, "iqm", n_resamples=n_resamples)
        episodes = np.arange(1, x.shape[1] + 1)
        frames.append(pd.DataFrame({
            "algorithm": display_label(g), "agent": g.agent, "group_hash": g.group_hash,
            "role": _role(g), "episode": episodes, "n_trials": g.n_trials,
            "statistic": "mean" if ci == "t" else "iqm", "interval": ci,
            "centre": centre, "ci_lo": lo, "ci_hi": hi,
            "show_interval": np.isin(episodes, stats.interval_episodes(x.shape[1], i, every)),
        }))
    return pd.concat(frames, ignore_index=True)


def final_table(runset: RunSet, n_resamples: int = stats.BOOTSTRAP_RESAMPLES) -> pd.DataFrame:
    """Robustness view: each metric at the last episode, mean [t] beside IQM [bootstrap]."""
    rows = []
    for g in runset.groups:
        for metric, (_, ylabel, _) in METRICS.items():
            x = metric_matrix(g, metric)[:, -1:]
            m, tlo, thi = stats.mean_t_interval(x)
            q, blo, bhi = stats.bootstrap_interval(x, "iqm", n_resamples=n_resamples)
            rows.append({
                "algorithm": display_label(g), "agent": g.agent, "metric": ylabel,
                "episode": g.n_episodes, "trials": g.n_trials,
                "mean": m[0], "t_lo": tlo[0], "t_hi": thi[0],
                "iqm": q[0], "boot_lo": blo[0], "boot_hi": bhi[0],
            })
    return pd.DataFrame(rows)


MAX_N_FRACTION = 0.95  # "at the largest N": steps whose n_obs is within 5 % of the group's max


def _checkpoint_share(runs: pd.DataFrame, wall_s: np.ndarray) -> float:
    """The loop's checkpoint waits over episodes plus those waits, summed over the runs; NaN unless
    every run recorded ``checkpoint_s``."""
    if "checkpoint_s" not in runs:
        return np.nan
    ck = pd.to_numeric(runs["checkpoint_s"], errors="coerce").to_numpy(dtype=float)
    if np.isnan(ck).any() or wall_s.sum() + ck.sum() <= 0:
        return np.nan
    return float(ck.sum() / (wall_s.sum() + ck.sum()))


def compute_table(runset: RunSet, group_steps: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Cost per group: wall time of a trial, core time in all, decision time overall and at the
    largest training-set size the group reached, the decisions' share of the episodes' time (the
    rest is the env step and the learning update), and the checkpoints' share of episodes plus
    checkpoints.

    ``group_steps`` maps a group_hash to its trials' step rows (columns ``n_obs``,
    ``decision_ms``). Wall times are the run records' ``wall_s`` (the episodes themselves, all
    attempts of a run) and ``checkpoint_s`` (the checkpoint writes after them; NaN for runs
    recorded before it was).
    """
    rows = []
    for g in runset.groups:
        steps = group_steps[g.group_hash]
        wall_s = g.runs["wall_s"].to_numpy(dtype=float)
        n_obs = steps["n_obs"].to_numpy(dtype=float)
        ms = steps["decision_ms"].to_numpy(dtype=float)
        n_max = float(n_obs.max()) if len(n_obs) else np.nan
        at_max = n_obs >= MAX_N_FRACTION * n_max
        last = g.episodes.loc[g.episodes.groupby("run_id")["episode"].idxmax(), "n_obs"]
        rows.append({
            "algorithm": display_label(g), "agent": g.agent, "role": _role(g),
            "trials": g.n_trials,
            "trial_wall_min_median": float(np.median(wall_s)) / 60.0,
            "trial_wall_min_max": float(wall_s.max()) / 60.0,
            "core_min_total": float(wall_s.sum()) / 60.0,
            "steps_per_trial": len(steps) / g.n_trials,
            "n_obs_final_mean": float(last.mean()),
            "n_obs_max": n_max,
            "decision_ms_mean": float(ms.mean()),
            "decision_ms_median": float(np.median(ms)),
            "decision_ms_median_at_max_n": float(np.median(ms[at_max])) if at_max.any()
            else np.nan,
            "decision_share": float(ms.sum() / 1e3 / wall_s.sum()) if wall_s.sum() > 0
            else np.nan,
            "checkpoint_share": _checkpoint_share(g.runs, wall_s),
        })
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------
# writers: Markdown and LaTeX by hand (pandas needs tabulate / jinja2 for them)


def _fmt(v, digits: int) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else ""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if np.isnan(v):
            return ""
        return str(int(v)) if float(v).is_integer() and digits == 0 else f"{v:.{digits}f}"
    return str(v)


# (centre, lo, hi) column triplets shown as one "centre [lo, hi]" column, under the centre's name
_TRIPLETS = (("n_obs_mean", "n_obs_ci_lo", "n_obs_ci_hi", "n_obs [95 % t]"),
             ("bv_size_mean", "bv_size_ci_lo", "bv_size_ci_hi", "bv_size [95 % t]"),
             ("mean", "t_lo", "t_hi", "mean [95 % t]"),
             ("iqm", "boot_lo", "boot_hi", "IQM [95 % bootstrap]"))


def formatted(df: pd.DataFrame, digits: int = 1) -> pd.DataFrame:
    """Strings for display: NaN as empty, counts as integers, floats to ``digits`` places, and
    each (centre, lo, hi) triplet as one "centre [lo, hi]" column (no interval: the centre alone).
    """
    out = pd.DataFrame(index=df.index)
    merged = {t[0]: t for t in _TRIPLETS if set(t[:3]) <= set(df.columns)}
    hidden = {c for t in merged.values() for c in t[1:3]}
    for col in df.columns:
        if col in hidden:
            continue
        d = 0 if col.startswith("paper_") or col in ("trials", "episodes") else digits
        if col in merged:
            c, lo, hi, name = merged[col]
            out[name] = [_fmt(m, d) + (f" [{_fmt(a, d)}, {_fmt(b, d)}]" if np.isfinite(a) else "")
                         for m, a, b in zip(df[c], df[lo], df[hi], strict=True)]
        else:
            out[col] = [_fmt(v, d) for v in df[col]]
    return out


def to_markdown(df: pd.DataFrame, digits: int = 1) -> str:
    s = formatted(df, digits)
    lines = ["| " + " | ".join(s.columns) + " |", "|" + "---|" * len(s.columns)]
    lines += ["| " + " | ".join(r) + " |" for r in s.itertuples(index=False)]
    return "\n".join(lines) + "\n"


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
        "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\^{}"}


def _tex(s: str) -> str:
    return "".join(_TEX.get(c, c) for c in s)


def to_latex(df: pd.DataFrame, caption: str, digits: int = 1) -> str:
    s = formatted(df, digits)
    align = "".join("r" if all(v == "" or v[0] in "-0123456789" for v in s[c]) else "l"
                    for c in s.columns)
    lines = [r"\begin{table}", r"\centering", rf"\caption{{{_tex(caption)}}}",
             rf"\begin{{tabular}}{{{align}}}", r"\hline",
             " & ".join(_tex(c) for c in s.columns) + r" \\", r"\hline"]
    lines += [" & ".join(_tex(v) for v in r) + r" \\" for r in s.itertuples(index=False)]
    lines += [r"\hline", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def write_table(df: pd.DataFrame, out_dir: Path, name: str, caption: str,
                digits: int = 1) -> list[Path]:
    """Write ``name``.csv (full precision), .md and .tex; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.csv", out_dir / f"{name}.md", out_dir / f"{name}.tex"]
    df.to_csv(paths[0], index=False)
    paths[1].write_text(f"{caption}\n\n" + to_markdown(df, digits))
    paths[2].write_text(to_latex(df, caption, digits))
    return paths
