"""What the run database's files hold: the Parquet schemas, the file names and the statuses.

The step and episode columns are the contract of docs/design.md (section 4); soarbench's own
additions come after them so the contract's positions stay. ``SCHEMA_VERSION`` is stored in every
Parquet file's metadata and in run.json: a run started under another version cannot resume.
"""

from __future__ import annotations

import pyarrow as pa

SCHEMA_VERSION = "2"  # 2: step columns greedy_action, info_action

# Status lifecycle: RUNNING -> COMPLETED | FAILED | INTERRUPTED
RUNNING, COMPLETED, FAILED, INTERRUPTED = "RUNNING", "COMPLETED", "FAILED", "INTERRUPTED"
STATUSES = (RUNNING, COMPLETED, FAILED, INTERRUPTED)

# The files of one run folder
RECORD = "run.json"
STEPS_DIR, STEPS_FILE, EPISODES_FILE = "steps", "steps.parquet", "episodes.parquet"
EVALS_FILE = "evals.parquet"  # deep-RL runs: evaluations on held-out starts (EVAL_SCHEMA)
CHECKPOINT = "checkpoint"
CHECKPOINT_TMP, CHECKPOINT_OLD = ".checkpoint.tmp", ".checkpoint.old"
CHECKPOINT_SPARE = ".checkpoint.spare"  # the checkpoint before last: the next one's files, reused
ARRAYS_FILE, META_FILE, PROGRESS_FILE = "agent.npz", "agent.json", "progress.json"
# what a run writes besides its record: a folder holding one of these is a run (a damaged one
# when its record is gone), and a resume rewrites, replaces or removes each
RUN_LOGS = (EPISODES_FILE, EVALS_FILE, STEPS_FILE, STEPS_DIR, CHECKPOINT)
LOCK_FILE = "run.lock"  # held by the one process writing the run

TIMING_COLUMNS = ("decision_ms", "wall_s")  # the only columns two runs of one config may differ in

_F64, _I32, _I64, _I8 = pa.float64(), pa.int32(), pa.int64(), pa.int8()


def _schema(kind: str, fields: list[tuple[str, pa.DataType]]) -> pa.Schema:
    meta = {"soarbench.table": kind, "soarbench.schema_version": SCHEMA_VERSION}
    return pa.schema(fields, metadata=meta)


# docs/design.md section 4: one row per transition; state columns are the state after it.
STEP_SCHEMA = _schema("steps", [
    ("run_id", pa.string()), ("episode", _I32), ("step", _I32),
    ("x_m", _F64), ("y_m", _F64), ("alt_m", _F64), ("airspeed_mps", _F64), ("bank_rad", _F64),
    ("gamma_rad", _F64), ("heading_rad", _F64), ("r_therm_m", _F64), ("psi_therm_rad", _F64),
    ("w_up_mps", _F64), ("action", _I8), ("roll_cmd", _I8), ("pitch_cmd", _I8),
    ("reward", _F64), ("energy_jpkg", _F64), ("energy_gain_jpkg", _F64),
    ("stall", pa.bool_()), ("crash", pa.bool_()), ("termination", pa.string()),
    ("q_value", _F64), ("info_value", _F64), ("omega", _F64), ("n_obs", _I64),
    ("decision_ms", _F64),
    # added after the contract's original columns (schema 2): which action each term alone picks
    ("greedy_action", _I8), ("info_action", _I8),
])
EPISODE_SCHEMA = _schema("episodes", [
    ("run_id", pa.string()), ("episode", _I32), ("steps", _I32), ("total_reward", _F64),
    ("mean_reward_per_step", _F64), ("mean_energy_gain_per_step", _F64),
    ("termination", pa.string()), ("n_obs", _I64), ("bv_size", _I64), ("start_x_m", _F64),
    ("start_y_m", _F64), ("start_alt_m", _F64), ("wall_s", _F64),
])
# A deep-RL run's evaluations: the deterministic policy on held-out starts (episodes 1..n of trial
# agent.sb3.eval_trial_seed, the same starts for every seed and algorithm, none trained on), every
# agent.sb3.eval_every training steps and once after the last; one row per (evaluation, start).
EVAL_SCHEMA = _schema("evals", [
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
])
STEP_COLUMNS = tuple(STEP_SCHEMA.names)
EPISODE_COLUMNS = tuple(EPISODE_SCHEMA.names)
EVAL_COLUMNS = tuple(EVAL_SCHEMA.names)
RUN_COLUMNS = ("run_id", "status", "alive", "agent", "seed", "experiment", "config_hash",
               "group_hash", "episodes_done", "episodes_total", "wall_s", "checkpoint_s", "path",
               "started_at", "finished_at", "heartbeat_at", "git_commit", "git_dirty", "error")
