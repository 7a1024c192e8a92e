"""The checked loader: is a run folder whole and consistent, before anything reads or changes it?

``check_run(path)`` reads a run's record, its episode table, the row counts of its step files
(Parquet footers) and its checkpoint's ``progress.json`` and ``agent.json``, and returns a
:class:`RunState`: the record (None when unreadable), the episodes really done, and one line per
problem, each naming the file. It never writes. ``deep=True`` (``soarbench verify``) also reads
every step file and every array of the checkpoint whole (the zip checks each array's CRC-32) and
checks a COMPLETED run's ``steps.parquet`` against its recorded SHA-256; otherwise the
checkpoint's arrays (about 400 MB at N = 5000) have only their sizes, and ``agent.npz`` its zip
directory's CRC-32s, compared with those ``progress.json`` records (which finds a swapped small
file), and are read whole and checked on resume (the large ones' XXH3-128, see
``store/arrays.py``), and a COMPLETED run's step log only has its footer read (with
``logs=True``, the report's check, also its SHA-256). The small files a resume builds on,
the episode table and an unfinished run's step files, are always checked against their
recorded SHA-256 (a Parquet page CRC does not cover the page header, so a garbled
header can still read back).

What a whole run holds, with k the episodes done:

- ``run.json``: a JSON object with ``run_id``, ``config_hash``, a known ``status``, ``seed``,
  ``episodes_done`` and ``episodes_total``.
- ``episodes.parquet``: episodes 1..k once each, of this run id (an unfinished run may hold one
  more, written before a kill; the resume drops it).
- the step log: COMPLETED, ``steps.parquet`` with as many rows as the episode table's ``steps``
  add up to; unfinished, ``steps/episode_000e.parquet`` for every e <= k, each with that episode's
  steps.
- ``checkpoint/progress.json``: this run's ``run_id`` and ``seed`` and k; ``agent.json`` of the
  run's agent kind; ``agent.npz`` and each large array's ``.npy`` of the recorded size. The
  record is written after the checkpoint, so an unfinished run's record may say k - 1 (a
  deep-RL run's, checkpointed every ``agent.sb3.checkpoint_every`` steps, any number below k):
  the checkpoint's k is what counts.
- ``.hydra/config.yaml`` (read in the deep check), where present: the config whose hash the
  record holds (``load_config`` reads it).
- the SHA-256 of the logs, where recorded (runs written before they were are checked without):
  ``progress.json`` those of the step files 1..k and of the episode table as of episode k,
  a COMPLETED ``run.json`` those of ``steps.parquet`` and ``episodes.parquet``.

A run whose writer is alive (a live RUNNING record, or a live lock held by another process) is
not judged: its writer is between files.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from soarbench.config import SB3_KINDS
from soarbench.store.arrays import array_problems
from soarbench.store.atomic import (
    SELF_SHA256,
    TMP_SUFFIX,
    checksum_ok,
    read_json,
    read_parquet,
    rows_sha256,
    zip_crcs,
)
from soarbench.store.folders import iter_run_dirs
from soarbench.store.identity import RUN_ID_DIGITS
from soarbench.store.liveness import is_alive
from soarbench.store.lock import RunLock, locked_elsewhere
from soarbench.store.schemas import (
    ARRAYS_FILE,
    CHECKPOINT,
    CHECKPOINT_OLD,
    CHECKPOINT_SPARE,
    CHECKPOINT_TMP,
    COMPLETED,
    EPISODE_COLUMNS,
    EPISODE_SCHEMA,
    EPISODES_FILE,
    EVAL_SCHEMA,
    EVALS_FILE,
    META_FILE,
    PROGRESS_FILE,
    RECORD,
    RUN_LOGS,
    RUNNING,
    SCHEMA_VERSION,
    STATUSES,
    STEPS_DIR,
    STEPS_FILE,
)

BROKEN = "BROKEN"  # shown for a damaged run; never written into a record
REQUIRED_FIELDS = ("run_id", "config_hash", "status", "seed", "episodes_done", "episodes_total")


class CheckpointError(RuntimeError):
    """A run this soarbench cannot continue (one line: what and what to do)."""


class RunDamaged(CheckpointError):
    """A run folder whose files are damaged or inconsistent: left as it is (one line)."""


def way_out(run_id: str | None) -> str:
    """The way to recompute one damaged run alone."""
    if not run_id:
        return "move the folder away to recompute it"
    return f"recompute this run alone with `soarbench train ... --force-run {run_id}`"


@dataclass
class RunState:
    """What :func:`check_run` found in one run folder."""

    path: Path
    record: dict[str, Any] | None  # None: run.json unreadable
    episodes_done: int = 0  # the checkpoint's count for an unfinished run
    steps_done: int | None = None  # an unfinished deep-RL run's checkpoint step (else None)
    problems: list[str] = field(default_factory=list)  # one line each, naming the file
    leftovers: list[Path] = field(default_factory=list)  # temporary files of killed writers
    alive: bool = False  # a RUNNING record whose job still runs (not judged)
    config_hash: str | None = None  # from the record, else from .hydra/config.yaml

    @property
    def broken(self) -> bool:
        return bool(self.problems)

    @property
    def run_id(self) -> str | None:
        rid = (self.record or {}).get("run_id")
        if rid:
            return str(rid)
        return self.config_hash[:RUN_ID_DIGITS] if self.config_hash else None

    @property
    def status(self) -> str | None:
        """The record's status, or BROKEN for a damaged run."""
        if self.broken:
            return BROKEN
        return (self.record or {}).get("status")

    @property
    def dead_running(self) -> bool:
        return (self.record or {}).get("status") == RUNNING and not self.alive

    def reason(self) -> str:
        return "; ".join(self.problems)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def checkpoint_dir(run_dir: Path) -> Path | None:
    """The folder holding the latest checkpoint: checkpoint/, or .checkpoint.tmp when a kill fell
    between the swap's two renames (checkpoint/ gone, .checkpoint.old still there)."""
    cur, tmp, old = run_dir / CHECKPOINT, run_dir / CHECKPOINT_TMP, run_dir / CHECKPOINT_OLD
    if cur.is_dir():
        return cur
    if (tmp / PROGRESS_FILE).is_file() and old.is_dir():
        return tmp
    return None


def leftover_files(run_dir: Path, record: dict[str, Any] | None) -> list[Path]:
    """Temporary files and folders a killed writer left (none while its job is alive)."""
    out = [p for p in run_dir.glob(f".*{TMP_SUFFIX}") if p.is_file()]
    out += [p for p in (run_dir / STEPS_DIR).glob(f".*{TMP_SUFFIX}")]
    for d in (run_dir / CHECKPOINT, run_dir / CHECKPOINT_TMP):
        out += [p for p in d.glob(f".*{TMP_SUFFIX}")]
    if (run_dir / CHECKPOINT).is_dir():  # else they may be the swap in the middle
        out += [p for p in (run_dir / CHECKPOINT_TMP, run_dir / CHECKPOINT_OLD) if p.exists()]
    if (record or {}).get("status") == COMPLETED:
        # compacted into steps.parquet already; the spare is for the next checkpoint
        out += [p for p in (run_dir / STEPS_DIR, run_dir / CHECKPOINT_SPARE) if p.is_dir()]
    dirs = {p for p in out if p.is_dir()}  # a file inside a listed folder goes with it
    return sorted({p for p in out if not any(d in p.parents for d in dirs)})


def _hash_from_hydra(run_dir: Path) -> str | None:
    """The config hash of .hydra/config.yaml: a run whose record is unreadable is still found."""
    f = run_dir / ".hydra" / "config.yaml"
    if not f.exists():
        return None
    try:
        from omegaconf import OmegaConf

        from soarbench.store.identity import config_hash

        return config_hash(OmegaConf.load(f))
    except Exception:  # noqa: BLE001 -- any failure: the run is just not identified
        return None


def agent_kind(rec: dict[str, Any]) -> str | None:
    """The agent kind in a record's config (None when the record holds none, or not as a
    mapping: an edited record must not raise here)."""
    cfg = rec.get("config")
    agent = cfg.get("agent") if isinstance(cfg, dict) else None
    kind = agent.get("kind") if isinstance(agent, dict) else None
    return kind if isinstance(kind, str) else None


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _check_record(path: Path, rec: dict[str, Any] | None, problems: list[str]) -> bool:
    f = path / RECORD
    if rec is None:
        problems.append(f"{f}: unreadable (not a JSON object)")
        return False
    missing = [k for k in REQUIRED_FIELDS if rec.get(k) is None]
    if missing:
        problems.append(f"{f}: incomplete, lacks {', '.join(missing)}")
        return False
    if not checksum_ok(rec):
        problems.append(f"{f}: garbled or edited (its content differs from its checksum)")
    elif SELF_SHA256 not in rec and ("checkpoint_s" in rec or "code_history" in rec):
        # these fields came after the checksum: a record holding one was written with one
        problems.append(f"{f}: edited (its checksum, {SELF_SHA256}, is gone)")
    history = rec.get("code_history", [])
    if not (isinstance(history, list) and all(
            isinstance(h, dict) and _int(h.get("from_episode")) is not None for h in history)):
        problems.append(f"{f}: code_history is not a list of attempts")
    for k in ("run_id", "config_hash"):
        if not isinstance(rec[k], str):
            problems.append(f"{f}: {k}={rec[k]!r} is not a text")
    if "config" in rec and not isinstance(rec["config"], dict):
        problems.append(f"{f}: config is not a mapping")
    if rec["status"] not in STATUSES:
        problems.append(f"{f}: unknown status {rec['status']!r}")
    version = rec.get("schema_version", SCHEMA_VERSION)  # older records lack it
    if not (isinstance(version, str) and re.fullmatch(r"[0-9]+", version)):  # ASCII: int() reads it
        problems.append(f"{f}: schema_version={version!r} is not a schema number")
    elif int(version) > int(SCHEMA_VERSION):
        # its logs may hold columns this code does not know or has never written: read nothing
        problems.append(f"{f}: written by a newer soarbench (log schema {version}; this one "
                        f"reads schemas up to {SCHEMA_VERSION}): read it with that version")
    for k in ("episodes_done", "episodes_total", "seed"):
        if _int(rec[k]) is None or rec[k] < 0:
            problems.append(f"{f}: {k}={rec[k]!r} is not a count")
    return not problems


def _check_checkpoint(path: Path, rec: dict[str, Any], deep: bool, problems: list[str]
                      ) -> tuple[int | None, dict[str, Any]]:
    """The checkpoint's episode count (None when there is none) and its progress.json ({} when
    unreadable), problems appended."""
    d = checkpoint_dir(path)
    if d is None:
        return None, {}
    progress = read_json(d / PROGRESS_FILE)
    if progress is None:
        problems.append(f"{d / PROGRESS_FILE}: unreadable")
        return None, {}
    if not checksum_ok(progress):
        problems.append(f"{d / PROGRESS_FILE}: garbled or edited (its content differs from its "
                        "checksum)")
    k = _int(progress.get("episodes_done"))
    if k is None:
        problems.append(f"{d / PROGRESS_FILE}: no episodes_done")
        return None, {}
    if progress.get("run_id") != rec["run_id"]:
        problems.append(f"{d / PROGRESS_FILE}: checkpoint of run {progress.get('run_id')}, "
                        f"not of this run {rec['run_id']} (copied in from another run?)")
    if "seed" in progress and progress["seed"] != rec["seed"]:
        problems.append(f"{d / PROGRESS_FILE}: checkpoint of seed {progress['seed']}, the run "
                        f"is seed {rec['seed']}")
    meta = read_json(d / META_FILE)
    kind = agent_kind(rec)
    if meta is None:
        problems.append(f"{d / META_FILE}: unreadable")
    elif "meta_sha256" in progress and sha256_of(d / META_FILE) != progress["meta_sha256"]:
        problems.append(f"{d / META_FILE}: not the file progress.json records (SHA-256)")
    elif kind and meta.get("kind") not in (None, kind):
        problems.append(f"{d / META_FILE}: checkpoint of agent kind {meta.get('kind')!r}, the "
                        f"run's agent is {kind!r}")
    npz = d / ARRAYS_FILE
    if not npz.is_file():
        problems.append(f"{npz}: missing")
    elif "arrays_bytes" in progress:
        size = npz.stat().st_size
        if size != progress["arrays_bytes"]:
            problems.append(f"{npz}: {size} bytes, progress.json records "
                            f"{progress['arrays_bytes']}")
        elif "arrays_crc32" in progress:  # the zip's own directory: cheap, finds a swap
            try:
                differs = zip_crcs(npz) != progress["arrays_crc32"]
            except Exception as exc:  # noqa: BLE001 -- a torn zip raises several types
                problems.append(f"{npz}: unreadable ({type(exc).__name__})")
            else:
                if differs:
                    problems.append(f"{npz}: its arrays' CRC-32s differ from those progress.json "
                                    "records")
                elif deep:
                    _read_npz(npz, problems)
        elif deep and sha256_of(npz) != progress.get("arrays_sha256"):
            problems.append(f"{npz}: its SHA-256 differs from the one progress.json records")
    elif deep:  # written before sizes were recorded: can it be read at all?
        _read_npz(npz, problems)
    problems += array_problems(d, progress, deep)
    return k, progress


def _read_npz(npz: Path, problems: list[str]) -> None:
    """Read every array of ``npz`` (the zip checks each one's CRC-32); a problem if it fails."""
    try:
        import numpy as np

        with np.load(npz, allow_pickle=False) as z:
            for name in z.files:
                z[name]
    except Exception as exc:  # noqa: BLE001 -- zip and npy raise several types
        problems.append(f"{npz}: unreadable ({type(exc).__name__})")


def _replaced(f: Path, where: str) -> str:
    return f"{f}: garbled or replaced (its SHA-256 differs from the one {where} records)"


def _sha_differs(f: Path, want: Any, where: str, problems: list[str]) -> bool:
    """Whether ``f``'s SHA-256 is not the recorded ``want`` (None: nothing recorded)."""
    if not isinstance(want, str) or sha256_of(f) == want:
        return False
    problems.append(_replaced(f, where))
    return True


def _checkpoint_table_differs(f: Path, progress: dict[str, Any], key: str, schema,
                              problems: list[str]) -> None:
    """A table the checkpoint marked done: its bytes as progress.json records them, or else
    (a resume under another pyarrow version rewrote it truncated, with other bytes) its rows
    as the checkpoint's ``<key>_rows_sha256`` records them; a problem appended if neither."""
    want = progress.get(f"{key}_sha256")
    if not isinstance(want, str) or sha256_of(f) == want:
        return
    rows = progress.get(f"{key}_rows_sha256")
    if isinstance(rows, str):
        try:
            if rows_sha256(read_parquet(f), schema) == rows:
                return
        except Exception:  # noqa: BLE001 -- unreadable: the bytes' verdict stands
            pass
    problems.append(_replaced(f, PROGRESS_FILE))


def _first_rows_differ(f: Path, first: Any, progress: dict[str, Any], key: str, schema,
                       problems: list[str]) -> None:
    """A table a kill left ahead of its checkpoint (rows written, checkpoint not): its first
    rows, ``first`` (a pa.Table), must be those the checkpoint's ``<key>_rows_sha256`` records,
    where it records them (the bytes' SHA-256 is of the shorter table and cannot tell)."""
    want = progress.get(f"{key}_rows_sha256")
    if isinstance(want, str) and rows_sha256(first, schema) != want:
        problems.append(f"{f}: garbled or replaced (the SHA-256 of its first {first.num_rows} "
                        f"rows differs from the one {PROGRESS_FILE} records)")


def _rows(f: Path, run_id: str, deep: bool, problems: list[str]) -> int | None:
    """Rows of a step file (its run_id column read, or deep: the whole file, page CRCs
    verified); None when unreadable or of another run, problems appended."""
    try:
        table = read_parquet(f) if deep else read_parquet(f, columns=["run_id"])
    except Exception as exc:  # noqa: BLE001 -- pyarrow raises several types for a torn file
        problems.append(f"{f}: unreadable Parquet ({type(exc).__name__})")
        return None
    if "run_id" not in table.column_names:  # a garbled footer can rename a column, still read
        problems.append(f"{f}: lacks column run_id")
        return None
    others = set(table.column("run_id").unique().to_pylist()) - {run_id}
    if others:
        problems.append(f"{f}: holds rows of another run ({', '.join(map(str, others))})")
        return None
    return table.num_rows


def _check_logs(path: Path, rec: dict[str, Any], done: int, progress: dict[str, Any], deep: bool,
                problems: list[str], hash_steps: bool = False) -> None:
    completed = rec["status"] == COMPLETED
    f = path / EPISODES_FILE
    if not f.exists():
        if done or completed:
            problems.append(f"{f}: missing ({done} episode(s) done)")
        return
    try:
        table = read_parquet(f)
        eps = table.to_pandas()
    except Exception as exc:  # noqa: BLE001
        problems.append(f"{f}: unreadable Parquet ({type(exc).__name__})")
        return
    # the table as of the checkpoint (a kill after its rewrite, before the checkpoint: one more)
    if completed:
        _sha_differs(f, rec.get("episodes_sha256"), RECORD, problems)
    elif len(eps) == done:
        _checkpoint_table_differs(f, progress, "episodes", EPISODE_SCHEMA, problems)
    elif len(eps) > done and done:  # its first rows must be the checkpoint's (the resume keeps
        _first_rows_differ(f, table.slice(0, done), progress, "episodes", EPISODE_SCHEMA,
                           problems)  # them, drops the rest)
    lacking = [c for c in EPISODE_COLUMNS if c not in eps.columns]
    if lacking:
        problems.append(f"{f}: lacks column(s) {', '.join(lacking)}")
        return
    if (eps["run_id"] != rec["run_id"]).any():
        problems.append(f"{f}: holds rows of another run ({sorted(set(eps['run_id']))})")
    episodes = [int(e) for e in eps["episode"]]
    twice = sorted({e for e in episodes if episodes.count(e) > 1})
    if twice:
        problems.append(f"{f}: episode(s) {twice} logged twice")
    expected = list(range(1, done + 1))
    # an unfinished run may hold episodes past its checkpoint, written before a kill (dropped at
    # resume): one for an agent checkpointed after every episode, any number for a deep-RL run
    # (a step budget, checkpointed every agent.sb3.checkpoint_every steps)
    beyond = episodes[len(expected):]
    kind = agent_kind(rec)
    extra_ok = len(beyond) <= (len(episodes) if kind in SB3_KINDS else 1)
    ok = episodes == expected or (
        not completed and episodes[:len(expected)] == expected and extra_ok
        and beyond == list(range(done + 1, done + 1 + len(beyond))))
    if not twice and not ok:
        problems.append(f"{f}: holds episodes {_span(episodes)}, the run has done {done}")
        return
    steps_of = dict(zip(eps["episode"].astype(int), eps["steps"].astype(int), strict=True))
    if completed:
        s = path / STEPS_FILE
        if not s.exists():
            problems.append(f"{s}: missing")
            return
        rows = _rows(s, rec["run_id"], deep, problems)
        want = sum(steps_of[e] for e in expected if e in steps_of)
        if rows is not None and rows != want:
            problems.append(f"{s}: {rows} rows, the episode table's steps add up to {want}")
        elif rows is not None and (deep or hash_steps):
            _sha_differs(s, rec.get("steps_sha256"), RECORD, problems)
        return
    for e in expected:
        s = path / STEPS_DIR / f"episode_{e:04d}.parquet"
        if not s.exists():
            problems.append(f"{s}: missing (episode {e} is done)")
            continue
        rows = _rows(s, rec["run_id"], deep, problems)
        if rows is not None and rows != steps_of.get(e):
            problems.append(f"{s}: {rows} rows, episode {e} has {steps_of.get(e)} steps")
        elif rows is not None:
            _sha_differs(s, (progress.get("steps_sha256") or {}).get(str(e)), PROGRESS_FILE,
                         problems)


def _check_step_names(path: Path, problems: list[str]) -> None:
    """Every file of an unfinished run's ``steps/`` that the store reads as a step file
    (``episode_*.parquet``) is named as it names them (``episode_0007.parquet``): a copy made
    beside one (``episode_0001 (copy).parquet``) is not read as an episode, nor crashes the
    resume half-way."""
    for f in sorted((path / STEPS_DIR).glob("episode_*.parquet")):
        m = re.fullmatch(r"episode_(\d+)\.parquet", f.name)
        if m is None or f.name != f"episode_{int(m[1]):04d}.parquet":
            problems.append(f"{f}: not a step file this run wrote (episode_NNNN.parquet); "
                            f"move it out of {path / STEPS_DIR}")


def _span(episodes: list[int]) -> str:
    if not episodes:
        return "none"
    return f"{episodes[0]}..{episodes[-1]} ({len(episodes)} rows)"


def check_run(path: str | Path, deep: bool = False, now: float | None = None,
              resume: bool = False, logs: bool = False) -> RunState:
    """Check the run folder ``path`` (see the module docstring); never writes.

    ``resume=True`` (``train``'s plan, before anything launches) also reads an unfinished run's
    checkpoint arrays whole, as ``deep`` does: the one a resume is about to build on, so a
    garbled array is refused in the plan, not found by the job after launch.

    ``logs=True`` (``soarbench report``, which reads the logs of every COMPLETED run) also
    checks a COMPLETED run's ``steps.parquet`` against its recorded SHA-256, as ``deep`` does,
    without reading the checkpoint's arrays: a step log torn on disk is not counted.
    """
    path = Path(path)
    rec = read_json(path / RECORD)
    state = RunState(path, rec, leftovers=leftover_files(path, rec))
    if not (path / RECORD).exists():
        found = [n for n in RUN_LOGS if (path / n).exists()]
        if found:  # a fresh folder (Hydra's .hydra/ only) is a new run; logs without one are not
            state.problems.append(f"{path / RECORD}: missing, but the folder holds "
                                  f"{', '.join(found)}")
        state.config_hash = _hash_from_hydra(path) if found else None
        return state
    state.config_hash = (rec or {}).get("config_hash") or _hash_from_hydra(path)
    if (rec is not None and is_alive(rec, now)) or locked_elsewhere(path, now):
        state.alive, state.leftovers = True, []
        state.episodes_done = _int((rec or {}).get("episodes_done")) or 0
        return state
    if not _check_record(path, rec, state.problems) or rec is None:
        return state
    k, progress = _check_checkpoint(path, rec, deep or (resume and rec["status"] != COMPLETED),
                                    state.problems)
    recorded = rec["episodes_done"]
    if rec["status"] == COMPLETED:
        if recorded != rec["episodes_total"]:
            state.problems.append(f"{path / RECORD}: COMPLETED with {recorded} of "
                                  f"{rec['episodes_total']} episodes")
        if k is not None and k != recorded:
            state.problems.append(f"{path / CHECKPOINT / PROGRESS_FILE}: checkpoint after "
                                  f"episode {k}, the run completed {recorded}")
        done = recorded
    else:
        if k is None and recorded and not any("progress.json" in p for p in state.problems):
            state.problems.append(f"{path / CHECKPOINT}: missing, the record says {recorded} "
                                  "episode(s) done")
        # the record counts a checkpoint after its commit, so a kill in between (or between
        # the swap's two renames) leaves it one checkpoint behind: one episode for an agent
        # checkpointed after every episode, any number for a deep-RL run (checkpointed every
        # agent.sb3.checkpoint_every steps)
        behind = k - recorded if k is not None else 0
        if k is not None and not 0 <= behind <= (k if agent_kind(rec) in SB3_KINDS else 1):
            state.problems.append(f"{checkpoint_dir(path) or path / CHECKPOINT}/{PROGRESS_FILE}: "
                                  f"checkpoint after episode {k}, the record says {recorded}")
        done = k or 0
        if k is not None and agent_kind(rec) in SB3_KINDS:  # it resumes at this step
            state.steps_done = _int(progress.get("steps_done"))
            if state.steps_done is None or state.steps_done < 0:
                state.problems.append(f"{checkpoint_dir(path)}/{PROGRESS_FILE}: no steps_done (a "
                                      "deep-RL checkpoint records the step it resumes at)")
    state.episodes_done = done
    if deep:  # the record's identity is its config's (load_runs reads the config from it)
        _check_identity(path, rec, state.problems)
    if deep:  # load_config reads .hydra/config.yaml: it must be this run's
        h = _hash_from_hydra(path)
        if h is not None and h != rec["config_hash"]:
            state.problems.append(
                f"{path / '.hydra' / 'config.yaml'}: the config of run {h[:RUN_ID_DIGITS]}, not "
                f"of this run {rec['run_id']} (its record's config is the run's)")
    _check_logs(path, rec, done, progress, deep, state.problems, hash_steps=logs)
    if rec["status"] != COMPLETED:  # the step files a resume truncates and compacts
        _check_step_names(path, state.problems)
    _check_evals(path, rec, progress, state.problems)
    return state


def _check_identity(path: Path, rec: dict[str, Any], problems: list[str]) -> None:
    """The record's ``config_hash`` must be the hash of its ``config`` and its ``run_id`` that
    hash's first digits (a record rewritten inconsistently, its checksum redone, is found)."""
    f = path / RECORD
    h = rec["config_hash"]
    if isinstance(h, str) and isinstance(rec["run_id"], str) and (
            rec["run_id"] != h[:RUN_ID_DIGITS]):
        problems.append(f"{f}: run_id {rec['run_id']} is not its config_hash's {h[:RUN_ID_DIGITS]}")
    cfg = rec.get("config")
    if not isinstance(cfg, dict) or not isinstance(h, str):
        return
    try:
        from soarbench.config import as_run_config
        from soarbench.store.identity import config_hash

        own = config_hash(as_run_config(cfg))
    except Exception as exc:  # noqa: BLE001 -- an edited config may fail anywhere in the schema
        problems.append(f"{f}: config is not a run config ({type(exc).__name__})")
        return
    if own != h:
        problems.append(f"{f}: config_hash {h[:RUN_ID_DIGITS]}... is not the hash of its config "
                        f"({own[:RUN_ID_DIGITS]}...)")


def _check_evals(path: Path, rec: dict[str, Any], progress: dict[str, Any],
                 problems: list[str]) -> None:
    """A deep-RL run's evaluation table: readable, of this run only, and the bytes its SHA-256
    records (run.json's once COMPLETED, else the checkpoint's when the table is the one the
    checkpoint marked done; a kill after its rewrite, before the checkpoint, leaves it ahead:
    then the rows of the steps the checkpoint covers, as it records them)."""
    f = path / EVALS_FILE
    completed = rec["status"] == COMPLETED
    want = rec.get("evals_sha256") if completed else progress.get("evals_sha256")
    if not f.exists():
        if isinstance(want, str):
            problems.append(f"{f}: missing ({RECORD if completed else PROGRESS_FILE} records it)")
        return
    if _rows(f, rec["run_id"], False, problems) is None:
        return
    if completed:
        _sha_differs(f, want, RECORD, problems)
        return
    try:
        table = read_parquet(f)
        steps = table.column("steps").to_pylist()
        final = table.column("final").to_pylist()
    except Exception as exc:  # noqa: BLE001 -- pyarrow raises several types for a torn file
        problems.append(f"{f}: unreadable Parquet ({type(exc).__name__})")
        return
    done = int(progress.get("steps_done") or 0)
    if max(steps, default=0) <= done:
        _checkpoint_table_differs(f, progress, "evals", EVAL_SCHEMA, problems)
        return
    # ahead of its checkpoint: the rows the checkpoint marked done (those a resume keeps,
    # store.RunStore.truncate_evals) must be the ones it recorded
    kept = [s <= done and not e for s, e in zip(steps, final, strict=True)]
    _first_rows_differ(f, table.filter(kept), progress, "evals", EVAL_SCHEMA, problems)


def unwritable(run_dir: str | Path) -> Path | None:
    """The first of the run folder and the files a resume or recompute rewrites, replaces or
    removes that this process may not write (``os.access``: read-only, or immutable, which root
    is refused too), or None: the record, the tables, the compacted step log, the step files'
    folder and the checkpoint folders with their files (the spare's are written over in place).
    ``train`` refuses such a run in its plan instead of failing half-way. (Hydra's .hydra/ and
    the job's log are Hydra's, written in the job's own folder.)"""
    root = Path(run_dir)
    todo = [root] + [root / n for n in (RECORD, *RUN_LOGS)]
    for name in (CHECKPOINT, CHECKPOINT_SPARE):  # their files are written over in place
        if (root / name).is_dir():
            todo += [root / name, *sorted((root / name).iterdir())]
    return next((p for p in todo if p.exists() and not os.access(p, os.W_OK)), None)


def check_runs(runs_dir: str | Path, deep: bool = False, logs: bool = False) -> list[RunState]:
    """:func:`check_run` of every run folder under ``runs_dir`` (readable record or not)."""
    now = time.time()
    return [check_run(d, deep, now, logs=logs) for d in iter_run_dirs(runs_dir)]


def damaged_runs(runs_dir: str | Path, logs: bool = False) -> dict[str, str]:
    """{run folder: what is wrong} of the damaged runs a reader of COMPLETED runs would
    otherwise miscount: COMPLETED runs with a damaged file, and runs whose record is too damaged
    to tell their status (an unfinished run is left out whole by such readers anyway).
    ``logs``: a COMPLETED run's step log checked by its SHA-256 too (the report reads it).
    A record is too damaged to tell when it is unreadable, lacks or has an unknown status, or
    differs from its own checksum (its status may be the edit: a COMPLETED run that such a
    reader would leave out without a word)."""
    def named(rec: dict[str, Any] | None) -> bool:
        return (rec is None or rec.get("status") not in STATUSES or not checksum_ok(rec)
                or rec.get("status") == COMPLETED)

    return {str(s.path): s.reason() for s in check_runs(runs_dir, logs=logs)
            if s.broken and named(s.record)}


def remove_leftovers(state: RunState) -> list[Path]:
    """Delete the leftover temporary files of a run that is not alive; the paths removed."""
    if state.alive:
        return []
    # steps/ of a damaged COMPLETED run may be the only whole copy of its step log
    gone = [p for p in state.leftovers if not (state.broken and p.name == STEPS_DIR)]
    for p in gone:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return gone


def clean_leftovers(path: str | Path) -> list[Path]:
    """``soarbench verify --clean`` of one run folder: its leftovers judged afresh under the
    run's lock and removed (a train that started since verify's check holds the lock, or takes
    it after: the two never interleave); the paths removed, none when the lock is held."""
    lock = RunLock(path, brief=True)  # a train waits for it rather than skip the run
    try:
        if not lock.acquire():
            return []
    except OSError:  # a folder this process cannot write: nothing can be removed either
        return []
    try:
        return remove_leftovers(check_run(path))
    finally:
        lock.release()


def locate_runs(runs_dir: str | Path, only: str | None = None) -> dict[str, Path]:
    """config_hash -> run folder under ``runs_dir``, from the record or, when that is
    unreadable, from .hydra/config.yaml (a damaged run is still found by its hash). ``only``:
    that config hash alone (a job looking up its own run: the copies of the other runs are
    not checked)."""
    found: dict[str, list[tuple[Path, dict[str, Any] | None]]] = {}
    for d in iter_run_dirs(runs_dir):
        rec = read_json(d / RECORD)
        h = (rec or {}).get("config_hash") or _hash_from_hydra(d)
        if isinstance(h, str) and (only is None or h == only):
            found.setdefault(h, []).append((d, rec))
    return {h: copies[0][0] if len(copies) == 1 else _best_copy(copies)
            for h, copies in found.items()}


def copy_rank(record: Any, path: str | Path, broken: bool = False, alive: bool = False) -> tuple:
    """Sort key of the copies of one run (one run id in several folders, databases merged),
    the preferred first: a whole one before a damaged one, COMPLETED before any other, one whose
    job runs before a dead one, the most episodes done, then the path. ``record``: run.json as
    a dict or a load_runs row (anything with ``get``). train (``locate_runs``) and the readers
    (``queries.chosen_copies``, which pass ``alive=False``: no liveness check) share it."""
    rec = record if record is not None else {}
    try:
        done = int(rec.get("episodes_done") or 0)
    except (TypeError, ValueError):  # NaN in a load_runs row without the field
        done = 0
    return (bool(broken), rec.get("status") != COMPLETED, not alive, -done, str(path))


def _best_copy(copies: list[tuple[Path, dict[str, Any] | None]]) -> Path:
    """The folder to plan from when one run is in several (``copy_rank``, the quick check
    deciding damage and liveness), so train skips a run that is COMPLETED somewhere instead of
    resuming or refusing another copy of it."""
    now = time.time()

    def key(copy):
        d, rec = copy
        state = check_run(d, now=now)
        return copy_rank(rec, d, broken=state.broken, alive=state.alive)

    return min(copies, key=key)[0]
