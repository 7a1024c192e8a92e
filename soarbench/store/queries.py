"""Finding and reading runs: the run folders under a root, and the pandas reading API.

``load_runs`` gives one row per run record, ``load_episodes`` and ``load_steps`` the logs of the
matching runs with the run's identity columns added, ``load_config`` a run's RunConfig.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from soarbench.config import RUNTIME_KEYS, RunConfig, as_run_config
from soarbench.store.atomic import read_json
from soarbench.store.folders import iter_run_dirs
from soarbench.store.liveness import is_alive
from soarbench.store.rundir import RunStore
from soarbench.store.schemas import (
    EPISODE_COLUMNS,
    EVAL_COLUMNS,
    RECORD,
    RUN_COLUMNS,
    STEP_COLUMNS,
)


def index_runs(runs_dir: str | Path = "runs") -> dict[str, tuple[Path, dict[str, Any]]]:
    """config_hash -> (run dir, record) for every readable run record under ``runs_dir``."""
    out: dict[str, tuple[Path, dict[str, Any]]] = {}
    for d in iter_run_dirs(runs_dir):
        rec = read_json(d / RECORD)
        if rec and rec.get("config_hash"):
            out.setdefault(rec["config_hash"], (d, rec))
    return out


def find_run(runs_dir: str | Path, cfg_hash: str) -> Path | None:
    hit = index_runs(runs_dir).get(cfg_hash)
    return hit[0] if hit else None


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def apply_filters(df: pd.DataFrame, filters: dict[str, Any]) -> pd.DataFrame:
    """key=value (==), key=list/tuple/set/range (isin) or key=callable(Series) -> bool mask.

    A double underscore in a key stands for a dot: ``agent__alpha=0.1`` filters ``agent.alpha``.
    """
    for key, value in filters.items():
        col = key if key in df.columns else key.replace("__", ".")
        if col not in df.columns:
            raise KeyError(f"unknown filter {key!r}; columns: {', '.join(map(str, df.columns))}")
        if callable(value):
            mask = value(df[col])
        elif isinstance(value, list | tuple | set | frozenset | range):
            mask = df[col].isin(list(value))
        else:
            mask = df[col] == value
        df = df[np.asarray(mask, dtype=bool)]
    return df.reset_index(drop=True)


def run_row(path: Path, rec: dict[str, Any], now: float) -> dict[str, Any]:
    """The load_runs row of one record: RUN_COLUMNS, then the config as dotted columns."""
    row = {c: rec.get(c) for c in RUN_COLUMNS}
    row["path"] = str(path)
    row["alive"] = is_alive(rec, now)
    for k, v in _flatten(rec.get("config") or {}).items():
        if k not in row and k not in RUNTIME_KEYS:
            row[k] = v
    return row


def load_runs(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """One row per run.json under ``runs_dir``: the RUN_COLUMNS, then every config value as a
    dotted column (``agent.alpha``, ``gp.noise_var``, ...). ``alive`` says whether a RUNNING
    record's job still runs. Filters: see :func:`apply_filters`."""
    rows = []
    now = time.time()
    for d in iter_run_dirs(runs_dir):
        rec = read_json(d / RECORD)
        if rec:
            rows.append(run_row(d, rec, now))
    df = pd.DataFrame(rows, columns=None if rows else list(RUN_COLUMNS))
    return apply_filters(df, filters) if filters else df


def _split_filters(filters: dict[str, Any], table_cols: tuple[str, ...]
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    own = {k: v for k, v in filters.items() if k in table_cols and k != "run_id"}
    return own, {k: v for k, v in filters.items() if k not in own}


_RUN_JOIN = ("agent", "seed", "experiment", "group_hash", "config_hash", "status")


def _load_table(runs_dir: str | Path, filters: dict[str, Any], table_cols: tuple[str, ...],
                read: Callable[[RunStore], pa.Table],
                read_cols: list[str] | None = None) -> pd.DataFrame:
    own, run_filters = _split_filters(filters, table_cols)
    runs = load_runs(runs_dir, **run_filters)
    frames = []
    for _, r in runs.iterrows():
        t = read(RunStore(r["path"]))
        if t.num_rows == 0:
            continue
        df = t.to_pandas()
        for c in _RUN_JOIN:
            df[c] = r[c]
        frames.append(df)
    if not frames:  # the columns a match would have had (those read, when only some are)
        return pd.DataFrame(columns=list(read_cols or table_cols) + list(_RUN_JOIN))
    out = pd.concat(frames, ignore_index=True)
    return apply_filters(out, own) if own else out


def load_episodes(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """The episode tables of the matching runs, with agent, seed, experiment, group_hash,
    config_hash and status of the run added. Filters on episode columns (``episode=range(1, 11)``)
    apply to rows, the others select runs as in :func:`load_runs`."""
    return _load_table(runs_dir, filters, EPISODE_COLUMNS, lambda s: s.read_episodes())


def load_evals(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """The evaluation tables of the matching deep-RL runs (held-out starts, ``EVAL_SCHEMA``),
    with the run columns of :func:`load_episodes` added. Filters as in :func:`load_episodes`
    (``final=True``: the evaluations after the last training step)."""
    return _load_table(runs_dir, filters, EVAL_COLUMNS, lambda s: s.read_evals())


def load_steps(runs_dir: str | Path = "runs", columns: list[str] | None = None,
               **filters: Any) -> pd.DataFrame:
    """The step logs of the matching runs (``columns`` to read only some), with the run columns
    of :func:`load_episodes` added. Filters as in :func:`load_episodes`."""
    cols = None
    if columns is not None:
        own = [k for k in filters if k in STEP_COLUMNS]
        cols = list(dict.fromkeys(["run_id", *columns, *own]))
    return _load_table(runs_dir, filters, STEP_COLUMNS, lambda s: s.read_steps(cols), cols)


def load_config(run_path: str | Path) -> RunConfig:
    """The RunConfig of a run, from its .hydra/config.yaml (or run.json when that is missing)."""
    from omegaconf import OmegaConf

    run_path = Path(run_path)
    f = run_path / ".hydra" / "config.yaml"
    if f.exists():
        return as_run_config(OmegaConf.load(f))
    rec = read_json(run_path / RECORD)
    if not rec or "config" not in rec:
        raise FileNotFoundError(f"{run_path} holds no run config (.hydra/config.yaml, run.json)")
    return as_run_config(rec["config"])
