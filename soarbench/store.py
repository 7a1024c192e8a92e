"""The run database: run records, Parquet logs, agent checkpoints, resume state and reading.

## Description

One directory per job, in Hydra's sweep layout ``runs/<sweep dir>/<job num>/``:

```
run.json               the run record (status lifecycle, heartbeat, hashes, provenance)
.hydra/                Hydra's composed config and overrides
steps/episode_0001.parquet ...   one step log per finished episode, while the run is going
steps.parquet          the step log, compacted from steps/ when the run ends
episodes.parquet       one row per finished episode (rewritten atomically after each)
checkpoint/            agent.npz + agent.json (the agent's state_dict) + progress.json
```

## Atomicity

Parquet files cannot be appended to and a killed writer leaves an unreadable file, so every file
is written whole to a temporary name starting with ``.`` in the same folder and then moved into
place with ``os.replace`` (atomic on one filesystem). The checkpoint is several files, so it is
written as a whole folder ``.checkpoint.tmp`` and swapped in by two renames; a kill between them is
repaired on the next read. Only the latest checkpoint is kept.

## Identity

A run is known by its config hash (SHA-256 of the resolved config without the runtime keys
``runs_dir``, ``force``, ``blas_threads``); ``run_id`` is its first 12 hex digits. The group hash
also leaves out ``seed``: the trials of one configuration share it.

## Status lifecycle

``RUNNING -> COMPLETED | FAILED | INTERRUPTED``. A RUNNING record whose heartbeat is older than
``STALE_S`` seconds, or whose process on this host no longer exists, is dead: a rerun resumes it.
"""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from soarbench.config import RUNTIME_KEYS, RunConfig, as_run_config, hashed_dict

SCHEMA_VERSION = "2"  # 2: step columns greedy_action, info_action
RUNNING, COMPLETED, FAILED, INTERRUPTED = "RUNNING", "COMPLETED", "FAILED", "INTERRUPTED"
STATUSES = (RUNNING, COMPLETED, FAILED, INTERRUPTED)
HEARTBEAT_S = 5.0  # how often a running job refreshes its heartbeat
STALE_S = 60.0  # a RUNNING record with an older heartbeat counts as dead
RECORD = "run.json"
STEPS_DIR, STEPS_FILE, EPISODES_FILE = "steps", "steps.parquet", "episodes.parquet"
CHECKPOINT = "checkpoint"
TIMING_COLUMNS = ("decision_ms", "wall_s")  # the only columns two runs of one config may differ in

_F64, _I32, _I64, _I8 = pa.float64(), pa.int32(), pa.int64(), pa.int8()


def schema_mismatch(run_dir: str | Path, record: dict[str, Any]) -> str | None:
    """Why the unfinished run in ``run_dir`` cannot resume under this code's step-log schema (its
    logs so far have other columns), or None when it can (or has nothing to resume)."""
    written = str(record.get("schema_version", SCHEMA_VERSION))
    if (record.get("status") == COMPLETED or not record.get("episodes_done")
            or written == SCHEMA_VERSION):
        return None
    return (f"{run_dir}: started with step-log schema {written}, this soarbench writes schema "
            f"{SCHEMA_VERSION}, so it cannot resume: rerun with --force or into another runs_dir")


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
STEP_COLUMNS = tuple(STEP_SCHEMA.names)
EPISODE_COLUMNS = tuple(EPISODE_SCHEMA.names)
RUN_COLUMNS = ("run_id", "status", "alive", "agent", "seed", "experiment", "config_hash",
               "group_hash", "episodes_done", "episodes_total", "wall_s", "path", "started_at",
               "finished_at", "heartbeat_at", "git_commit", "error")


# ---------------------------------------------------------------------------------------------
# Hashing and provenance
# ---------------------------------------------------------------------------------------------

def config_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain data, without the ``hydra`` node."""
    from omegaconf import OmegaConf

    c = as_run_config(cfg)
    return OmegaConf.to_container(OmegaConf.structured(c), resolve=True)


def _digest(data: dict[str, Any]) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def config_hash(cfg: Any) -> str:
    """SHA-256 of the config that decides what a run computes (``config.hashed_dict``)."""
    return _digest(hashed_dict(cfg))


def group_hash(cfg: Any) -> str:
    """Like :func:`config_hash` without the seed: every trial of one configuration shares it."""
    return _digest({k: v for k, v in hashed_dict(cfg).items() if k != "seed"})


def run_id_of(cfg_hash: str) -> str:
    return cfg_hash[:12]


@functools.cache
def git_commit() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the source tree holding this package, or (None, None) outside git.

    Read once per process: a reused launcher worker keeps running the code it imported, so a
    commit made later must not be recorded for the runs it goes on to start.
    """
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10).stdout
        return commit, bool(dirty.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for name in ("soarbench", "numpy", "scipy", "pandas", "pyarrow", "hydra-core", "omegaconf",
                 "gymnasium", "hydra-joblib-launcher", "hydra-submitit-launcher"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------------
# Atomic writing
# ---------------------------------------------------------------------------------------------

def _tmp_path(path: Path) -> Path:
    # pid and thread in the name: two writers of one file never share a temporary file
    return path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}.tmp")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a hidden temporary file beside ``path``, then ``os.replace`` it."""
    path = Path(path)
    tmp = _tmp_path(path)
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def write_parquet(table: pa.Table, path: str | Path) -> None:
    """Write a whole Parquet file atomically (schema metadata kept)."""
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue().to_pybytes())


def read_json(path: str | Path) -> dict[str, Any] | None:
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


# ---------------------------------------------------------------------------------------------
# Liveness
# ---------------------------------------------------------------------------------------------

def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # this process is starting the run, so the recorded attempt has ended
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def scheduler_job_id() -> str | None:
    """The cluster scheduler's id of this job (SLURM), stable when the job is requeued."""
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID"):
        return f"{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '')}"
    return env.get("SLURM_JOB_ID")


def is_alive(record: dict[str, Any], now: float | None = None) -> bool:
    """True when a RUNNING record's job still runs: heartbeat fresh and, on this host, pid alive.

    A record written by an earlier attempt of this very scheduler job (a requeue) is dead.
    """
    if record.get("status") != RUNNING:
        return False
    sched = scheduler_job_id()
    if sched is not None and record.get("scheduler_job_id") == sched:
        return False
    now = time.time() if now is None else now
    if now - float(record.get("heartbeat_unix", 0.0)) > STALE_S:
        return False
    if record.get("host") == socket.gethostname() and record.get("pid") is not None:
        return _pid_alive(int(record["pid"]))
    return True


# ---------------------------------------------------------------------------------------------
# One run directory
# ---------------------------------------------------------------------------------------------

class RunStore:
    """Reading and writing inside one run directory; every write is atomic."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.record: dict[str, Any] = read_json(self.path / RECORD) or {}
        self._lock = threading.Lock()

    # -- record ------------------------------------------------------------------------------
    def write_record(self, **fields: Any) -> dict[str, Any]:
        """Update fields of run.json (and the heartbeat) and rewrite it atomically."""
        with self._lock:
            self.record.update(fields)
            self.record["updated_at"] = _now()
            self.record["heartbeat_at"] = self.record["updated_at"]
            self.record["heartbeat_unix"] = time.time()
            atomic_write_json(self.path / RECORD, self.record)
            return dict(self.record)

    def heartbeat(self) -> None:
        self.write_record()

    def start(self, cfg: RunConfig, cfg_hash: str, grp_hash: str, overrides: list[str],
              episodes_done: int) -> dict[str, Any]:
        """Mark the run RUNNING (a new attempt), keeping the creation time of earlier attempts."""
        commit, dirty = git_commit()
        rec = self.record
        return self.write_record(
            schema_version=SCHEMA_VERSION, run_id=run_id_of(cfg_hash), status=RUNNING,
            agent=cfg.agent.name, seed=cfg.seed, experiment=cfg.experiment.name,
            config_hash=cfg_hash, group_hash=grp_hash, episodes_total=cfg.experiment.episodes,
            episodes_done=episodes_done, created_at=rec.get("created_at", _now()),
            started_at=_now(), finished_at=None, attempts=int(rec.get("attempts", 0)) + 1,
            host=socket.gethostname(), pid=os.getpid(), scheduler_job_id=scheduler_job_id(),
            git_commit=commit, git_dirty=dirty,
            versions=package_versions(), error=None, overrides=list(overrides),
            config=config_dict(cfg), wall_s=float(rec.get("wall_s", 0.0)) if episodes_done else 0.0,
        )

    def finish(self, status: str, error: str | None = None) -> dict[str, Any]:
        return self.write_record(status=status, error=error, finished_at=_now())

    # -- logs --------------------------------------------------------------------------------
    def _episode_file(self, episode: int) -> Path:
        return self.path / STEPS_DIR / f"episode_{episode:04d}.parquet"

    def write_episode_steps(self, episode: int, table: pa.Table) -> None:
        (self.path / STEPS_DIR).mkdir(exist_ok=True)
        write_parquet(table.cast(STEP_SCHEMA), self._episode_file(episode))

    def read_episodes(self) -> pa.Table:
        f = self.path / EPISODES_FILE
        return pq.read_table(f) if f.exists() else EPISODE_SCHEMA.empty_table()

    def append_episode(self, row: dict[str, Any]) -> None:
        """Rewrite episodes.parquet with one more row (it holds at most a few hundred)."""
        new = pa.Table.from_pylist([row], schema=EPISODE_SCHEMA)
        table = pa.concat_tables([self.read_episodes().cast(EPISODE_SCHEMA), new])
        write_parquet(table, self.path / EPISODES_FILE)

    def truncate(self, episodes_done: int) -> None:
        """Drop every log of an episode after ``episodes_done`` (a killed attempt's leftovers)."""
        for f in sorted((self.path / STEPS_DIR).glob("episode_*.parquet")):
            if int(f.stem.split("_")[1]) > episodes_done:
                f.unlink()
        for f in (self.path / STEPS_DIR).glob(".*"):
            f.unlink()  # temporary files of a killed writer
        eps = self.read_episodes()
        if eps.num_rows and max(eps.column("episode").to_pylist()) > episodes_done:
            keep = np.asarray(eps.column("episode")) <= episodes_done
            write_parquet(eps.filter(pa.array(keep)), self.path / EPISODES_FILE)

    def wipe(self) -> None:
        """Remove every log and checkpoint (``--force``); the record and .hydra/ stay."""
        for name in (STEPS_DIR, CHECKPOINT, ".checkpoint.tmp", ".checkpoint.old"):
            shutil.rmtree(self.path / name, ignore_errors=True)
        for name in (STEPS_FILE, EPISODES_FILE):
            (self.path / name).unlink(missing_ok=True)

    def compact(self) -> None:
        """Join the per-episode step files into steps.parquet (steps/ is removed by the caller
        once the run is marked COMPLETED, so a kill in between loses nothing)."""
        files = sorted((self.path / STEPS_DIR).glob("episode_*.parquet"))
        tables = [pq.read_table(f).cast(STEP_SCHEMA) for f in files]
        table = pa.concat_tables(tables) if tables else STEP_SCHEMA.empty_table()
        write_parquet(table, self.path / STEPS_FILE)

    def read_steps(self, columns: list[str] | None = None) -> pa.Table:
        """The step log: steps.parquet once compacted, else the per-episode files so far."""
        if (self.path / STEPS_FILE).exists():
            return pq.read_table(self.path / STEPS_FILE, columns=columns)
        files = sorted((self.path / STEPS_DIR).glob("episode_*.parquet"))
        if not files:
            schema = STEP_SCHEMA if columns is None else pa.schema(
                [STEP_SCHEMA.field(c) for c in columns])
            return schema.empty_table()
        return pa.concat_tables([pq.read_table(f, columns=columns) for f in files])

    # -- checkpoint --------------------------------------------------------------------------
    def save_checkpoint(self, arrays: dict[str, np.ndarray], meta: dict[str, Any],
                        progress: dict[str, Any]) -> None:
        """Write agent.npz, agent.json and progress.json as one folder, swapped in atomically."""
        tmp, old, cur = (self.path / n for n in (".checkpoint.tmp", ".checkpoint.old", CHECKPOINT))
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(tmp / "agent.npz", buf.getvalue())
        atomic_write_json(tmp / "agent.json", meta)
        atomic_write_json(tmp / "progress.json", progress)
        shutil.rmtree(old, ignore_errors=True)
        if cur.exists():
            os.rename(cur, old)
        os.rename(tmp, cur)
        shutil.rmtree(old, ignore_errors=True)

    def load_checkpoint(self) -> tuple[dict[str, np.ndarray], dict, dict] | None:
        """(arrays, meta, progress) of the latest finished episode, or None before the first."""
        tmp, old, cur = (self.path / n for n in (".checkpoint.tmp", ".checkpoint.old", CHECKPOINT))
        if not cur.exists() and old.exists() and tmp.exists():
            os.rename(tmp, cur)  # killed between the two renames: tmp was complete
        if not cur.exists():
            return None
        progress = read_json(cur / "progress.json")
        meta = read_json(cur / "agent.json")
        if progress is None or meta is None or not (cur / "agent.npz").exists():
            return None
        with np.load(cur / "agent.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        return arrays, meta, progress


class Heartbeat:
    """A daemon thread refreshing run.json's heartbeat every ``interval_s`` seconds."""

    def __init__(self, store: RunStore, interval_s: float = HEARTBEAT_S):
        self.store, self.interval_s = store, interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soarbench-heartbeat",
                                        daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.store.heartbeat()
            except OSError:
                pass  # a transient filesystem error must not kill the run

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()


# ---------------------------------------------------------------------------------------------
# Finding runs
# ---------------------------------------------------------------------------------------------

_SKIP_DIRS = {STEPS_DIR, CHECKPOINT, ".hydra", ".submitit"}


def iter_run_dirs(runs_dir: str | Path = "runs") -> Iterator[Path]:
    """Every folder under ``runs_dir`` holding a run.json (sorted; log folders not entered)."""
    root = Path(runs_dir)
    if not root.is_dir():
        return
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in _SKIP_DIRS and not d.startswith("."))
        if RECORD in filenames:
            yield Path(dirpath)


def index_runs(runs_dir: str | Path = "runs") -> dict[str, tuple[Path, dict[str, Any]]]:
    """config_hash -> (run dir, record) for every run under ``runs_dir``."""
    out: dict[str, tuple[Path, dict[str, Any]]] = {}
    for d in iter_run_dirs(runs_dir):
        rec = read_json(d / RECORD)
        if rec and rec.get("config_hash"):
            out.setdefault(rec["config_hash"], (d, rec))
    return out


def find_run(runs_dir: str | Path, cfg_hash: str) -> Path | None:
    hit = index_runs(runs_dir).get(cfg_hash)
    return hit[0] if hit else None


# ---------------------------------------------------------------------------------------------
# Reading API
# ---------------------------------------------------------------------------------------------

def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _apply_filters(df: pd.DataFrame, filters: dict[str, Any]) -> pd.DataFrame:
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


def load_runs(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """One row per run.json under ``runs_dir``: the RUN_COLUMNS, then every config value as a
    dotted column (``agent.alpha``, ``gp.noise_var``, ...). ``alive`` says whether a RUNNING
    record's job still runs. Filters: see :func:`_apply_filters`."""
    rows = []
    now = time.time()
    for d in iter_run_dirs(runs_dir):
        rec = read_json(d / RECORD)
        if not rec:
            continue
        row = {c: rec.get(c) for c in RUN_COLUMNS}
        row["path"] = str(d)
        row["alive"] = is_alive(rec, now)
        for k, v in _flatten(rec.get("config") or {}).items():
            if k not in row and k not in RUNTIME_KEYS:
                row[k] = v
        rows.append(row)
    df = pd.DataFrame(rows, columns=None if rows else list(RUN_COLUMNS))
    return _apply_filters(df, filters) if filters else df


def _split_filters(filters: dict[str, Any], table_cols: tuple[str, ...]
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    own = {k: v for k, v in filters.items() if k in table_cols and k != "run_id"}
    return own, {k: v for k, v in filters.items() if k not in own}


_RUN_JOIN = ("agent", "seed", "experiment", "group_hash", "config_hash", "status")


def _load_table(runs_dir: str | Path, filters: dict[str, Any], table_cols: tuple[str, ...],
                read: Callable[[RunStore], pa.Table]) -> pd.DataFrame:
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
    if not frames:
        return pd.DataFrame(columns=list(table_cols) + list(_RUN_JOIN))
    out = pd.concat(frames, ignore_index=True)
    return _apply_filters(out, own) if own else out


def load_episodes(runs_dir: str | Path = "runs", **filters: Any) -> pd.DataFrame:
    """The episode tables of the matching runs, with agent, seed, experiment, group_hash,
    config_hash and status of the run added. Filters on episode columns (``episode=range(1, 11)``)
    apply to rows, the others select runs as in :func:`load_runs`."""
    return _load_table(runs_dir, filters, EPISODE_COLUMNS, lambda s: s.read_episodes())


def load_steps(runs_dir: str | Path = "runs", columns: list[str] | None = None,
               **filters: Any) -> pd.DataFrame:
    """The step logs of the matching runs (``columns`` to read only some), with the run columns
    of :func:`load_episodes` added. Filters as in :func:`load_episodes`."""
    cols = None
    if columns is not None:
        own = [k for k in filters if k in STEP_COLUMNS]
        cols = list(dict.fromkeys(["run_id", *columns, *own]))
    return _load_table(runs_dir, filters, STEP_COLUMNS, lambda s: s.read_steps(cols))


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


class CheckpointError(RuntimeError):
    """A checkpoint this version of soarbench cannot restore (one line: what and what to do)."""
