"""The report's input: finished runs, grouped into trials of one configuration.

### Description
Reads the run database (docs/design.md section 4) through ``soarbench.store``'s reading API
(load_runs, load_episodes, load_config, RunStore.read_steps); a Parquet file is opened on its own
only to name it when the store's bulk read fails. Runs are grouped by their seed-free
``group_hash``: two groups that differ in anything but the seed are never pooled. Runs that are
not COMPLETED are listed and left out.

### Errors
Every problem the user must fix raises :class:`ReportError` with one line naming the file or run.
With ``skip_bad`` a corrupt or unreadable run is left out instead, with a note saying why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from soarbench import store
from soarbench.config import REFERENCE_KINDS, SB3_KINDS

# the episode table's columns, the store's schema (docs/design.md section 4): the report reads
# them all, and the store refuses a table that lacks one
EPISODE_COLUMNS = store.EPISODE_COLUMNS
STEP_COLUMNS = ("episode", "step", "x_m", "y_m", "alt_m", "airspeed_mps", "termination")  # figures'



class ReportError(Exception):
    """A problem with the input that stops the report; the message is one line."""


@dataclass
class Group:
    """The COMPLETED trials of one configuration (one group_hash), ordered by seed."""

    group_hash: str
    agent: str  # the agent's config name (run.json "agent")
    kind: str  # agent.kind: "gp_sarsa", or a reference policy's ("random", "expert", "constant")
    label: str  # unique display label
    runs: pd.DataFrame  # one row per COMPLETED trial: run_id, seed, path, ...
    episodes: pd.DataFrame  # episode-table rows of those trials
    config: dict  # the agent fields of the group's config (equal across its trials)
    excluded: list[str] = field(default_factory=list)  # "run_id (STATUS)" left out

    @property
    def reference(self) -> bool:
        """A reference policy (random, expert, a constant), not a learner."""
        return self.kind in REFERENCE_KINDS or self.agent in REFERENCE_KINDS

    @property
    def n_trials(self) -> int:
        return len(self.runs)

    @property
    def n_episodes(self) -> int:
        return int(self.episodes["episode"].max()) if len(self.episodes) else 0

    def matrix(self, column: str) -> np.ndarray:
        """Episode-table column as (n_trials, n_episodes), trials in seed order."""
        wide = self.episodes.pivot(index="run_id", columns="episode", values=column)
        return wide.loc[list(self.runs["run_id"])].to_numpy()


@dataclass
class RunSet:
    """Everything the report read: the groups and one-line notes on what was left out."""

    runs_dir: Path
    records: pd.DataFrame  # every run record found, any status
    groups: list[Group]  # the agents run for a number of episodes (the paper's tables)
    notes: list[str]
    # the deep-RL baselines (a step budget: their trials have different episode counts), shown
    # in the baselines section only (report/baselines.py)
    budget_groups: list[Group] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# reading: soarbench.store's reading API, and a diagnosis that names a bad file




def read_parquet(path: Path, skip_bad: bool = False) -> pd.DataFrame | None:
    """One Parquet file; a missing or corrupt one raises ReportError naming it (skip_bad: None)."""
    try:
        return pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a torn file
        if skip_bad:
            return None
        raise ReportError(f"corrupt or unreadable Parquet file {path}: {exc}") from exc


def _read_episodes(runs_dir: Path, done: pd.DataFrame, skip_bad: bool, bulk: bool = True
                   ) -> tuple[pd.DataFrame, set[str]]:
    """Episode tables of the COMPLETED runs in ``done``; (rows, run_ids of unreadable runs).

    One bulk read through the store (``bulk``: no run is in two folders, so the store reads the
    runs of ``done``); only when it fails, or without ``bulk``, is each run's file read on its
    own, to name the bad one (or leave it out with ``skip_bad``).
    """
    if bulk:
        try:
            eps = store.load_episodes(str(runs_dir), status="COMPLETED")
            return eps[eps["run_id"].isin(done["run_id"])], set()
        except Exception:  # a corrupt file somewhere: find and name it below
            pass
    frames, bad = [], set()
    for r in done.itertuples():
        ep = read_parquet(Path(r.path) / store.EPISODES_FILE, skip_bad=skip_bad)
        if ep is None:
            bad.add(r.run_id)
        else:
            frames.append(ep.assign(run_id=r.run_id))
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()), bad


def _one_copy_per_run(records: pd.DataFrame, damaged: dict[str, str], skip_bad: bool
                      ) -> tuple[pd.DataFrame, list[str]]:
    """One record per run id (``store.chosen_copies``, a damaged copy avoided) and a note for
    each run found in several folders (two databases merged, a sweep folder copied).

    The copies' logs are compared (``store.differing_log``: step logs, episode and evaluation
    tables, every column but the timing ones; a copy not COMPLETED over the episodes it holds):
    equal ones are one trial, counted once; copies that differ raise, since which one is right
    is the user's call. A copy not COMPLETED, or damaged, is named and left out.
    """
    dup = store.copied(records)
    if not dup.any():
        return records, []
    chosen = store.chosen_copies(records, avoid=frozenset(damaged))
    notes = []
    for run_id, copies in records[dup].groupby("run_id", sort=True):
        kept = chosen[chosen["run_id"] == run_id].iloc[0]
        why = []
        for c in copies[copies["path"] != kept["path"]].itertuples():
            if c.path in damaged:
                why.append(f"{c.path} (damaged: {damaged[c.path]})")
                continue
            if kept["status"] != store.COMPLETED:  # no COMPLETED copy: nothing to hold to
                why.append(f"{c.path} ({c.status})")
                continue
            finished = c.status == store.COMPLETED  # kept is COMPLETED here
            try:  # a copy not finished must hold the start of the same logs
                what = store.differing_log(kept["path"], c.path, start=not finished)
            except Exception as exc:  # pyarrow raises several types for a torn file
                if not finished:  # left out, as before this check (a torn kept copy
                    # stops the report where its logs are read)
                    torn = "" if _logs_read(c.path) else ", unreadable log"
                    why.append(f"{c.path} ({c.status}{torn})")
                    continue
                if not skip_bad:
                    raise ReportError(f"run {run_id}: a copy's log is unreadable "
                                      f"({kept['path']} or {c.path}): {exc}") from exc
                if not _logs_read(kept["path"]) and _logs_read(c.path):
                    # the copy chosen is the torn one: the run is counted from this one
                    why.append(f"{kept['path']} (unreadable log)")
                    chosen = pd.concat([chosen[chosen["path"] != kept["path"]],
                                        records.loc[[c.Index]]])
                    kept = records.loc[c.Index]
                else:
                    why.append(f"{c.path} (unreadable log)")
                continue
            if what:
                raise ReportError(store.differ_message(kept, records.loc[c.Index], what))
            why.append(f"{c.path} (equal logs)" if finished
                       else f"{c.path} ({c.status}: the start of the same logs)")
        notes.append(f"run {run_id} ({kept['agent']} seed {kept['seed']}) is in "
                     f"{len(copies)} folders: counted once, from {kept['path']}; left out "
                     f"{', '.join(why)}")
    return chosen, notes


def _logs_read(path: str) -> bool:
    """Whether a run's step log, episode and evaluation tables read whole."""
    run = store.RunStore(path)
    try:
        for read in (run.read_steps, run.read_episodes, run.read_evals):
            read().to_pandas()
    except Exception:  # pyarrow raises several types for a torn file
        return False
    return True


def load_config_dict(run_path: str | Path) -> dict:
    """The run's resolved config (store.load_config) as a plain dict; {} if it has none."""
    from omegaconf import OmegaConf

    try:
        cfg = store.load_config(run_path)
    except FileNotFoundError:
        return {}
    return OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)  # type: ignore


def load_steps(run_path: str | Path, skip_bad: bool = False,
               columns: tuple[str, ...] = STEP_COLUMNS) -> pd.DataFrame | None:
    """The step log of one run (by default the columns the figures use); None if bad and
    ``skip_bad``. Read from the run's own directory: no scan of the other run records."""
    try:
        steps = store.RunStore(run_path).read_steps(list(columns)).to_pandas()
    except Exception as exc:  # pyarrow raises several types for a torn file
        if skip_bad:
            return None
        raise ReportError(f"corrupt or unreadable step log in {run_path}: {exc}") from exc
    if steps.empty:
        if skip_bad:
            return None
        raise ReportError(f"no step log in {run_path} (steps.parquet missing or empty)")
    return steps


# ---------------------------------------------------------------------------------------------
# grouping


def load_runset(runs_dir: str | Path, skip_bad: bool = False,
                damaged: dict[str, str] | None = None) -> RunSet:
    """Read, check and group every run under ``runs_dir``; ``damaged`` (run folder -> reason,
    the store's checked loader) are left out, each named in the notes."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        what = "is a file, not a folder" if runs_dir.exists() else "does not exist"
        raise ReportError(f"runs directory {runs_dir} {what}")
    notes: list[str] = []
    records = store.load_runs(str(runs_dir))
    if records.empty:
        raise ReportError(
            f"no runs in {runs_dir}: expected <sweep>/<job>/run.json files written by "
            "'soarbench train'"
        )
    missing = {"run_id", "status", "agent", "seed", "group_hash", "path"} - set(records.columns)
    if missing:
        raise ReportError(f"run records in {runs_dir} lack field(s) {sorted(missing)}")
    damaged = damaged or {}
    known = set(records["path"])
    # a damaged run without a readable record belongs to no group: named on its own
    notes += [f"skipped damaged run {path}: {why}" for path, why in damaged.items()
              if path not in known]
    n_records = len(records)
    records, copy_notes = _one_copy_per_run(records, damaged, skip_bad)
    notes += copy_notes
    damaged_ids = {r.run_id: damaged[r.path] for r in records.itertuples() if r.path in damaged}
    all_episodes, bad = _read_episodes(runs_dir, records[records["status"] == "COMPLETED"],
                                       skip_bad, bulk=len(records) == n_records)
    shown = _shown_status(records)

    groups: list[Group] = []
    budget_groups: list[Group] = []
    for ghash, recs in records.groupby("group_hash", sort=True):
        recs = recs.sort_values(["seed", "run_id"])
        excluded = [f"{r.run_id} ({shown[r.path]})" for r in recs.itertuples()
                    if r.status != "COMPLETED" and r.run_id not in damaged_ids]
        excluded += [f"{r} (damaged, skipped: {damaged_ids[r]})"
                     for r in recs["run_id"] if r in damaged_ids and r not in bad]
        excluded += [f"{r} (corrupt episodes.parquet, skipped)"
                     for r in recs["run_id"] if r in bad]
        bad_or_damaged = bad | set(damaged_ids)
        done = recs[(recs["status"] == "COMPLETED") & ~recs["run_id"].isin(bad_or_damaged)]
        empty = sorted(set(done["run_id"]) - set(all_episodes.get("run_id", ())))
        if empty and not skip_bad:
            raise ReportError(f"COMPLETED run(s) {', '.join(empty)} in {runs_dir} have no "
                              "episode rows (episodes.parquet missing or empty)")
        excluded += [f"{r} (no episode rows, skipped)" for r in empty]
        done = done[~done["run_id"].isin(empty)]
        agent = str(recs["agent"].iloc[0])
        if recs["agent"].nunique() != 1:
            raise ReportError(f"group {ghash}: runs name different agents {sorted(recs['agent'])}")
        if excluded:
            notes.append(
                f"{agent} [{ghash[:8]}]: left out {len(excluded)} run(s): {', '.join(excluded)}; "
                f"{len(done)} trial(s) remain"
            )
        if done.empty:
            continue
        episodes = all_episodes[all_episodes["run_id"].isin(done["run_id"])]
        episodes = episodes[list(EPISODE_COLUMNS)].reset_index(drop=True)
        episodes["success"] = (episodes["termination"] == "success").astype(float)
        cfg = load_config_dict(done["path"].iloc[0])
        agent_cfg = dict(cfg.get("agent", {})) if cfg else {}
        kind = str(agent_cfg.get("kind", agent if agent in REFERENCE_KINDS else "gp_sarsa"))
        if kind in SB3_KINDS:
            budget_groups.append(Group(str(ghash), agent, kind, agent, done.reset_index(drop=True),
                                       episodes, agent_cfg, excluded))
            continue
        counts = episodes.groupby("run_id")["episode"].nunique()
        if counts.nunique() != 1:
            raise ReportError(
                f"{agent} [{ghash[:8]}]: trials logged different episode counts "
                f"({dict(counts)}); a COMPLETED group must be complete"
            )
        if episodes.duplicated(["run_id", "episode"]).any():
            raise ReportError(f"{agent} [{ghash[:8]}]: an episode is logged twice in one run")
        groups.append(
            Group(ghash, agent, kind, agent, done.reset_index(drop=True), episodes, agent_cfg,
                  excluded)
        )
        if len(done) == 1:
            notes.append(f"{agent} [{ghash[:8]}]: a single trial: no interval")

    if not groups and not budget_groups:
        status = pd.Series([shown[p] for p in records["path"]]).value_counts().to_dict()
        raise ReportError(
            f"no COMPLETED runs in {runs_dir} ({len(records)} run(s): "
            + ", ".join(f"{n} {s}" for s, n in status.items()) + ")"
        )
    _label(groups)
    _label(budget_groups)
    # learners first in the paper's order, then the reference policies
    order = ["egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy"]
    groups.sort(key=lambda g: (g.reference, order.index(g.agent) if g.agent in order else 99,
                               g.agent, g.group_hash))
    return RunSet(runs_dir, records, groups, notes, budget_groups)


def _shown_status(records: pd.DataFrame) -> dict[str, str]:
    """Each record's status by its path, ``RUNNING (dead)`` for a RUNNING one whose job no
    longer runs (the liveness rules, as ``soarbench runs`` shows it): that run waits for a
    train to resume it, not for its job to end. Only a record read again RUNNING is judged:
    one that ended meanwhile, or whose folder is gone, stays RUNNING (its job was never seen
    dead)."""
    shown = dict(zip(records["path"], records["status"].astype(str), strict=True))
    for path in records.loc[records["status"] == store.RUNNING, "path"]:
        record = store.read_json(Path(path) / store.RECORD) or {}
        if record.get("status") == store.RUNNING and not store.is_alive(record):
            shown[path] = "RUNNING (dead)"
    return shown


def _label(groups: list[Group]) -> None:
    """Agent name as the label; where one agent has several groups, a constant policy's action
    (``agent=constant agent.action=K``) or else a short group hash is appended."""
    names = pd.Series([g.agent for g in groups])
    for g, dup in zip(groups, names.duplicated(keep=False), strict=True):
        action = g.config.get("action")
        if dup and g.kind == "constant" and action is not None:
            g.label = f"{g.agent} [action {action}]"
        else:
            g.label = f"{g.agent} [{g.group_hash[:8]}]" if dup else g.agent
