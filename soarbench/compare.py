"""Are two run databases the same computation? Compare the logs of runs with one config hash.

A run is a pure function of its resolved config (docs/design.md section 6): two COMPLETED runs with
the same config hash, whatever the launcher, machine, resume history or soarbench commit, must hold
the same values in every log column but the timing ones (``store.TIMING_COLUMNS``). This module
checks that for every config hash that two run databases share.

``compare_run_dirs(a, b, rtol=0.0) -> pd.DataFrame`` (one row per shared config hash):
``run_id``, ``agent``, ``seed``, ``steps`` (rows compared), ``equal`` (bool),
``first_difference`` (``''`` when equal, else the first differing column, row, episode and step,
and the two values, or the differing row counts), ``max_value_rel`` (the largest relative
difference of the value columns, when the row counts agree), ``only_in_one``, ``commit_a``,
``commit_b``. Columns present in only one log (a newer step-log schema adds some) are not
compared and are listed in ``only_in_one``. A deep-RL run's evaluation table
(``evals.parquet``) is compared too. A run COMPLETED in several folders of one database is
compared from its first copy when its copies hold the same logs, and is a difference when they
do not (which copy is right is unknown, as ``soarbench verify``'s DIFFER says).

### Tolerance
With ``rtol = 0`` (the default) every column must be equal. With ``rtol > 0`` the value columns
(``VALUE_COLUMNS``: the Qbar, the information value and the weight of each decision, floats the
arithmetic of the GP produces) may differ by ``|a - b| <= rtol max(|a|, |b|)``, so a change that
only reorders floating-point sums can be checked; every trajectory column (state, action,
reward, energy, termination, n_obs, greedy and information actions, the episode table) must
still be equal bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from soarbench import store as st

RESULT_COLUMNS = ("run_id", "agent", "seed", "steps", "equal", "first_difference",
                  "max_value_rel", "only_in_one", "commit_a", "commit_b")
VALUE_COLUMNS = ("q_value", "info_value", "omega")


def _completed(runs_dir: str | Path) -> dict[str, list[tuple[Path, dict]]]:
    # whole runs only: a damaged one is named by the caller (store.check_runs), not read here;
    # a run COMPLETED in several folders of one database: every copy (_copies_differ)
    out: dict[str, list[tuple[Path, dict]]] = {}
    for s in st.check_runs(runs_dir):
        if s.status == st.COMPLETED and s.config_hash and s.record:
            out.setdefault(s.config_hash, []).append((s.path, s.record))
    return out


def _copies_differ(copies: list[tuple[Path, dict]]) -> str:
    """'' when the COMPLETED copies of one run in one database hold the same logs (the run is
    then compared from the first), else which differ: the comparison would depend on which
    copy was read, so it is not made (``soarbench verify`` says DIFFER too)."""
    first = copies[0][0]
    for path, _ in copies[1:]:
        what = st.differing_log(first, path)
        if what:
            return (f"COMPLETED in {len(copies)} folders of one database whose {what} differ "
                    f"({first}, {path}): keep one (soarbench verify lists them)")
    return ""


def relative_difference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """|x - y| / max(|x|, |y|) element-wise; 0 where both are equal (NaN pairs included)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    scale = np.maximum(np.abs(x), np.abs(y))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(x - y) / scale
    same = (x == y) | (np.isnan(x) & np.isnan(y))
    return np.where(same, 0.0, np.where(np.isnan(rel), np.inf, rel))


def _where(a: pd.DataFrame, row: int) -> str:
    if "episode" in a.columns and "step" in a.columns:
        return f"row {row} (episode {a['episode'].iloc[row]}, step {a['step'].iloc[row]})"
    return f"row {row}"


def first_difference(a: pd.DataFrame, b: pd.DataFrame, rtol: float = 0.0) -> str:
    """'' when ``a`` and ``b`` hold the same values (NaN equals NaN) in their shared columns,
    the value columns within ``rtol`` (module docstring), else a description of the first
    difference: the column, the row (0-based; with episode and step when the frame has them)
    and the two values."""
    if len(a) != len(b):
        return f"{len(a)} rows against {len(b)}"
    for col in [c for c in a.columns if c in b.columns]:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        tolerant = rtol > 0.0 and col in VALUE_COLUMNS
        if x.dtype.kind == "f" and y.dtype.kind == "f":
            if tolerant:
                same = relative_difference(x, y) <= rtol
            else:
                same = (x == y) | (np.isnan(x) & np.isnan(y))
        else:
            same = x == y
        if not np.all(same):
            row = int(np.argmin(same))
            text = f"{col} at {_where(a, row)}: {_plain(x[row])!r} against {_plain(y[row])!r}"
            if tolerant:
                rel = float(relative_difference(x[row:row + 1], y[row:row + 1])[0])
                text += f" (relative difference {rel:.2e} > rtol {rtol:g})"
            return text
    return ""


def _plain(v):
    """A numpy scalar as its Python value (a string column's values are Python str already)."""
    return v.item() if hasattr(v, "item") else v


def max_value_rel(a: pd.DataFrame, b: pd.DataFrame) -> float:
    """Largest relative difference of the value columns of two logs of equal length (NaN when
    the lengths differ or no value column is shared)."""
    cols = [c for c in VALUE_COLUMNS if c in a.columns and c in b.columns]
    if len(a) != len(b) or not cols:
        return float("nan")
    return max((float(relative_difference(a[c].to_numpy(), b[c].to_numpy()).max(initial=0.0))
                for c in cols), default=0.0)


def _logs(path: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    store = st.RunStore(path)
    s, e = store.read_steps().to_pandas(), store.read_episodes().to_pandas()
    v = store.read_evals().to_pandas()  # empty for every run but a deep-RL one
    drop = list(st.TIMING_COLUMNS)
    s, e, v = (t.drop(columns=[c for c in drop if c in t]) for t in (s, e, v))
    return s, e, v


def compare_run_dirs(a: str | Path, b: str | Path, rtol: float = 0.0) -> pd.DataFrame:
    """Compare every COMPLETED run of ``a`` with the COMPLETED run of ``b`` of the same config
    hash; see the module docstring for the columns and ``rtol``."""
    rtol = float(rtol)
    if not (rtol >= 0.0 and np.isfinite(rtol)):
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol}")
    runs_a, runs_b = _completed(a), _completed(b)
    rows = []
    for h in sorted(set(runs_a) & set(runs_b)):
        (path_a, ra), (path_b, rb) = runs_a[h][0], runs_b[h][0]
        ids = {"run_id": ra.get("run_id"), "agent": ra.get("agent"), "seed": ra.get("seed"),
               "commit_a": (ra.get("git_commit") or "")[:10],
               "commit_b": (rb.get("git_commit") or "")[:10]}
        try:
            copies = _copies_differ(runs_a[h]) or _copies_differ(runs_b[h])
            if copies:
                rows.append({**ids, "steps": 0, "equal": False, "max_value_rel": "",
                             "only_in_one": "", "first_difference": copies})
                continue
            (sa, ea, va), (sb, eb, vb) = _logs(path_a), _logs(path_b)
        except (OSError, pa.ArrowException) as exc:  # a log the quick check could not see is bad
            rows.append({**ids, "steps": 0, "equal": False, "max_value_rel": "", "only_in_one": "",
                         "first_difference": f"unreadable log ({type(exc).__name__}: "
                                             f"{str(exc).splitlines()[0]}): soarbench verify "
                                             "names the file"})
            continue
        diff = ""
        for name, x, y in (("steps", sa, sb), ("episodes", ea, eb), ("evals", va, vb)):
            d = first_difference(x, y, rtol)
            if d:
                diff = f"{name}: {d}"
                break
        only = sorted(set(sa.columns) ^ set(sb.columns))
        rel = max_value_rel(sa, sb)
        rows.append({
            **ids, "steps": len(sa), "equal": not diff, "first_difference": diff,
            "max_value_rel": "" if np.isnan(rel) else f"{rel:.1e}", "only_in_one": ",".join(only),
        })
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))
