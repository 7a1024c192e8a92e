"""One run folder: its record, its logs and its checkpoint; every write atomic.

```
run.json               the run record (status lifecycle, heartbeat, hashes, provenance)
.hydra/                Hydra's composed config and overrides
steps/episode_0001.parquet ...   one step log per finished episode, while the run is going
steps.parquet          the step log, compacted from steps/ when the run ends
episodes.parquet       one row per finished episode (rewritten atomically after each)
checkpoint/            agent.npz + agent.json (the agent's state_dict) + progress.json
```

Every log file's SHA-256 is kept where the checked loader finds it: ``progress.json`` holds those
of the step files and the episode table as of its episode, ``run.json`` of a COMPLETED run those of
``steps.parquet`` and ``episodes.parquet`` (keys ``steps_sha256``, ``episodes_sha256``).

The checkpoint is several files, so it is written as a whole folder ``.checkpoint.tmp`` and
swapped in by two renames; a kill between them is repaired on the next read. Only the latest
checkpoint is kept.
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
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from soarbench.config import RunConfig
from soarbench.store.atomic import (
    SELF_SHA256,
    atomic_write_bytes,
    atomic_write_checked_json,
    read_json,
    read_parquet,
    write_parquet,
    zip_crcs,
)
from soarbench.store.check import RunDamaged, way_out
from soarbench.store.identity import config_dict, git_commit, package_versions, run_id_of
from soarbench.store.liveness import scheduler_job_id
from soarbench.store.schemas import (
    ARRAYS_FILE,
    CHECKPOINT,
    CHECKPOINT_OLD,
    CHECKPOINT_TMP,
    EPISODE_SCHEMA,
    EPISODES_FILE,
    META_FILE,
    PROGRESS_FILE,
    RECORD,
    RUNNING,
    SCHEMA_VERSION,
    STEP_SCHEMA,
    STEPS_DIR,
    STEPS_FILE,
)


def now_text() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def episode_of(step_file: Path) -> int:
    """The episode number of ``steps/episode_0007.parquet`` (7)."""
    return int(step_file.stem.split("_")[1])


class RunStore:
    """Reading and writing inside one run directory; every write is atomic."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.record: dict[str, Any] = read_json(self.path / RECORD) or {}
        self._lock = threading.Lock()
        # SHA-256 of each step file written (episode -> hex) and of the episode table
        self.steps_sha256: dict[int, str] = {}
        self.episodes_sha256: str | None = None

    # -- record ------------------------------------------------------------------------------
    def write_record(self, **fields: Any) -> dict[str, Any]:
        """Update fields of run.json (and the heartbeat) and rewrite it atomically."""
        with self._lock:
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
              episodes_done: int) -> dict[str, Any]:
        """Mark the run RUNNING (a new attempt), keeping the creation time of earlier attempts."""
        commit, dirty = git_commit()
        rec = self.record
        for key in ("steps_sha256", "episodes_sha256"):  # a COMPLETED run's, until it ends again
            rec.pop(key, None)
        return self.write_record(
            schema_version=SCHEMA_VERSION, run_id=run_id_of(cfg_hash), status=RUNNING,
            agent=cfg.agent.name, seed=cfg.seed, experiment=cfg.experiment.name,
            config_hash=cfg_hash, group_hash=grp_hash, episodes_total=cfg.experiment.episodes,
            episodes_done=episodes_done, created_at=rec.get("created_at", now_text()),
            started_at=now_text(), finished_at=None, attempts=int(rec.get("attempts", 0)) + 1,
            host=socket.gethostname(), pid=os.getpid(), scheduler_job_id=scheduler_job_id(),
            git_commit=commit, git_dirty=dirty,
            versions=package_versions(), error=None, overrides=list(overrides),
            config=config_dict(cfg), wall_s=float(rec.get("wall_s", 0.0)) if episodes_done else 0.0,
            # a run resumed from before checkpoint_s was recorded keeps None: its sum is unknown
            checkpoint_s=rec.get("checkpoint_s") if episodes_done else 0.0,
        )

    def finish(self, status: str, error: str | None = None) -> dict[str, Any]:
        return self.write_record(status=status, error=error, finished_at=now_text())

    # -- logs --------------------------------------------------------------------------------
    def episode_file(self, episode: int) -> Path:
        return self.path / STEPS_DIR / f"episode_{episode:04d}.parquet"

    def step_files(self) -> list[Path]:
        """The per-episode step files so far, in episode order."""
        return sorted((self.path / STEPS_DIR).glob("episode_*.parquet"))

    def write_episode_steps(self, episode: int, table: pa.Table) -> None:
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
        new = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA)
        table = pa.concat_tables([self.read_episodes().cast(EPISODE_SCHEMA), new])
        self.episodes_sha256 = write_parquet(table, self.path / EPISODES_FILE)

    def truncate(self, episodes_done: int) -> None:
        """Drop every log of an episode after ``episodes_done`` (a killed attempt's leftovers)."""
        for f in self.step_files():
            if episode_of(f) > episodes_done:
                f.unlink()
        self.steps_sha256 = {e: h for e, h in self.steps_sha256.items() if e <= episodes_done}
        for f in (self.path / STEPS_DIR).glob(".*"):
            f.unlink()  # temporary files of a killed writer
        eps = self.read_episodes()
        if eps.num_rows and max(eps.column("episode").to_pylist()) > episodes_done:
            keep = np.asarray(eps.column("episode")) <= episodes_done
            self.episodes_sha256 = write_parquet(eps.filter(pa.array(keep)),
                                                 self.path / EPISODES_FILE)

    def wipe(self) -> None:
        """Remove every log and checkpoint (a recompute); the record and .hydra/ stay."""
        for name in (STEPS_DIR, CHECKPOINT, CHECKPOINT_TMP, CHECKPOINT_OLD):
            shutil.rmtree(self.path / name, ignore_errors=True)
        for name in (STEPS_FILE, EPISODES_FILE):
            (self.path / name).unlink(missing_ok=True)
        self.steps_sha256, self.episodes_sha256 = {}, None

    def compact(self) -> None:
        """Join the per-episode step files into steps.parquet (steps/ is removed by the caller
        once the run is marked COMPLETED, so a kill in between loses nothing). The record written
        next (``finish``) keeps the SHA-256 of steps.parquet and of the episode table."""
        tables = [read_parquet(f).cast(STEP_SCHEMA) for f in self.step_files()]
        table = pa.concat_tables(tables) if tables else STEP_SCHEMA.empty_table()
        self.record["steps_sha256"] = write_parquet(table, self.path / STEPS_FILE)
        episodes = self.path / EPISODES_FILE
        if episodes.exists():
            self.record["episodes_sha256"] = hashlib.sha256(episodes.read_bytes()).hexdigest()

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
                        progress: dict[str, Any]) -> None:
        """Write agent.npz, agent.json and progress.json as one folder, swapped in atomically."""
        tmp, old, cur = (self.path / n for n in (CHECKPOINT_TMP, CHECKPOINT_OLD, CHECKPOINT))
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        # straight into the (temporary) folder: no copy in memory, and no hash pass of our own,
        # since the zip already holds each array's CRC-32 (checked by every read)
        with open(tmp / ARRAYS_FILE, "wb") as f:
            np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub: **kwds are arrays
            f.flush()
            os.fsync(f.fileno())
        meta_text = (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()
        atomic_write_bytes(tmp / META_FILE, meta_text)
        # sizes and checksums of the other two files: a check need not read the (large) arrays
        # to trust them, and a file swapped in from another run is found
        # and of the logs it marks done (written before it): a log garbled on disk is found
        done = int(progress["episodes_done"])
        logs: dict[str, Any] = {"steps_sha256": {
            str(e): h for e, h in sorted(self.steps_sha256.items()) if e <= done}}
        if self.episodes_sha256 is not None:
            logs["episodes_sha256"] = self.episodes_sha256
        atomic_write_checked_json(tmp / PROGRESS_FILE, {
            **progress, **logs, "arrays_bytes": (tmp / ARRAYS_FILE).stat().st_size,
            "arrays_crc32": zip_crcs(tmp / ARRAYS_FILE),
            "meta_sha256": hashlib.sha256(meta_text).hexdigest()})
        shutil.rmtree(old, ignore_errors=True)
        if cur.exists():
            os.rename(cur, old)
        os.rename(tmp, cur)
        shutil.rmtree(old, ignore_errors=True)

    def load_checkpoint(self) -> tuple[dict[str, np.ndarray], dict, dict] | None:
        """(arrays, meta, progress) of the latest finished episode, or None before the first.

        The arrays are checked against the size and the arrays' CRC-32s (or, written before
        those, the SHA-256) in progress.json, and each array's CRC-32 on reading it; a checkpoint
        that does not read back raises RunDamaged (one line).
        """
        tmp, old, cur = (self.path / n for n in (CHECKPOINT_TMP, CHECKPOINT_OLD, CHECKPOINT))
        if not cur.exists() and old.exists() and tmp.exists():
            os.rename(tmp, cur)  # killed between the two renames: tmp was complete
        if not cur.exists():
            return None
        progress = read_json(cur / PROGRESS_FILE)
        meta = read_json(cur / META_FILE)
        npz = cur / ARRAYS_FILE
        if progress is None or meta is None or not npz.exists():
            raise RunDamaged(f"{cur}: progress.json, agent.json or agent.npz missing or "
                             f"unreadable; {way_out(self.record.get('run_id'))}")
        recorded = progress.get("arrays_crc32")
        if "arrays_bytes" in progress and npz.stat().st_size != progress["arrays_bytes"]:
            raise RunDamaged(f"{npz}: not the size progress.json records; "
                             f"{way_out(self.record.get('run_id'))}")
        if "arrays_sha256" in progress and (
                hashlib.sha256(npz.read_bytes()).hexdigest() != progress["arrays_sha256"]):
            raise RunDamaged(f"{npz}: not the arrays progress.json records (SHA-256); "
                             f"{way_out(self.record.get('run_id'))}")
        try:
            if recorded is not None and zip_crcs(npz) != recorded:
                raise RunDamaged(f"{npz}: not the arrays progress.json records (CRC-32s); "
                                 f"{way_out(self.record.get('run_id'))}")
            with np.load(npz, allow_pickle=False) as z:  # each array's CRC-32 checked
                arrays = {k: z[k] for k in z.files}
        except RunDamaged:
            raise
        except Exception as exc:  # noqa: BLE001 -- zip and npy raise several types
            raise RunDamaged(f"{npz}: unreadable ({type(exc).__name__}); "
                             f"{way_out(self.record.get('run_id'))}") from exc
        self.steps_sha256 = {int(e): h for e, h in (progress.get("steps_sha256") or {}).items()}
        self.episodes_sha256 = progress.get("episodes_sha256")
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
