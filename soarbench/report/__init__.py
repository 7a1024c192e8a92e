"""``soarbench report``: finished runs -> the paper's tables and figures, with intervals.

### Description
:func:`build_report` reads a run database (docs/design.md section 4), groups the COMPLETED runs by
their seed-free group hash (trials of one configuration), and writes into ``out_dir``:

| file | what |
|---|---|
| ``table1_observations.{md,csv,tex}`` | paper Table 1: observations, BV size at a trial's end |
| ``table2_terminations.{md,csv,tex}`` | paper Table 2: terminations summed over trials, + timeout |
| ``claims.{md,csv,tex}`` | the paper's section-8 claims, each holds yes/no, with its numbers |
| ``final_episode.{md,csv,tex}`` | last episode of each curve: mean [t] and IQM [bootstrap] |
| ``compute.{md,csv,tex}`` | wall time per trial, core time, decision time at the largest N |
| ``curves_{reward,energy,cumsteps}.csv`` | exactly what Figures 4-6 draw |
| ``figure4_reward``, ``figure5_energy``, ``figure6_cumsteps`` ``.{png,pdf}`` | paper Figures 4-6 |
| ``figure_success.{png,pdf}``, ``curves_success.csv`` | success rate per episode (not in paper) |
| ``baselines_*``, ``figure_sample_efficiency`` | the baselines section (``report/baselines.py``) |
| ``figure7_value.{png,pdf}`` | paper Figure 7: max_a Q over distance and bearing, 4 airspeeds |
| ``figure8_paths3d``, ``figure9_paths_top`` ``.{png,pdf}`` | paper Figures 8-9 |
| ``index.md``, ``index.html`` | groups, trials, interval, config, notes; html self-contained |

### Arguments
- ``ci``: "t" (the paper's: mean over trials, 95 % Student-t) or "bootstrap" (the robustness
  view: interquartile mean, 95 % BCa bootstrap from a fixed random state) for Figures 4-6.
- ``skip_bad``: leave out damaged runs (the store's checked loader: unreadable or incomplete
  records, row counts that disagree, a checkpoint of another run) and corrupt files, each named
  in the report's notes, instead of stopping with :class:`ReportError` naming every one.

### Atomic
The report is built in a hidden folder beside ``out_dir`` and moved into place when whole: a
failure or a kill while building leaves ``out_dir`` as it was. Into an existing ``out_dir`` the
files are moved one by one (milliseconds) under a marker file ``.report-incomplete``, removed
when the last is in; other files there (notes, scripts) stay.
- ``figure7_run``: run_id or run directory of the trial for Figures 7-9; default the lowest-seed
  trial of ``egp_full`` (else of the first learner).
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from soarbench import store
from soarbench.report import baselines, claims, figures, tables
from soarbench.report.data import ReportError, RunSet, load_config_dict, load_runset, load_steps
from soarbench.report.html import Section, config_text, write_index
from soarbench.report.stats import BOOTSTRAP_RESAMPLES
from soarbench.report.value import load_q_values
from soarbench.store.liveness import pid_exists

__all__ = ["ReportError", "ReportResult", "build_report"]

log = logging.getLogger(__name__)

TRAJECTORY_EPISODES = (1, 20, 50)  # paper Figures 8-9; 50 becomes the last episode if fewer
FIG7_GRID = (61, 73)  # distance x bearing points of Figure 7
# paper section 8.3, one eGP-SARSA(lambda) trial (soarbench/paper_values/README.md)
PAPER_EPISODES = {20: "107 steps, 12.6 J/kg per step, success",
                  50: "107 steps, 15.1 J/kg per step"}


@dataclass
class ReportResult:
    """What build_report wrote."""

    out_dir: Path
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # one line each: left out, single trial, ...
    skipped: dict[str, str] = field(default_factory=dict)  # figure name -> reason


def _pick_run(runset: RunSet, figure7_run: str | None):
    """(group, run row) of the trial shown in Figures 7-9."""
    if figure7_run is not None:
        for g in runset.groups:
            for r in g.runs.itertuples():
                if str(figure7_run) == str(r.run_id) or \
                        Path(str(figure7_run)).resolve() == Path(r.path).resolve():
                    if g.reference:  # asked for by name: not silently left without Figure 7
                        raise ReportError(
                            f"figure7_run {figure7_run!r} is a run of {g.agent}, a reference "
                            "policy: it has no value function for Figure 7; give a learner's "
                            "run (e.g. egp_full)")
                    return g, r
        raise ReportError(
            f"figure7_run {figure7_run!r} is not a COMPLETED run in {runset.runs_dir}")
    learners = [g for g in runset.groups if not g.reference]
    pool = [g for g in learners if g.agent == "egp_full"] or learners or runset.groups
    g = pool[0]
    return g, next(g.runs.itertuples())


def _group_steps(runset: RunSet, skip_bad: bool) -> dict[str, pd.DataFrame]:
    """n_obs and decision_ms of every step of each group's trials, one read per run."""
    out = {}
    for g in runset.groups:
        frames = [load_steps(r.path, skip_bad=skip_bad, columns=("n_obs", "decision_ms"))
                  for r in g.runs.itertuples()]
        frames = [f for f in frames if f is not None]
        out[g.group_hash] = (pd.concat(frames, ignore_index=True) if frames else
                             pd.DataFrame({"n_obs": [], "decision_ms": []}))
    return out


def _groups_table(runset: RunSet, ci: str) -> pd.DataFrame:
    method = {"t": "mean, 95 % Student-t across trials",
              "bootstrap": "IQM, 95 % BCa bootstrap across trials"}[ci]
    return pd.DataFrame([{
        "algorithm": tables.display_label(g), "group_hash": g.group_hash[:12],
        "trials": g.n_trials, "seeds": " ".join(str(s) for s in g.runs["seed"]),
        "episodes": g.n_episodes, "left_out": "; ".join(g.excluded),
        "interval": method if g.n_trials > 1 else "none (single trial)",
        "config": config_text(g.config),
    } for g in runset.groups])


def _trial_episodes(runset) -> pd.DataFrame:
    """Every group's episode rows with its label as ``agent`` and each trial's ``seed``."""
    parts = []
    for g in runset.groups:
        seeds = g.runs.set_index("run_id")["seed"]
        e = g.episodes[["run_id", "episode", "termination", "mean_energy_gain_per_step"]].copy()
        e["agent"], e["seed"] = g.label, e["run_id"].map(seeds).astype(int)
        parts.append(e)
    return pd.concat(parts, ignore_index=True)


def build_report(runs_dir="runs", out_dir="report", ci: str = "t", skip_bad: bool = False,
                 figure7_run: str | None = None,
                 n_resamples: int = BOOTSTRAP_RESAMPLES) -> ReportResult:
    """Write the report of every finished run under ``runs_dir`` into ``out_dir``.

    Raises ReportError (one line) on an empty or missing runs directory, no COMPLETED run, a
    corrupt file (unless ``skip_bad``), a bad ``ci`` or an unknown ``figure7_run``.
    """
    if ci not in tables.CI_METHODS:
        raise ReportError(f"ci must be one of {', '.join(tables.CI_METHODS)}; got {ci!r}")
    # read and check every input before writing anything: a bad input leaves no half report
    # the runs it would read: COMPLETED records, and records too damaged to tell (an unfinished
    # run is left out whole or not); logs=True: a COMPLETED run's step log, which the report
    # reads, checked by its SHA-256 too
    damaged = store.damaged_runs(runs_dir, logs=True)
    if damaged and not skip_bad:
        raise ReportError(f"{len(damaged)} corrupt or damaged run(s) under {runs_dir}: "
                          + "; ".join(damaged.values())
                          + " (soarbench verify lists them; --skip-bad reports without them)")
    runset = load_runset(runs_dir, skip_bad=skip_bad, damaged=damaged)
    if not runset.groups:
        raise ReportError(f"only deep-RL runs in {runs_dir}: the report needs an agent run for "
                          "episodes beside them (a GP learner or a reference policy, e.g. "
                          "agent=constant_straight)")
    group, run = _pick_run(runset, figure7_run)
    who = f"{tables.display_label(group)}, seed {run.seed} ({run.run_id})"
    cfg = load_config_dict(run.path)
    steps = load_steps(run.path, skip_bad=skip_bad)
    final = Path(out_dir)
    out = _building_dir(final)
    try:
        res = _write_report(out, runset, ci, skip_bad, n_resamples, group, run, who, cfg, steps)
        _publish(out, final)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    res.out_dir = final
    res.files = [final / f.name for f in res.files]
    return res


def _building_dir(final: Path) -> Path:
    """A fresh hidden folder beside ``final`` for the report under construction."""
    final.parent.mkdir(parents=True, exist_ok=True)
    for old in final.parent.glob(f".{final.name}.building-*"):
        pid = old.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not pid_exists(int(pid)):
            shutil.rmtree(old, ignore_errors=True)  # left by a killed report
    out = final.parent / f".{final.name}.building-{os.getpid()}"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    return out


INCOMPLETE_MARKER = ".report-incomplete"


def _publish(built: Path, final: Path) -> None:
    """Move the whole report in ``built`` to ``final`` (see the module docstring)."""
    if not final.exists():
        os.rename(built, final)  # one atomic rename
        return
    marker = final / INCOMPLETE_MARKER
    marker.write_text("soarbench report was moving a new report into this folder when it "
                      "stopped: its files are a mix of two reports; rerun soarbench report\n")
    for f in sorted(built.iterdir()):
        os.replace(f, final / f.name)
    marker.unlink()
    built.rmdir()


def _write_report(out: Path, runset: RunSet, ci: str, skip_bad: bool, n_resamples: int, group,
                  run, who: str, cfg: dict, steps) -> ReportResult:
    res = ReportResult(out, notes=list(runset.notes))
    sections: list[Section] = []

    t1, t2 = tables.table1(runset), tables.table2(runset)
    for df, name, title, cap in (
        (t1, "table1_observations", "Table 1: observations and training inputs",
         "Mean over trials of the observations (n_obs) and training-set size (bv_size) at the end "
         "of a trial, 95 % Student-t interval, beside the paper's Table 1 (paper_*)."),
        (t2, "table2_terminations", "Table 2: episode terminations",
         "Terminations summed over all trials and episodes, beside the paper's Table 2 (paper_*: "
         "10 trials x 50 episodes; the paper has no timeout column)."),
    ):
        files = tables.write_table(df, out, name, f"{title}. {cap}")
        res.files += files
        sections.append(Section(title, cap, table=df, files=tuple(files)))

    t_curves = {}  # the paper's statistic, which the claims are checked on
    for key, name, title in (("reward", "figure4_reward", "Figure 4: Average reward"),
                             ("energy", "figure5_energy", "Figure 5: Average specific energy gain"),
                             ("success", "figure_success", "Success rate per episode (not in the "
                              "paper)"),
                             ("cumsteps", "figure6_cumsteps", "Figure 6: Cumulative steps")):
        curves = tables.curve_table(runset, key, ci, n_resamples=n_resamples)
        t_curves[key] = curves if ci == "t" else tables.curve_table(runset, key, "t")
        csv = out / f"curves_{key}.csv"
        curves.to_csv(csv, index=False)
        fig = figures.curve_figure(curves, tables.METRICS[key][1], title)
        files = figures.save(fig, out, name)
        res.files += [csv, *files]
        sections.append(Section(title,
                                "Intervals every 5 episodes, offset by one episode per agent, all "
                                "at the last episode; reference policies dashed.",
                                image=files[0], files=(*files, csv)))

    checked = claims.check_claims(t1, t2, t_curves["reward"], t_curves["energy"],
                                  trials=claims.per_trial(_trial_episodes(runset)))
    cap = ("The paper's section-8 claims checked on these runs (Student-t intervals; 'n/a' when an "
           "agent the claim names is missing).")
    files = tables.write_table(checked, out, "claims", f"Claims of the paper. {cap}")
    res.files += files
    sections.append(Section("Claims of the paper", cap, table=checked, files=tuple(files)))

    fin = tables.final_table(runset, n_resamples=n_resamples)
    files = tables.write_table(fin, out, "final_episode", "Final episode, per metric: mean with "
                               "95 % Student-t interval, IQM with 95 % BCa bootstrap interval.")
    res.files += files
    sections.append(Section("Robustness: final episode",
                            "Mean [t_lo, t_hi] (the paper's statistic) beside the interquartile "
                            "mean [boot_lo, boot_hi] (bootstrap, fixed random state).",
                            table=fin, files=tuple(files)))

    comp = tables.compute_table(runset, _group_steps(runset, skip_bad))
    cap = ("Wall time of a trial (run records, all attempts), core time of the group, and the "
           "decision time per step: mean, median, and median over the steps with n_obs within "
           f"{100 * (1 - tables.MAX_N_FRACTION):.0f} % of the group's largest n_obs; "
           "decision_share: the decisions' part of the episodes' time (the rest: env step and "
           "learning update); checkpoint_share: the episode loop's waits for checkpoints as a "
           "part of episodes plus those waits (the commits behind the next episode not "
           "included; blank for runs that did not record them). Timings depend on the "
           "machine and its load.")
    files = tables.write_table(comp, out, "compute", f"Compute. {cap}", digits=2)
    res.files += files
    sections.append(Section("Compute", cap, table=comp, files=tuple(files)))

    files, extra = baselines.write_section(runset, out)
    res.files += files
    sections += extra

    sections += _figure7(res, out, run.path, steps, cfg, who)
    sections += _figures89(res, out, run, steps, cfg, group, who)

    res.notes += [f"{name} skipped: {why}" for name, why in res.skipped.items()]
    for note in res.notes:  # also in index.md/html; logged so a CLI run shows them on stderr
        log.warning(note)
    res.files += list(write_index(out, f"soarbench report: {runset.runs_dir}",
                                  _groups_table(runset, ci), res.notes, sections))
    return res


def _thermal_and_box(cfg: dict) -> tuple[dict, float]:
    from dataclasses import asdict

    from soarbench.config import EnvConfig, ThermalConfig

    thermal = {**asdict(ThermalConfig()), **cfg.get("thermal", {})}
    env = {**asdict(EnvConfig()), **cfg.get("env", {})}
    return thermal, float(env["box_m"])


def _figure7(res: ReportResult, out: Path, run_path, steps: pd.DataFrame | None, cfg: dict,
             who: str) -> list[Section]:
    q_values, why = load_q_values(run_path)
    if q_values is None:
        res.skipped["Figure 7"] = why
        return []
    thermal, box_m = _thermal_and_box(cfg)
    cx, cy = thermal["centre_x_m"], thermal["centre_y_m"]
    # r_therm spans 0 to the farthest box corner (docs/design.md section 2, the GP input box)
    r_max = max(np.hypot(cx - x, cy - y) for x in (0, box_m) for y in (0, box_m))
    r_m = np.linspace(0.0, r_max, FIG7_GRID[0])
    psi = np.linspace(-np.pi, np.pi, FIG7_GRID[1])
    grids = {v: figures.value_grid(q_values, r_m, psi, v) for v in figures.FIG7_AIRSPEEDS_MPS}
    fig = figures.value_figure(grids, r_m, psi,
                               f"Figure 7: learned value at the best action, {who}")
    files = figures.save(fig, out, "figure7_value")
    res.files += files
    crash_v = steps.loc[steps["termination"] == "crash", "airspeed_mps"] if steps is not None \
        else pd.Series(dtype=float)
    crash_txt = (f"slowest airspeed at a crash in this trial: {crash_v.min():.1f} m/s"
                 if len(crash_v) else "no crash in this trial")
    return [Section("Figure 7: learned value function",
                    f"max over the 9 actions of the GP posterior mean, {who}; {crash_txt} "
                    "(paper, one eGP trial: 30.9 m/s).", image=files[0], files=tuple(files))]


def _figures89(res: ReportResult, out: Path, run, steps: pd.DataFrame | None, cfg: dict, group,
               who: str) -> list[Section]:
    if steps is None:
        res.skipped["Figures 8-9"] = f"the step log of {run.path} is missing or corrupt"
        return []
    n = group.n_episodes
    eps = sorted({e for e in TRAJECTORY_EPISODES[:-1] if e <= n}
                 | {min(TRAJECTORY_EPISODES[-1], n)})
    thermal, box_m = _thermal_and_box(cfg)
    starts = group.episodes[group.episodes["run_id"] == run.run_id]
    f8, f9 = figures.trajectory_figures(steps, eps, thermal, box_m, who, starts)
    files8 = figures.save(f8, out, "figure8_paths3d")
    files9 = figures.save(f9, out, "figure9_paths_top")
    res.files += files8 + files9
    rows = starts.set_index("episode")
    eps_txt = "; ".join(
        f"episode {e}: {int(rows.loc[e, 'steps'])} steps, "
        f"{rows.loc[e, 'mean_energy_gain_per_step']:.1f} J/kg per step, "
        f"{rows.loc[e, 'termination']}"
        + (f" (paper, one eGP trial: {PAPER_EPISODES[e]})" if e in PAPER_EPISODES else "")
        for e in eps)
    return [Section("Figure 8: flight paths", f"{who}. {eps_txt}.", image=files8[0],
                    files=tuple(files8)),
            Section("Figure 9: top view", f"{who}. {eps_txt}.", image=files9[0],
                    files=tuple(files9))]
