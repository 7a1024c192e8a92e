"""From a ``train`` command line to its job list: ranges expanded, every job composed against the
typed schema, range-checked and named, before anything is launched."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from soarbench.cli.app import UsageError

RANGE_RE = re.compile(r"^(?P<key>[^=]+)=(?P<a>[^=]*?)\.\.(?P<b>[^=]*)$")
INT_RE = re.compile(r"^[+-]?\d+$")
NUM_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
MAX_JOBS = 10_000  # jobs of one command: a larger sweep is refused before it is expanded


def expand_ranges(args: list[str]) -> list[str]:
    """Rewrite every ``key=a..b`` (integers, a <= b) as the Hydra sweep ``key=a,a+1,...,b``."""
    out = []
    for arg in args:
        m = RANGE_RE.match(arg)
        if m is None:
            out.append(arg)
            continue
        key, a, b = m["key"], m["a"].strip(), m["b"].strip()
        if not (INT_RE.match(a) and INT_RE.match(b)):
            if NUM_RE.match(a) and NUM_RE.match(b):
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
    from soarbench.config import CONF_DIR, ConfigError, register_configs, validate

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
            if len(seeds) == 1 and INT_RE.match(seeds[0]):
                seeded.setdefault(rest, []).append((num, job_ov, int(seeds[0])))
                continue
            cfg = composed_and_checked(compose, [*hydra_ov, *job_ov])
            jobs.append(Job(num, list(job_ov), cfg, st.config_hash(cfg)))
        for rest, members in seeded.items():  # checked with a seed of its own (not seed 0,
            # which a deep-RL held-out trial seed may be), then with each seed
            base = composed_and_checked(compose, [*hydra_ov, *rest, f"seed={members[0][2]}"])
            for _, _ov, seed in members:  # the checks that read the seed, with each one: its
                try:  # range, a deep-RL run's held-out trial seed other than it (25 us a seed)
                    validate(dataclasses.replace(base, seed=seed))
                except ConfigError as exc:
                    raise UsageError(explain(exc)) from exc
            hashes = st.seed_hashes(base, [seed for _, _, seed in members])
            for (num, ov, seed), h in zip(members, hashes, strict=True):
                jobs.append(Job(num, list(ov), dataclasses.replace(base, seed=seed), h))
        launch_ov = _launch_form(compose, hydra_ov, task)  # every job composes; the base?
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
    return jobs, hydra_ov, launch_ov


def _launch_form(compose, hydra_ov: list[str], task) -> list[str]:
    """The task overrides as they are handed to Hydra's launch.

    Hydra composes a sweep's base config, its fixed overrides on the defaults of the swept keys,
    before any job. A fixed override that applies only under a swept value (``agent=ppo,dqn
    agent.sb3.total_steps=300``: the default agent has no sb3 node) stopped the launch there,
    though every job composes (``expand_jobs`` composed each). Such an override is handed over as
    a sweep of its one value, ``key=choice(value)``: Hydra leaves it out of the base and gives
    it to every job, so the jobs, their order and their configs are those already composed."""
    lines = [str(o.input_line) for o in task]
    if not any(o.is_sweep_override() for o in task):
        return lines

    def composes(fixed: list[str]) -> bool:
        try:
            compose("config", overrides=[*hydra_ov, *fixed])
            return True
        except Exception:  # noqa: BLE001 -- any failure here is Hydra's at launch
            return False

    fixed = [i for i, o in enumerate(task) if not o.is_sweep_override()]
    if composes([lines[i] for i in fixed]):
        return lines
    # the fixed overrides that fail on the base alone go as one-value sweeps (the others keep
    # their form: a group choice such as experiment=quick must stay in the base)
    alone = [i for i in fixed if not task[i].is_delete() and not composes([lines[i]])]
    given = list(lines)
    for i in alone:
        key, _, value = lines[i].partition("=")
        lines[i] = f"{key}=choice({value or repr('')})"
    swept = [str(o.input_line) for o in task if o.is_sweep_override()]
    if not composes([lines[i] for i in fixed if i not in alone]):  # failing only together
        raise UsageError(
            f"{' '.join(lines[i] for i in fixed)} do not apply together to the config without "
            f"the sweep {' '.join(swept)}, which Hydra composes first: launch one value of "
            "the sweep per command")
    # choice() cannot hold null, and its jobs get a quoted string unquoted (choice('1'): 1)
    lost = [given[i] for i in alone if _job_values([lines[i]]) != _job_values([given[i]])]
    if lost:
        raise UsageError(
            f"{' '.join(lost)}: does not apply to the config without the sweep "
            f"{' '.join(swept)}, which Hydra composes first, and Hydra cannot give it to every "
            "job as a one-value sweep (a null or a quoted string): launch one value of the "
            "sweep per command")
    return lines


def _job_values(lines: list[str]) -> list[list[tuple[str, str]]] | None:
    """The (key, value) of every override of every job Hydra's sweeper makes of ``lines``, in
    job order (None if they do not parse): ``key=choice('1')`` gives its jobs ``key=1``, an int,
    where ``key='1'`` gives the string."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    try:
        batches = BasicSweeper.split_arguments(parser.parse_overrides(lines), None)[0]
        return [[(o.get_key_element(), repr(o.value())) for o in parser.parse_overrides(job)]
                for job in batches]
    except Exception:  # noqa: BLE001 -- choice(null) does not parse
        return None


def composed_and_checked(compose, overrides: list[str]):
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
                             f"{j.cfg.agent.name} (thermal.kind={j.cfg.thermal.kind}) does not "
                             f"read {dropped}; sweep it in a command of the runs that read it")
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
