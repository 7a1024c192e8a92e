"""The run database: run records, Parquet logs, agent checkpoints, resume state and reading.

One folder per job, in Hydra's sweep layout ``runs/<sweep dir>/<job num>/``. The package is split
by concern; every name other modules use is re-exported here (``from soarbench import store as
st; st.load_runs(...)``):

| module | concern |
|---|---|
| ``schemas`` | Parquet schemas (steps, episodes, evals), ``SCHEMA_VERSION``, file names, statuses |
| ``identity`` | config hash, group hash, run id; provenance (``git_commit``, package versions) |
| ``atomic`` | atomic file writes (hidden temporary file, then ``os.replace``) |
| ``liveness`` | heartbeats and the rules deciding whether a RUNNING record's job still runs |
| ``rundir`` | ``RunStore``: one run folder's record, logs and checkpoint |
| ``queries`` | finding runs under a root; ``load_runs``, ``load_episodes``, ``load_steps`` ... |
| ``check`` | the checked loader: is a run folder whole? (``check_run``, ``RunState``) |
| ``lock`` | ``RunLock``: one writer per run |
| ``plan`` | ``plan(record, force)``: what happens to an existing run |

## Status lifecycle

``RUNNING -> COMPLETED | FAILED | INTERRUPTED``. A RUNNING record whose heartbeat is older than
``STALE_S`` seconds, or whose process on this host no longer exists, is dead: a rerun resumes it.
"""

from __future__ import annotations

from soarbench.store.atomic import (
    atomic_write_bytes,
    atomic_write_checked_json,
    atomic_write_json,
    checksum_ok,
    read_json,
    rows_sha256,
    write_output,
    write_parquet,
)
from soarbench.store.check import (
    BROKEN,
    CheckpointError,
    RunDamaged,
    RunState,
    check_run,
    check_runs,
    clean_leftovers,
    damaged_runs,
    locate_runs,
    remove_leftovers,
    unwritable,
    way_out,
)
from soarbench.store.identity import (
    config_dict,
    config_hash,
    git_commit,
    git_commit_text,
    group_hash,
    package_versions,
    run_id_of,
    seed_hashes,
)
from soarbench.store.liveness import (
    HEARTBEAT_S,
    STALE_S,
    Heartbeat,
    ended_on_this_host,
    is_alive,
    pid_exists,
    scheduler_job_id,
)
from soarbench.store.lock import LockLost, RunLock, locked_elsewhere
from soarbench.store.plan import Action, Plan, plan, plan_run, schema_mismatch
from soarbench.store.queries import (
    UNREADABLE,
    DuplicateRunError,
    apply_filters,
    chosen_copies,
    copied,
    differ_message,
    differing_log,
    find_run,
    index_runs,
    iter_run_dirs,
    load_config,
    load_episodes,
    load_evals,
    load_runs,
    load_steps,
    same_start,
    same_values,
)
from soarbench.store.rundir import RunStore
from soarbench.store.schemas import (
    CHECKPOINT,
    COMPLETED,
    EPISODE_COLUMNS,
    EPISODE_SCHEMA,
    EPISODES_FILE,
    EVAL_COLUMNS,
    EVAL_SCHEMA,
    EVALS_FILE,
    FAILED,
    INTERRUPTED,
    LOCK_FILE,
    RECORD,
    RUN_COLUMNS,
    RUN_LOGS,
    RUNNING,
    SCHEMA_VERSION,
    STATUSES,
    STEP_COLUMNS,
    STEP_SCHEMA,
    STEPS_DIR,
    STEPS_FILE,
    TIMING_COLUMNS,
)

__all__ = [
    "BROKEN", "LOCK_FILE", "LockLost", "RunDamaged", "RunLock", "RunState", "check_run",
    "check_runs",
    "damaged_runs",
    "locate_runs", "seed_hashes", "locked_elsewhere", "atomic_write_checked_json", "checksum_ok",
    "plan_run", "clean_leftovers", "remove_leftovers", "unwritable", "way_out",
    "CHECKPOINT", "COMPLETED", "EPISODES_FILE", "EVALS_FILE", "EPISODE_COLUMNS", "EPISODE_SCHEMA",
    "EVAL_COLUMNS", "EVAL_SCHEMA", "FAILED",
    "HEARTBEAT_S", "INTERRUPTED", "RECORD", "RUN_LOGS", "RUNNING", "RUN_COLUMNS", "SCHEMA_VERSION",
    "STALE_S", "STATUSES", "STEPS_DIR", "STEPS_FILE", "STEP_COLUMNS", "STEP_SCHEMA",
    "TIMING_COLUMNS", "Action", "CheckpointError", "Heartbeat", "Plan", "RunStore", "apply_filters",
    "atomic_write_bytes", "atomic_write_json", "config_dict", "config_hash", "find_run",
    "write_output", "git_commit", "git_commit_text", "group_hash", "pid_exists",
    "ended_on_this_host", "index_runs", "is_alive", "iter_run_dirs",
    "load_config", "load_episodes", "load_evals", "load_runs", "load_steps", "package_versions",
    "plan", "read_json", "run_id_of", "schema_mismatch", "scheduler_job_id",
    "rows_sha256", "UNREADABLE", "DuplicateRunError", "chosen_copies", "copied", "differ_message",
    "differing_log", "same_start", "same_values",
    "write_parquet",
]

