"""The report's input: finished runs, grouped into trials of one configuration.

### Description
Reads the run database (DESIGN.md section 4) through ``soarbench.store`` when it provides the
reading API, and directly from the documented files (``run.json``, ``episodes.parquet``,
``steps.parquet``, ``.hydra/config.yaml``) otherwise, so the report works on any directory that
follows the contract. Runs are grouped by their seed-free ``group_hash``: two groups that differ in
anything but the seed are never pooled. Runs that are not COMPLETED are listed and left out.

### Errors
Every problem the user must fix raises :class:`ReportError` with one line naming the file or run.
With ``skip_bad`` a corrupt or unreadable run is left out instead, with a note saying why.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

REFERENCE_KINDS = ("random", "expert")  # reference policies: drawn dashed, "(not learning)"
TERMINATIONS = ("success", "crash", "lateral", "timeout")
EPISODE_COLUMNS = (
    "run_id", "episode", "steps", "total_reward", "mean_reward_per_step",
    "mean_energy_gain_per_step", "termination", "n_obs", "bv_size",
)  # the columns the report uses (of DESIGN.md section 4's episode table)
STEP_COLUMNS = ("episode", "step", "x_m", "y_m", "alt_m", "airspeed_mps", "termination")


class ReportError(Exception):
    """A problem with the input that stops the report; the message is one line."""


@dataclass
class Group:
    """The COMPLETED trials of one configuration (one group_hash), ordered by seed."""

    group_hash: str
    agent: str  # the agent's config name (run.json "agent")
    kind: str  # agent.kind: "gp_sarsa", "random" or "expert"
    label: str  # unique display label
    runs: pd.DataFrame  # one row per COMPLETED trial: run_id, seed, path, ...
    episodes: pd.DataFrame  # episode-table rows of those trials
    config: dict  # the agent fields of the group's config (equal across its trials)
    excluded: list[str] = field(default_factory=list)  # "run_id (STATUS)" left out

    @property
    def reference(self) -> bool:
        """A reference policy (random / expert), not a learner."""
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
    groups: list[Group]
    notes: list[str]


# ---------------------------------------------------------------------------------------------
# reading single files


def _store():
    """soarbench.store if it has the reading API, else None."""
    try:
        from soarbench import store
    except ImportError:
        return None
    return store if hasattr(store, "load_runs") else None


def _read_records(runs_dir: Path, skip_bad: bool, notes: list[str]) -> pd.DataFrame:
    store = _store()
    if store is not None:
        try:
            df = store.load_runs(str(runs_dir))
        except Exception as exc:  # the store names its own bad file
            raise ReportError(f"cannot read run records in {runs_dir}: {exc}") from exc
        return df.reset_index(drop=True)
    rows = []
    for path in sorted(runs_dir.rglob("run.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            msg = f"corrupt run record {path}: {exc}"
            if not skip_bad:
                raise ReportError(msg) from exc
            notes.append(msg + " (skipped)")
            continue
        rec["path"] = str(path.parent)
        rows.append(rec)
    return pd.DataFrame(rows)


def read_parquet(path: Path, columns=None, skip_bad: bool = False) -> pd.DataFrame | None:
    """One Parquet file; a missing or corrupt one raises ReportError naming it (skip_bad: None)."""
    try:
        return pd.read_parquet(path, columns=list(columns) if columns else None)
    except Exception as exc:  # pyarrow raises several types for a torn file
        if skip_bad:
            return None
        raise ReportError(f"corrupt or unreadable Parquet file {path}: {exc}") from exc


def load_config_dict(run_path: str | Path) -> dict:
    """The run's resolved config as a plain dict (store.load_config, else .hydra/config.yaml)."""
    store = _store()
    if store is not None and hasattr(store, "load_config"):
        cfg = store.load_config(run_path)
        from dataclasses import asdict, is_dataclass

        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
        return asdict(cfg) if is_dataclass(cfg) else dict(cfg)
    path = Path(run_path) / ".hydra" / "config.yaml"
    if not path.exists():
        return {}
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def load_steps(run_path: str | Path, skip_bad: bool = False) -> pd.DataFrame | None:
    """The step log of one run (compacted file, else the per-episode files)."""
    run_path = Path(run_path)
    path = run_path / "steps.parquet"
    if not path.exists():
        parts = sorted((run_path / "steps").glob("episode_*.parquet"))
        if not parts:
            if skip_bad:
                return None
            raise ReportError(f"no step log in {run_path} (steps.parquet missing)")
        frames = [read_parquet(p, STEP_COLUMNS, skip_bad) for p in parts]
        if any(f is None for f in frames):
            return None
        return pd.concat(frames, ignore_index=True)
    return read_parquet(path, STEP_COLUMNS, skip_bad)


# ---------------------------------------------------------------------------------------------
# grouping


def load_runset(runs_dir: str | Path, skip_bad: bool = False) -> RunSet:
    """Read, check and group every run under ``runs_dir``."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        raise ReportError(f"runs directory {runs_dir} does not exist")
    notes: list[str] = []
    records = _read_records(runs_dir, skip_bad, notes)
    if records.empty:
        raise ReportError(
            f"no runs in {runs_dir}: expected <sweep>/<job>/run.json files written by "
            "'soarbench train'"
        )
    missing = {"run_id", "status", "agent", "seed", "group_hash", "path"} - set(records.columns)
    if missing:
        raise ReportError(f"run records in {runs_dir} lack field(s) {sorted(missing)}")

    groups: list[Group] = []
    for ghash, recs in records.groupby("group_hash", sort=True):
        recs = recs.sort_values(["seed", "run_id"])
        done = recs[recs["status"] == "COMPLETED"]
        excluded = [f"{r.run_id} ({r.status})" for r in recs.itertuples()
                    if r.status != "COMPLETED"]
        agent = str(recs["agent"].iloc[0])
        if recs["agent"].nunique() != 1:
            raise ReportError(f"group {ghash}: runs name different agents {sorted(recs['agent'])}")
        frames, keep = [], []
        for r in done.itertuples():
            ep = read_parquet(Path(r.path) / "episodes.parquet", skip_bad=skip_bad)
            if ep is None:
                excluded.append(f"{r.run_id} (corrupt episodes.parquet, skipped)")
                continue
            frames.append(ep.assign(run_id=r.run_id))
            keep.append(r.Index)
        done = done.loc[keep]
        label = agent
        if excluded:
            notes.append(
                f"{agent} [{ghash[:8]}]: left out {len(excluded)} run(s): {', '.join(excluded)}; "
                f"{len(done)} trial(s) remain"
            )
        if done.empty:
            continue
        episodes = pd.concat(frames, ignore_index=True)
        counts = episodes.groupby("run_id")["episode"].nunique()
        if counts.nunique() != 1:
            raise ReportError(
                f"{agent} [{ghash[:8]}]: trials logged different episode counts "
                f"({dict(counts)}); a COMPLETED group must be complete"
            )
        if episodes.duplicated(["run_id", "episode"]).any():
            raise ReportError(f"{agent} [{ghash[:8]}]: an episode is logged twice in one run")
        cfg = load_config_dict(done["path"].iloc[0])
        agent_cfg = dict(cfg.get("agent", {})) if cfg else {}
        kind = str(agent_cfg.get("kind", agent if agent in REFERENCE_KINDS else "gp_sarsa"))
        groups.append(
            Group(ghash, agent, kind, label, done.reset_index(drop=True), episodes, agent_cfg,
                  excluded)
        )
        if len(done) == 1:
            notes.append(f"{agent} [{ghash[:8]}]: a single trial: no interval")

    if not groups:
        status = records["status"].value_counts().to_dict()
        raise ReportError(
            f"no COMPLETED runs in {runs_dir} ({len(records)} run(s): "
            + ", ".join(f"{n} {s}" for s, n in status.items()) + ")"
        )
    _label(groups)
    # learners first in the paper's order, then the reference policies
    order = ["egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy"]
    groups.sort(key=lambda g: (g.reference, order.index(g.agent) if g.agent in order else 99,
                               g.agent, g.group_hash))
    return RunSet(runs_dir, records, groups, notes)


def _label(groups: list[Group]) -> None:
    """Agent name as the label; a short group hash appended where one agent has several groups."""
    names = pd.Series([g.agent for g in groups])
    for g, dup in zip(groups, names.duplicated(keep=False), strict=True):
        g.label = f"{g.agent} [{g.group_hash[:8]}]" if dup else g.agent
