"""One writer per run: an exclusive lock file in the run folder.

``run.lock`` is created with ``O_CREAT | O_EXCL`` (exactly one process succeeds) and holds the
holder's host, pid, scheduler job id and heartbeat, refreshed with the record's. A lock whose
holder is dead by the liveness rules (heartbeat older than ``STALE_S``, process gone on this host,
an earlier attempt of this SLURM job) is taken over; the takeover itself holds an exclusive
``flock`` on a second file, ``.run.lock.takeover``, so two processes finding one stale lock cannot
both take it, and a takeover killed half-way blocks none after it (the kernel drops its flock; the
empty file stays, part of the lock like run.lock). A process that finds a live lock leaves the
run alone ("running elsewhere"), unless the lock is marked brief (``RunLock(path, brief=True)``:
held for a moment's maintenance, such as ``verify --clean``'s removal of leftovers) and the
process asked to wait for such holders (``acquire(wait_brief_s=...)``: a train does, so a verify
run beside it never makes it skip a run). A holder that was only paused (SIGSTOP, a frozen
node) and wakes after its lock was taken over finds out at its next write: the run's store calls
``ensure_held`` before each one, and it stops with :class:`LockLost` instead of overwriting the
new holder's files (one write already under way at the pause can still land: the check narrows
the window to it, it does not fence the file system).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
import uuid
from pathlib import Path
from typing import Any

from soarbench.store.atomic import atomic_write_json, read_json
from soarbench.store.liveness import STALE_S, holder_alive, scheduler_job_id
from soarbench.store.schemas import LOCK_FILE

_HELD: set[str] = set()  # tokens of the locks this process holds


class LockLost(RuntimeError):
    """This process's lock on a run was taken over while it ran: its heartbeat went stale (the
    process was paused, or cut off from the file system) and another process took the run. The
    store checks before every write (``RunLock.ensure_held``), so from then on it writes nothing."""


def lock_alive(holder: dict[str, Any], now: float | None = None) -> bool:
    """Whether the lock ``holder`` (its JSON) belongs to a live process."""
    if holder.get("host") == socket.gethostname() and holder.get("pid") == os.getpid():
        return holder.get("token") in _HELD  # this process: alive while it holds it
    return holder_alive(holder, now)


def locked_elsewhere(run_dir: str | Path, now: float | None = None) -> bool:
    """Whether another live process holds the lock of ``run_dir``."""
    holder = read_json(Path(run_dir) / LOCK_FILE)
    return holder is not None and holder.get("token") not in _HELD and lock_alive(holder, now)


class RunLock:
    """``acquire()`` -> bool; ``refresh()`` with the heartbeat; ``release()`` (or ``with``)."""

    def __init__(self, run_dir: str | Path, brief: bool = False):
        self.file = Path(run_dir) / LOCK_FILE
        self.token = uuid.uuid4().hex
        self.held = False
        self.brief = brief  # held for a moment's maintenance, not for a run (module docstring)

    def _content(self) -> dict[str, Any]:
        return {"host": socket.gethostname(), "pid": os.getpid(), "token": self.token,
                "scheduler_job_id": scheduler_job_id(), "heartbeat_unix": time.time(),
                "brief": self.brief}

    def holder(self) -> dict[str, Any] | None:
        return read_json(self.file)

    def acquire(self, wait_brief_s: float = 0.0) -> bool:
        """Take the lock; False when a live process holds it (after waiting up to
        ``wait_brief_s`` while the live holder is a brief one)."""
        deadline = time.monotonic() + wait_brief_s
        while not self._acquire():
            holder = self.holder()  # None: released (or being written) since: try again
            if (holder is not None and not holder.get("brief")) or time.monotonic() >= deadline:
                return False
            time.sleep(0.05)
        return True

    def _acquire(self) -> bool:
        try:
            fd = os.open(self.file, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return self._take_over()
        with os.fdopen(fd, "w") as f:
            json.dump(self._content(), f)
            f.flush()
            os.fsync(f.fileno())
        self._mark_held()
        return True

    def _mark_held(self) -> None:
        self.held = True
        _HELD.add(self.token)

    def _take_over(self) -> bool:
        seen = self.holder()
        if seen is None:
            # being written by its creator this instant, or torn: judge it by its age
            try:
                if time.time() - self.file.stat().st_mtime < STALE_S:
                    return False
            except FileNotFoundError:
                return self._acquire()
        elif lock_alive(seen):
            return False
        guard = self.file.with_name(f".{LOCK_FILE}.takeover")
        fd = os.open(guard, os.O_CREAT | os.O_WRONLY, 0o644)
        try:
            # an flock, not a file's existence: the kernel drops it when its holder dies, so a
            # takeover killed half-way leaves nothing that blocks the next one (the file stays)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False  # another process is taking it over this instant
            if self.holder() != seen:  # someone else took it meanwhile
                return False
            atomic_write_json(self.file, self._content())
            self._mark_held()
            return True
        finally:
            os.close(fd)  # releases the flock

    def ensure_held(self) -> None:
        """Raise :class:`LockLost` unless the lock file still names this lock (a write guard:
        ``RunStore(path, guard=lock.ensure_held)``)."""
        if self.held and self._token_on_disk() in (self.token, None):
            return
        self.held = False
        _HELD.discard(self.token)
        raise LockLost(f"{self.file.parent}: another process took this run over after this "
                       "one's heartbeat went stale (paused or cut off); this one stops and "
                       "writes nothing more")

    def _token_on_disk(self) -> str | None:
        """The token the lock file names: "" when it is gone (released by a new holder that
        finished), None when it exists but cannot be read now (a transient error: trusted, as
        the heartbeat trusts one), after a few short retries."""
        for _ in range(3):
            try:
                return str(json.loads(self.file.read_text()).get("token", ""))
            except FileNotFoundError:
                return ""
            except (OSError, ValueError, AttributeError):
                time.sleep(0.05)
        return None

    def refresh(self) -> None:
        """Renew the heartbeat (only while this lock is still ours)."""
        if self.held and (self.holder() or {}).get("token") == self.token:
            atomic_write_json(self.file, self._content())

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        _HELD.discard(self.token)
        if (self.holder() or {}).get("token") == self.token:
            self.file.unlink(missing_ok=True)

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()
