"""``soarbench tune``: the fair test's coordinate search (soarbench.report.tuning holds the
rule)."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from soarbench.cli.app import UsageError, app, fail
from soarbench.cli.console import check_out_file
from soarbench.cli.jobs import composed_and_checked, expand_jobs, expand_ranges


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
        cfg = composed_and_checked(compose, setting)
    return [o for o in setting if o in option or unread_override(cfg, o) is None]


MAX_REACHABLE = 64  # settings an option refused from the start is tried on (_refuse_bad_options)


def _reachable(start: list[str], earlier: list[list[list[str]]]):
    """The settings the search can stand at after the coordinates ``earlier``: the start first
    (then each combination of one option or none per earlier coordinate), made lazily."""
    import itertools

    for picks in itertools.product(*[[None, *options] for options in earlier]):
        setting = start
        try:
            for opt in picks:
                if opt is not None:
                    setting = _without_unread(_with(setting, opt), opt)
        except UsageError:  # a combination the search cannot reach
            continue
        yield setting


def _refuse_bad_options(start: list[str], coords: list[list[list[str]]], seed: int) -> None:
    """UsageError for an option no setting the search can reach accepts (an unknown key, a bad
    or out-of-range value), before any trial runs: a later coordinate's typo would otherwise
    stop the search only after the earlier coordinates' trials had run. Each option is tried
    from the start; one refused there is tried from the settings the earlier coordinates can
    lead to (a key read only after an earlier winner, agent.gamma_r after agent.rollout=greedy),
    at most MAX_REACHABLE of them (beyond, it is checked when the search gets there)."""
    for k, options in enumerate(coords):
        for opt in options:
            refused: UsageError | None = None
            for n, setting in enumerate(_reachable(start, coords[:k])):
                if n == MAX_REACHABLE:
                    refused = None
                    break
                try:
                    _trial_hashes(_without_unread(_with(setting, opt), opt), [seed])
                except UsageError as exc:
                    refused = refused or exc
                else:
                    refused = None
                    break
            if refused is not None:
                raise refused


def _run_train(argv: list[str]) -> tuple[int, int | None]:
    """Run one ``soarbench train`` command line: (its exit code, the signal tune got meanwhile).

    A Ctrl-C or SIGTERM to tune is passed on to the train and its workers (a hangup as a
    SIGTERM), and tune waits for them to record INTERRUPTED and print their summary. The train
    gets its own process group so that a terminal's Ctrl-C reaches it once, through tune, as it
    would reach a train started by hand. (subprocess.call SIGKILLed the train 0.25 s after a
    Ctrl-C, leaving runs RUNNING, and a SIGTERM to tune alone left the train training on,
    orphaned.)
    """
    import os
    import signal
    import subprocess

    got: list[int] = []
    unsent: list[int] = []  # got while the train was being started: no group to send to yet
    child: list[subprocess.Popen] = []

    def send(signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child[0].pid, signum)

    def forward(signum: int, frame: Any) -> None:
        got.append(signum)
        # a hangup (the terminal closed) reaches tune alone, the train being in its own group:
        # it is passed on as a SIGTERM, so the runs record INTERRUPTED (not left training on)
        signum = signal.SIGTERM if signum == signal.SIGHUP else signum
        if child:
            send(signum)
        else:
            unsent.append(signum)

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        child.append(subprocess.Popen(argv, process_group=0))
        while unsent:  # each once: one that comes from here on is sent by forward itself
            send(unsent.pop(0))
        code = child[0].wait()
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    return code, (got[0] if got else None)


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
    ties: Annotated[str, typer.Option(
        help="What ties in successes, so the late gain decides: every_seed (equal on every "
             "seed, the fair test's) or mean (equal means).")] = "every_seed",
) -> None:
    """Coordinate search on tuning seeds: OVERRIDES fix the starting config (one learner).

    Each coordinate's options are tried from the current setting (itself one of them), every
    option on every seed (trials found by config hash are not rerun), and the decision rule of
    docs/tuning/fair_test_plan.md picks the coordinate's value before the next one: successes
    per trial, kept unless beaten by more than one SE of the per-seed paired differences.
    """
    from soarbench import store as st
    from soarbench.report.tuning import TIES

    if ties not in TIES:
        fail(f"--ties {ties!r}: choose one of {', '.join(TIES)}")

    def span(flag: str, text: str) -> tuple[int, int]:
        try:
            lo, hi = (int(v) for v in text.split(".."))
        except ValueError:  # the line names the flag that is wrong, not both
            fail(f"{flag} {text!r}: write a..b with integers")
        return lo, hi

    a, b = span("--seeds", seeds)
    first, last = span("--episodes", episodes)
    for flag, (lo, hi) in (("--seeds", (a, b)), ("--episodes", (first, last))):
        if lo > hi:
            fail(f"{flag} {lo}..{hi}: empty range; a..b needs a <= b")
    try:
        check_out_file(out, beside=".json")
    except UsageError as exc:
        fail(str(exc))
    seed_list = list(range(a, b + 1))
    if len(seed_list) < 2 or a < 1000:
        fail(f"--seeds {seeds}: need at least 2 tuning seeds, all 1000 or above (the report's "
              "seeds are below 1000)")
    args = expand_ranges(list(ctx.args))
    if any(ov.split("=", 1)[0].lstrip("+~") == "seed" for ov in args):
        fail("tune takes its seeds from --seeds (tuning seeds 1000 and up); drop seed= from "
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
        _refuse_bad_options(current, coords, a)
    except UsageError as exc:
        fail(str(exc))
    n_episodes = jobs[0].cfg.experiment.episodes
    if not 1 <= first <= last <= n_episodes:
        fail(f"--episodes {episodes}: the window must lie in 1..{n_episodes}, the episodes of "
              "each trial (experiment.episodes)")
    runs_dir = Path(jobs[0].cfg.runs_dir).resolve()
    log: list[dict[str, Any]] = []
    lines = [f"# Coordinate search: {' '.join(current)}", "",
             f"Seeds {seeds}; objective: successes per trial ({jobs[0].cfg.experiment.episodes} "
             f"episodes), ties {TIES[ties]} "
             f"broken by the mean energy gain per step over episodes {episodes}; "
             "an option replaces the current one only if it beats it by more than one SE of "
             "the per-seed paired differences.", "",
             "Command: `soarbench tune " + " ".join(
                 [*args, *(f"--coord '{c}'" for c in coord), f"--seeds {seeds}",
                  f"--episodes {episodes}", *([f"--ties {ties}"] if ties != "every_seed"
                                              else [])]) + "`", ""]
    try:
        current = _search(coords, current, hydra_ov, seed_list, (a, b), (first, last), runs_dir,
                          ties, dry_run, lines, log)
    except KeyboardInterrupt:  # between two trains (a train passes its own Ctrl-C on)
        typer.echo("interrupted; rerun tune to resume (finished trials are kept)", err=True)
        raise typer.Exit(130) from None
    if dry_run:
        raise typer.Exit(0)
    lines += ["## Result", "", f"`{' '.join(current)}`", ""]
    text = "\n".join(lines)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        st.atomic_write_bytes(out, text.encode())
        st.atomic_write_json(out.with_suffix(".json"), {"final": current, "coordinates": log})
    typer.echo(text)


def _refuse_damaged(runs_dir: Path) -> None:
    """One line and exit 2 when a run under ``runs_dir`` is damaged (``store.damaged_runs``):
    the trials' objectives would miss it or count another run's rows."""
    from soarbench import store as st

    damaged = st.damaged_runs(runs_dir)
    if damaged:
        fail(f"{len(damaged)} damaged run(s) under {runs_dir}: {'; '.join(damaged.values())}"
             " (soarbench verify lists them; a trial's objective is not read past them)")


def _search(coords, current: list[str], hydra_ov: list[str], seed_list: list[int],
            seeds: tuple[int, int], window: tuple[int, int], runs_dir: Path, ties: str,
            dry_run: bool, lines: list[str], log: list[dict[str, Any]]) -> list[str]:
    """The coordinates in order from ``current``: each one's trials run (unless ``dry_run``),
    decided, its table added to ``lines`` and its record to ``log``; the final setting.

    A dry run decides a coordinate whose trials are all COMPLETED already (a search resumed)
    and goes on from its decision; it stops at the first coordinate with trials still to run,
    since the settings after it depend on its decision."""
    import numpy as np
    import pandas as pd

    from soarbench import store as st
    from soarbench.report.tables import to_markdown
    from soarbench.report.tuning import decide, trial_objectives

    a, b = seeds
    first, last = window
    _refuse_damaged(runs_dir)  # before any trial runs, not a coordinate later
    for number, options in enumerate(coords, 1):
        settings, hashes = [current], []
        try:
            for opt in options:
                settings.append(_without_unread(_with(current, opt), opt))
            for s in settings:
                hashes.append(_trial_hashes(s, seed_list))
        except UsageError as exc:
            fail(str(exc))
        as_is = all(s == _with(current, o) for s, o in zip(settings[1:], options, strict=True))
        uniq = [i for i, h in enumerate(hashes) if h not in hashes[:i]]
        settings, hashes = [settings[i] for i in uniq], [hashes[i] for i in uniq]
        named = [" ".join(ov for ov in s if ov not in current) or "(current)" for s in settings]
        typer.echo(f"coordinate {number}: {len(settings)} setting(s) x {len(seed_list)} seeds "
                   f"({' | '.join(named)})")
        if not dry_run:
            _launch_trials(options, settings, current, hydra_ov, as_is, a, b)
        ids = {h[:12] for hs in hashes for h in hs}
        if not dry_run:  # the trials just run, read through the checked loader as report does
            _refuse_damaged(runs_dir)
        try:
            eps = st.load_episodes(runs_dir, status="COMPLETED") if runs_dir.exists() else None
        except st.DuplicateRunError as exc:  # a run in two folders whose logs differ
            fail(str(exc))
        obj = (trial_objectives(eps[eps["run_id"].isin(ids)], first, last) if eps is not None
               and not eps.empty else pd.DataFrame(columns=["successes", "late_gain"]))
        missing = [h[:12] for hs in hashes for h in hs if h[:12] not in obj.index]
        if missing and dry_run:
            typer.echo(f"  {len(missing)} of {len(ids)} trial(s) to run; the coordinates after "
                       "this one start from its decision")
            break
        if missing:
            fail(f"trial {missing[0]} has no COMPLETED run under {runs_dir}")
        succ = np.array([[obj.loc[h[:12], "successes"] for h in hs] for hs in hashes])
        gain = np.array([[obj.loc[h[:12], "late_gain"] for h in hs] for hs in hashes])
        decision = decide(succ, gain, current=0, ties=ties)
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
    return current


def _launch_trials(options, settings, current, hydra_ov, as_is: bool, a: int, b: int) -> None:
    """Run one coordinate's trials (``soarbench train``, seeds a..b); trials already COMPLETED
    are skipped by train itself. Exits as tune on a signal or a failed train."""
    import signal

    from soarbench.runner import EXIT_SIGTERM

    keys = {ov.split("=", 1)[0] for opt in options for ov in opt}
    # one sweep of one key, unless an option dropped a carried-over key it does not read
    # (as_is false): a sweep sets every key for every job (as train documents), so that
    # trial would get another run id than the one decided on
    if len(keys) == 1 and all(len(opt) == 1 for opt in options) and as_is:
        key = keys.pop()
        values = ",".join(opt[0].split("=", 1)[1] for opt in options)
        launches = [_with(current, [f"{key}={values}"]), current]  # current: if not swept
    else:
        launches = settings
    for s in launches:  # trials already COMPLETED are skipped by train itself
        argv = [sys.executable, "-m", "soarbench", "train", *hydra_ov, *s,
                f"seed={a}..{b}"]
        code, signum = _run_train(argv)
        if signum is not None or code in (130, EXIT_SIGTERM):  # Ctrl-C, SIGTERM, hangup
            typer.echo("interrupted; rerun tune to resume (finished trials are kept)",
                       err=True)
            raise typer.Exit(EXIT_SIGTERM if signum == signal.SIGTERM else
                             128 + signal.SIGHUP if signum == signal.SIGHUP else
                             130 if signum is not None else code)
        if code == 2:  # train refused (bad input or a damaged trial): a rerun alone won't do
            fail(f"soarbench train {' '.join(argv[4:])} refused to run (exit 2, its line above): "
                 "mend what it names, then rerun tune (finished trials are kept)")
        if code != 0:
            fail(f"soarbench train {' '.join(argv[4:])} exited {code}; rerun tune to "
                  "resume (finished trials are kept)")
