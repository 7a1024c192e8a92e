"""Is the job that wrote a RUNNING record still running? Heartbeats and the liveness rules.

A running job refreshes its heartbeat every ``HEARTBEAT_S`` seconds. Its record is dead when the
heartbeat is older than ``STALE_S``, or when, on this host, its process no longer exists, or when
it was written by an earlier attempt of this very scheduler job (a SLURM requeue).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HEARTBEAT_S = 5.0  # how often a running job refreshes its heartbeat
STALE_S = 60.0  # a heartbeat older than this counts as dead


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host exists (this process itself counts as not alive:
    it is starting the run, so a recorded attempt under its pid has ended)."""
    return pid != os.getpid() and pid_exists(pid)


def pid_exists(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host (signal 0; another user's counts). A zombie
    (exited, not yet reaped by its parent: a job killed under ``timeout`` stays one for a
    moment) has ended: its state in ``/proc/<pid>/stat`` is Z (or X)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return _proc_state(pid) not in ("Z", "X")


def _proc_state(pid: int) -> str | None:
    """The one-letter state of ``pid`` from /proc (None where there is no /proc, e.g. macOS)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes().decode(errors="replace")
    except OSError:
        return None
    # "pid (comm) S ...": comm may hold spaces and parentheses, so split after the last ')'
    rest = stat.rpartition(")")[2].split()
    return rest[0] if rest else None


def scheduler_job_id() -> str | None:
    """The cluster scheduler's id of this job (SLURM), stable when the job is requeued."""
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID"):
        return f"{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '')}"
    return env.get("SLURM_JOB_ID")


def holder_alive(holder: dict[str, Any], now: float | None = None) -> bool:
    """The liveness rules applied to ``host``, ``pid``, ``heartbeat_unix`` and
    ``scheduler_job_id`` of a record or lock."""
    sched = scheduler_job_id()
    if sched is not None and holder.get("scheduler_job_id") == sched:
        return False
    now = time.time() if now is None else now
    try:
        beat = float(holder.get("heartbeat_unix", 0.0))
    except (TypeError, ValueError):
        return False
    if now - beat > STALE_S:
        return False
    if holder.get("host") == socket.gethostname() and holder.get("pid") is not None:
        try:
            pid = int(holder["pid"])
        except (TypeError, ValueError):  # an edited record: no process of its
            return False
        return pid_alive(pid)
    return True


def ended_on_this_host(holder: dict[str, Any]) -> bool:
    """Whether the job of a record or lock ran on this host and its process is gone: certain,
    unlike ``holder_alive``'s rules (a stale heartbeat, a record of this very SLURM job), which
    may count a job that still runs as dead."""
    pid = holder.get("pid")
    return (holder.get("host") == socket.gethostname() and isinstance(pid, int)
            and not isinstance(pid, bool) and not pid_exists(pid))


def is_alive(record: dict[str, Any], now: float | None = None) -> bool:
    """True when a RUNNING record's job still runs (see the module docstring)."""
    return record.get("status") == "RUNNING" and holder_alive(record, now)


class Heartbeat:
    """A daemon thread calling ``beat()`` every ``interval_s`` seconds."""

    def __init__(self, beat: Any, interval_s: float = HEARTBEAT_S):
        # a RunStore (its .heartbeat) or any callable
        self.beat: Callable[[], None] = beat.heartbeat if hasattr(beat, "heartbeat") else beat
        self.interval_s = interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soarbench-heartbeat",
                                        daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.beat()
            except OSError:
                pass  # a transient filesystem error must not kill the run

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
