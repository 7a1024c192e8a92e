"""The evaluation table of a deep-RL run (``evals.parquet``): the deterministic policy on held-out
starts, every ``agent.sb3.eval_every`` training steps and once after the last.

One row per (evaluation, held-out start). The held-out starts are episodes 1..n of trial
``agent.sb3.eval_trial_seed`` (the env's own start stream, so every seed and every algorithm is
evaluated on the same starts, none of which it trained on). Written atomically by the store's
writer, like every other log; only the rows at or before the last checkpoint survive a resume.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from soarbench import store as st

EVALS_FILE = st.EVALS_FILE
_F64, _I32, _I64 = pa.float64(), pa.int32(), pa.int64()
EVAL_SCHEMA = pa.schema([
    ("run_id", pa.string()),
    ("steps", _I64),  # training env steps taken when the policy was evaluated
    ("episodes_done", _I64),  # training episodes finished by then
    ("final", pa.bool_()),  # the evaluation after the last training step
    ("eval_episode", _I32),  # the held-out start: episode k of trial eval_trial_seed
    ("start_x_m", _F64), ("start_y_m", _F64), ("start_alt_m", _F64),
    ("eval_steps", _I32),  # steps of the evaluation episode
    ("total_reward", _F64), ("mean_energy_gain_per_step", _F64),
    ("energy_gain_jpkg", _F64),  # specific energy at the end minus at the start
    ("termination", pa.string()),
], metadata={"soarbench.table": "evals", "soarbench.schema_version": st.SCHEMA_VERSION})
EVAL_COLUMNS = tuple(EVAL_SCHEMA.names)


def read_evals(run_dir: str | Path) -> pa.Table:
    f = Path(run_dir) / EVALS_FILE
    return pq.read_table(f) if f.exists() else EVAL_SCHEMA.empty_table()


def append_evals(run_dir: str | Path, rows: list[dict[str, Any]]) -> None:
    """Rewrite evals.parquet with ``rows`` added (atomically)."""
    if not rows:
        return
    new = pa.Table.from_pylist(rows, schema=EVAL_SCHEMA)
    table = pa.concat_tables([read_evals(run_dir).cast(EVAL_SCHEMA), new])
    st.write_parquet(table, Path(run_dir) / EVALS_FILE)


def truncate_evals(run_dir: str | Path, steps_done: int) -> None:
    """Drop the rows of evaluations after ``steps_done`` training steps (a killed attempt's) and
    any final evaluation (a run being resumed has not finished: its final one is redone)."""
    t = read_evals(run_dir)
    if not t.num_rows:
        return
    keep = (np.asarray(t.column("steps")) <= steps_done) & ~np.asarray(t.column("final"))
    if not keep.all():
        st.write_parquet(t.filter(pa.array(keep)), Path(run_dir) / EVALS_FILE)
