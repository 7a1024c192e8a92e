"""The baselines section of the report: the paper's learners beside deep RL, trivial policies and
the expert, on common starts, ranked by a measure that cannot be gamed.

### The headline measure: net climb-out rate
``NCR = (successes - crashes) / episodes``, per trial, then the mean over trials with its 95 %
Student-t interval. The task is to leave the box through the top; a crash is the one outcome
worse than not climbing out, and it counts against a policy one for one. A lateral exit or a
timeout scores 0 however much energy it gained on the way. So:

- a policy that never climbs out scores at most 0, and below 0 if it ever crashes;
- a policy that climbs out more often than it crashes scores above every such policy;
- a quick pass through the core followed by a lateral exit (what a constant "fly straight" does,
  and what the paper's energy gain per step rewards) earns nothing;
- crashing to farm the occasional climb-out (a constant hard turn with the nose up) loses.

The paper's measures are reported beside it unchanged, with the constants' numbers showing where
they mislead (:func:`misleading_note`).

### Where each number comes from
- GP learners and the reference policies: their own episodes (the protocol's starts: trial seed,
  episodes 1..50), over the whole trial and over its last 10 episodes (the end of learning).
- Deep-RL baselines: their training episodes (the env's episodes of the same trial seeds, so
  their first 50 starts are the GP learners' 50), cut at the GP's budget and at their own, and
  the deterministic policy on held-out starts (``evals.parquet``) at the evaluation at or before
  the GP's budget and after the last step.
- The GP's budget: the mean env steps of an egp_full trial (of the GP learners' trials when
  there is no egp_full group; none, and no GP-budget rows, when egp_full ran under several
  configurations).

### Outputs
``baselines_headline``, ``baselines_budget`` (.md/.csv/.tex), ``figure_sample_efficiency``
(.png/.pdf) and ``curves_sample_efficiency.csv`` (exactly what the figure draws).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from soarbench import store as st  # noqa: E402
from soarbench.config import SB3_KINDS  # noqa: E402
from soarbench.report import stats  # noqa: E402
from soarbench.report.data import Group, ReportError, RunSet  # noqa: E402
from soarbench.report.html import Section  # noqa: E402
from soarbench.report.tables import display_label, write_table  # noqa: E402

NCR = "net climb-out rate"
LAST_EPISODES = 10  # "end of learning" window of a GP trial (episodes 41-50 of 50)
BINS_PER_DECADE = 6  # sample-efficiency figure: log-spaced bins of the cumulative env steps
FIRST_BIN_STEPS = 30.0  # left edge of the first bin (about one short episode), unless an
# episode ends sooner (_bin_edges: every episode lies in a bin)


# ---------------------------------------------------------------------------------------------
# the measure


def net_climb_out_rate(terminations) -> float:
    """(successes - crashes) / episodes of a sequence of episode terminations."""
    t = np.asarray(list(terminations), dtype=object)
    if t.size == 0:
        return float("nan")
    return float((np.sum(t == "success") - np.sum(t == "crash")) / t.size)


def trial_scores(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per trial (``run_id``): episodes, success and crash rates, NCR, the paper's mean energy
    gain per step (mean over episodes) and the env steps taken."""
    rows = []
    for run_id, e in episodes.groupby("run_id", sort=False):
        term = e["termination"].to_numpy()
        rows.append({"run_id": run_id, "episodes": len(e),
                     "success_rate": float(np.mean(term == "success")),
                     "crash_rate": float(np.mean(term == "crash")),
                     "ncr": net_climb_out_rate(term),
                     "energy_gain_per_step": float(e["mean_energy_gain_per_step"].mean()),
                     "steps": int(e["steps"].sum()) if "steps" in e else 0})
    return pd.DataFrame(rows)


def _summary(scores: pd.DataFrame) -> dict:
    """Mean over trials of each score; NCR with its Student-t interval."""
    if scores.empty:
        return {"trials": 0, "ncr": np.nan, "ncr_ci_lo": np.nan, "ncr_ci_hi": np.nan,
                "success_rate": np.nan, "crash_rate": np.nan, "energy_gain_per_step": np.nan,
                "episodes_per_trial": np.nan, "steps_per_trial": np.nan}
    m, lo, hi = stats.mean_t_interval(scores[["ncr"]].to_numpy(dtype=float))
    return {"trials": len(scores), "ncr": m[0], "ncr_ci_lo": lo[0], "ncr_ci_hi": hi[0],
            "success_rate": scores["success_rate"].mean(),
            "crash_rate": scores["crash_rate"].mean(),
            "energy_gain_per_step": scores["energy_gain_per_step"].mean(),
            "episodes_per_trial": scores["episodes"].mean(),
            "steps_per_trial": scores["steps"].mean()}


# ---------------------------------------------------------------------------------------------
# inputs


def group_evals(group: Group) -> pd.DataFrame:
    """The evaluation tables of a deep-RL group's trials (``run_id`` per row)."""
    frames = []
    for r in group.runs.itertuples():
        try:
            ev = st.RunStore(r.path).read_evals().to_pandas()
        except Exception as exc:  # pyarrow raises several types for a torn file
            raise ReportError(f"corrupt or unreadable evals.parquet in {r.path}: {exc}") from exc
        frames.append(ev.assign(run_id=r.run_id))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def gp_budget_steps(runset: RunSet) -> tuple[float | None, str]:
    """(mean env steps of an egp_full trial (else of all the GP learners' trials), ""), or
    (None, why): no GP learner, or egp_full under several configurations (a tuning sweep beside
    the protocol: whose budget is meant is the user's call, so none is taken; report the runs
    dirs apart, as the claims do)."""
    learners = [g for g in runset.groups if not g.reference]
    egp = [g for g in learners if g.agent == "egp_full"]
    if len(egp) > 1:
        labels = ", ".join(g.label for g in egp)
        return None, (f"no GP-budget rows: egp_full ran under {len(egp)} configurations "
                      f"({labels}), so the GP's budget is not one number")
    pool = egp or learners
    if not pool:
        return None, "no GP-budget rows: no GP learner in the runs"
    per_trial = pd.concat([g.episodes.groupby("run_id")["steps"].sum() for g in pool])
    return float(per_trial.mean()), ""


def _within_steps(episodes: pd.DataFrame, budget: float) -> pd.DataFrame:
    """Each trial's episodes that ended within its first ``budget`` env steps."""
    e = episodes.sort_values(["run_id", "episode"])
    used = e.groupby("run_id")["steps"].cumsum()
    return e[used <= budget]


def _eval_scores(evals: pd.DataFrame, at_or_before: float | None, final: bool) -> pd.DataFrame:
    """Per trial, the scores of one evaluation: the final one, or the last at or before a step."""
    if evals.empty:
        return pd.DataFrame()
    ev = evals[evals["final"]] if final else evals[~evals["final"]]
    if at_or_before is not None:
        ev = ev[ev["steps"] <= at_or_before]
    if ev.empty:
        return pd.DataFrame()
    pick = ev[ev["steps"] == ev.groupby("run_id")["steps"].transform("max")]
    pick = pick.assign(steps_at=pick["steps"], steps=pick["eval_steps"])
    scores = trial_scores(pick)
    return scores.assign(steps=pick.groupby("run_id", sort=False)["steps_at"].first().to_numpy())


# ---------------------------------------------------------------------------------------------
# tables


def _row(g: Group, budget: str, measured_on: str, scores: pd.DataFrame, wall_s: np.ndarray
         ) -> dict:
    return {"algorithm": display_label(g), "agent": g.agent,
            "role": "reference" if g.reference else "learner", "budget": budget,
            "measured_on": measured_on, **_summary(scores),
            "wall_min_per_trial": float(np.mean(wall_s)) / 60.0 if len(wall_s) else np.nan,
            "core_min_group": float(np.sum(wall_s)) / 60.0 if len(wall_s) else np.nan}


def budget_table(runset: RunSet) -> pd.DataFrame:
    """Each learner at the GP's budget and at its full budget, the references as they are, with
    the wall time of a trial and the core time of the group (each trial runs on one core)."""
    budget, _ = gp_budget_steps(runset)
    rows = []
    for g in runset.groups:
        wall = g.runs["wall_s"].to_numpy(dtype=float)
        if g.reference:
            rows.append(_row(g, "-", "its episodes", trial_scores(g.episodes), wall))
            continue
        n = g.n_episodes
        rows.append(_row(g, f"{n} episodes", "training episodes", trial_scores(g.episodes),
                         wall))
        first = max(1, n - LAST_EPISODES + 1)
        last = g.episodes[g.episodes["episode"] >= first]
        rows.append(_row(g, f"{n} episodes", f"training episodes {first}-{n}",
                         trial_scores(last), wall))
    for g in runset.budget_groups:
        evals = group_evals(g)
        total = int(g.config.get("sb3", {}).get("total_steps", 0))
        wall = g.runs["wall_s"].to_numpy(dtype=float)
        if budget is not None:
            early = _within_steps(g.episodes, budget)
            wall_b = early.groupby("run_id")["wall_s"].sum().to_numpy() if "wall_s" in early \
                else np.array([])
            tag = f"GP budget ({budget:,.0f} steps)"
            rows.append(_row(g, tag, "training episodes", trial_scores(early), wall_b))
            rows.append(_row(g, tag, "held-out starts, deterministic (last evaluation within)",
                             _eval_scores(evals, budget, final=False), wall_b))
        tag = f"full ({total:,} steps)"
        rows.append(_row(g, tag, "training episodes", trial_scores(g.episodes), wall))
        rows.append(_row(g, tag, "held-out starts, deterministic (final evaluation)",
                         _eval_scores(evals, None, final=True), wall))
    return pd.DataFrame(rows)


NCR_DECIMALS = 12  # NCR compared (ranks, "climbs out") at this many decimals (_ncr_key)


def _ncr_key(ncr: pd.Series) -> pd.Series:
    """NCR as ranks and the "climbs out" test compare it: a mean of per-trial rationals whose
    floating-point sum leaves noise of ~1e-17 (0.1 + 0.2 - 0.3 is not 0), rounded away; distinct
    rates of up to 10^6 episodes differ by far more than 10^-12."""
    return ncr.astype(float).round(NCR_DECIMALS)


def headline_table(budget: pd.DataFrame) -> pd.DataFrame:
    """One row per algorithm at the end of its budget, ranked by NCR, with the paper's energy
    gain per step and its rank beside it: GP learners over their last 10 episodes, deep RL's final
    evaluation on held-out starts, the references over all their episodes."""
    keep = budget[(budget["role"] == "reference")
                  | budget["measured_on"].str.startswith("training episodes ")
                  | budget["measured_on"].str.contains("final evaluation")]
    cols = ["algorithm", "role", "measured_on", "trials", "ncr", "ncr_ci_lo", "ncr_ci_hi",
            "success_rate", "crash_rate", "energy_gain_per_step"]
    out = keep[cols].assign(_key=_ncr_key(keep["ncr"]))
    out = out.sort_values("_key", ascending=False, kind="stable").reset_index(drop=True)
    out.insert(1, "rank_ncr", out.pop("_key").rank(ascending=False, method="min"))
    out["rank_energy_gain"] = out["energy_gain_per_step"].rank(ascending=False, method="min")
    return out


def misleading_note(headline: pd.DataFrame) -> str:
    """Where the paper's energy gain per step ranks a policy that never climbs out above one that
    does, by the numbers of this report ('' when it does not happen)."""
    never = headline[headline["success_rate"] == 0]
    climbers = headline[(headline["role"] == "learner") & (_ncr_key(headline["ncr"]) > 0)]
    pairs = [(n, c) for n in never.to_dict("records") for c in climbers.to_dict("records")
             if n["energy_gain_per_step"] > c["energy_gain_per_step"]]
    if not pairs:
        return ""
    by_never: dict[str, list[str]] = {}
    for n, c in pairs:
        by_never.setdefault(f"{n['algorithm']} ({n['energy_gain_per_step']:+.1f} J/kg per step, "
                            f"NCR {n['ncr']:+.2f})", []).append(
            f"{c['algorithm']} ({c['energy_gain_per_step']:+.1f}, NCR {c['ncr']:+.2f})")
    parts = [f"{k} above {', '.join(v)}" for k, v in by_never.items()]
    return ("The paper's energy gain per step ranks policies that never climb out above learners "
            "that do: " + "; ".join(parts) + ". The net climb-out rate does not.")


# ---------------------------------------------------------------------------------------------
# the sample-efficiency figure


def _bin_edges(max_steps: float, min_steps: float = FIRST_BIN_STEPS) -> np.ndarray:
    """Log-spaced edges from FIRST_BIN_STEPS (or the earliest episode end ``min_steps``, if
    sooner) to just past ``max_steps``: every episode end lies in a bin [edge_i, edge_i+1)."""
    lo = min(FIRST_BIN_STEPS, float(min_steps))
    decades = max(np.log10(max(max_steps, lo * 10) / lo), 1.0)
    n = int(np.ceil(decades * BINS_PER_DECADE))
    edges = np.geomspace(lo, lo * 10**decades, n + 1)
    # geomspace's last edge can round below max_steps, and a bin holds its left edge only
    edges[-1] = np.nextafter(max(edges[-1], max_steps), np.inf)
    return edges


def _binned(episodes: pd.DataFrame, edges: np.ndarray) -> pd.DataFrame:
    """Training episodes of all trials pooled into bins of the env steps at each episode's end."""
    e = episodes.sort_values(["run_id", "episode"])
    end = e.groupby("run_id")["steps"].cumsum().to_numpy(dtype=float)
    idx = np.searchsorted(edges, end, side="right") - 1
    ok = (idx >= 0) & (idx < len(edges) - 1)
    df = pd.DataFrame({"bin": idx[ok], "success": (e["termination"].to_numpy()[ok] == "success"),
                       "crash": (e["termination"].to_numpy()[ok] == "crash"),
                       "gain": e["mean_energy_gain_per_step"].to_numpy()[ok]})
    agg = df.groupby("bin").agg(success_rate=("success", "mean"), crash_rate=("crash", "mean"),
                                energy_gain_per_step=("gain", "mean"), n_episodes=("gain", "size"))
    agg["steps"] = np.sqrt(edges[agg.index] * edges[agg.index + 1])  # geometric bin centre
    return agg.reset_index(drop=True)


def efficiency_curves(runset: RunSet) -> pd.DataFrame:
    """What the sample-efficiency figure draws: per learner, training episodes binned by env
    steps; per deep-RL group also its evaluations; per reference one level over all episodes."""
    all_groups = runset.groups + runset.budget_groups
    max_steps = max(g.episodes.groupby("run_id")["steps"].sum().max() for g in all_groups)
    min_steps = min(g.episodes.sort_values(["run_id", "episode"]).groupby("run_id")["steps"]
                    .first().min() for g in all_groups)
    edges = _bin_edges(float(max_steps), float(min_steps))
    frames = []
    for g in all_groups:
        base = {"algorithm": display_label(g), "role": "reference" if g.reference else "learner"}
        if g.reference:
            s = _summary(trial_scores(g.episodes))
            frames.append(pd.DataFrame([{**base, "source": "reference (all episodes)",
                                         "steps": np.nan, "success_rate": s["success_rate"],
                                         "crash_rate": s["crash_rate"],
                                         "energy_gain_per_step": s["energy_gain_per_step"],
                                         "n_episodes": len(g.episodes)}]))
            continue
        frames.append(_binned(g.episodes, edges).assign(**base, source="training episodes"))
        if g.kind in SB3_KINDS:
            ev = group_evals(g)
            if not ev.empty:
                per = ev.groupby("steps").agg(
                    success_rate=("termination", lambda t: np.mean(t == "success")),
                    crash_rate=("termination", lambda t: np.mean(t == "crash")),
                    energy_gain_per_step=("mean_energy_gain_per_step", "mean"),
                    n_episodes=("termination", "size")).reset_index()
                per = per[per["steps"] > 0]  # step 0 has no place on a log axis
                frames.append(per.assign(**base, source="held-out evaluation"))
    cols = ["algorithm", "role", "source", "steps", "success_rate", "crash_rate",
            "energy_gain_per_step", "n_episodes"]
    return pd.concat(frames, ignore_index=True)[cols]


def efficiency_figure(curves: pd.DataFrame, gp_budget: float | None) -> Figure:
    """Success rate and energy gain per step against env steps (log axis)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    names = list(dict.fromkeys(curves["algorithm"]))
    for ax, col, label in ((axes[0], "success_rate", "success rate"),
                           (axes[1], "energy_gain_per_step",
                            "mean specific energy gain per step (J/kg)")):
        for i, name in enumerate(names):
            c = curves[curves["algorithm"] == name]
            colour = f"C{i % 10}"
            ref = c[c["source"].str.startswith("reference")]
            if len(ref):
                ax.axhline(ref[col].iloc[0], color=colour, ls="--", lw=1.1, label=name)
                continue
            tr = c[c["source"] == "training episodes"]
            ax.plot(tr["steps"], tr[col], color=colour, lw=1.5, label=f"{name} (training)")
            ev = c[c["source"] == "held-out evaluation"]
            if len(ev):
                ax.plot(ev["steps"], ev[col], color=colour, ls=":", marker="o", ms=3,
                        label=f"{name} (held-out, deterministic)")
        if gp_budget is not None:
            ax.axvline(gp_budget, color="grey", lw=0.8, ls="-.")
        ax.set_xscale("log")
        ax.set_xlabel("environment steps of a trial")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylim(-0.02, 1.02)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle("Sample efficiency: training episodes pooled over trials in log-spaced bins of "
                 "the steps at their end; references dashed; grey: the GP's budget", fontsize=9)
    rows = (len(labels) + 3) // 4
    fig.tight_layout(rect=(0.0, 0.035 * rows + 0.02, 1.0, 0.96))
    return fig


# ---------------------------------------------------------------------------------------------
# the section


def write_section(runset: RunSet, out: Path) -> tuple[list[Path], list[Section]]:
    """Write the baselines tables and figure into ``out``; (files, report sections)."""
    from soarbench.report import figures

    files: list[Path] = []
    sections: list[Section] = []
    budget = budget_table(runset)
    head = headline_table(budget)
    note = misleading_note(head)
    cap = (f"Headline: {NCR} (NCR) = (successes - crashes) / episodes, per trial, mean over "
           "trials with a 95 % Student-t interval; GP learners over their last "
           f"{LAST_EPISODES} episodes, deep RL's final evaluation on held-out starts, the "
           "references over all their episodes. The paper's energy gain per step and its rank "
           "beside it. " + note)
    f = write_table(head, out, "baselines_headline", f"Baselines, ranked. {cap}", digits=2)
    files += f
    sections.append(Section(f"Baselines: {NCR}", cap, table=head, files=tuple(f)))

    gp_budget, why = gp_budget_steps(runset)
    cap = ("Each learner at the GP's budget (the mean env steps of an egp_full trial) and at its "
           "full budget; training episodes and, for deep RL, the deterministic policy on "
           "held-out starts. Wall time per trial and core time of the group (one core per "
           "trial); at the GP's budget, the wall time of the training episodes within it. "
           "Timings depend on the machine and its load." + (f" ({why}.)" if why else ""))
    f = write_table(budget, out, "baselines_budget", f"Budgets. {cap}", digits=2)
    files += f
    sections.append(Section("Baselines: at the GP's budget and at their own", cap, table=budget,
                            files=tuple(f)))

    curves = efficiency_curves(runset)
    csv = out / "curves_sample_efficiency.csv"
    curves.to_csv(csv, index=False)
    f = figures.save(efficiency_figure(curves, gp_budget), out, "figure_sample_efficiency")
    files += [csv, *f]
    sections.append(Section("Baselines: sample efficiency",
                            "Success rate and energy gain per step against the env steps of a "
                            "trial (log axis); GP learners over their episodes, deep RL over its "
                            "budget (training, and the held-out evaluations), references as "
                            "horizontal lines.", image=f[0], files=(*f, csv)))
    return files, sections
