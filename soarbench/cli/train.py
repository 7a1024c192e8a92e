"""``soarbench train``: expand and check the jobs, launch them through Hydra, sum up."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from soarbench.cli.app import UsageError, app, fail
from soarbench.cli.console import (
    check_hydra_overrides,
    check_writable,
    job_states,
    print_jobs,
    print_states,
)
from soarbench.cli.jobs import Job, expand_jobs, expand_ranges, sweep_name

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _launch(argv: list[str]) -> int:
    """Run the Hydra app with ``argv`` as its command line; its exit code."""
    from soarbench.runner import EXIT_SIGTERM, hydra_main
    from soarbench.signals import Interrupted, sigterm_as_exception

    old = sys.argv
    sys.argv = ["soarbench", *argv]
    try:
        # SIGTERM to this process (or its whole group) stops the launcher, whose workers get it
        # too, and comes back here so the summary is printed
        with sigterm_as_exception():  # also raises one a finaliser dropped meanwhile
            hydra_main()
        return 0
    except Interrupted:
        return EXIT_SIGTERM
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = old

_PASSTHROUGH_FLAGS = ("--cfg", "-c", "--info", "-i", "--resolve", "--package", "-p")


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
             options_metavar="[OPTIONS] [OVERRIDES]...")
def train(
    ctx: typer.Context,
    force: Annotated[bool, typer.Option("--force", help="Recompute COMPLETED runs too.")] = False,
    force_run: Annotated[list[str] | None, typer.Option(
        "--force-run", metavar="RUN_ID",
        help="Recompute this run alone, damaged or not (repeatable).")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print the job list, stop.")] = False,
    multirun: Annotated[bool, typer.Option(
        "-m", "--multirun", help="Accepted for Hydra habits; every launch is a sweep.")] = False,
) -> None:
    """Train agents; OVERRIDES are Hydra's (soarbench train [OVERRIDES]).

    key=value sets a value; key=a,b,c sweeps it; key=a..b sweeps the integers a to b
    (seed=0..9). Example: soarbench train agent=egp_full,random seed=0..9 experiment=quick.
    COMPLETED runs are skipped, the others resume from their last checkpoint (a GP agent's
    last finished episode, a deep-RL run's last checkpoint step); a damaged
    run stops the command before anything starts (--force-run RUN_ID recomputes it).
    """
    from soarbench import store as st
    from soarbench.runner import EXIT_SIGTERM

    args = list(ctx.args)
    if any(a.split("=")[0] in _PASSTHROUGH_FLAGS for a in args):
        raise typer.Exit(_launch(args))  # Hydra's own inspection flags (--cfg job, --info)
    for a in args:
        if a.startswith("-"):
            fail(f"no such option {a}; train's options are --force, --force-run RUN_ID, "
                  "--dry-run and -m, and Hydra's --cfg, --info, --resolve, --package; the rest "
                  "are overrides key=value")
        if not a.strip():
            fail("an empty argument; give overrides as key=value")
    try:
        overrides = expand_ranges(args)
        jobs, hydra_ov, task_ov = expand_jobs(overrides)
        runs_dir = Path(jobs[0].cfg.runs_dir).resolve()
        check_writable(runs_dir, "runs_dir")
        sweep_dir = check_hydra_overrides(hydra_ov, runs_dir) or runs_dir / sweep_name(jobs)
        by_id = {j.run_id: j for j in jobs}
        unknown = sorted(set(force_run or ()) - set(by_id))
        if unknown:
            raise UsageError(f"--force-run {', '.join(unknown)}: not a run of this command "
                             f"(its run ids: {', '.join(sorted(by_id)[:10])}"
                             + (", ..." if len(by_id) > 10 else "") + ")")
        _refuse_forcing_copies(force_run or (), runs_dir)
        _refuse_foreign_job_folders(jobs, sweep_dir)
    except UsageError as exc:
        fail(str(exc))
    user_keys = {o.split("=")[0].lstrip("+~") for o in overrides}
    extra = [f"runs_dir={runs_dir}"]
    if "hydra.sweep.dir" not in user_keys:
        extra.append(f"hydra.sweep.dir={sweep_dir}")
    launcher_set = any(k == "hydra/launcher" or k.startswith("hydra.launcher.") for k in user_keys)
    if not launcher_set and len(jobs) == 1:
        extra.append("hydra/launcher=basic")  # one job: in this process, with a progress bar
    if force:
        extra.append("force=true")
    # the runtime key force=true (an override, even a swept one) is --force for its jobs: the
    # runner plans with the job's own config, so the printed plan must too
    forced = [force or bool(j.cfg.force) for j in jobs]
    states = job_states(jobs, runs_dir, sweep_dir, resume=[not f for f in forced])
    plans = [st.plan_run(s, f, force_run=j.run_id in (force_run or ()))
             for j, s, f in zip(jobs, states, forced, strict=True)]
    refused = [p.reason for p in plans if p.action is st.Action.REFUSE]
    for s, p in zip(states, plans, strict=True):  # a run to compute in a folder it cannot write
        if p.computes and s is not None and (f := st.unwritable(s.path)) is not None:
            refused.append(f"{f}: not writable (read-only or immutable), and {s.run_id}'s "
                           f"{p} writes there: make it writable (chmod u+w, chattr -i), or "
                           "move the run away")
    if refused:  # one line per damaged run; nothing launched, nothing changed
        for reason in refused:
            typer.echo(f"error: {reason}", err=True)
        raise typer.Exit(2)
    print_jobs(jobs, plans, str(sweep_dir))
    if dry_run:
        raise typer.Exit(0)
    if all(p.action is st.Action.SKIP for p in plans):
        typer.echo("every run is COMPLETED already: nothing to do (--force recomputes)")
        raise typer.Exit(0)
    for j, s, p in zip(jobs, states, plans, strict=True):
        if p.action is st.Action.RECOMPUTE and p.reason == "--force-run" and s is not None:
            _reset_run(j, s.path)
    for var in BLAS_ENV:
        os.environ.setdefault(var, "1")  # inherited by worker processes started from here
    keep = [o for o in task_ov if o.split("=")[0].lstrip("+~") != "runs_dir"]
    try:
        code = _launch([*hydra_ov, *keep, *extra])
    except KeyboardInterrupt:
        code = 130
    if code != 0:
        _record_dead_jobs(jobs, runs_dir, sweep_dir)
    _summary(jobs, runs_dir, sweep_dir, code)
    if code in (130, EXIT_SIGTERM):
        typer.echo("interrupted" + (" (SIGTERM)" if code == EXIT_SIGTERM else ""), err=True)
        raise typer.Exit(code)


def _refuse_foreign_job_folders(jobs: list[Job], sweep_dir: Path) -> None:
    """Bad input when a job's folder ``sweep_dir/<num>`` holds another run (a hydra.sweep.dir
    given again for other jobs): Hydra writes the job's .hydra/ there before any check of the
    runner, which would give that run another run's config."""
    from soarbench import store as st

    clashes = []
    for j in jobs:
        own = sweep_dir / str(j.num)
        rec = st.read_json(own / st.RECORD) or {}  # its hash, cheaply (a re-run of a big sweep)
        h, rid = rec.get("config_hash"), rec.get("run_id")
        if not isinstance(h, str) and any((own / n).exists() for n in (st.RECORD, *st.RUN_LOGS)):
            state = st.check_run(own)  # a damaged record: identified by its .hydra config
            h, rid = state.config_hash, state.run_id
        if isinstance(h, str) and h != j.config_hash:
            clashes.append(f"job {j.num} ({j.cfg.agent.name} seed {j.cfg.seed}) would run in "
                           f"{own}, which holds run {rid} ({rec.get('agent', '?')} seed "
                           f"{rec.get('seed', '?')})")
    if clashes:
        more = f" (+{len(clashes) - 1} more job(s))" if len(clashes) > 1 else ""
        raise UsageError(f"hydra.sweep.dir={sweep_dir}: {clashes[0]}{more}; Hydra would "
                         "overwrite that run's .hydra/: give another hydra.sweep.dir, or leave "
                         "it out")


def _refuse_forcing_copies(run_ids, runs_dir: Path) -> None:
    """--force-run of a run held in several folders (databases merged) is refused: which copy
    to discard is the user's call, and the others would still hold the old logs."""
    if not run_ids:
        return
    from soarbench import store as st

    if not runs_dir.is_dir():  # a new database: no copies
        return
    runs = st.load_runs(str(runs_dir))
    if runs.empty:
        return
    for rid in run_ids:
        paths = sorted(runs.loc[runs["run_id"] == rid, "path"])
        if len(paths) > 1:
            raise UsageError(f"--force-run {rid}: the run is in {len(paths)} folders "
                             f"({', '.join(paths)}); remove the copies not to recompute, then "
                             "force the one left")


def _reset_run(job: Job, path: Path) -> None:
    """--force-run: discard the run's logs and record (under its lock), keep its identity."""
    from soarbench import store as st
    from soarbench.runner import BRIEF_LOCK_WAIT_S

    lock = st.RunLock(path)
    # a brief holder (verify --clean, a launch recording its dead jobs) is waited out, as the
    # runner does: it is no live run
    if not lock.acquire(wait_brief_s=BRIEF_LOCK_WAIT_S):
        fail(f"{path}: running elsewhere; --force-run leaves a live run alone")
    try:
        st.RunStore(path).reset({
            "run_id": job.run_id, "config_hash": job.config_hash, "agent": job.cfg.agent.name,
            "seed": job.cfg.seed, "experiment": job.cfg.experiment.name,
            "episodes_total": job.cfg.experiment.episodes})
    finally:
        lock.release()


def _record_dead_jobs(jobs: list[Job], runs_dir: Path, sweep_dir: Path,
                      wait_s: float = 10.0) -> None:
    """After a launch that did not end cleanly: the records of this command's runs left RUNNING
    by a worker that is gone are marked INTERRUPTED, each under its run's lock (joblib stops its
    workers outright when the launcher alone is interrupted, or when one worker dies, and they
    cannot record it). Only a record whose job certainly ended is touched
    (``store.ended_on_this_host``, not the liveness rules, which count a record of this very
    SLURM job as dead: a concurrent command in one allocation keeps its runs); this command's
    own workers still ending are waited for, up to ``wait_s``. A second Ctrl-C skips it all."""
    import time

    import psutil

    from soarbench import store as st

    try:
        children = {c.pid for c in psutil.Process().children(recursive=True)}
        running = [s.path for s in job_states(jobs, runs_dir, sweep_dir) if s is not None
                   and not s.broken and (s.record or {}).get("status") == st.RUNNING]
        deadline = time.time() + wait_s
        while time.time() < deadline:  # only the records are read again, not the runs
            pids = {(st.read_json(p / st.RECORD) or {}).get("pid") for p in running}
            if not any(isinstance(pid, int) and pid in children and st.pid_exists(pid)
                       for pid in pids):
                break
            time.sleep(0.2)
        for path in running:
            lock = st.RunLock(path, brief=True)
            try:
                if not lock.acquire():
                    continue
            except OSError:
                continue
            try:
                rec = st.read_json(path / st.RECORD) or {}
                if rec.get("status") == st.RUNNING and st.ended_on_this_host(rec):
                    st.RunStore(path, guard=lock.ensure_held).finish(
                        st.INTERRUPTED, error="its worker was stopped with the launcher (or "
                                              "died) before it could record its end; the next "
                                              "train resumes it")
            except (OSError, st.LockLost):
                pass  # left RUNNING: verify says DEAD and the next train resumes it all the same
            finally:
                lock.release()
    except KeyboardInterrupt:
        pass  # the records stay RUNNING (dead): listed so, resumed by the next train


def _summary(jobs: list[Job], runs_dir: Path, sweep_dir: Path, code: int | None) -> None:
    """The results table of the command's runs; exit 1 when one did not complete."""
    from soarbench import store as st

    states = job_states(jobs, runs_dir, sweep_dir)
    found = [s for s in states if s is not None]
    if found:
        print_states(found, "results")
    # complete: COMPLETED and whole; a live run of another process is left alone, not failed
    # (also before its record exists: its lock in the job's folder is live); a dead RUNNING
    # record (a killed worker) did not complete
    def left_alone(job: Job) -> bool:
        return st.locked_elsewhere(sweep_dir / str(job.num))

    unstarted = sum(1 for j, s in zip(jobs, states, strict=True)
                    if s is None and not left_alone(j))
    bad = unstarted + sum(1 for s in states if s is not None and (
        s.broken or (s.status != st.COMPLETED and not s.alive)))
    if bad or code not in (0, None):
        why = ("; see each run's run.json 'error'" if bad > unstarted else "") + (
            f"; {unstarted} not started" if unstarted else "")
        typer.echo(f"{max(bad, 1)} of {len(jobs)} run(s) did not complete{why}", err=True)
        if code not in (130, 143):
            raise typer.Exit(1)
