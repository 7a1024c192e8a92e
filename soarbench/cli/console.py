"""What the commands print (rich tables of jobs and run states), and the checks of the paths they
write."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import typer

from soarbench.cli.app import UsageError
from soarbench.cli.jobs import INT_RE, Job


def _console():
    from rich.console import Console

    # Not a terminal (a pipe, a log file, a test): wide enough that nothing is cut.
    return Console(highlight=False, width=None if sys.stdout.isatty() else 200)


def _fmt_wall(s: Any) -> str:
    try:
        s = float(s)
    except (TypeError, ValueError):
        return "-"
    if s != s:  # NaN
        return "-"
    m, sec = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else f"{m}m{sec:02d}s" if m else f"{s:.1f}s"


def job_states(jobs: list[Job], runs_dir: Path, sweep_dir: Path,
               resume: bool | list[bool] = False) -> list:
    """The checked state of each job's existing run (None: no run yet).

    A run is found by its config hash anywhere under runs_dir (its record's, or for an unreadable
    record its .hydra config's), else in the job's own Hydra folder ``sweep_dir/<num>``.
    ``resume``: read the arrays of the checkpoints a resume would build on (the plan, before
    launch: ``store.check_run(resume=True)``), for every job or per job (a forced job does not
    resume); the summary after the runs does not.
    """
    from soarbench import store as st

    where = st.locate_runs(runs_dir)
    out = []
    per_job = resume if isinstance(resume, list) else [resume] * len(jobs)
    for j, reads in zip(jobs, per_job, strict=True):
        path = where.get(j.config_hash)
        own = sweep_dir / str(j.num)
        if path is None and (own / st.RECORD).exists():
            state = st.check_run(own, resume=reads)
            if state.config_hash in (None, j.config_hash):
                state.config_hash = j.config_hash
                found: st.RunState | None = state
                out.append(found)
                continue
        out.append(st.check_run(path, resume=reads) if path is not None else None)
    return out


def print_jobs(jobs: list[Job], plans: list, sweep_dir: str) -> None:
    from rich.table import Table

    common = [o for o in jobs[0].overrides if all(o in j.overrides for j in jobs)]
    title = f"{len(jobs)} job(s) -> {sweep_dir}" + (f"\ncommon: {' '.join(common)}" if common
                                                    else "")
    t = Table(title=title, title_justify="left")
    for col in ("job", "run_id", "agent", "seed", "sweep values", "state"):
        t.add_column(col, overflow="fold")
    for j, p in zip(jobs, plans, strict=True):
        own = [o for o in j.overrides if o not in common]
        t.add_row(str(j.num), j.run_id, j.cfg.agent.name, str(j.cfg.seed), " ".join(own), str(p))
    _console().print(t)


def _state_text(state) -> str:
    """Status shown for a checked run: BROKEN, RUNNING (dead), or the record's."""
    from soarbench import store as st

    if state.broken:
        return st.BROKEN
    status = str((state.record or {}).get("status"))
    return "RUNNING (dead)" if state.dead_running else status


def episodes_text(rec: dict) -> str:
    """The runs table's progress cell: episodes done of the total; for a deep-RL run (a step
    budget, whose record counts its episodes done as the total too) the steps done of its budget,
    so a killed one never reads as whole ("15/15")."""
    done = rec.get("episodes_done", "?")
    if rec.get("steps_total") is not None:
        return f"{done} ({rec.get('steps_done', '?')}/{rec['steps_total']} steps)"
    return f"{done}/{rec.get('episodes_total', '?')}"


def print_states(states: list, title: str) -> None:
    """The runs table; below it one line per damaged run with the reason."""
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for col in ("run_id", "agent", "seed", "status", "episodes", "wall time", "path"):
        t.add_column(col, overflow="fold")
    cwd = Path.cwd()
    for s in states:
        rec = s.record or {}
        path = s.path
        try:
            path = path.resolve().relative_to(cwd)
        except ValueError:
            pass
        t.add_row(str(s.run_id or "?"), str(rec.get("agent", "?")), str(rec.get("seed", "?")),
                  _state_text(s), episodes_text(rec), _fmt_wall(rec.get("wall_s")), str(path))
    _console().print(t)
    for s in states:
        if s.broken:
            typer.echo(f"BROKEN {s.run_id or '?'}: {s.reason()}")
    folders: dict[str, list[str]] = {}
    for s in states:
        if s.run_id:
            folders.setdefault(s.run_id, []).append(str(s.path))
    for run_id, paths in sorted(folders.items()):
        if len(paths) > 1:
            typer.echo(f"COPIES {run_id}: in {len(paths)} folders ({', '.join(paths)}); read "
                       "once (soarbench verify compares them)")


def check_writable(path: Path, what: str) -> None:
    """Bad input when ``path`` (a folder, made if missing) cannot be written: probe the nearest
    existing folder with a temporary file (as root, permission bits alone do not tell)."""
    import tempfile

    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                where = "is a file" if p == path else f"lies under the file {p}"
                raise UsageError(f"{what}={path}: {where}; it must be a folder (made if missing)")
            try:
                with tempfile.TemporaryFile(dir=p):
                    pass
            except OSError as exc:
                raise UsageError(f"{what}={path}: {p} is not writable ({exc.strerror}); give "
                                 "a folder you can write") from None
            return


def check_out_file(out: Path | None, beside: str | None = None) -> None:
    """Bad input (UsageError) when ``out`` cannot be written as a file: checked before any
    work, so a long search or table is never lost to a bad path at the end. A device or a pipe
    (``/dev/stdout``) is taken, unless the command also writes a file ``beside`` it (a
    suffix): that one would be made in the device's folder."""
    if out is None:
        return
    if out.is_dir():
        raise UsageError(f"--out {out}: is a folder; give a file name")
    if out.exists() and not out.is_file():  # a device or a pipe (/dev/stdout): written into
        if beside is not None:
            raise UsageError(f"--out {out}: is not a regular file, and the {beside} file goes "
                             "beside it; give a file name")
        if not os.access(out, os.W_OK):
            raise UsageError(f"--out {out}: is not writable; give a file you can write")
        return
    under = next((p for p in out.parents if p.exists()), None)
    if under is not None and not under.is_dir():
        raise UsageError(f"--out {out}: lies under the file {under}; give a file in a folder")
    check_writable(out.parent, "--out's folder")


def check_hydra_overrides(hydra_ov: list[str], runs_dir: Path) -> Path | None:
    """The user's hydra.sweep.dir (None if not given), refused outside runs_dir; a bad
    hydra.launcher.n_jobs refused."""
    sweep_dir = None
    for o in hydra_ov:
        key, _, value = o.partition("=")
        key = key.lstrip("+~")
        if key == "hydra.launcher.n_jobs":
            if not INT_RE.match(value.strip()) or int(value) == 0:
                raise UsageError(f"{o}: n_jobs takes a non-zero integer (-1: one job per core, "
                                 "n > 0: at most n at once)")
        if key == "hydra.sweep.subdir":
            raise UsageError(f"{o}: a job's folder is <sweep dir>/<job number>, which the run "
                             "database relies on; leave hydra.sweep.subdir out (hydra.sweep.dir "
                             "may be set, inside runs_dir)")
        if key == "hydra.sweep.dir":
            sweep_dir = Path(value).resolve()
            if runs_dir != sweep_dir and runs_dir not in sweep_dir.parents:
                raise UsageError(f"{o}: outside runs_dir={runs_dir}; the sweep folder must lie "
                                 "inside the run database (or leave hydra.sweep.dir out)")
            from soarbench import store as st

            inner = sweep_dir.relative_to(runs_dir).parts
            hidden = [p for p in inner if p in (st.STEPS_DIR, st.CHECKPOINT, ".hydra",
                                                ".submitit") or p.startswith(".")]
            if hidden:
                raise UsageError(f"{o}: a folder named {hidden[0]!r} holds a run's own files, "
                                 "and the database does not look inside it; name the sweep "
                                 "folder otherwise")
    return sweep_dir
