"""Finding and reading runs: the run folders under a root, and the pandas reading API.

``load_runs`` gives one row per run record, ``load_episodes`` and ``load_steps`` the logs of the
matching runs with the run's identity columns added, ``load_config`` a run's RunConfig.

### A run in several folders
Two databases merged, or a sweep folder copied, hold one run (one run id) in two folders. The
log readers read each run once, from ``chosen_copies``: its COMPLETED copy (the first by path),
else the copy with the most episodes done. A run is a pure function of its config, so its
COMPLETED copies must hold the same values in every column of the table read but the timing
ones, and a copy not finished (INTERRUPTED, FAILED, RUNNING) the values of a COMPLETED copy's
first rows: the readers check that and raise :class:`DuplicateRunError` when they do not (which copy
is right is the user's call: ``soarbench compare`` shows where they differ).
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
from soarbench.store.check import check_run, copy_rank
from soarbench.store.folders import iter_run_dirs
from soarbench.store.identity import config_hash
from soarbench.store.liveness import is_alive
from soarbench.store.rundir import RunStore
from soarbench.store.schemas import (
    COMPLETED,
    EPISODE_COLUMNS,
    EVAL_COLUMNS,
    RECORD,
    RUN_COLUMNS,
    STEP_COLUMNS,
    TIMING_COLUMNS,
)


class DuplicateRunError(ValueError):
    """One run (one run id) is in several folders whose logs differ (COMPLETED ones over all
    their rows, a copy not finished over the episodes it holds); one line."""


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


def _is_null(value: Any) -> bool:
    return value is None or (isinstance(value, float) and np.isnan(value))


def apply_filters(df: pd.DataFrame, filters: dict[str, Any]) -> pd.DataFrame:
    """key=value (==), key=list/tuple/set/range (isin) or key=callable(Series) -> bool mask.

    A double underscore in a key stands for a dot: ``agent__alpha=0.1`` filters ``agent.alpha``.
    None (or NaN), alone or in a list, matches a null value: a config value left null
    (``agent.beta_tol``, ``gp.box_lo``) or a record field never set (``error``).
    """
    for key, value in filters.items():
        col = key if key in df.columns else key.replace("__", ".")
        if col not in df.columns:
            raise KeyError(f"unknown filter {key!r}; columns: {', '.join(map(str, df.columns))}")
        if callable(value):
            mask = value(df[col])
        elif isinstance(value, list | tuple | set | frozenset | range):
            values = list(value)
            # a null reads back as NaN in a float column and None in an object one: neither
            # == nor isin matches it in both, so nulls are selected by isna
            mask = df[col].isin([v for v in values if not _is_null(v)])
            if any(_is_null(v) for v in values):
                mask |= df[col].isna()
        elif _is_null(value):
            mask = df[col].isna()
        else:
            mask = df[col] == value
        df = df[np.asarray(mask, dtype=bool)]
    return df.reset_index(drop=True)


def run_row(path: Path, rec: dict[str, Any], now: float) -> dict[str, Any]:
    """The load_runs row of one record: RUN_COLUMNS, then the config as dotted columns."""
    row = {c: rec.get(c) for c in RUN_COLUMNS}
    row["path"] = str(path)
    row["alive"] = is_alive(rec, now)
    cfg = rec.get("config")
    for k, v in _flatten(cfg if isinstance(cfg, dict) else {}).items():
        if k not in row and k not in RUNTIME_KEYS:
            row[k] = v
    return row


def load_runs(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """One row per run.json under ``runs_dir`` (a run in two folders has two): the RUN_COLUMNS,
    then every config value as a dotted column (``agent.alpha``, ``gp.noise_var``, ...).
    ``alive`` says whether a RUNNING record's job still runs. Filters: see
    :func:`apply_filters`."""
    root = Path(runs_dir)
    if not root.is_dir():  # a mistyped path is not an empty database
        if root.exists():
            raise NotADirectoryError(f"{runs_dir} is a file, not the folder of a run database")
        raise FileNotFoundError(f"{runs_dir} does not exist: give the folder of a run database")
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


def copied(runs: pd.DataFrame) -> pd.Series:
    """(len(runs),) bool: the rows whose run id another row has too (a record without a run id
    is nobody's copy)."""
    ids = runs["run_id"] if "run_id" in runs else pd.Series(None, index=runs.index)
    return ids.notna() & ids.duplicated(keep=False)


def _preference(runs: pd.DataFrame, avoid: frozenset[str]) -> pd.Index:
    """The index of ``runs`` in the order copies are preferred (``check.copy_rank``)."""
    return pd.Index(sorted(runs.index, key=lambda i: copy_rank(
        runs.loc[i], runs.at[i, "path"], broken=runs.at[i, "path"] in avoid)))


def chosen_copies(runs: pd.DataFrame, avoid: frozenset[str] = frozenset()) -> pd.DataFrame:
    """One row of ``runs`` (load_runs rows) per run id: its COMPLETED copy, else the copy with
    the most episodes done; ties by path. A copy whose path is in ``avoid`` (a damaged one) is
    taken only when every copy is. Rows without a run id are kept as they are."""
    if runs.empty or not copied(runs).any():
        return runs
    dup = copied(runs)
    order = _preference(runs[dup], avoid)
    first = runs.loc[order].drop_duplicates("run_id", keep="first").index
    return runs.loc[~dup | runs.index.isin(first)]


def same_values(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Whether two tables of one run hold the same values in every column but the timing ones
    (NaN equal to NaN, as ``soarbench compare`` counts them)."""
    a = a.drop(columns=[c for c in TIMING_COLUMNS if c in a.columns])
    b = b.drop(columns=[c for c in TIMING_COLUMNS if c in b.columns])
    return list(a.columns) == list(b.columns) and a.reset_index(drop=True).equals(
        b.reset_index(drop=True))


def same_start(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Whether the shorter of two tables of one run holds the values (``same_values``) of the
    longer's first rows: a copy of a run that has not finished against another copy (its
    logs hold whole episodes only, the start of the same logs when both are right)."""
    n = min(len(a), len(b))
    return same_values(a.iloc[:n], b.iloc[:n])


def differing_log(path_a: str | Path, path_b: str | Path, start: bool = False) -> str:
    """'' when two copies of one run hold the same values (``same_values``; with ``start``,
    ``same_start``: one copy not finished) in their step logs, episode and evaluation tables,
    else the name of the first that differs ("step logs", "episode tables", "evaluation
    tables")."""
    a, b = RunStore(path_a), RunStore(path_b)
    same = same_start if start else same_values
    for what, read in (("step logs", RunStore.read_steps), ("episode tables",
                       RunStore.read_episodes), ("evaluation tables", RunStore.read_evals)):
        if not same(read(a).to_pandas(), read(b).to_pandas()):
            return what
    return ""


def differ_message(kept: Any, other: Any, what: str) -> str:
    """The one line of a reader or the report that refuses a run whose copies ``kept`` and
    ``other`` (load_runs rows of one run id) hold different ``what`` ("step logs", ...)."""
    head = f"run {other['run_id']} ({other['agent']} seed {other['seed']})"
    if kept["status"] == COMPLETED and other["status"] == COMPLETED:
        where = f"is COMPLETED in two folders whose {what} differ"
    else:  # a copy not finished: its logs are not the start of the other's
        where = (f"is {kept['status']} in {kept['path']} and {other['status']} in "
                 f"{other['path']}, whose {what} differ over the episodes both hold")
    return (f"{head} {where}: soarbench compare {kept['path']} {other['path']} shows where; "
            "keep one")


UNREADABLE = (OSError, pa.ArrowException)  # a torn or missing log file


def _read_copies(copies: pd.DataFrame, read: Callable[[RunStore], pa.Table], what: str
                 ) -> tuple[pd.Series, pa.Table]:
    """(the row read, its table) of one run in several folders: the first copy in the order
    of ``chosen_copies`` that reads; when that one is COMPLETED, every other copy that reads
    must hold the same values, a copy not finished over the rows it holds (else
    DuplicateRunError, unless the deep check finds it damaged: passed over); one that does not
    read is passed over (verify names it). Copies none of which is COMPLETED are not compared."""
    rows = [copies.loc[i] for i in _preference(copies, frozenset())]
    got, error = None, None
    for r in rows:
        try:
            got = (r, read(RunStore(r["path"])))
            break
        except UNREADABLE as exc:
            error = error or exc
    if got is None:
        raise error  # type: ignore[misc]  # no copy reads: the first one's error
    kept, table = got
    if kept["status"] != COMPLETED:  # no COMPLETED copy that reads: nothing to hold to
        return kept, table
    mine = table.to_pandas()
    for r in rows:
        if r["path"] == kept["path"]:
            continue
        try:
            theirs = read(RunStore(r["path"])).to_pandas()
        except UNREADABLE:
            continue
        # a copy not finished must hold the start of the same logs
        if not (same_values if r["status"] == COMPLETED else same_start)(mine, theirs):
            if check_run(r["path"], deep=True).broken:  # a damaged spare: verify names it
                continue
            if check_run(kept["path"], deep=True).broken:
                raise DuplicateRunError(
                    f"run {r['run_id']}: its copy read, {kept['path']}, is damaged (soarbench "
                    f"verify names the file) and differs from the copy in {r['path']}; "
                    "remove the damaged one")
            raise DuplicateRunError(differ_message(kept, r, what))
    return kept, table


def _load_table(runs_dir: str | Path, filters: dict[str, Any], table_cols: tuple[str, ...],
                read: Callable[[RunStore], pa.Table],
                read_cols: list[str] | None = None, what: str = "logs") -> pd.DataFrame:
    own, run_filters = _split_filters(filters, table_cols)
    runs = load_runs(runs_dir, **run_filters)
    dup = copied(runs) if not runs.empty else pd.Series(False, index=runs.index)
    groups = dict(list(runs[dup].groupby("run_id"))) if dup.any() else {}
    frames = []
    for _, r in chosen_copies(runs).iterrows():
        if r["run_id"] in groups:  # a run in several folders: read once, copies checked
            r, t = _read_copies(groups[r["run_id"]], read, what)
        else:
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
    """The episode tables of the matching runs, each run once (``chosen_copies``), with agent,
    seed, experiment, group_hash, config_hash and status of the run added. Filters on episode
    columns (``episode=range(1, 11)``) apply to rows, the others select runs as in
    :func:`load_runs`."""
    return _load_table(runs_dir, filters, EPISODE_COLUMNS, lambda s: s.read_episodes(),
                       what="episode tables")


def load_evals(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """The evaluation tables of the matching deep-RL runs (held-out starts, ``EVAL_SCHEMA``),
    with the run columns of :func:`load_episodes` added. Filters as in :func:`load_episodes`
    (``final=True``: the evaluations after the last training step)."""
    return _load_table(runs_dir, filters, EVAL_COLUMNS, lambda s: s.read_evals(),
                       what="evaluation tables")


def load_steps(runs_dir: str | Path = "runs", columns: list[str] | None = None,
               **filters: Any) -> pd.DataFrame:
    """The step logs of the matching runs (``columns`` to read only some), with the run columns
    of :func:`load_episodes` added. Filters as in :func:`load_episodes`."""
    cols = None
    if columns is not None:
        unknown = [c for c in columns if c not in STEP_COLUMNS]
        if unknown:
            raise KeyError(f"unknown step column(s) {', '.join(map(repr, unknown))}; columns: "
                           f"{', '.join(STEP_COLUMNS)}")
        own = [k for k in filters if k in STEP_COLUMNS]
        cols = list(dict.fromkeys(["run_id", *columns, *own]))
    return _load_table(runs_dir, filters, STEP_COLUMNS, lambda s: s.read_steps(cols), cols,
                       what="step logs")


def load_config(run_path: str | Path) -> RunConfig:
    """The RunConfig of a run, from its .hydra/config.yaml when that is the run's (its hash the
    record's, or the record unreadable), else from run.json's config (a .hydra/ that another
    job's Hydra overwrote is never read as this run's)."""
    from omegaconf import OmegaConf

    run_path = Path(run_path)
    f = run_path / ".hydra" / "config.yaml"
    rec = read_json(run_path / RECORD)
    if f.exists():
        cfg = as_run_config(OmegaConf.load(f))
        want = (rec or {}).get("config_hash")
        if not (want and isinstance((rec or {}).get("config"), dict)) or config_hash(cfg) == want:
            return cfg
    if not rec or "config" not in rec:
        raise FileNotFoundError(f"{run_path} holds no run config (.hydra/config.yaml, run.json)")
    return as_run_config(rec["config"])
