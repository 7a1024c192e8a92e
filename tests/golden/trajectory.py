"""Fly a golden case through the real runner, store its logs as CSV, compare two logs.

What is stored: every step-log column but ``run_id`` and the timing columns (the state after each
transition, action and commands, reward, energy, termination, ``n_obs``, the greedy and
information actions, ``q_value``, ``info_value``, ``omega``), and every episode-table column but
the timing ones. CSV rather than Parquet so that a regenerated file shows in a diff which values
changed; floats are written with Python's shortest round-trip repr, so reading them back gives the
same float64 bits (``regenerate`` checks that).

How they are compared: the value columns ``VALUE_COLUMNS`` to a relative tolerance of
``VALUE_RTOL`` = 1e-9 (they come out of GP solves, whose last bits may move when BLAS work is
batched or reordered; a real change of the learner moves them far more), every other column
exactly (a different action, state or reward is a different run).

Where they were made: ``platform.json`` names the CPU, numpy's AVX-512 dispatch and OpenBLAS's
kernels of the machine that wrote them. The trajectory columns hold across x86-64 CPUs only where
no CPU-dispatched function decides them: numpy's float64 ``arctan2`` once did (SIMD code on
AVX-512, the C library's elsewhere; physics/libm.py), and a failure message names both platforms.
The value columns move with BLAS's kernels and numpy's exp (1e-14 here), inside ``VALUE_RTOL``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from omegaconf import OmegaConf

from soarbench import store as st
from soarbench.compare import VALUE_COLUMNS  # the same columns `soarbench compare --rtol` spares
from soarbench.config import RUNTIME_KEYS, RunConfig

GOLDEN_DIR = Path(__file__).resolve().parent
CASES = ("egp_full", "sparse_egp")  # each has GOLDEN_DIR/<name>.yaml
TABLES = ("steps", "episodes")
VALUE_RTOL = 1e-9
# run_id is the config hash's prefix: a test of its own checks it, the trajectory test does not
NOT_COMPARED = ("run_id",)
_SCHEMAS = {"steps": st.STEP_SCHEMA, "episodes": st.EPISODE_SCHEMA}
_DROPPED = {"steps": ("run_id", *st.TIMING_COLUMNS), "episodes": st.TIMING_COLUMNS}  # if present


PLATFORM_FILE = GOLDEN_DIR / "platform.json"


def platform() -> dict[str, Any]:
    """What decides the last bits of a run on this machine: the CPU, whether numpy dispatches
    its AVX-512 code, and OpenBLAS's kernels (threadpoolctl's reading)."""
    from threadpoolctl import threadpool_info

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f
                        if line.startswith("model name")), cpu)
    except OSError:
        pass
    from numpy._core._multiarray_umath import __cpu_features__ as features

    blas = [f"{i.get('internal_api')} {i.get('architecture')}" for i in threadpool_info()
            if i.get("user_api") == "blas"]
    return {"cpu": cpu, "numpy_avx512_skx": bool(features.get("AVX512_SKX")),
            "blas": sorted(blas), "numpy": np.__version__}


def stored_platform() -> dict[str, Any] | None:
    import json

    return json.loads(PLATFORM_FILE.read_text()) if PLATFORM_FILE.exists() else None


def config_path(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.yaml"


def log_path(name: str, table: str) -> Path:
    return GOLDEN_DIR / f"{name}_{table}.csv"


def pinned_config(name: str) -> RunConfig:
    """The case's YAML merged onto the typed schema (an unknown or mistyped key fails here)."""
    merged = OmegaConf.merge(OmegaConf.structured(RunConfig), OmegaConf.load(config_path(name)))
    return OmegaConf.to_object(merged)


def unpinned_fields(yaml_path: Path) -> list[str]:
    """Schema fields (dotted) that a pinned YAML leaves to the package defaults."""
    pinned = OmegaConf.to_container(OmegaConf.load(yaml_path))

    def missing(node: Any, data: dict[str, Any], prefix: str) -> list[str]:
        out = []
        for f in dataclasses.fields(node):
            if prefix == "" and f.name in RUNTIME_KEYS:  # how to run, set by the caller
                continue
            value = getattr(node, f.name)
            if f.name not in data:
                out.append(prefix + f.name)
            elif dataclasses.is_dataclass(value):
                out += missing(value, data[f.name] or {}, prefix + f.name + ".")
        return out

    return missing(RunConfig(), pinned, "")


def fly(name: str, work_dir: Path) -> dict[str, pd.DataFrame]:
    """Run the case with ``soarbench.runner.run`` in ``work_dir``; its stored columns by table."""
    from soarbench import runner

    cfg = pinned_config(name)
    cfg.runs_dir = str(work_dir)
    run_dir = Path(work_dir) / name
    status = runner.run(cfg, run_dir)
    if status != st.COMPLETED:
        raise RuntimeError(f"golden run {name} ended {status}, see {run_dir / st.RECORD}")
    store = st.RunStore(run_dir)
    logs = {"steps": store.read_steps().to_pandas(), "episodes": store.read_episodes().to_pandas()}
    return {t: df.drop(columns=[c for c in _DROPPED[t] if c in df]) for t, df in logs.items()}


def write_log(df: pd.DataFrame, path: Path) -> None:
    df.to_csv(path, index=False, na_rep="nan", lineterminator="\n")


def read_log(path: Path, table: str) -> pd.DataFrame:
    """A stored log with the column types of the run database's schema."""
    columns = pd.read_csv(path, nrows=0).columns
    fields = {f.name: f.type for f in _SCHEMAS[table] if f.name in columns}
    floats = [c for c, t in fields.items() if pa.types.is_floating(t)]
    # floats as text, then numpy's correctly rounded parse (pandas' fast parser need not give
    # back the written bits); keep_default_na=False: an empty termination stays ''
    dtype = {c: (str if c in floats or t == pa.string() else t.to_pandas_dtype())
             for c, t in fields.items()}
    df = pd.read_csv(path, dtype=dtype, keep_default_na=False)
    for c in floats:
        df[c] = np.array(df[c].tolist(), dtype=np.float64)
    return df


def read_golden(name: str) -> dict[str, pd.DataFrame]:
    return {t: read_log(log_path(name, t), t) for t in TABLES}


def _same(golden: np.ndarray, now: np.ndarray, rtol: float) -> np.ndarray:
    if golden.dtype.kind == "f" and now.dtype.kind == "f":
        return np.isclose(now, golden, rtol=rtol, atol=0.0, equal_nan=True)
    return golden == now


def first_difference(golden: pd.DataFrame, now: pd.DataFrame,
                     value_rtol: float = VALUE_RTOL) -> str | None:
    """None when ``now`` reproduces ``golden``, else where it first departs: the earliest row
    at which any column differs, the first such column in table order, both values.

    Every stored column must be in ``now``, in the stored order; a column that ``now`` adds after
    them (a later log schema's) is not compared, so adding a log column needs no regeneration
    (which would also refresh the value columns' last bits, hiding what the change did)."""
    cols_g = [c for c in golden.columns if c not in NOT_COMPARED]
    cols_n = [c for c in now.columns if c not in NOT_COMPARED]
    if cols_n[:len(cols_g)] != cols_g:
        return f"columns differ: golden {cols_g}, now {cols_n}"
    n = min(len(golden), len(now))
    first: dict[str, int] = {}
    for col in cols_g:
        rtol = value_rtol if col in VALUE_COLUMNS else 0.0
        same = _same(golden[col].to_numpy()[:n], now[col].to_numpy()[:n], rtol)
        if not same.all():
            first[col] = int(np.argmin(same))
    if not first:
        return None if len(golden) == len(now) else (
            f"{len(golden)} rows in golden, {len(now)} now (the first {n} rows agree)")
    row = min(first.values())
    col = next(c for c in cols_g if first.get(c) == row)
    where = ", ".join(f"{k} {golden[k].iloc[row]}" for k in ("episode", "step") if k in golden)
    tol = f" (rtol {value_rtol:g})" if col in VALUE_COLUMNS else " (exact)"
    also = sorted(set(first) - {col})
    g, v = (_plain(df[col].iloc[row]) for df in (golden, now))
    return (f"column {col!r}{tol}, row {row} ({where}): golden {g!r}, now {v!r}"
            + (f"; other columns that differ: {', '.join(also)}" if also else ""))


def _plain(x: Any) -> Any:
    """A numpy scalar as the Python value it holds (for a readable message)."""
    return x.item() if isinstance(x, np.generic) else x
