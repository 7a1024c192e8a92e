"""The ``soarbench`` command line (Typer): train, runs, report, fit-hypers, bench.

## train

``soarbench train [OVERRIDES]`` passes Hydra overrides through. ``key=a..b`` becomes the integers
a to b (``seed=0..9``); any sweep value (``agent=egp_full,random``, ``agent.alpha=0.1,0.3``) makes
the launch a sweep, and every launch uses Hydra's multirun layout. Before anything is launched the
job list is expanded (by Hydra's own sweeper logic), every job's config is composed against the
typed schema and range-checked, and the list is printed; bad input gets one line and exit code 2
with nothing written. The sweep folder is ``runs_dir/<experiment>-<agent>-<hash>``, the hash taken
over the jobs' config hashes, so the same command finds the same folders again.

Launcher: joblib (one job per core, one BLAS thread per job) for a sweep; a single job runs in this
process (basic launcher) with a rich progress bar. ``hydra/launcher=...`` chooses another.

## Exit codes

0 every run COMPLETED (or left alone because another live process runs it); 1 a run FAILED or was
INTERRUPTED; 2 bad input (nothing written); 130 interrupted from the keyboard.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="soarbench: resource-constrained RL for soaring gliders (IJRR 2015 repro).")

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_RANGE = re.compile(r"^(?P<key>[^=]+)=(?P<a>[^=]*?)\.\.(?P<b>[^=]*)$")
_INT = re.compile(r"^[+-]?\d+$")
_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


class UsageError(Exception):
    """Bad input: the message is the one line shown to the user (exit code 2)."""


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


# ---------------------------------------------------------------------------------------------
# Expanding and validating the job list
# ---------------------------------------------------------------------------------------------

def expand_ranges(args: list[str]) -> list[str]:
    """Rewrite every ``key=a..b`` (integers, a <= b) as the Hydra sweep ``key=a,a+1,...,b``."""
    out = []
    for arg in args:
        m = _RANGE.match(arg)
        if m is None:
            out.append(arg)
            continue
        key, a, b = m["key"], m["a"].strip(), m["b"].strip()
        if not (_INT.match(a) and _INT.match(b)):
            if _NUM.match(a) and _NUM.match(b):
                raise UsageError(f"{arg}: a..b takes integers (list the values instead: "
                                 f"{key}=v1,v2,...)")
            out.append(arg)  # not a range (the schema reports a bad value)
            continue
        lo, hi = int(a), int(b)
        if hi < lo:
            raise UsageError(f"{arg}: empty range; {key}=a..b needs a <= b")
        out.append(f"{key}=" + ",".join(str(i) for i in range(lo, hi + 1)))
    return out


def _schema_keys(path: str) -> list[str] | None:
    from omegaconf import DictConfig, OmegaConf

    from soarbench.config import RunConfig

    node = OmegaConf.structured(RunConfig)
    if path:
        node = OmegaConf.select(node, path)
    return list(node.keys()) if isinstance(node, DictConfig) else None


def explain(exc: BaseException) -> str:
    """One line for a composition or validation error: what is wrong and what is allowed."""
    from hydra.errors import (
        ConfigCompositionException,
        MissingConfigException,
        OverrideParseException,
    )

    from soarbench.config import ConfigError

    msg = str(exc)
    first = next((ln.strip() for ln in msg.splitlines() if ln.strip()), type(exc).__name__)
    if isinstance(exc, ConfigError | UsageError):
        return msg
    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file:
        group, _, name = exc.missing_cfg_file.rpartition("/")
        if exc.options:
            return (f"unknown {group or 'config'} '{name}'; choose one of: "
                    + ", ".join(sorted(exc.options)))
        return first
    if isinstance(exc, OverrideParseException):
        return f"cannot parse override: {first}"
    from omegaconf.errors import ConfigKeyError

    if isinstance(exc, ConfigCompositionException | ConfigKeyError):
        m = re.match(r"Could not override '([^']+)'", first)
        unknown = re.search(r"Key '([^']+)' (?:is )?not in ", msg)
        if m or unknown:
            full = re.search(r"full_key: (\S+)", msg)
            key = m.group(1) if m else full.group(1) if full else unknown.group(1)
            parent = key.rpartition(".")[0]
            keys = _schema_keys(parent)
            where = f"keys of {parent}" if parent else "top-level keys"
            allowed = f"; {where}: {', '.join(keys)}" if keys else ""
            return f"unknown config key '{key}'{allowed}"
        m = re.match(r"Error merging override (.+)", first)
        if m:
            cause = exc.__cause__
            why = (str(cause).splitlines() or ["bad value"])[0] if cause else "bad value"
            return f"bad value in '{m.group(1)}': {why}"
        return first
    return first


@dataclass
class Job:
    """One expanded job: its own overrides, its config and its identity."""

    num: int
    overrides: list[str]
    cfg: Any
    config_hash: str

    @property
    def run_id(self) -> str:
        return self.config_hash[:12]


def _check_runs_dir(path: Path) -> None:
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == path else f"lies under the file {p}"
                raise UsageError(f"runs_dir={path}: {what}; it must be a folder (made if missing)")
            return


def expand_jobs(overrides: list[str]) -> tuple[list[Job], list[str], list[str]]:
    """(jobs, hydra overrides, task overrides) of a command line, every job validated.

    Raises UsageError (one line) for anything wrong: nothing is written.
    """
    from hydra import compose, initialize_config_dir
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from soarbench import store as st
    from soarbench.build import check
    from soarbench.config import CONF_DIR, register_configs

    register_configs()
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as exc:  # noqa: BLE001 -- any parse error is bad input
        raise UsageError(explain(exc)) from exc
    hydra_ov = [o.input_line for o in parsed if o.is_hydra_override()]
    task = [o for o in parsed if not o.is_hydra_override()]
    try:
        batches = BasicSweeper.split_arguments(task, None)[0] if task else [[]]
    except Exception as exc:  # noqa: BLE001
        raise UsageError(explain(exc)) from exc
    jobs: list[Job] = []
    seen: dict[str, int] = {}
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3", job_name="train"):
        for num, job_ov in enumerate(batches):
            try:
                cfg = check(compose("config", overrides=[*hydra_ov, *job_ov]))
            except Exception as exc:  # noqa: BLE001
                raise UsageError(explain(exc)) from exc
            h = st.config_hash(cfg)
            if h in seen:
                raise UsageError(f"jobs {seen[h]} and {num} have the same config "
                                 f"({' '.join(job_ov)}): drop the repeated sweep value")
            seen[h] = num
            jobs.append(Job(num, list(job_ov), cfg, h))
    dirs = {str(Path(j.cfg.runs_dir).resolve()) for j in jobs}
    if len(dirs) > 1:
        raise UsageError("runs_dir cannot be swept: all jobs of one command share one database")
    _check_runs_dir(Path(dirs.pop()))
    return jobs, hydra_ov, [o.input_line for o in task]


def sweep_name(jobs: list[Job]) -> str:
    """A stable folder name for a job list: experiment, agent(s) and a hash of the config hashes."""
    digest = hashlib.sha256("".join(sorted(j.config_hash for j in jobs)).encode()).hexdigest()
    agents = sorted({j.cfg.agent.name for j in jobs})
    exps = sorted({j.cfg.experiment.name for j in jobs})
    agent = agents[0] if len(agents) == 1 else f"{len(agents)}agents"
    exp = exps[0] if len(exps) == 1 else f"{len(exps)}experiments"
    return re.sub(r"[^A-Za-z0-9_.-]", "_", f"{exp}-{agent}-{digest[:8]}")


# ---------------------------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------------------------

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


def _plan_of(job: Job, index: dict, force: bool):
    """What the runner will do with this job's run (the store's one rule)."""
    from soarbench import store as st

    path, rec = index.get(job.config_hash, (None, None))
    return st.plan(rec, force, path)


def _print_jobs(jobs: list[Job], index: dict, force: bool, sweep_dir: str) -> None:
    from rich.table import Table

    common = [o for o in jobs[0].overrides if all(o in j.overrides for j in jobs)]
    title = f"{len(jobs)} job(s) -> {sweep_dir}" + (f"\ncommon: {' '.join(common)}" if common
                                                    else "")
    t = Table(title=title, title_justify="left")
    for col in ("job", "run_id", "agent", "seed", "sweep values", "state"):
        t.add_column(col, overflow="fold")
    for j in jobs:
        own = [o for o in j.overrides if o not in common]
        t.add_row(str(j.num), j.run_id, j.cfg.agent.name, str(j.cfg.seed), " ".join(own),
                  str(_plan_of(j, index, force)))
    _console().print(t)


def _print_runs(df, title: str) -> None:
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for col in ("run_id", "agent", "seed", "status", "episodes", "wall time", "path"):
        t.add_column(col, overflow="fold")
    cwd = Path.cwd()
    for _, r in df.iterrows():
        status = str(r["status"])
        if status == "RUNNING" and not r["alive"]:
            status = "RUNNING (dead)"
        path = Path(r["path"])
        try:
            path = path.resolve().relative_to(cwd)
        except ValueError:
            pass
        t.add_row(str(r["run_id"]), str(r["agent"]), str(r["seed"]), status,
                  f"{r['episodes_done']}/{r['episodes_total']}", _fmt_wall(r["wall_s"]), str(path))
    _console().print(t)


# ---------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------

def _launch(argv: list[str]) -> int:
    """Run the Hydra app with ``argv`` as its command line; its exit code."""
    from soarbench.runner import hydra_main

    old = sys.argv
    sys.argv = ["soarbench", *argv]
    try:
        hydra_main()
        return 0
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
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print the job list, stop.")] = False,
    multirun: Annotated[bool, typer.Option(
        "-m", "--multirun", help="Accepted for Hydra habits; every launch is a sweep.")] = False,
) -> None:
    """Train agents; OVERRIDES are Hydra's (soarbench train [OVERRIDES]).

    key=value sets a value; key=a,b,c sweeps it; key=a..b sweeps the integers a to b
    (seed=0..9). Example: soarbench train agent=egp_full,random seed=0..9 experiment=quick.
    COMPLETED runs are skipped, the others resume from their last finished episode.
    """
    from soarbench import store as st

    args = list(ctx.args)
    if any(a.split("=")[0] in _PASSTHROUGH_FLAGS for a in args):
        raise typer.Exit(_launch(args))  # Hydra's own inspection flags (--cfg job, --info)
    try:
        overrides = expand_ranges(args)
        jobs, hydra_ov, task_ov = expand_jobs(overrides)
    except UsageError as exc:
        _fail(str(exc))
    runs_dir = Path(jobs[0].cfg.runs_dir).resolve()
    user_keys = {o.split("=")[0].lstrip("+~") for o in overrides}
    sweep_dir = runs_dir / sweep_name(jobs)
    extra = [f"runs_dir={runs_dir}"]
    if "hydra.sweep.dir" not in user_keys:
        extra.append(f"hydra.sweep.dir={sweep_dir}")
    else:
        sweep_dir = Path(next(o for o in overrides if o.startswith("hydra.sweep.dir=")
                              ).split("=", 1)[1])
    launcher_set = any(k == "hydra/launcher" or k.startswith("hydra.launcher.") for k in user_keys)
    if not launcher_set and len(jobs) == 1:
        extra.append("hydra/launcher=basic")  # one job: in this process, with a progress bar
    if force:
        extra.append("force=true")
    index = st.index_runs(runs_dir)
    plans = [_plan_of(j, index, force) for j in jobs]
    for p in plans:
        if p.action is st.Action.REFUSE:
            _fail(p.reason)
    _print_jobs(jobs, index, force, str(sweep_dir))
    if dry_run:
        raise typer.Exit(0)
    if all(p.action is st.Action.SKIP for p in plans):
        typer.echo("every run is COMPLETED already: nothing to do (--force recomputes)")
        raise typer.Exit(0)
    for var in BLAS_ENV:
        os.environ.setdefault(var, "1")  # inherited by worker processes started from here
    keep = [o for o in task_ov if o.split("=")[0].lstrip("+~") != "runs_dir"]
    try:
        code = _launch([*hydra_ov, *keep, *extra])
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        raise typer.Exit(130) from None
    index = st.index_runs(runs_dir)
    df = st.load_runs(runs_dir, config_hash=[j.config_hash for j in jobs])
    if len(df):
        df = df.set_index("config_hash").loc[
            [j.config_hash for j in jobs if j.config_hash in set(df["config_hash"])]
        ].reset_index()
        _print_runs(df, "results")
    statuses = [index[j.config_hash][1].get("status") if j.config_hash in index else None
                for j in jobs]
    bad = sum(s not in (st.COMPLETED, st.RUNNING) for s in statuses)
    if bad or code not in (0, None):
        typer.echo(f"{max(bad, 1)} of {len(jobs)} run(s) did not complete; see run.json 'error'",
                   err=True)
        raise typer.Exit(1)


@app.command()
def runs(
    runs_dir: Annotated[Path, typer.Argument(help="Root of the run database.")] = Path("runs"),
    agent: Annotated[str | None, typer.Option(help="Only this agent.")] = None,
    status: Annotated[str | None, typer.Option(
        help="Only this status (RUNNING, COMPLETED, FAILED, INTERRUPTED).")] = None,
) -> None:
    """List the runs under RUNS_DIR: agent, seed, status, episodes, wall time, path."""
    from soarbench import store as st

    if runs_dir.exists() and not runs_dir.is_dir():
        _fail(f"{runs_dir} is a file; give the folder of the run database")
    filters: dict[str, Any] = {}
    if agent:
        filters["agent"] = agent
    if status:
        if status.upper() not in st.STATUSES:
            _fail(f"--status {status}: choose one of {', '.join(st.STATUSES)}")
        filters["status"] = status.upper()
    df = st.load_runs(runs_dir)
    if len(df) and filters:
        df = st.apply_filters(df, filters)
    if not len(df):
        typer.echo(f"no runs under {runs_dir}")
        return
    df = df.sort_values(["agent", "seed", "path"], kind="stable")
    _print_runs(df, f"{len(df)} run(s) under {runs_dir}")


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
        "--skip-bad", help="Skip unreadable or partial runs.")] = False,
) -> None:
    """Rebuild the paper's tables and figures from the run database."""
    from soarbench.report import ReportError, build_report

    if out.exists() and not out.is_dir():
        _fail(f"--out {out}: is a file; it must be a folder (made if missing)")
    try:
        build_report(runs_dir, out, ci=ci.value, skip_bad=skip_bad)
    except ReportError as exc:
        _fail(str(exc))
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
        _fail(f"--episodes {episodes!r}: write a..b with integers, e.g. 41..50")
    if not runs_dir.is_dir():
        _fail(f"{runs_dir} is not a folder")
    try:
        df = table_of(str(runs_dir), [k.strip() for k in by.split(",")], first, last)
    except KeyError as exc:
        _fail(str(exc.args[0]))
    if df.empty:
        _fail(f"no COMPLETED run under {runs_dir} reaches episode {last}")
    text = to_markdown(df, digits=2)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    typer.echo(text)


@app.command()
def compare(
    runs_a: Annotated[Path, typer.Argument(help="One run database.")],
    runs_b: Annotated[Path, typer.Argument(help="The other.")],
) -> None:
    """Check that runs of the same config in two databases logged the same values.

    Every COMPLETED run of RUNS_A is compared with the COMPLETED run of RUNS_B that has its config
    hash, in every step and episode column but the timing ones. Exit 1 if any differs.
    """
    from soarbench.compare import compare_run_dirs
    from soarbench.report.tables import to_markdown

    for d in (runs_a, runs_b):
        if not d.is_dir():
            _fail(f"{d} is not a folder")
    df = compare_run_dirs(runs_a, runs_b)
    if df.empty:
        _fail(f"no COMPLETED run of {runs_a} has the config hash of a COMPLETED run of {runs_b}")
    typer.echo(to_markdown(df, digits=0))
    n_diff = int((~df["equal"]).sum())
    typer.echo(f"{len(df) - n_diff} of {len(df)} shared run(s) equal in every non-timing column")
    if n_diff:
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
    import numpy as np
    import yaml

    from soarbench import store as st
    from soarbench.build import load_agent
    from soarbench.gp import fit_pooled

    if n_starts < 1:
        _fail(f"--n-starts={n_starts} is out of range: must be an integer >= 1")
    sets, lines, kernel_forms = [], [], set()
    for run_path in run_paths:
        if not (run_path / st.RECORD).exists():
            _fail(f"{run_path} is not a run folder (no {st.RECORD})")
        try:
            agent = load_agent(run_path)
        except (FileNotFoundError, st.CheckpointError) as exc:
            _fail(str(exc))
        gp = getattr(agent, "gp", None)
        if gp is None or gp.n < 2:
            _fail(f"{run_path}: the agent holds no GP training set to fit (is it a GP-SARSA run?)")
        sets.append((np.asarray(gp.X), np.asarray(gp.y)))
        kernel_forms.add(gp.kernel.periodic)
        rec = st.read_json(run_path / st.RECORD) or {}
        lines.append(f"# Run {rec.get('run_id')} ({rec.get('agent')}, seed {rec.get('seed')}, "
                     f"{gp.n} points), commit {rec.get('git_commit')}")
    if len(kernel_forms) > 1:
        _fail(f"the runs use different bearing kernels {sorted(kernel_forms)}: fit them apart")
    periodic = kernel_forms.pop()
    hp, nlml = fit_pooled(sets, periods=[None, 2.0 * np.pi, None, None, None],
                          n_starts=n_starts, seed=seed, periodic=periodic)
    first = st.read_json(run_paths[0] / st.RECORD) or {}
    label = name or f"fit-{first.get('run_id', run_paths[0].name)}"
    data = {"name": label,
            "length_scales": [float(v) for v in np.asarray(hp.length_scales)],
            "signal_var": float(hp.signal_var), "noise_var": float(hp.noise_var),
            "periodic": periodic}
    paths = " ".join(str(p) for p in run_paths)
    text = (f"# Fitted by: soarbench fit-hypers {paths} --n-starts {n_starts} --seed {seed}\n"
            + "\n".join(lines) + f"\n# NLML {float(nlml):.6g} (summed over "
            f"{len(sets)} training set(s), {sum(len(y) for _, y in sets)} points)\n"
            + yaml.safe_dump(data, sort_keys=False))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    typer.echo(text, nl=False)


@app.command()
def bench() -> None:
    """Run the benchmarks (benchmarks/run_all.py of a source checkout)."""
    import importlib.util
    import runpy

    sys.path.insert(0, str(Path.cwd()))
    try:
        found = importlib.util.find_spec("benchmarks.run_all") is not None
    except ModuleNotFoundError:
        found = False
    if not found:
        typer.echo("benchmarks are not importable from here: run `make bench` in a source "
                   "checkout of soarbench", err=True)
        raise typer.Exit(1)
    runpy.run_module("benchmarks.run_all", run_name="__main__")


if __name__ == "__main__":
    app()
