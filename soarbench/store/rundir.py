"""One run folder: its record, its logs and its checkpoint; every write atomic.

```
run.json               the run record (status lifecycle, heartbeat, hashes, provenance)
.hydra/                Hydra's composed config and overrides
steps/episode_0001.parquet ...   one step log per finished episode, while the run is going
steps.parquet          the step log, compacted from steps/ when the run ends
episodes.parquet       one row per finished episode (rewritten atomically after each)
evals.parquet          a deep-RL run's evaluations on held-out starts (rewritten before each
                       checkpoint)
checkpoint/            the agent's state_dict: its small arrays in agent.npz, each large one in
                       a .npy (store/arrays.py), agent.json; progress.json (written last)
.checkpoint.spare/     the checkpoint before last, whose files the next one overwrites in place
```

Every log file's SHA-256 is kept where the checked loader finds it: ``progress.json`` holds those
of the step files, the episode table and the evaluation table as of its checkpoint, ``run.json``
of a COMPLETED run those of ``steps.parquet``, ``episodes.parquet`` and ``evals.parquet`` (keys
``steps_sha256``, ``episodes_sha256``, ``evals_sha256``; a run written before a key existed
lacks it and is checked without it).

The checkpoint is several files, so it is written as a whole folder ``.checkpoint.tmp`` (the
spare, recycled) and swapped in by renames; a kill between them is repaired on the next read.
Its arrays are written at the end of the episode; the fsyncs, progress.json and the swap (the
commit, mostly a wait for the disk) run in a thread behind the next episode, which waits for it
before it writes its own logs. A kill before the commit ends resumes from the checkpoint before.
A COMPLETED run keeps only its last checkpoint.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from soarbench.config import SB3_KINDS, RunConfig
from soarbench.store.arrays import read_arrays, write_arrays
from soarbench.store.atomic import (
    SELF_SHA256,
    atomic_write_checked_json,
    read_json,
    read_parquet,
    rows_sha256,
    write_parquet,
)
from soarbench.store.check import CheckpointError, RunDamaged, way_out
from soarbench.store.identity import config_dict, git_commit, package_versions, run_id_of
from soarbench.store.liveness import scheduler_job_id
from soarbench.store.lock import LockLost
from soarbench.store.schemas import (
    ARRAYS_FILE,
    CHECKPOINT,
    CHECKPOINT_OLD,
    CHECKPOINT_SPARE,
    CHECKPOINT_TMP,
    COMPLETED,
    EPISODE_SCHEMA,
    EPISODES_FILE,
    EVAL_SCHEMA,
    EVALS_FILE,
    FAILED,
    META_FILE,
    PROGRESS_FILE,
    RECORD,
    RUNNING,
    SCHEMA_VERSION,
    STEP_SCHEMA,
    STEPS_DIR,
    STEPS_FILE,
)

_LOG_SHA_KEYS = ("steps_sha256", "episodes_sha256", "evals_sha256")  # run.json, COMPLETED


def now_text() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def episode_of(step_file: Path) -> int:
    """The episode number of ``steps/episode_0007.parquet`` (7)."""
    return int(step_file.stem.split("_")[1])


class RunStore:
    """Reading and writing inside one run directory; every write is atomic."""

    def __init__(self, path: str | Path, guard: Callable[[], None] | None = None):
        self.path = Path(path)
        # called before every write: the runner's RunLock.ensure_held (raises LockLost)
        self.guard: Callable[[], None] = guard if guard is not None else (lambda: None)
        self.record: dict[str, Any] = read_json(self.path / RECORD) or {}
        self._lock = threading.Lock()
        # SHA-256 of each step file written (episode -> hex) and of the episode table
        self.steps_sha256: dict[int, str] = {}
        self.episodes_sha256: str | None = None
        self.evals_sha256: str | None = None
        # the same tables' rows (atomic.rows_sha256), kept in the checkpoint beside the bytes':
        # a resume under another pyarrow rewrites a truncated table with other bytes
        self.episodes_rows_sha256: str | None = None
        self.evals_rows_sha256: str | None = None
        self._commit_thread: threading.Thread | None = None  # a checkpoint committing behind
        self._commit_error: BaseException | None = None

    # -- record ------------------------------------------------------------------------------
    def write_record(self, **fields: Any) -> dict[str, Any]:
        """Update fields of run.json (and the heartbeat) and rewrite it atomically."""
        with self._lock:
            self.guard()
            self.record.update(fields)
            self.record["updated_at"] = now_text()
            self.record["heartbeat_at"] = self.record["updated_at"]
            self.record["heartbeat_unix"] = time.time()
            self.record.pop(SELF_SHA256, None)
            atomic_write_checked_json(self.path / RECORD, self.record)
            return dict(self.record)

    def heartbeat(self) -> None:
        self.write_record()

    def start(self, cfg: RunConfig, cfg_hash: str, grp_hash: str, overrides: list[str],
              episodes_done: int, resumed: bool | None = None) -> dict[str, Any]:
        """Mark the run RUNNING (a new attempt), keeping the creation time of earlier attempts.

        ``resumed``: whether this attempt continues from a checkpoint (default: whether episodes
        are done), so it keeps the earlier attempts' wall time, checkpoint time and code. A
        deep-RL run's checkpoint falls mid-episode, before its first episode's end too; the
        attempts whose code made the steps of the episode under way are kept with it.
        """
        if resumed is None:
            resumed = bool(episodes_done)
        # the attempts that made what is kept: those from episodes up to the one under way for
        # a deep-RL run (resumed at a step within it), up to the last kept one for the others
        upto = episodes_done + (1 if cfg.agent.kind in SB3_KINDS else 0)
        commit, dirty = git_commit()
        rec = self.record
        for key in _LOG_SHA_KEYS:  # a COMPLETED run's, until it ends again
            rec.pop(key, None)
        # git_commit and versions describe this attempt; the code of each attempt that added
        # episodes is kept (a resume under other code: the run's episodes came from both)
        code = {"from_episode": episodes_done + 1, "git_commit": commit, "git_dirty": dirty,
                "versions": package_versions()}
        kept = rec.get("code_history")  # checked by check_run; a list of dicts with ints
        history = [h for h in kept if isinstance(h, dict)
                   and isinstance(h.get("from_episode"), int)
                   and h["from_episode"] <= upto] if (
            resumed and isinstance(kept, list)) else []
        if resumed and not history and rec.get("git_commit") is not None:
            # a run started before code_history was kept: its first attempts' code, as recorded
            history = [{"from_episode": 1, "git_commit": rec.get("git_commit"),
                        "git_dirty": rec.get("git_dirty"), "versions": rec.get("versions")}]
        last = history[-1] if history else None
        if last is None or any(last.get(k) != code[k] for k in ("git_commit", "git_dirty",
                                                               "versions")):
            history.append(code)
        totals: dict[str, Any] = {"episodes_total": cfg.experiment.episodes}
        if cfg.agent.kind in SB3_KINDS and cfg.agent.sb3 is not None:
            # a step budget has no episode total: a deep-RL record counts the episodes done as
            # both from the start (sb3_runner keeps it so), and its steps of the budget, so a
            # run killed before its first checkpoint reads 0 of them, never "0/50"
            totals = {"episodes_total": episodes_done, "steps_total": cfg.agent.sb3.total_steps,
                      "steps_done": int(rec.get("steps_done") or 0) if resumed else 0}
        return self.write_record(
            schema_version=SCHEMA_VERSION, run_id=run_id_of(cfg_hash), status=RUNNING,
            agent=cfg.agent.name, seed=cfg.seed, experiment=cfg.experiment.name,
            config_hash=cfg_hash, group_hash=grp_hash, **totals,
            episodes_done=episodes_done, created_at=rec.get("created_at", now_text()),
            started_at=now_text(), finished_at=None, attempts=int(rec.get("attempts", 0)) + 1,
            host=socket.gethostname(), pid=os.getpid(), scheduler_job_id=scheduler_job_id(),
            git_commit=commit, git_dirty=dirty,
            versions=code["versions"], code_history=history, error=None,
            overrides=list(overrides),
            config=config_dict(cfg), wall_s=float(rec.get("wall_s", 0.0)) if resumed else 0.0,
            # a run resumed from before checkpoint_s was recorded keeps None: its sum is unknown
            checkpoint_s=rec.get("checkpoint_s") if resumed else 0.0,
        )

    def finish(self, status: str, error: str | None = None) -> dict[str, Any]:
        try:
            self.wait_checkpoint()
        except CheckpointError as exc:  # the run ends anyway: say so in its record
            status = FAILED if status == COMPLETED else status
            error = "\n".join(e for e in (error, str(exc)) if e)
        return self.write_record(status=status, error=error, finished_at=now_text())

    # -- logs --------------------------------------------------------------------------------
    def episode_file(self, episode: int) -> Path:
        return self.path / STEPS_DIR / f"episode_{episode:04d}.parquet"

    def step_files(self) -> list[Path]:
        """The per-episode step files so far, in episode order."""
        return sorted((self.path / STEPS_DIR).glob("episode_*.parquet"))

    def write_episode_steps(self, episode: int, table: pa.Table) -> None:
        # the logs run at most one episode ahead of the checkpoint that marks them done
        self.wait_checkpoint()
        self.guard()
        (self.path / STEPS_DIR).mkdir(exist_ok=True)
        self.steps_sha256[episode] = write_parquet(table.cast(STEP_SCHEMA),
                                                   self.episode_file(episode))

    def read_episodes(self) -> pa.Table:
        f = self.path / EPISODES_FILE
        return read_parquet(f) if f.exists() else EPISODE_SCHEMA.empty_table()

    def append_episode(self, row: dict[str, Any]) -> None:
        """Rewrite episodes.parquet with one more row (it holds at most a few hundred)."""
        self.append_episodes([row])

    def append_episodes(self, rows: list[dict[str, Any]]) -> None:
        """Rewrite episodes.parquet with ``rows`` appended."""
        self.wait_checkpoint()
        self.guard()
        new = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA)
        table = pa.concat_tables([self.read_episodes().cast(EPISODE_SCHEMA), new])
        self.episodes_sha256 = write_parquet(table, self.path / EPISODES_FILE)
        self.episodes_rows_sha256 = rows_sha256(table, EPISODE_SCHEMA)

    def truncate(self, episodes_done: int) -> None:
        """Drop every log of an episode after ``episodes_done`` (a killed attempt's leftovers)."""
        self.guard()
        for f in self.step_files():
            if episode_of(f) > episodes_done:
                f.unlink()
        self.steps_sha256 = {e: h for e, h in self.steps_sha256.items() if e <= episodes_done}
        for f in (self.path / STEPS_DIR).glob(".*"):
            f.unlink()  # temporary files of a killed writer
        eps = self.read_episodes()
        if eps.num_rows and max(eps.column("episode").to_pylist()) > episodes_done:
            keep = np.asarray(eps.column("episode")) <= episodes_done
            kept = eps.filter(pa.array(keep))
            self.episodes_sha256 = write_parquet(kept, self.path / EPISODES_FILE)
            self.episodes_rows_sha256 = rows_sha256(kept, EPISODE_SCHEMA)
        else:
            self._bytes_as_on_disk("episodes_sha256", EPISODES_FILE)

    def read_evals(self) -> pa.Table:
        """The evaluation table (empty for every run but a deep-RL one)."""
        f = self.path / EVALS_FILE
        return read_parquet(f) if f.exists() else EVAL_SCHEMA.empty_table()

    def append_evals(self, rows: list[dict[str, Any]]) -> None:
        """Rewrite evals.parquet with ``rows`` appended (nothing to do for none)."""
        if not rows:
            return
        self.wait_checkpoint()
        self.guard()
        new = pa.Table.from_pylist(rows, schema=EVAL_SCHEMA)
        table = pa.concat_tables([self.read_evals().cast(EVAL_SCHEMA), new])
        self.evals_sha256 = write_parquet(table, self.path / EVALS_FILE)
        self.evals_rows_sha256 = rows_sha256(table, EVAL_SCHEMA)

    def truncate_evals(self, steps_done: int | None) -> None:
        """Drop the evaluations after ``steps_done`` training steps (a killed attempt's) and
        any final one (a run being resumed has not finished: its final evaluation is redone);
        None: remove the table (a run starting from its first step)."""
        self.guard()
        if steps_done is None:
            (self.path / EVALS_FILE).unlink(missing_ok=True)
            self.evals_sha256 = self.evals_rows_sha256 = None
            return
        t = self.read_evals()
        keep = (np.asarray(t.column("steps")) <= steps_done) & ~np.asarray(t.column("final"))
        if not keep.all():
            kept = t.filter(pa.array(keep))
            self.evals_sha256 = write_parquet(kept, self.path / EVALS_FILE)
            self.evals_rows_sha256 = rows_sha256(kept, EVAL_SCHEMA)
        else:
            self._bytes_as_on_disk("evals_sha256", EVALS_FILE)

    def _bytes_as_on_disk(self, key: str, name: str) -> None:
        """A table a resume keeps as it is: its bytes' SHA-256 as they are now. The plan has
        checked it, by its bytes or, written by another pyarrow version, by its rows; the next
        checkpoint then records these bytes, not the ones of a file no longer there."""
        f = self.path / name
        if f.exists() and getattr(self, key) is not None:
            setattr(self, key, hashlib.sha256(f.read_bytes()).hexdigest())

    def wipe(self) -> None:
        """Remove every log and checkpoint (a recompute); the record and .hydra/ stay."""
        self.guard()
        for name in (STEPS_DIR, CHECKPOINT, CHECKPOINT_TMP, CHECKPOINT_OLD, CHECKPOINT_SPARE):
            shutil.rmtree(self.path / name, ignore_errors=True)
        for name in (STEPS_FILE, EPISODES_FILE, EVALS_FILE):
            (self.path / name).unlink(missing_ok=True)
        self.steps_sha256, self.episodes_sha256, self.evals_sha256 = {}, None, None
        self.episodes_rows_sha256 = self.evals_rows_sha256 = None

    def compact(self) -> None:
        """Join the per-episode step files into steps.parquet (steps/ is removed by the caller
        once the run is marked COMPLETED, so a kill in between loses nothing). The record written
        next (``finish``) keeps the SHA-256 of steps.parquet and of the episode table."""
        self.wait_checkpoint()
        self.guard()
        files = self.step_files()
        # every finished episode's steps, once: a file gone meanwhile (removed by hand or by
        # another process) must fail the run, not leave a COMPLETED one with steps missing
        have, n = [episode_of(f) for f in files], self.read_episodes().num_rows
        if have != list(range(1, n + 1)):
            missing = sorted(set(range(1, n + 1)) - set(have))
            raise RunDamaged(f"{self.path / STEPS_DIR}: the step files of episode(s) "
                             f"{missing or sorted(set(have) - set(range(1, n + 1)))} are "
                             f"{'missing' if missing else 'not in the episode table'}; the run "
                             "cannot be compacted: " + way_out(self.record.get("run_id")))
        tables = [read_parquet(f).cast(STEP_SCHEMA) for f in files]
        table = pa.concat_tables(tables) if tables else STEP_SCHEMA.empty_table()
        shas = {"steps_sha256": write_parquet(table, self.path / STEPS_FILE)}
        for key, name in (("episodes_sha256", EPISODES_FILE), ("evals_sha256", EVALS_FILE)):
            f = self.path / name
            if f.exists():
                shas[key] = hashlib.sha256(f.read_bytes()).hexdigest()
        with self._lock:  # the heartbeat thread serialises the record meanwhile
            self.record.update(shas)

    def read_steps(self, columns: list[str] | None = None) -> pa.Table:
        """The step log: steps.parquet once compacted, else the per-episode files so far."""
        if (self.path / STEPS_FILE).exists():
            return read_parquet(self.path / STEPS_FILE, columns=columns)
        files = self.step_files()
        if not files:
            schema = STEP_SCHEMA if columns is None else pa.schema(
                [STEP_SCHEMA.field(c) for c in columns])
            return schema.empty_table()
        return pa.concat_tables([read_parquet(f, columns=columns) for f in files])

    # -- checkpoint --------------------------------------------------------------------------
    def save_checkpoint(self, arrays: dict[str, np.ndarray], meta: dict[str, Any],
                        progress: dict[str, Any], record: dict[str, Any] | None = None,
                        background: bool = False) -> None:
        """Write the agent's arrays and agent.json now, into ``.checkpoint.tmp`` (the spare of
        the checkpoint before last, recycled); then commit them: fsync, progress.json, the
        folder swap, and ``record``'s fields into run.json. ``background=True`` commits in a
        thread while the caller goes on (the commit is mostly a wait for the disk);
        :meth:`wait_checkpoint` joins it, and every log write, save, ``compact`` and ``finish``
        does first, so that the logs never run more than one episode ahead of the checkpoint.
        """
        self.wait_checkpoint()
        self.guard()
        t0 = time.perf_counter()
        tmp = self._checkpoint_folder()
        manifest, files = write_arrays(tmp, arrays)
        meta_text = (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()
        (tmp / META_FILE).write_bytes(meta_text)
        # the hashes of the logs it marks done (written before it), taken now: the next
        # episode's logs are written while a background commit runs
        done = int(progress["episodes_done"])
        logs: dict[str, Any] = {"steps_sha256": {
            str(e): h for e, h in sorted(self.steps_sha256.items()) if e <= done}}
        for key in ("episodes_sha256", "evals_sha256", "episodes_rows_sha256",
                    "evals_rows_sha256"):
            if getattr(self, key) is not None:
                logs[key] = getattr(self, key)
        # sizes and checksums of the other files: a check need not read the (large) arrays to
        # trust them, a file swapped in from another run is found, and so is a garbled log
        progress = {**progress, **logs, **manifest,
                    "meta_sha256": hashlib.sha256(meta_text).hexdigest()}
        files.append(tmp / META_FILE)
        if background:
            self._add_checkpoint_time(time.perf_counter() - t0)
            self._commit_thread = threading.Thread(
                target=self._commit_in_thread, args=(tmp, files, progress, dict(record or {})),
                name="checkpoint-commit", daemon=True)
            self._commit_thread.start()
        else:
            self._commit_checkpoint(tmp, files, progress, {})
            self._add_checkpoint_time(time.perf_counter() - t0)
            if record:
                self.write_record(**record)

    def _add_checkpoint_time(self, seconds: float) -> None:
        """Add to the record's ``checkpoint_s``: the time callers wait for checkpoints (a
        background commit's own time is not waited for; None stays None: not recorded)."""
        with self._lock:
            if self.record.get("checkpoint_s") is not None:
                self.record["checkpoint_s"] = float(self.record["checkpoint_s"]) + seconds

    def _checkpoint_folder(self) -> Path:
        """An empty-or-recyclable ``.checkpoint.tmp``: a killed save's, else the spare (the
        checkpoint before last, whose large files are overwritten in place), else a new one."""
        tmp = self.path / CHECKPOINT_TMP
        if tmp.is_dir():
            (tmp / PROGRESS_FILE).unlink(missing_ok=True)  # not a finished checkpoint any more
            return tmp
        for name in (CHECKPOINT_SPARE, CHECKPOINT_OLD):
            if (self.path / name).is_dir():
                os.rename(self.path / name, tmp)
                (tmp / PROGRESS_FILE).unlink(missing_ok=True)
                return tmp
        tmp.mkdir()
        return tmp

    def _commit_checkpoint(self, tmp: Path, files: list[Path], progress: dict[str, Any],
                           record: dict[str, Any]) -> None:
        """Make ``tmp`` durable and the current checkpoint, then write ``record`` into run.json.
        progress.json is written last inside ``tmp``: a folder without it is not a checkpoint."""
        for f in files:
            fd = os.open(f, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        # progress.json makes tmp a finished checkpoint and the swap makes it the current one:
        # both only while the run is ours (a background commit can outlive the lock)
        self.guard()
        atomic_write_checked_json(tmp / PROGRESS_FILE, progress)
        self.guard()
        old, cur, spare = (self.path / n for n in (CHECKPOINT_OLD, CHECKPOINT, CHECKPOINT_SPARE))
        shutil.rmtree(old, ignore_errors=True)
        if cur.exists():
            os.rename(cur, old)
        os.rename(tmp, cur)
        if old.exists():
            shutil.rmtree(spare, ignore_errors=True)
            os.rename(old, spare)
        if record:
            self.write_record(**record)

    def _commit_in_thread(self, *args: Any) -> None:
        try:
            self._commit_checkpoint(*args)
        except BaseException as exc:  # noqa: BLE001 -- handed to the caller by wait_checkpoint
            self._commit_error = exc

    def wait_checkpoint(self) -> None:
        """Join a background commit; its error, if it had one, is raised here (once)."""
        thread, self._commit_thread = self._commit_thread, None
        if thread is not None:
            t0 = time.perf_counter()
            thread.join()
            self._add_checkpoint_time(time.perf_counter() - t0)
        error, self._commit_error = self._commit_error, None
        if isinstance(error, LockLost):
            raise error
        if error is not None:
            raise CheckpointError(f"{self.path}: the checkpoint's commit failed "
                                  f"({type(error).__name__}: {error})") from error

    def drop_spare(self) -> None:
        """Remove the spare checkpoint folder (a finished run keeps only its last checkpoint)."""
        self.guard()
        shutil.rmtree(self.path / CHECKPOINT_SPARE, ignore_errors=True)

    def load_checkpoint(self) -> tuple[dict[str, np.ndarray], dict, dict] | None:
        """(arrays, meta, progress) of the latest finished episode, or None before the first.

        Every array is checked against what progress.json records (the small ones' zip size and
        CRC-32s, or before those its SHA-256; each large one's size, dtype, shape and XXH3-128)
        and the zip's CRC-32s again on reading; a checkpoint that does not read back raises
        RunDamaged (one line).
        """
        tmp, old, cur = (self.path / n for n in (CHECKPOINT_TMP, CHECKPOINT_OLD, CHECKPOINT))
        if not cur.exists() and old.exists() and (tmp / PROGRESS_FILE).exists():
            os.rename(tmp, cur)  # killed between the two renames: tmp was complete
        if not cur.exists():
            return None
        progress = read_json(cur / PROGRESS_FILE)
        meta = read_json(cur / META_FILE)
        npz = cur / ARRAYS_FILE
        if progress is None or meta is None or not npz.exists():
            raise RunDamaged(f"{cur}: progress.json, agent.json or agent.npz missing or "
                             f"unreadable; {way_out(self.record.get('run_id'))}")
        if "arrays_sha256" in progress and (
                hashlib.sha256(npz.read_bytes()).hexdigest() != progress["arrays_sha256"]):
            raise RunDamaged(f"{npz}: not the arrays progress.json records (SHA-256); "
                             f"{way_out(self.record.get('run_id'))}")
        try:
            arrays = read_arrays(cur, progress)
        except ValueError as exc:
            raise RunDamaged(f"{exc}; {way_out(self.record.get('run_id'))}") from exc
        except Exception as exc:  # noqa: BLE001 -- zip and npy raise several types
            raise RunDamaged(f"{npz}: unreadable ({type(exc).__name__}); "
                             f"{way_out(self.record.get('run_id'))}") from exc
        self.steps_sha256 = {int(e): h for e, h in (progress.get("steps_sha256") or {}).items()}
        self.episodes_sha256 = progress.get("episodes_sha256")
        self.evals_sha256 = progress.get("evals_sha256")
        self.episodes_rows_sha256 = progress.get("episodes_rows_sha256")
        self.evals_rows_sha256 = progress.get("evals_rows_sha256")
        return arrays, meta, progress

    def reset(self, identity: dict[str, Any]) -> None:
        """Discard every log, checkpoint and the record, keeping only the run's identity
        (``--force-run``: the next launch computes the run anew in this folder)."""
        self.wipe()
        created = self.record.get("created_at") if self.record else None
        self.record = {}
        self.write_record(**identity, status="INTERRUPTED", episodes_done=0, wall_s=0.0,
                          checkpoint_s=0.0,
                          created_at=created or now_text(), error="reset by --force-run")
