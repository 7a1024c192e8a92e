"""The database and report commands: runs, verify, report, sweep-table, compare, fit-hypers."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from soarbench.cli.app import UsageError, app, fail
from soarbench.cli.console import check_out_file, check_writable, print_states


@app.command()
def runs(
    runs_dir: Annotated[Path, typer.Argument(help="Root of the run database.")] = Path("runs"),
    agent: Annotated[str | None, typer.Option(help="Only this agent.")] = None,
    status: Annotated[str | None, typer.Option(
        help="Only this status (RUNNING, COMPLETED, FAILED, INTERRUPTED, BROKEN).")] = None,
) -> None:
    """List the runs under RUNS_DIR: agent, seed, status, episodes, wall time, path.

    Every run is read through the store's checked loader: a damaged one is listed as BROKEN
    with the reason (the file and what is wrong with it).
    """
    from soarbench import store as st

    if not runs_dir.exists():
        fail(f"{runs_dir} does not exist; give the folder of the run database")
    if not runs_dir.is_dir():
        fail(f"{runs_dir} is a file; give the folder of the run database")
    allowed = (*st.STATUSES, st.BROKEN)
    if status and status.upper() not in allowed:
        fail(f"--status {status}: choose one of {', '.join(allowed)}")
    states = st.check_runs(runs_dir)
    if agent:
        states = [s for s in states if (s.record or {}).get("agent") == agent]
    if status:
        states = [s for s in states if s.status == status.upper()]
    if not states:
        what = " ".join(f for f in (f"--agent {agent}" if agent else "",
                                    f"--status {status}" if status else "") if f)
        typer.echo(f"no runs under {runs_dir}" + (f" match {what}" if what else ""))
        return
    states.sort(key=lambda s: (str((s.record or {}).get("agent", "")),
                               (s.record or {}).get("seed", -1)
                               if isinstance((s.record or {}).get("seed"), int) else -1,
                               str(s.path)))
    print_states(states, f"{len(states)} run(s) under {runs_dir}")


@app.command()
def verify(
    runs_dir: Annotated[Path, typer.Argument(help="Root of the run database.")],
    clean: Annotated[bool, typer.Option(
        "--clean", help="Remove leftover temporary files (nothing else).")] = False,
) -> None:
    """Check every run under RUNS_DIR, like a file-system check: one line per problem.

    Reads every file whole: records, episode tables, step logs (rows against the episode table),
    checkpoints (run id, seed, episode; each array read whole: the small ones checked by their
    zip CRC-32s, the large .npy ones by size, dtype, shape and XXH3-128); also lists leftover
    temporary files of killed writers, RUNNING records whose job is dead, and a run COMPLETED in
    several folders (COPY: equal logs, a copy not finished holding their start, no problem;
    DIFFER: a problem; CHANGED: a copy changed while it was compared). A run whose job is
    writing it is listed as LIVE and not checked. --clean removes leftovers under each run's
    lock (a run a train holds is left alone). Exit 1 if any problem.
    """
    from soarbench import store as st

    if not runs_dir.is_dir():
        fail(f"{runs_dir} is not a folder; give the folder of the run database")
    states = st.check_runs(runs_dir, deep=True)
    if not states:  # a mistyped path would otherwise pass as a database without problems
        fail(f"no run under {runs_dir}: give the folder of the run database")
    done_in: dict[str, Path] = {}  # run id -> a folder where it is COMPLETED and whole
    for s in states:
        if s.status == st.COMPLETED and s.run_id:
            done_in.setdefault(s.run_id, s.path)
    n_problems = 0
    for s in states:
        for p in s.problems:
            typer.echo(f"BROKEN {p}")
            n_problems += 1
        if s.alive:
            typer.echo(f"LIVE {s.path}: its job is writing it; not checked (run verify once it "
                       "ends)")
        if s.dead_running:
            why = st.schema_mismatch(s.path, s.record or {})
            then = (f"the next train refuses it: {why}" if why else
                    "the next train refuses it: it is damaged (BROKEN above)" if s.broken else
                    "the next train resumes it")
            if s.run_id in done_in:  # train plans from the COMPLETED copy and skips the run
                then = (f"the run is COMPLETED in {done_in[s.run_id]}, so train skips it: "
                        "remove this copy")
            typer.echo(f"DEAD {s.path / st.RECORD}: RUNNING, but its job is dead (not complete; "
                       f"{then})")
            n_problems += 1
        removed = st.clean_leftovers(s.path) if clean and s.leftovers else []
        for f in removed:
            typer.echo(f"removed {f}")
        for f in (f for f in s.leftovers if f not in removed and f.exists()):
            kept = (" (kept: a train holds its run, or the run is damaged and this may hold its "
                    "only whole step log)") if clean else ""
            typer.echo(f"LEFTOVER {f}: temporary file of a killed writer (--clean removes){kept}")
            n_problems += 1
    n_problems += _check_copies(states)
    typer.echo(f"{len(states)} run(s) checked, {n_problems} problem(s)")
    if n_problems:
        raise typer.Exit(1)


def _check_copies(states) -> int:
    """verify's lines for a run in several whole folders (databases merged, a sweep folder
    copied) of which one is COMPLETED: COPY when every copy logged the same values in every
    non-timing column of its step log, episode and evaluation tables (a copy not finished: the
    start of the same logs; the readers and the report read the COMPLETED one), a problem,
    DIFFER, when one does not. Returns the number of problems."""
    from soarbench import store as st

    by_id: dict[str, list] = {}
    for s in states:  # a copy its job is writing is not compared: its files are changing
        if not s.problems and not s.alive and (s.record or {}).get("run_id"):
            by_id.setdefault(s.record["run_id"], []).append(s)
    n = 0
    for run_id, copies in sorted(by_id.items()):
        done = sorted((c.path for c in copies if c.status == st.COMPLETED), key=str)
        if len(copies) < 2 or not done:
            continue
        rest = sorted((c for c in copies if c.status != st.COMPLETED), key=lambda c: str(c.path))
        try:
            differ = [(p, what) for p in done[1:] if (what := st.differing_log(done[0], p))]
            differ += [(c.path, what) for c in rest
                       if (what := st.differing_log(done[0], c.path, start=True))]
        except st.UNREADABLE as exc:  # checked whole a moment ago: a writer changed it since
            typer.echo(f"CHANGED run {run_id}: a copy changed while verify compared its "
                       f"copies ({type(exc).__name__}: {exc}); is a train writing it? run verify "
                       "again once it ends")
            n += 1
            continue
        where = ", ".join(map(str, done))
        also = "".join(f"; {c.status} in {c.path}" for c in rest)
        if differ:
            typer.echo(f"DIFFER run {run_id}: COMPLETED in {where}{also}; the {differ[0][1]} of "
                       f"two differ (the report refuses the run: keep one; soarbench compare "
                       f"{done[0]} {differ[0][0]} shows where)")
            n += 1
        elif rest:
            typer.echo(f"COPY run {run_id}: COMPLETED in {where}{also}, the start of the same "
                       "logs (read once, from the COMPLETED copy)")
        else:
            typer.echo(f"COPY run {run_id}: COMPLETED in {where} with equal logs (read once)")
    return n


class CI(StrEnum):
    t = "t"
    bootstrap = "bootstrap"


@app.command()
def report(
    runs_dir: Annotated[Path, typer.Argument(help="Root of the run database.")] = Path("runs"),
    out: Annotated[Path, typer.Option("--out", help="Folder for tables and figures.")] = Path(
        "report"),
    ci: Annotated[CI, typer.Option("--ci", help="Interval: t (the paper's) or bootstrap.")] = CI.t,
    skip_bad: Annotated[bool, typer.Option(
        "--skip-bad", help="Leave damaged runs out (each listed in the report's notes).")] = False,
) -> None:
    """Rebuild the paper's tables and figures from the run database.

    Damaged runs stop it (exit 2, each named) unless --skip-bad. The report is built beside
    --out and moved in when whole: a failure leaves --out as it was.
    """
    from soarbench.report import ReportError, build_report

    try:
        check_writable(out, "--out")
        if runs_dir.is_dir():  # not over the database, nor inside one of its run folders
            from soarbench import store as st

            root, dest = runs_dir.resolve(), out.resolve()
            inside = [d for d in (dest, *dest.parents) if d == root or root in d.parents]
            run_dirs = [d for d in inside if (d / st.RECORD).exists()]
            if dest == root or run_dirs:
                where = (f"is the run database ({runs_dir})" if dest == root else
                         f"lies inside the run folder {run_dirs[0]} of {runs_dir}")
                raise UsageError(f"--out {out}: {where}; give a folder of its own "
                                 "(the report is not a run)")
    except UsageError as exc:
        fail(str(exc))
    try:
        build_report(runs_dir, out, ci=ci.value, skip_bad=skip_bad)
    except ReportError as exc:
        fail(str(exc))
    typer.echo(f"report written to {out}")


@app.command("sweep-table")
def sweep_table(
    runs_dir: Annotated[Path, typer.Argument(help="Root of the sweep's runs.")],
    by: Annotated[str, typer.Option(help="Comma-separated swept config keys.")] = (
        "agent.alpha,agent.gamma,agent.lam"),
    episodes: Annotated[str, typer.Option(help="Objective window a..b (episodes).")] = "41..50",
    out: Annotated[Path | None, typer.Option(help="Also write the table here (Markdown).")] = None,
) -> None:
    """Rank a sweep's settings by the tuning objective: mean energy gain per step, late episodes."""
    from soarbench.report.sweep import sweep_table as table_of
    from soarbench.report.tables import to_markdown

    try:
        first, last = (int(v) for v in episodes.split(".."))
    except ValueError:
        fail(f"--episodes {episodes!r}: write a..b with integers, e.g. 41..50")
    if first > last:
        fail(f"--episodes {episodes}: empty range; a..b needs a <= b")
    if first < 1:
        fail(f"--episodes {episodes}: out of range; episodes are numbered from 1")
    if not runs_dir.is_dir():
        fail(f"{runs_dir} is not a folder")
    keys = [k.strip() for k in by.split(",")]
    if not all(keys):
        fail(f"--by {by!r}: an empty key; give comma-separated config keys")
    try:
        check_out_file(out)
    except UsageError as exc:
        fail(str(exc))
    from soarbench import store as st
    from soarbench.report.data import ReportError

    try:
        df = table_of(str(runs_dir), keys, first, last)
    except (st.DuplicateRunError, ReportError) as exc:  # copies that differ; a damaged run
        fail(str(exc))
    except KeyError as exc:  # no such config column: or no run to have one
        if st.load_runs(str(runs_dir), status=st.COMPLETED).empty:
            fail(f"no COMPLETED run under {runs_dir}")
        fail(str(exc.args[0]))
    if df.empty:
        fail(f"no COMPLETED run under {runs_dir} reaches episode {last}")
    text = to_markdown(df, digits=2)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        st.write_output(out, (text + "\n").encode())  # a kill leaves the old file or the new
    typer.echo(text)


@app.command()
def compare(
    runs_a: Annotated[Path, typer.Argument(help="One run database.")],
    runs_b: Annotated[Path, typer.Argument(help="The other.")],
    rtol: Annotated[float, typer.Option(
        help="Relative tolerance of the value columns q_value, info_value and omega "
             "(|a - b| <= rtol max(|a|, |b|)); 0, the default, compares them exactly. Every "
             "other column is always compared exactly.")] = 0.0,
) -> None:
    """Check that runs of the same config in two databases logged the same values.

    Every COMPLETED run of RUNS_A is compared with the COMPLETED run of RUNS_B that has its config
    hash, in every step and episode column but the timing ones. Runs COMPLETED on one side only,
    and damaged runs, are listed. Exit 1 if any differs, is one-sided or is damaged; a differing
    run is shown with the column, episode, step and the two values. Exit 2 when no COMPLETED
    run of RUNS_A has a counterpart in RUNS_B and none is damaged (most likely the wrong pair
    of folders).
    """
    import math

    from soarbench import store as st
    from soarbench.compare import VALUE_COLUMNS, compare_run_dirs
    from soarbench.report.tables import to_markdown

    if not (math.isfinite(rtol) and rtol >= 0.0):
        fail(f"--rtol {rtol}: must be a finite number >= 0 (0 compares every column exactly)")
    for d in (runs_a, runs_b):
        if not d.is_dir():
            fail(f"{d} is not a folder")
    problems = 0
    done: dict[Path, set[str]] = {}
    damaged: dict[Path, set[str]] = {}
    for d in (runs_a, runs_b):  # damaged runs are named and left out of the comparison
        done[d], damaged[d] = set(), set()
        for s in st.check_runs(d):
            if s.broken:
                typer.echo(f"damaged in {d}: {s.reason()}")
                problems += 1
                if s.config_hash:
                    damaged[d].add(s.config_hash)
            elif s.status == st.COMPLETED and s.config_hash:
                done[d].add(s.config_hash)
    df = compare_run_dirs(runs_a, runs_b, rtol)
    if df.empty and not problems:  # nothing in common: most likely the wrong pair of folders
        fail(f"no COMPLETED run of {runs_a} ({len(done[runs_a])} COMPLETED) has the config "
              f"hash of a COMPLETED run of {runs_b} ({len(done[runs_b])} COMPLETED): nothing "
              "to compare")
    if not df.empty:
        typer.echo(to_markdown(df, digits=0))
    for d, other in ((runs_a, runs_b), (runs_b, runs_a)):
        for h in sorted(done[d] - done[other]):
            if h in damaged[other]:  # one problem, named above: not a second one here
                typer.echo(f"only in {d}: run {h[:12]} (its copy in {other} is damaged, above)")
                continue
            typer.echo(f"only in {d}: run {h[:12]}")
            problems += 1
    n_diff = int((~df["equal"]).sum()) if len(df) else 0
    how = "in every non-timing column"
    if rtol > 0.0:
        how += f" ({', '.join(VALUE_COLUMNS)} within rtol {rtol:g}, the rest exactly)"
    typer.echo(f"{len(df) - n_diff} of {len(df)} shared run(s) equal {how}")
    if n_diff or problems:
        raise typer.Exit(1)


@app.command("fit-hypers")
def fit_hypers(
    run_paths: Annotated[list[Path], typer.Argument(
        help="One or more run folders with a checkpoint; several are fitted together (pooled).")],
    name: Annotated[str | None, typer.Option(help="Label (default: fit-<run_id>).")] = None,
    n_starts: Annotated[int, typer.Option(help="Optimiser restarts.")] = 5,
    seed: Annotated[int, typer.Option(help="Seed of the restarts.")] = 0,
    out: Annotated[Path | None, typer.Option(
        help="Also write the YAML here (e.g. soarbench/conf/gp/fitted.yaml).")] = None,
) -> None:
    """Fit GP hyperparameters (paper 3.1) to runs' final training sets; print conf/gp YAML.

    Several runs are pooled as independent GPs sharing the hyperparameters (summed NLML).
    """
    import shlex

    import numpy as np
    import yaml

    from soarbench import store as st
    from soarbench.build import load_agent
    from soarbench.config import SB3_KINDS
    from soarbench.gp import fit_pooled

    if n_starts < 1:
        fail(f"--n-starts={n_starts} is out of range: must be an integer >= 1")
    sets, lines, kernel_forms = [], [], set()
    if seed < 0:
        fail(f"--seed={seed} is out of range: must be an integer >= 0")
    try:
        check_out_file(out)
    except UsageError as exc:
        fail(str(exc))
    seen: dict[str, Path] = {}
    for run_path in run_paths:
        if not (run_path / st.RECORD).exists():
            fail(f"{run_path} is not a run folder (no {st.RECORD})")
        state = st.check_run(run_path)
        if state.broken:
            fail(f"{run_path} is damaged: {state.reason()}")
        rid = str(state.run_id)
        if rid in seen:  # pooled twice, its points would count twice in the summed NLML
            fail(f"{run_path}: run {rid} is given twice ({seen[rid]}); give each run once")
        seen[rid] = run_path
        kind = st.load_config(run_path).agent.kind
        if kind in SB3_KINDS:  # no GP to restore: one line, as for a reference policy
            fail(f"{run_path}: a deep-RL run ({kind}) holds no GP training set to fit; give "
                 "GP-SARSA runs")
        if state.status != st.COMPLETED:  # its checkpoint: the set after its last episode
            typer.echo(f"note: {run_path} is {state.status} ({state.episodes_done} episode(s) "
                       "done): its training set is the one after its last finished episode",
                       err=True)
        try:
            agent = load_agent(run_path)
        except (FileNotFoundError, st.CheckpointError) as exc:
            fail(str(exc))
        gp = getattr(agent, "gp", None)
        if gp is None or gp.n < 2:
            fail(f"{run_path}: the agent holds no GP training set to fit (is it a GP-SARSA run?)")
        sets.append((np.asarray(gp.X), np.asarray(gp.y)))
        kernel_forms.add(gp.kernel.periodic)
        rec = st.read_json(run_path / st.RECORD) or {}
        lines.append(f"# Run {rec.get('run_id')} ({rec.get('agent')}, seed {rec.get('seed')}, "
                     f"{gp.n} points), commit {rec.get('git_commit')}")
    if len(kernel_forms) > 1:
        fail(f"the runs use different bearing kernels {sorted(kernel_forms)}: fit them apart")
    periodic = kernel_forms.pop()
    from soarbench.build import GP_PERIODS_RAD

    hp, nlml = fit_pooled(sets, periods=list(GP_PERIODS_RAD),
                          n_starts=n_starts, seed=seed, periodic=periodic)
    first = st.read_json(run_paths[0] / st.RECORD) or {}
    label = name or f"fit-{first.get('run_id', run_paths[0].name)}"
    data = {"name": label,
            "length_scales": [float(v) for v in np.asarray(hp.length_scales)],
            "signal_var": float(hp.signal_var), "noise_var": float(hp.noise_var),
            "periodic": periodic}
    paths = " ".join(str(p) for p in run_paths)
    named = f" --name {shlex.quote(name)}" if name is not None else ""  # the command, whole
    text = (f"# Fitted by: soarbench fit-hypers {paths}{named} --n-starts {n_starts} "
            f"--seed {seed}\n"
            + "\n".join(lines) + f"\n# NLML {float(nlml):.6g} (summed over "
            f"{len(sets)} training set(s), {sum(len(y) for _, y in sets)} points)\n"
            + yaml.safe_dump(data, sort_keys=False))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        st.write_output(out, text.encode())  # a config file: never half-written
    typer.echo(text, nl=False)
