"""Are two run databases the same computation? Compare the logs of runs with one config hash.

A run is a pure function of its resolved config (docs/design.md section 6): two COMPLETED runs with
the same config hash, whatever the launcher, machine, resume history or soarbench commit, must hold
the same values in every log column but the timing ones (``store.TIMING_COLUMNS``). This module
checks that for every config hash that two run databases share.

``compare_run_dirs(a, b) -> pd.DataFrame`` (one row per shared config hash): ``run_id``, ``agent``,
``seed``, ``steps`` (rows compared), ``equal`` (bool), ``first_difference`` (``''`` when equal,
else the first differing column and row, or the differing row counts), ``commit_a``, ``commit_b``.
Columns present in only one log (a newer step-log schema adds some) are not compared and are
listed in ``only_in_one``. A deep-RL run's evaluation table (``evals.parquet``) is compared too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from soarbench import store as st
from soarbench.evaltable import read_evals

RESULT_COLUMNS = ("run_id", "agent", "seed", "steps", "equal", "first_difference",
                  "only_in_one", "commit_a", "commit_b")


def _completed(runs_dir: str | Path) -> dict[str, tuple[Path, dict]]:
    # whole runs only: a damaged one is named by the caller (store.check_runs), not read here
    return {s.config_hash: (s.path, s.record) for s in st.check_runs(runs_dir)
            if s.status == st.COMPLETED and s.config_hash and s.record}


def first_difference(a: pd.DataFrame, b: pd.DataFrame) -> str:
    """'' when ``a`` and ``b`` hold the same values (NaN equals NaN) in their shared columns,
    else a description of the first difference: the column and the row (0-based)."""
    if len(a) != len(b):
        return f"{len(a)} rows against {len(b)}"
    for col in [c for c in a.columns if c in b.columns]:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f" and y.dtype.kind == "f":
            same = (x == y) | (np.isnan(x) & np.isnan(y))
        else:
            same = x == y
        if not np.all(same):
            row = int(np.argmin(same))
            return f"{col} at row {row}: {_plain(x[row])!r} against {_plain(y[row])!r}"
    return ""


def _plain(v):
    """A numpy scalar as its Python value (a string column's values are Python str already)."""
    return v.item() if hasattr(v, "item") else v


def _logs(path: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    store = st.RunStore(path)
    s, e = store.read_steps().to_pandas(), store.read_episodes().to_pandas()
    v = read_evals(path).to_pandas()  # empty for every run but a deep-RL one
    drop = list(st.TIMING_COLUMNS)
    return tuple(t.drop(columns=[c for c in drop if c in t]) for t in (s, e, v))


def compare_run_dirs(a: str | Path, b: str | Path) -> pd.DataFrame:
    """Compare every COMPLETED run of ``a`` with the COMPLETED run of ``b`` of the same config
    hash; see the module docstring for the columns."""
    runs_a, runs_b = _completed(a), _completed(b)
    rows = []
    for h in sorted(set(runs_a) & set(runs_b)):
        (path_a, ra), (path_b, rb) = runs_a[h], runs_b[h]
        (sa, ea, va), (sb, eb, vb) = _logs(path_a), _logs(path_b)
        diff = ""
        for name, x, y in (("steps", sa, sb), ("episodes", ea, eb), ("evals", va, vb)):
            d = first_difference(x, y)
            if d:
                diff = f"{name}: {d}"
                break
        only = sorted(set(sa.columns) ^ set(sb.columns))
        rows.append({
            "run_id": ra.get("run_id"), "agent": ra.get("agent"), "seed": ra.get("seed"),
            "steps": len(sa), "equal": not diff, "first_difference": diff,
            "only_in_one": ",".join(only), "commit_a": (ra.get("git_commit") or "")[:10],
            "commit_b": (rb.get("git_commit") or "")[:10],
        })
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))
