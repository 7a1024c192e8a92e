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

import dataclasses
import hashlib
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from typer.core import TyperGroup


class _OneLineErrors(TyperGroup):
    """Click's own usage errors (a bad option value, a missing argument, an unknown option) as
    one ``error:`` line and exit code 2, as every error of soarbench's own checks, instead of
    Typer's multi-line panel; everything else (help, exit codes, Ctrl-C) as Typer does it."""

    # click's base of its usage errors: the one Typer's public BadParameter derives from (Typer
    # 0.2x ships its own copy of click, older ones use click's)
    _click_error: type[Exception] = next(
        c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             windows_expand_args: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        try:
            code = super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        except self._click_error as exc:
            message = exc.format_message()  # type: ignore[attr-defined]
            if type(exc).__name__ == "NoArgsIsHelpError":  # no arguments: the help, not an error
                if message:  # (Typer's rich help has been printed already, and says nothing here)
                    typer.echo(message, err=True)
            else:
                typer.echo(f"error: {message}", err=True)
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        # typer.Exit(k) comes back as k; a command's own return value is never an exit code
        # (every command returns None and exits through typer.Exit)
        sys.exit(code if isinstance(code, int) and not isinstance(code, bool) else 0)


app = typer.Typer(add_completion=False, no_args_is_help=True, cls=_OneLineErrors,
                  help="soarbench: resource-constrained RL for soaring gliders (IJRR 2015 repro).")

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_RANGE = re.compile(r"^(?P<key>[^=]+)=(?P<a>[^=]*?)\.\.(?P<b>[^=]*)$")
_INT = re.compile(r"^[+-]?\d+$")
_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
MAX_JOBS = 10_000  # jobs of one command: a larger sweep is refused before it is expanded


class UsageError(Exception):
    """Bad input: the message is the one line shown to the user (exit code 2)."""


def _fail(message: str) -> NoReturn:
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
        if hi - lo + 1 > MAX_JOBS:
            raise UsageError(f"{arg}: {hi - lo + 1} values; one command takes at most "
                             f"{MAX_JOBS} jobs (split the sweep)")
        out.append(f"{key}=" + ",".join(str(i) for i in range(lo, hi + 1)))
    return out


def _schema_keys(path: str) -> list[str] | None:
    from omegaconf import DictConfig, OmegaConf

    from soarbench.config import RunConfig

    node = OmegaConf.structured(RunConfig)
    if path:
        node = OmegaConf.select(node, path)
    return [str(k) for k in node.keys()] if isinstance(node, DictConfig) else None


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
            hint = (" (ray needs its extra: pip install -e '.[ray]')"
                    if (group, name) == ("hydra/launcher", "ray") else "")
            return (f"unknown {group or 'config'} '{name}'; choose one of: "
                    + ", ".join(sorted(exc.options)) + hint)
        return first
    if isinstance(exc, OverrideParseException):
        return f"cannot parse override: {first}"
    from omegaconf.errors import ConfigKeyError

    if isinstance(exc, ConfigCompositionException | ConfigKeyError):
        m = re.match(r"Could not override '([^']+)'", first)
        unknown = re.search(r"Key '([^']+)' (?:is )?not in ", msg)
        if m or unknown:
            full = re.search(r"full_key: (\S+)", msg)
            hit = m or full or unknown
            assert hit is not None  # one of m, unknown matched
            key = hit.group(1)
            parent = key.rpartition(".")[0]
            keys = _schema_keys(parent)
            where = f"keys of {parent}" if parent else "top-level keys"
            allowed = f"; {where}: {', '.join(keys)}" if keys else ""
            return f"unknown config key '{key}'{allowed}"
        m = re.match(r"Error merging override (.+)", first)
        if m:
            cause = exc.__cause__
            why = (str(cause).splitlines() or ["bad value"])[0] if cause else "bad value"
            hint = ""
            dashed = re.fullmatch(r"([\w.]+)=(\d+)-(\d+)", m.group(1))
            if dashed:  # seed=0-9 for seed=0..9
                hint = f" (a range of integers is {dashed[1]}={dashed[2]}..{dashed[3]})"
            elif ".." in m.group(1):  # seed=0..1,5 or seed=a..b
                hint = (" (a range is key=a..b alone, a and b integers; else list the values, "
                        "key=v1,v2,..., or give range(a,b))")
            return f"bad value in '{m.group(1)}': {why}{hint}"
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
    from hydra.core.override_parser.types import ValueType

    from soarbench import store as st
    from soarbench.config import CONF_DIR, SEED_MAX, register_configs

    register_configs()
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as exc:  # noqa: BLE001 -- any parse error is bad input
        raise UsageError(explain(exc)) from exc
    hydra_ov = [str(o.input_line) for o in parsed if o.is_hydra_override()]
    task = [o for o in parsed if not o.is_hydra_override()]
    given: dict[str, str] = {}
    for o in parsed:  # Hydra would keep the last silently (seed=0..1 seed=2: seed 2 alone)
        key = o.get_key_element().lstrip("+~")
        if key in given:
            raise UsageError(f"{key} is given twice ({given[key]} and {o.input_line}); give it "
                             "once (key=a,b sweeps it)")
        given[key] = str(o.input_line)
    globbed = [str(o.input_line) for o in task if o.value_type == ValueType.GLOB_CHOICE_SWEEP]
    if globbed:
        raise UsageError(f"{globbed[0]}: glob() sweeps are not supported here; list the values "
                         "(key=a,b) or give a range (key=a..b)")
    try:
        batches = BasicSweeper.split_arguments(task, None)[0] if task else [[]]
    except Exception as exc:  # noqa: BLE001
        raise UsageError(explain(exc)) from exc
    if len(batches) > MAX_JOBS:
        raise UsageError(f"{len(batches)} jobs; one command takes at most {MAX_JOBS} "
                         "(split the sweep)")
    jobs: list[Job] = []
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3", job_name="train"):
        # Hydra's composition is the slow part (about 0.1 s a job): the jobs that differ only in
        # their seed share one composed, validated config, copied with each seed
        seeded: dict[tuple[str, ...], list[tuple[int, list[str], int]]] = {}
        for num, job_ov in enumerate(batches):
            seeds = [o.split("=", 1)[1] for o in job_ov if o.startswith("seed=")]
            rest = tuple(o for o in job_ov if not o.startswith("seed="))
            if len(seeds) == 1 and _INT.match(seeds[0]):
                seeded.setdefault(rest, []).append((num, job_ov, int(seeds[0])))
                continue
            cfg = _checked(compose, [*hydra_ov, *job_ov])
            jobs.append(Job(num, list(job_ov), cfg, st.config_hash(cfg)))
        for rest, members in seeded.items():
            base = _checked(compose, [*hydra_ov, *rest])
            for _, _ov, seed in members:
                if not 0 <= seed <= SEED_MAX:
                    raise UsageError(f"seed={seed} is out of range: must be an integer in "
                                     f"[0, {SEED_MAX}] (it is stored as a 64-bit integer)")
            hashes = st.seed_hashes(base, [seed for _, _, seed in members])
            for (num, ov, seed), h in zip(members, hashes, strict=True):
                jobs.append(Job(num, list(ov), dataclasses.replace(base, seed=seed), h))
    jobs.sort(key=lambda j: j.num)
    seen: dict[str, int] = {}
    for j in jobs:  # before _check_read: jobs of equal overrides are a repeated value
        if j.config_hash in seen:
            raise UsageError(f"jobs {seen[j.config_hash]} and {j.num} have the same config "
                             f"({' '.join(j.overrides)}): drop the repeated sweep value")
        seen[j.config_hash] = j.num
    _check_read(jobs)
    if not jobs:
        raise UsageError("the overrides give no job (an empty sweep, e.g. range(3,0)); "
                         "write a..b with a <= b or list the values")
    dirs = {str(Path(j.cfg.runs_dir).resolve()) for j in jobs}
    if len(dirs) > 1:
        raise UsageError("runs_dir cannot be swept: all jobs of one command share one database")
    _check_runs_dir(Path(dirs.pop()))
    return jobs, hydra_ov, [str(o.input_line) for o in task]


def _checked(compose, overrides: list[str]):
    """The composed config of ``overrides``, checked (build.check); UsageError if bad."""
    from soarbench.build import check

    try:
        return check(compose("config", overrides=overrides))
    except Exception as exc:  # noqa: BLE001 -- any composition or check error is bad input
        raise UsageError(_null_parent(compose, overrides) or explain(exc)) from exc


def _check_read(jobs: list[Job]) -> None:
    """UsageError for an override whose key no job of the command reads (``agent=random
    agent.alpha=0.3``), and for two jobs that differ only in keys their agent does not read
    (``agent=egp_full,random agent.alpha=0.3,0.5``: two random jobs, one computation): either
    would give the same computation a second run id. A key that some job reads is set for every
    job, as before (``agent=egp_full,random agent.alpha=0.5``: the earlier protocols' reference
    runs were made so, and their run ids stay reachable)."""
    from soarbench.config import unread_override

    unread: dict[str, str] = {}
    read: set[str] = set()
    verdicts: dict[tuple[int, str], str | None] = {}  # jobs differing in their seed share an agent
    same: dict[tuple[str, ...], Job] = {}
    for j in jobs:
        kept = []
        for o in j.overrides:
            key = o.split("=", 1)[0].lstrip("+~")
            if (id(j.cfg.agent), o) not in verdicts:
                verdicts[id(j.cfg.agent), o] = unread_override(j.cfg, o)
            line = verdicts[id(j.cfg.agent), o]
            if line is None:
                read.add(key)
                kept.append(o)
            else:
                unread.setdefault(key, line)
        twin = same.setdefault(tuple(sorted(kept)), j)
        if twin is not j:
            dropped = " ".join(o for o in j.overrides if o not in kept)
            raise UsageError(f"jobs {twin.num} and {j.num} are one computation: agent="
                             f"{j.cfg.agent.name} does not read {dropped}; sweep it in a command "
                             "of the agents that read it")
    for key, line in unread.items():
        if key not in read:
            raise UsageError(line)


def _null_parent(compose, overrides: list[str]) -> str | None:
    """The line for an override of a key under a node this config leaves null (``agent.sb3.*``
    with an agent that is not deep RL), whose composition error says only "Unexpected type for
    root: NoneType"; None when no override is such a key."""
    from omegaconf import OmegaConf

    groups = [o for o in overrides if "." not in o.split("=", 1)[0].lstrip("+~")]
    try:
        base = compose("config", overrides=groups)
    except Exception:  # noqa: BLE001 -- the group choices themselves are bad: explain() says so
        return None
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        parts = key.split(".")
        for i in range(1, len(parts)):
            parent = ".".join(parts[:i])
            if OmegaConf.select(base, parent, default="absent") is None:
                agent = OmegaConf.select(base, "agent.name")
                hint = " (only the deep-RL agents, agent=ppo or agent=dqn, have one)" \
                    if parent == "agent.sb3" else ""
                return f"cannot set '{key}' with agent={agent}: its {parent} is null{hint}"
    return None


def sweep_name(jobs: list[Job]) -> str:
    """A stable folder name for a job list: experiment, agent(s) and a hash of the config hashes
    in job order. Hydra numbers the jobs in that order, so one folder's ``<job num>`` is always
    the same run: the same jobs listed in another order go to another folder, never into a
    folder of another run. (The "ordered" prefix keeps these names apart from those of the
    earlier rule, which hashed the sorted list.)"""
    digest = hashlib.sha256(("ordered:" + ",".join(j.config_hash for j in jobs)).encode()
                            ).hexdigest()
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


def _job_states(jobs: list[Job], runs_dir: Path, sweep_dir: Path, resume: bool = False) -> list:
    """The checked state of each job's existing run (None: no run yet).

    A run is found by its config hash anywhere under runs_dir (its record's, or for an unreadable
    record its .hydra config's), else in the job's own Hydra folder ``sweep_dir/<num>``.
    ``resume``: read the arrays of the checkpoints a resume would build on (the plan, before
    launch: ``store.check_run(resume=True)``); the summary after the runs does not.
    """
    from soarbench import store as st

    where = st.locate_runs(runs_dir)
    out = []
    for j in jobs:
        path = where.get(j.config_hash)
        own = sweep_dir / str(j.num)
        if path is None and (own / st.RECORD).exists():
            state = st.check_run(own, resume=resume)
            if state.config_hash in (None, j.config_hash):
                state.config_hash = j.config_hash
                found: st.RunState | None = state
                out.append(found)
                continue
        out.append(st.check_run(path, resume=resume) if path is not None else None)
    return out


def _print_jobs(jobs: list[Job], plans: list, sweep_dir: str) -> None:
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


def _episodes_text(rec: dict) -> str:
    """The runs table's progress cell: episodes done of the total; for a deep-RL run (a step
    budget, whose record counts its episodes done as the total too) the steps done of its budget,
    so a killed one never reads as whole ("15/15")."""
    done = rec.get("episodes_done", "?")
    if rec.get("steps_total") is not None:
        return f"{done} ({rec.get('steps_done', '?')}/{rec['steps_total']} steps)"
    return f"{done}/{rec.get('episodes_total', '?')}"


def _print_states(states: list, title: str) -> None:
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
                  _state_text(s), _episodes_text(rec), _fmt_wall(rec.get("wall_s")), str(path))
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


def _check_writable(path: Path, what: str) -> None:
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


def _check_out_file(out: Path | None) -> None:
    """Bad input (UsageError) when ``out`` cannot be written as a file: checked before any
    work, so a long search or table is never lost to a bad path at the end."""
    if out is None:
        return
    if out.is_dir():
        raise UsageError(f"--out {out}: is a folder; give a file name")
    under = next((p for p in out.parents if p.exists()), None)
    if under is not None and not under.is_dir():
        raise UsageError(f"--out {out}: lies under the file {under}; give a file in a folder")
    _check_writable(out.parent, "--out's folder")


def _check_hydra_overrides(hydra_ov: list[str], runs_dir: Path) -> Path | None:
    """The user's hydra.sweep.dir (None if not given), refused outside runs_dir; a bad
    hydra.launcher.n_jobs refused."""
    sweep_dir = None
    for o in hydra_ov:
        key, _, value = o.partition("=")
        key = key.lstrip("+~")
        if key == "hydra.launcher.n_jobs":
            if not _INT.match(value.strip()) or int(value) == 0:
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


# ---------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------

def _launch(argv: list[str]) -> int:
    """Run the Hydra app with ``argv`` as its command line; its exit code."""
    from soarbench.runner import EXIT_SIGTERM, Interrupted, hydra_main, sigterm_as_exception

    old = sys.argv
    sys.argv = ["soarbench", *argv]
    try:
        # SIGTERM to this process (or its whole group) stops the launcher, whose workers get it
        # too, and comes back here so the summary is printed
        with sigterm_as_exception():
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
    COMPLETED runs are skipped, the others resume from their last finished episode; a damaged
    run stops the command before anything starts (--force-run RUN_ID recomputes it).
    """
    from soarbench import store as st
    from soarbench.runner import EXIT_SIGTERM

    args = list(ctx.args)
    if any(a.split("=")[0] in _PASSTHROUGH_FLAGS for a in args):
        raise typer.Exit(_launch(args))  # Hydra's own inspection flags (--cfg job, --info)
    for a in args:
        if a.startswith("-"):
            _fail(f"no such option {a}; train's options are --force, --force-run RUN_ID, "
                  "--dry-run and -m, and Hydra's --cfg, --info, --resolve, --package; the rest "
                  "are overrides key=value")
        if not a.strip():
            _fail("an empty argument; give overrides as key=value")
    try:
        overrides = expand_ranges(args)
        jobs, hydra_ov, task_ov = expand_jobs(overrides)
        runs_dir = Path(jobs[0].cfg.runs_dir).resolve()
        _check_writable(runs_dir, "runs_dir")
        sweep_dir = _check_hydra_overrides(hydra_ov, runs_dir) or runs_dir / sweep_name(jobs)
        by_id = {j.run_id: j for j in jobs}
        unknown = sorted(set(force_run or ()) - set(by_id))
        if unknown:
            raise UsageError(f"--force-run {', '.join(unknown)}: not a run of this command "
                             f"(its run ids: {', '.join(sorted(by_id)[:10])}"
                             + (", ..." if len(by_id) > 10 else "") + ")")
        _refuse_forcing_copies(force_run or (), runs_dir)
        _refuse_foreign_job_folders(jobs, sweep_dir)
    except UsageError as exc:
        _fail(str(exc))
    user_keys = {o.split("=")[0].lstrip("+~") for o in overrides}
    extra = [f"runs_dir={runs_dir}"]
    if "hydra.sweep.dir" not in user_keys:
        extra.append(f"hydra.sweep.dir={sweep_dir}")
    launcher_set = any(k == "hydra/launcher" or k.startswith("hydra.launcher.") for k in user_keys)
    if not launcher_set and len(jobs) == 1:
        extra.append("hydra/launcher=basic")  # one job: in this process, with a progress bar
    if force:
        extra.append("force=true")
    states = _job_states(jobs, runs_dir, sweep_dir, resume=not force)
    plans = [st.plan_run(s, force, force_run=j.run_id in (force_run or ()))
             for j, s in zip(jobs, states, strict=True)]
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
    _print_jobs(jobs, plans, str(sweep_dir))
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

    lock = st.RunLock(path)
    if not lock.acquire():
        _fail(f"{path}: running elsewhere; --force-run leaves a live run alone")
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
        running = [s.path for s in _job_states(jobs, runs_dir, sweep_dir) if s is not None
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

    states = _job_states(jobs, runs_dir, sweep_dir)
    found = [s for s in states if s is not None]
    if found:
        _print_states(found, "results")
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
        _fail(f"{runs_dir} does not exist; give the folder of the run database")
    if not runs_dir.is_dir():
        _fail(f"{runs_dir} is a file; give the folder of the run database")
    allowed = (*st.STATUSES, st.BROKEN)
    if status and status.upper() not in allowed:
        _fail(f"--status {status}: choose one of {', '.join(allowed)}")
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
    _print_states(states, f"{len(states)} run(s) under {runs_dir}")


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
        _fail(f"{runs_dir} is not a folder; give the folder of the run database")
    states = st.check_runs(runs_dir, deep=True)
    if not states:  # a mistyped path would otherwise pass as a database without problems
        _fail(f"no run under {runs_dir}: give the folder of the run database")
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
            then = f"the next train refuses it: {why}" if why else "the next train resumes it"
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
        _check_writable(out, "--out")
        if runs_dir.is_dir():  # not over the database, nor inside one of its run folders
            from soarbench import store as st

            root, dest = runs_dir.resolve(), out.resolve()
            inside = [d for d in (dest, *dest.parents) if d == root or root in d.parents]
            if dest == root or any((d / st.RECORD).exists() for d in inside):
                where = "is the run database" if dest == root else "lies inside a run folder"
                raise UsageError(f"--out {out}: {where} ({runs_dir}); give a folder of its own "
                                 "(the report is not a run)")
    except UsageError as exc:
        _fail(str(exc))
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
    if first > last:
        _fail(f"--episodes {episodes}: empty range; a..b needs a <= b")
    if first < 1:
        _fail(f"--episodes {episodes}: out of range; episodes are numbered from 1")
    if not runs_dir.is_dir():
        _fail(f"{runs_dir} is not a folder")
    keys = [k.strip() for k in by.split(",")]
    if not all(keys):
        _fail(f"--by {by!r}: an empty key; give comma-separated config keys")
    try:
        _check_out_file(out)
    except UsageError as exc:
        _fail(str(exc))
    from soarbench import store as st

    try:
        df = table_of(str(runs_dir), keys, first, last)
    except st.DuplicateRunError as exc:  # a run in two folders whose logs differ
        _fail(str(exc))
    except KeyError as exc:  # no such config column: or no run to have one
        if st.load_runs(str(runs_dir), status=st.COMPLETED).empty:
            _fail(f"no COMPLETED run under {runs_dir}")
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
    rtol: Annotated[float, typer.Option(
        help="Relative tolerance of the value columns q_value, info_value and omega "
             "(|a - b| <= rtol max(|a|, |b|)); 0, the default, compares them exactly. Every "
             "other column is always compared exactly.")] = 0.0,
) -> None:
    """Check that runs of the same config in two databases logged the same values.

    Every COMPLETED run of RUNS_A is compared with the COMPLETED run of RUNS_B that has its config
    hash, in every step and episode column but the timing ones. Runs COMPLETED on one side only,
    and damaged runs, are listed. Exit 1 if any differs, is one-sided or is damaged; a differing
    run is shown with the column, episode, step and the two values.
    """
    import math

    from soarbench import store as st
    from soarbench.compare import VALUE_COLUMNS, compare_run_dirs
    from soarbench.report.tables import to_markdown

    if not (math.isfinite(rtol) and rtol >= 0.0):
        _fail(f"--rtol {rtol}: must be a finite number >= 0 (0 compares every column exactly)")
    for d in (runs_a, runs_b):
        if not d.is_dir():
            _fail(f"{d} is not a folder")
    problems = 0
    done: dict[Path, set[str]] = {}
    for d in (runs_a, runs_b):  # damaged runs are named and left out of the comparison
        done[d] = set()
        for s in st.check_runs(d):
            if s.broken:
                typer.echo(f"damaged in {d}: {s.reason()}")
                problems += 1
            elif s.status == st.COMPLETED and s.config_hash:
                done[d].add(s.config_hash)
    df = compare_run_dirs(runs_a, runs_b, rtol)
    if df.empty and not problems:  # nothing in common: most likely the wrong pair of folders
        _fail(f"no COMPLETED run of {runs_a} ({len(done[runs_a])} COMPLETED) has the config "
              f"hash of a COMPLETED run of {runs_b} ({len(done[runs_b])} COMPLETED): nothing "
              "to compare")
    if not df.empty:
        typer.echo(to_markdown(df, digits=0))
    for d, other in ((runs_a, runs_b), (runs_b, runs_a)):
        for h in sorted(done[d] - done[other]):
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
    import numpy as np
    import yaml

    from soarbench import store as st
    from soarbench.build import load_agent
    from soarbench.gp import fit_pooled

    if n_starts < 1:
        _fail(f"--n-starts={n_starts} is out of range: must be an integer >= 1")
    sets, lines, kernel_forms = [], [], set()
    if seed < 0:
        _fail(f"--seed={seed} is out of range: must be an integer >= 0")
    try:
        _check_out_file(out)
    except UsageError as exc:
        _fail(str(exc))
    seen: dict[str, Path] = {}
    for run_path in run_paths:
        if not (run_path / st.RECORD).exists():
            _fail(f"{run_path} is not a run folder (no {st.RECORD})")
        state = st.check_run(run_path)
        if state.broken:
            _fail(f"{run_path} is damaged: {state.reason()}")
        rid = str(state.run_id)
        if rid in seen:  # pooled twice, its points would count twice in the summed NLML
            _fail(f"{run_path}: run {rid} is given twice ({seen[rid]}); give each run once")
        seen[rid] = run_path
        if state.status != st.COMPLETED:  # its checkpoint: the set after its last episode
            typer.echo(f"note: {run_path} is {state.status} ({state.episodes_done} episode(s) "
                       "done): its training set is the one after its last finished episode",
                       err=True)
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


# ---------------------------------------------------------------------------------------------
# tune: the fair test's coordinate search (soarbench.report.tuning holds the rule)
# ---------------------------------------------------------------------------------------------

def parse_coordinate(spec: str) -> list[list[str]]:
    """The options of one ``--coord``: ``key=a,b,c`` (one override each) or options of several
    overrides separated by ``|`` (``agent.gamma_thres=0.3 | agent.level_gain=sum``)."""
    if "|" in spec:
        options = [opt.split() for opt in spec.split("|")]
    else:
        key, sep, values = spec.partition("=")
        if not sep or not key.strip() or not values:
            raise UsageError(f"--coord {spec!r}: write key=a,b,c or 'k=v | k=v k2=v2'")
        options = [[f"{key.strip()}={v.strip()}"] for v in values.split(",")]
    if not options or any(not o or any("=" not in ov for ov in o) for o in options):
        raise UsageError(f"--coord {spec!r}: every option needs key=value overrides")
    for o in options:
        for ov in o:
            key = ov.split("=", 1)[0].lstrip("+~")
            if key in ("seed", "runs_dir", "force", "blas_threads") or key.startswith("hydra"):
                raise UsageError(f"--coord {spec!r}: {key} is not a setting of the learner "
                                 "(seeds come from --seeds; how to run is not tuned)")
    seen = [tuple(sorted(o)) for o in options]
    if len(set(seen)) < len(seen):
        raise UsageError(f"--coord {spec!r}: an option is listed twice")
    return options


def _with(base: list[str], option: list[str]) -> list[str]:
    """``base`` overrides with each key of ``option`` set to the option's value (keys compared
    without Hydra's +/~ prefixes; a key ``base`` adds with ``+`` keeps it in the option)."""
    def key(ov: str) -> str:
        return ov.split("=", 1)[0].lstrip("+~")

    added = {key(ov): ov[:len(ov) - len(ov.lstrip("+"))] for ov in base if ov.startswith("+")}
    keys = {key(ov) for ov in option}
    option = [ov if ov.startswith(("+", "~")) else added.get(key(ov), "") + ov for ov in option]
    return [ov for ov in base if key(ov) not in keys] + option


def _without_unread(setting: list[str], option: list[str]) -> list[str]:
    """``setting`` without the overrides carried over from the current one that its own config
    does not read (an option ``agent.rollout=none`` after ``agent.gamma_r=0.7``); the option's
    own keys stay, so one it does not read is refused as on the command line."""
    from hydra import compose, initialize_config_dir

    from soarbench.config import CONF_DIR, register_configs, unread_override

    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3", job_name="tune"):
        cfg = _checked(compose, setting)
    return [o for o in setting if o in option or unread_override(cfg, o) is None]


def _trial_hashes(overrides: list[str], seeds: list[int]) -> list[str]:
    """The config hash of each seed's trial of ``overrides`` (validated; UsageError if bad)."""
    jobs, _, _ = expand_jobs([*overrides, f"seed={','.join(map(str, seeds))}"])
    by_seed = {j.cfg.seed: j.config_hash for j in jobs}
    if len(jobs) != len(seeds):
        raise UsageError(f"{' '.join(overrides)}: sweeps a value; a tuning option is one config")
    return [by_seed[s] for s in seeds]


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
             options_metavar="[OPTIONS] [OVERRIDES]...")
def tune(
    ctx: typer.Context,
    coord: Annotated[list[str], typer.Option(
        "--coord", help="One coordinate's options, searched in the order given (repeatable): "
                        "key=a,b,c or 'k=v | k=v k2=v2'.")],
    seeds: Annotated[str, typer.Option(help="Tuning seeds a..b (1000 and up).")] = "1000..1002",
    episodes: Annotated[str, typer.Option(
        help="Late-episode window a..b of the tie-breaking energy gain.")] = "41..50",
    out: Annotated[Path | None, typer.Option(
        help="Write the search's log here (Markdown; the same as JSON beside it).")] = None,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Print each coordinate's trials, run nothing.")] = False,
) -> None:
    """Coordinate search on tuning seeds: OVERRIDES fix the starting config (one learner).

    Each coordinate's options are tried from the current setting (itself one of them), every
    option on every seed (trials found by config hash are not rerun), and the decision rule of
    docs/tuning/fair_test_plan.md picks the coordinate's value before the next one: successes
    per trial, kept unless beaten by more than one SE of the per-seed paired differences.
    """
    import subprocess

    import numpy as np
    import pandas as pd

    from soarbench import store as st
    from soarbench.report.tables import to_markdown
    from soarbench.report.tuning import decide, trial_objectives

    try:
        a, b = (int(v) for v in seeds.split(".."))
        first, last = (int(v) for v in episodes.split(".."))
    except ValueError:
        _fail(f"--seeds {seeds!r} / --episodes {episodes!r}: write a..b with integers")
    for flag, (lo, hi) in (("--seeds", (a, b)), ("--episodes", (first, last))):
        if lo > hi:
            _fail(f"{flag} {lo}..{hi}: empty range; a..b needs a <= b")
    try:
        _check_out_file(out)
    except UsageError as exc:
        _fail(str(exc))
    seed_list = list(range(a, b + 1))
    if len(seed_list) < 2 or a < 1000:
        _fail(f"--seeds {seeds}: need at least 2 tuning seeds, all 1000 or above (the report's "
              "seeds are below 1000)")
    args = expand_ranges(list(ctx.args))
    if any(ov.split("=", 1)[0].lstrip("+~") == "seed" for ov in args):
        _fail("tune takes its seeds from --seeds (tuning seeds 1000 and up); drop seed= from "
              "the overrides")
    hydra_ov = [ov for ov in args if ov.startswith("hydra")]
    current = [ov for ov in args if not ov.startswith("hydra")]  # seed= refused above
    try:
        coords = [parse_coordinate(c) for c in coord]
        jobs, _, _ = expand_jobs([*current, f"seed={a}"])
        if len(jobs) > 1:
            raise UsageError(f"{' '.join(current)}: sweeps a value ({len(jobs)} jobs); tune "
                             "searches from one config (one agent, one value per key): the "
                             "values to try go in --coord")
    except UsageError as exc:
        _fail(str(exc))
    n_episodes = jobs[0].cfg.experiment.episodes
    if not 1 <= first <= last <= n_episodes:
        _fail(f"--episodes {episodes}: the window must lie in 1..{n_episodes}, the episodes of "
              "each trial (experiment.episodes)")
    runs_dir = Path(jobs[0].cfg.runs_dir).resolve()
    log: list[dict[str, Any]] = []
    lines = [f"# Coordinate search: {' '.join(current)}", "",
             f"Seeds {seeds}; objective: successes per trial ({jobs[0].cfg.experiment.episodes} "
             f"episodes), ties broken by the mean energy gain per step over episodes {episodes}; "
             "an option replaces the current one only if it beats it by more than one SE of "
             "the per-seed paired differences.", "",
             "Command: `soarbench tune " + " ".join(
                 [*args, *(f"--coord '{c}'" for c in coord), f"--seeds {seeds}",
                  f"--episodes {episodes}"]) + "`", ""]
    for number, options in enumerate(coords, 1):
        settings, hashes = [current], []
        try:
            for opt in options:
                settings.append(_without_unread(_with(current, opt), opt))
            for s in settings:
                hashes.append(_trial_hashes(s, seed_list))
        except UsageError as exc:
            _fail(str(exc))
        uniq = [i for i, h in enumerate(hashes) if h not in hashes[:i]]
        settings, hashes = [settings[i] for i in uniq], [hashes[i] for i in uniq]
        typer.echo(f"coordinate {number}: {len(settings)} setting(s) x {len(seed_list)} seeds "
                   f"({' | '.join(' '.join(o) for o in options)})")
        if dry_run:
            continue
        keys = {ov.split("=", 1)[0] for opt in options for ov in opt}
        if len(keys) == 1 and all(len(opt) == 1 for opt in options):  # one sweep of one key
            key = keys.pop()
            values = ",".join(opt[0].split("=", 1)[1] for opt in options)
            launches = [_with(current, [f"{key}={values}"]), current]  # current: if not swept
        else:
            launches = settings
        for s in launches:  # trials already COMPLETED are skipped by train itself
            argv = [sys.executable, "-m", "soarbench", "train", *hydra_ov, *s,
                    f"seed={a}..{b}"]
            code = subprocess.call(argv)
            if code != 0:
                _fail(f"soarbench train {' '.join(argv[4:])} exited {code}; rerun tune to "
                      "resume (finished trials are kept)")
        ids = {h[:12] for hs in hashes for h in hs}
        try:
            eps = st.load_episodes(runs_dir, status="COMPLETED")
        except st.DuplicateRunError as exc:  # a run in two folders whose logs differ
            _fail(str(exc))
        obj = trial_objectives(eps[eps["run_id"].isin(ids)], first, last)
        try:
            succ = np.array([[obj.loc[h[:12], "successes"] for h in hs] for hs in hashes])
            gain = np.array([[obj.loc[h[:12], "late_gain"] for h in hs] for hs in hashes])
        except KeyError as exc:
            _fail(f"trial {exc.args[0]} has no COMPLETED run under {runs_dir}")
        decision = decide(succ, gain, current=0)
        rows = []
        for i, s in enumerate(settings):
            changed = [ov for ov in s if ov not in current] or ["(current)"]
            rows.append({"setting": " ".join(changed),
                         "successes per seed": " ".join(str(int(v)) for v in succ[i]),
                         "mean successes": succ[i].mean(), "late gain": gain[i].mean(),
                         "chosen": "yes" if i == decision.chosen else ""})
        lines += [f"## Coordinate {number}", "", to_markdown(pd.DataFrame(rows), digits=2), "",
                  f"Decision: {decision.reason}.", ""]
        log.append({"coordinate": number, "settings": settings, "seeds": seed_list,
                    "run_ids": [[h[:12] for h in hs] for hs in hashes],
                    "successes": succ.tolist(), "late_gain": gain.tolist(),
                    "chosen": decision.chosen, "reason": decision.reason})
        current = settings[decision.chosen]
        typer.echo(f"  -> {' '.join(current)} ({decision.reason})")
    if dry_run:
        raise typer.Exit(0)
    lines += ["## Result", "", f"`{' '.join(current)}`", ""]
    text = "\n".join(lines)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        st.atomic_write_bytes(out, text.encode())
        st.atomic_write_json(out.with_suffix(".json"), {"final": current, "coordinates": log})
    typer.echo(text)


@app.command()
def bench(
    out_dir: Annotated[Path, typer.Argument(
        help="Folder of the tables (make bench writes docs/bench).")] = Path("bench_results"),
    quick: Annotated[bool, typer.Option("--quick", help="Small sizes, for a smoke test.")] = False,
) -> None:
    """Run the benchmarks (benchmarks/run_all.py of a source checkout) into OUT_DIR."""
    import importlib
    import importlib.util

    sys.path.insert(0, str(Path.cwd()))
    try:
        found = importlib.util.find_spec("benchmarks.run_all") is not None
    except ModuleNotFoundError:
        found = False
    if not found:  # bad input (exit 2, one line): the command was given where it cannot run
        _fail("benchmarks are not importable from here: run soarbench bench from the root of "
              "a source checkout of soarbench")
    try:
        _check_writable(out_dir, "OUT_DIR")
    except UsageError as exc:
        _fail(str(exc))
    importlib.import_module("benchmarks.run_all").main(
        [str(out_dir), *(["--quick"] if quick else [])])


if __name__ == "__main__":
    app()
