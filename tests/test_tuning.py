"""The fair test's decision rule (soarbench.report.tuning) on tiny hand-computed arrays, and
``soarbench tune`` on tiny trials."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soarbench.cli import UsageError, app, parse_coordinate
from soarbench.report.tuning import (
    beats,
    decide,
    mean_ranks,
    paired_difference,
    trial_objectives,
)


def test_paired_difference_by_hand():
    # d = [2, 3, 0]: mean 5/3; sd = sqrt(((1/3)^2 + (4/3)^2 + (5/3)^2) / 2) = sqrt(7/3)
    mean, se = paired_difference(np.array([3, 5, 4]), np.array([1, 2, 4]))
    assert mean == pytest.approx(5 / 3)
    assert se == pytest.approx(np.sqrt(7 / 3) / np.sqrt(3))
    with pytest.raises(ValueError, match="at least 2 seeds"):
        paired_difference(np.array([1.0]), np.array([0.0]))


def test_beats_needs_more_than_one_standard_error():
    assert beats(np.array([3, 5, 4]), np.array([1, 2, 4]))  # 1.67 > 0.88
    assert not beats(np.array([4, 1, 2]), np.array([1, 2, 1]))  # d = [3,-1,1]: 1 < 2/sqrt(3)
    assert beats(np.array([2, 2, 2]), np.array([1, 1, 1]))  # SE 0, mean 1
    assert not beats(np.array([1, 1, 1]), np.array([1, 1, 1]))  # no difference


def test_decide_takes_the_largest_winning_difference_else_keeps_the_current():
    succ = np.array([[1, 2, 4], [3, 5, 4], [4, 5, 6]])  # options 1 and 2 both beat option 0
    gain = np.zeros((3, 3))
    assert decide(succ, gain, current=0).chosen == 2  # mean +2.67 against +1.67
    assert decide(np.array([[4, 1, 2], [1, 2, 1]]), np.zeros((2, 3)), current=1).chosen == 1


def test_late_gain_breaks_only_exact_ties_in_successes():
    succ = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0]])
    gain = np.array([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0], [9.0, 9.0, 9.0]])
    d = decide(succ, gain, current=0)
    assert d.chosen == 1 and "tied" in d.reason  # option 2 does not tie and does not beat
    assert decide(succ[:1].repeat(2, 0), np.array([[1.0, 2, 3], [1.5, 1, 3]]), 0).chosen == 0


def test_decision_rule_edge_cases_by_hand():
    """The rule's edges, each outcome worked out by hand (SE = sd(d, ddof=1) / sqrt(n))."""
    zeros = np.zeros((2, 2))
    # one seed: no SE, refused rather than decided
    with pytest.raises(ValueError, match="at least 2 seeds"):
        decide(np.array([[0], [5]]), np.zeros((2, 1)), current=0)
    # all differences equal: SE 0; +1 on every seed beats, -1 and 0 do not
    assert decide(np.array([[1, 2, 3], [2, 3, 4]]), np.zeros((2, 3)), current=0).chosen == 1
    assert decide(np.array([[2, 3, 4], [1, 2, 3]]), np.zeros((2, 3)), current=0).chosen == 0
    # "more than" one SE: d = [0, 2] has mean 1, sd sqrt(2), SE sqrt(2) / sqrt(2) = 1: kept;
    # d = [0, 0, 3]: mean 1, sd sqrt((1 + 1 + 4) / 2) = sqrt(3), SE 1: kept
    assert decide(np.array([[3, 3], [3, 5]]), zeros, current=0).chosen == 0
    assert decide(np.array([[1, 1, 1], [1, 1, 4]]), np.zeros((2, 3)), current=0).chosen == 0
    # d = [1, 2]: mean 1.5, SE 0.5: beats; the current need not be row 0
    assert decide(np.array([[4, 6], [3, 4]]), zeros, current=1).chosen == 0
    # two winners of equal mean successes (+1, SE 0 both): the late gain's mean difference
    # picks (+2 against +1); equal in both, the first listed
    succ = np.array([[0, 0], [1, 1], [1, 1]])
    assert decide(succ, np.array([[0.0, 0], [1, 1], [2, 2]]), current=0).chosen == 2
    assert decide(succ, np.zeros((3, 2)), current=0).chosen == 1
    # a winner in successes beats a larger late gain of a tied option
    d = decide(np.array([[0, 0], [0, 0], [1, 1]]), np.array([[0.0, 0], [9, 9], [0, 0]]), 0)
    assert d.chosen == 2 and "successes +1.00" in d.reason
    # tied successes on every seed: gain d = [1, 3], mean 2, SE 1 -> beats; gain d = [0, 2]
    # (mean 1 = SE 1) does not
    tie = np.array([[2, 1], [2, 1]])
    assert decide(tie, np.array([[0.0, 0], [1, 3]]), current=0).chosen == 1
    assert decide(tie, np.array([[0.0, 0], [0, 2]]), current=0).chosen == 0
    # equal mean successes but not seed by seed (d = [1, -1]) is no exact tie: the late gain,
    # +10 on both seeds, is not consulted and the current stays
    assert decide(np.array([[1, 2], [2, 1]]), np.array([[0.0, 0], [10, 10]]), 0).chosen == 0
    # a NaN late gain (no finite window) never wins a tie
    assert decide(tie, np.array([[0.0, 0], [np.nan, 5]]), current=0).chosen == 0


def test_mean_ranks_by_hand():
    a = np.array([[2, 0], [5, 0], [1, 0]])  # ranks 2, 1, 3
    b = np.array([[3, 1], [3, 2], [0, 0]])  # equal successes: late gain decides: 2, 1, 3
    assert mean_ranks([a, b]).tolist() == [2.0, 1.0, 3.0]
    tie = np.array([[1, 1], [1, 1], [0, 0]])
    assert mean_ranks([tie]).tolist() == [1.5, 1.5, 3.0]


def test_trial_objectives_count_successes_and_average_the_window():
    eps = pd.DataFrame({
        "run_id": ["a"] * 4 + ["b"] * 2,
        "episode": [1, 2, 3, 4, 1, 2],
        "termination": ["success", "crash", "success", "timeout", "success", "success"],
        "mean_energy_gain_per_step": [1.0, 2.0, 3.0, 5.0, 0.0, 0.0],
    })
    obj = trial_objectives(eps, 3, 4)
    assert obj.loc["a"].tolist() == [2, 4.0]  # run b never reached episode 4: left out
    assert list(obj.index) == ["a"]


def test_coordinate_syntax():
    assert parse_coordinate("agent.alpha=0.1,0.5") == [["agent.alpha=0.1"], ["agent.alpha=0.5"]]
    assert parse_coordinate("a.b=1 | c.d=2 e.f=3") == [["a.b=1"], ["c.d=2", "e.f=3"]]
    for bad in ("agent.alpha", "=1,2", "a.b=1 | oops"):
        with pytest.raises(UsageError):
            parse_coordinate(bad)


@pytest.mark.slow
def test_tune_runs_each_option_on_each_seed_and_logs_the_rule(tmp_path):
    """Two coordinates of tiny trials: every trial COMPLETED, the log's numbers are the runs'
    own, a second call reruns nothing."""
    from soarbench import store as st
    from soarbench.config import AgentConfig

    current_alpha = AgentConfig.alpha  # the search starts from the defaults: one option is them
    args = ["tune", "agent=epsilon_greedy", "experiment=quick", "experiment.episodes=3",
            "experiment.max_steps=12", f"runs_dir={tmp_path / 'runs'}",
            "--coord", f"agent.alpha=0.15,{current_alpha}",
            "--coord", "agent.epsilon=0.2 | agent.lam=0.4",
            "--seeds", "1000..1001", "--episodes", "2..3", "--out", str(tmp_path / "log.md")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    log = json.loads((tmp_path / "log.json").read_text())
    eps = st.load_episodes(tmp_path / "runs")
    runs = st.load_runs(tmp_path / "runs")
    # 2 settings, then the winner and 2 more: 4 settings x 2 seeds
    assert len(runs) == 4 * 2 and set(runs["status"]) == {"COMPLETED"}
    for c in log["coordinates"]:
        for ids, succ in zip(c["run_ids"], c["successes"], strict=True):
            for rid, s in zip(ids, succ, strict=True):
                mine = eps[eps["run_id"] == rid]
                assert s == (mine["termination"] == "success").sum()
    last = log["coordinates"][-1]
    assert log["final"] == last["settings"][last["chosen"]]
    assert last["settings"][0] == log["coordinates"][0]["settings"][log["coordinates"][0]["chosen"]]
    # the log's command reruns the same search (its --episodes window included)
    assert "--seeds 1000..1001 --episodes 2..3`" in (tmp_path / "log.md").read_text()
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("episodes.parquet")}
    assert CliRunner().invoke(app, args).exit_code == 0
    assert {p: p.stat().st_mtime_ns for p in before} == before


def test_a_dry_run_goes_on_from_the_decisions_its_finished_trials_allow(tmp_path, monkeypatch):
    """A dry run decides each coordinate whose trials are all COMPLETED and goes on from its
    winner, as the search did (it used to list every coordinate from the start setting); it
    stops at the first coordinate with trials to run. A Ctrl-C between trains (here while the
    episodes load) ends tune with 130 and its resume hint, not Click's "Aborted!" and 1."""
    from soarbench import store as st
    from soarbench.config import AgentConfig

    runs = tmp_path / "runs"
    base = ["tune", "agent=epsilon_greedy", "experiment=quick", "experiment.episodes=3",
            "experiment.max_steps=12", f"runs_dir={runs}", "--seeds", "1000..1001",
            "--episodes", "2..3"]
    coords = ["--coord", f"agent.alpha=0.15,{AgentConfig.alpha}",
              "--coord", "agent.epsilon=0.2 | agent.lam=0.4"]
    res = CliRunner().invoke(app, [*base, *coords, "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "coordinate 1: 2 setting(s)" in res.output and "4 of 4 trial(s) to run" in res.output
    assert "coordinate 2" not in res.output and not runs.exists()  # nothing run, nothing made
    res = CliRunner().invoke(app, [*base, *coords, "--out", str(tmp_path / "log.md")])
    assert res.exit_code == 0, res.output
    searched = [ln for ln in res.output.splitlines() if ln.startswith("  -> ")]
    assert len(searched) == 2
    res = CliRunner().invoke(app, [*base, *coords, "--dry-run"])
    assert res.exit_code == 0, res.output
    assert [ln for ln in res.output.splitlines() if ln.startswith("  -> ")] == searched
    # a third coordinate never run: from the final setting (its trials are there), then the stop
    res = CliRunner().invoke(app, [*base, *coords, "--coord", "agent.lam=0.6,0.7", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[-2].startswith("coordinate 3: 3 setting(s)")
    assert res.output.splitlines()[-1].startswith("  4 of 6 trial(s) to run")

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(st, "load_episodes", ctrl_c)
    res = CliRunner().invoke(app, [*base, *coords])
    assert res.exit_code == 130, res.output
    assert res.output.strip().splitlines()[-1] == (
        "interrupted; rerun tune to resume (finished trials are kept)")


def test_tune_refuses_the_report_seeds(tmp_path):
    res = CliRunner().invoke(app, ["tune", "agent=epsilon_greedy", "--coord", "agent.alpha=0.1",
                                   "--seeds", "0..2", f"runs_dir={tmp_path}"])
    assert res.exit_code == 2 and "1000 or above" in res.output
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("flags, words", [
    (["--seeds", "1001..1000"], ["--seeds 1001..1000", "empty range"]),
    (["--episodes", "3..2"], ["--episodes 3..2", "empty range"]),
    # the line names the one flag that is not a..b (it named both)
    (["--seeds", "1000"], ["error: --seeds '1000': write a..b with integers"]),
    (["--episodes", "1..x"], ["error: --episodes '1..x': write a..b with integers"]),
    # the default window 41..50 beyond trials of 3 episodes: refused before any trial runs
    ([], ["--episodes 41..50", "1..3", "experiment.episodes"]),
])
def test_tune_refuses_an_empty_or_unreachable_window_before_running(tmp_path, flags, words):
    res = CliRunner().invoke(app, ["tune", "agent=epsilon_greedy", "experiment=quick",
                                   "experiment.episodes=3", "--coord", "agent.alpha=0.1",
                                   f"runs_dir={tmp_path / 'runs'}", *flags])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.output
    for w in words:
        assert w in lines[0], lines[0]
    other = "--episodes" if "--seeds" in flags else "--seeds"
    assert other not in lines[0]
    assert not any(tmp_path.iterdir())


def test_a_tuning_option_that_switches_mode_drops_the_keys_it_no_longer_reads(tmp_path):
    """From agent.gamma_r=0.6, the option agent.rollout=none reads no gamma_r: the carried-over
    key is dropped (it would be refused on the command line); the option's own keys stay."""
    from soarbench.cli.tune import _with, _without_unread

    current = ["agent=egp_full", "agent.gamma_r=0.6"]
    none, greedy = ["agent.rollout=none"], ["agent.rollout=greedy"]
    assert _without_unread(_with(current, none), none) == ["agent=egp_full", "agent.rollout=none"]
    assert _without_unread(_with(current, greedy), greedy) == [*current, "agent.rollout=greedy"]
    own = ["agent.rollout=none", "agent.level_gain=sum"]  # its own unread key: kept, refused later
    assert "agent.level_gain=sum" in _without_unread(_with(current, own), own)
    res = CliRunner().invoke(app, ["tune", *current, "--coord", "agent.rollout=none | "
                                   "agent.rollout=greedy", f"runs_dir={tmp_path / 'runs'}",
                                   "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "coordinate 1: 3 setting(s)" in res.output
    res = CliRunner().invoke(app, ["tune", *current, "--coord", "agent.rollout=greedy | "
                                   "agent.rollout=none agent.level_gain=sum",
                                   f"runs_dir={tmp_path / 'runs'}",
                                   "--dry-run"])
    assert res.exit_code == 2 and "no agent of this command reads agent.level_gain" in res.output


def _tune_processes(marker: str) -> list[int]:
    """Pids of live processes whose command line holds ``marker`` (this test's runs_dir)."""
    from pathlib import Path

    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit() and int(p.name) != os.getpid():
            try:
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                state = (p / "stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if marker in cmd and state != "Z":
                pids.append(int(p.name))
    return pids


@pytest.mark.parametrize("when", ["while starting", "just started"])
def test_a_signal_as_the_train_starts_reaches_it_once(monkeypatch, when):
    """A SIGTERM that comes while the train is being started is sent once the train is there;
    one that comes right after it started (its handler runs between the Popen's return and the
    check for one that came while starting) was sent twice: by the handler, and again by that
    check (got was not empty). A train takes a second signal as a second Ctrl-C (it then skips
    recording its dead jobs). The handler is called where the signal would be handled."""
    import signal
    import subprocess
    import sys

    from soarbench.cli import tune as tune_cli

    sent: list[tuple[int, int]] = []

    class Train:
        pid = 4242

        def __init__(self, argv, process_group=None):
            assert process_group == 0
            if when == "while starting":
                signal.getsignal(signal.SIGTERM)(signal.SIGTERM, None)

        def wait(self):
            return 143

    def profile(frame, event, arg):  # the handler runs right after child.append(Train(...))
        if (when == "just started" and event == "c_return" and not sent
                and frame.f_code.co_name == "_run_train"
                and getattr(arg, "__name__", "") == "append"
                and isinstance(getattr(arg, "__self__", None), list)
                and any(isinstance(x, Train) for x in arg.__self__)):
            signal.getsignal(signal.SIGTERM)(signal.SIGTERM, None)

    monkeypatch.setattr(subprocess, "Popen", Train)
    monkeypatch.setattr(os, "killpg", lambda pid, signum: sent.append((pid, signum)))
    sys.setprofile(profile)
    try:
        got = tune_cli._run_train(["train"])
    finally:
        sys.setprofile(None)
    assert got == (143, signal.SIGTERM)
    assert sent == [(4242, signal.SIGTERM)]


def test_a_hangup_of_tune_stops_its_train_as_a_sigterm(monkeypatch):
    """The train runs in its own process group, so a terminal's hangup reaches tune alone: it
    ended tune and left the train training on, orphaned. It is passed on as a SIGTERM (the runs
    record INTERRUPTED), and tune's handlers are restored after."""
    import signal
    import subprocess

    from soarbench.cli import tune as tune_cli

    sent: list[tuple[int, int]] = []

    class Train:
        pid = 4343

        def __init__(self, argv, process_group=None):
            assert process_group == 0

        def wait(self):
            signal.getsignal(signal.SIGHUP)(signal.SIGHUP, None)  # the terminal closes
            return 143

    monkeypatch.setattr(subprocess, "Popen", Train)
    monkeypatch.setattr(os, "killpg", lambda pid, signum: sent.append((pid, signum)))
    before = signal.getsignal(signal.SIGHUP)
    assert tune_cli._run_train(["train"]) == (143, signal.SIGHUP)
    assert sent == [(4343, signal.SIGTERM)]
    assert signal.getsignal(signal.SIGHUP) == before


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM to tune", "Ctrl-C"])
def test_an_interrupted_search_stops_its_trials_and_resumes(tmp_path, how):
    """A SIGTERM to tune's pid (a scheduler, kill) and a Ctrl-C (SIGINT to the terminal's
    process group) stop the train it runs: no trial trains on (before: the SIGTERM left the child
    orphaned, training; the Ctrl-C SIGKILLed it 0.25 s later, its runs left RUNNING), the runs
    record INTERRUPTED, tune exits 143 / 130; rerun, the search resumes and completes."""
    import contextlib
    import signal
    import subprocess
    import sys
    import time

    from soarbench import store as st

    runs = tmp_path / "runs"
    argv = [sys.executable, "-m", "soarbench", "tune", "agent=epsilon_greedy",
            "experiment=quick", "experiment.episodes=300", "experiment.max_steps=4",
            f"runs_dir={runs}", "--coord", "agent.alpha=0.15", "--seeds", "1000..1001",
            "--episodes", "1..2", "--out", str(tmp_path / "log.md")]
    err_file = (tmp_path / "stderr.txt").open("wb")  # a pipe would wait for an orphan too
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err_file,
                            start_new_session=True,  # its own group: the test's Ctrl-C target
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until a trial is under way
            recs = [st.read_json(p) or {} for p in runs.glob(f"*/*/{st.RECORD}")]
            if any(r.get("status") == "RUNNING" and r.get("episodes_done", 0) >= 1
                   for r in recs):
                break
            time.sleep(0.2)
        else:
            pytest.fail("no trial started")
        if how == "Ctrl-C":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        proc.wait(timeout=120)
        err = (tmp_path / "stderr.txt").read_text()
        left = _tune_processes(str(runs))  # at once: tune is gone only after its trials
        assert not left, f"processes still running: {left}"
        assert proc.returncode == (130 if how == "Ctrl-C" else 143), err[-2000:]
        assert "interrupted" in err.splitlines()[-1]
        states = [st.check_run(p.parent) for p in runs.glob(f"*/*/{st.RECORD}")]
        status = {str((s.record or {}).get("status")) for s in states}
        assert "INTERRUPTED" in status and status <= {"INTERRUPTED", "COMPLETED"}, status
        assert not (tmp_path / "log.md").exists()  # the log is the finished search's
    finally:
        # what the old code left behind: the train and its workers, in tune's process group
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    res = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    log = json.loads((tmp_path / "log.json").read_text())
    eps = st.load_episodes(runs, status="COMPLETED")
    (coord,) = log["coordinates"]
    for ids, succ in zip(coord["run_ids"], coord["successes"], strict=True):
        for rid, s in zip(ids, succ, strict=True):
            mine = eps[eps["run_id"] == rid]
            assert len(mine) == 300 and s == (mine["termination"] == "success").sum()


@pytest.mark.parametrize("later, words", [
    ("agent.gamma=2", "error: agent.gamma=2.0 is out of range: must lie in [0, 1]"),
    ("agent.epsilon=0.2 | agent.nope=1", "error: unknown config key 'agent.nope'"),
])
def test_a_bad_option_of_a_later_coordinate_is_refused_before_any_trial(tmp_path, later, words):
    """Before, coordinate 1's trials ran (and were written) before coordinate 2's bad value was
    refused."""
    res = CliRunner().invoke(app, ["tune", "agent=epsilon_greedy", "experiment=quick",
                                   "experiment.episodes=2", "experiment.max_steps=5",
                                   f"runs_dir={tmp_path / 'runs'}", "--coord", "agent.alpha=0.15",
                                   "--coord", later, "--episodes", "1..2",
                                   "--out", str(tmp_path / "log.md")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith(words), res.output
    assert not any(tmp_path.iterdir())


def test_an_option_read_only_after_an_earlier_winner_is_not_refused_up_front():
    """agent.gamma_r is read under agent.rollout=greedy, not under none: from the start alone it
    is refused, after a coordinate that can choose greedy it is not."""
    from soarbench.cli.tune import _refuse_bad_options

    start = ["agent=egp_full", "agent.rollout=none"]
    gamma_r = [["agent.gamma_r=0.5"]]
    with pytest.raises(UsageError, match="agent.gamma_r"):
        _refuse_bad_options(start, [gamma_r], 1000)
    _refuse_bad_options(start, [[["agent.rollout=greedy"]], gamma_r], 1000)
    with pytest.raises(UsageError, match="agent.gamma_r"):  # nothing earlier reads it either
        _refuse_bad_options(start, [[["agent.alpha=0.3"]], gamma_r], 1000)


@pytest.mark.slow
def test_a_one_key_coordinate_that_drops_a_carried_over_key_runs_the_trials_it_decides_on(
        tmp_path):
    """``agent.selection=epsilon,energy`` from ``agent.epsilon=0.2``: the energy option reads no
    epsilon, so its trial is the one without it. Before, the coordinate was launched as one
    sweep, which sets agent.epsilon=0.2 for every job (another run id), and the search stopped:
    "trial ... has no COMPLETED run", after training the wrong trials."""
    from soarbench import store as st
    from soarbench.cli.tune import _trial_hashes

    runs = tmp_path / "runs"
    start = ["agent=epsilon_greedy", "agent.epsilon=0.2", "experiment=quick",
             "experiment.episodes=2", "experiment.max_steps=5", f"runs_dir={runs}"]
    res = CliRunner().invoke(app, ["tune", *start, "--coord", "agent.selection=epsilon,energy",
                                   "--seeds", "1000..1001", "--episodes", "1..2",
                                   "--out", str(tmp_path / "log.md")])
    assert res.exit_code == 0, res.output
    (coord,) = json.loads((tmp_path / "log.json").read_text())["coordinates"]
    energy = [o for o in start if o != "agent.epsilon=0.2"] + ["agent.selection=energy"]
    assert coord["settings"][-1] == energy
    assert coord["run_ids"][-1] == [h[:12] for h in _trial_hashes(energy, [1000, 1001])]
    assert set(st.load_runs(runs)["status"]) == {"COMPLETED"}


def test_the_mean_reading_of_a_tie_lets_the_late_gain_decide_equal_means():
    """Option 1 (successes 0 0 2) ties the current 0 1 1 in the mean, not on every seed; its late
    gain is +3 on every seed (SE 0). Under the fair test's reading the current option stays,
    under the mean reading option 1 wins; an option better in successes wins under both."""
    succ = np.array([[0, 1, 1], [0, 0, 2]])
    gain = np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 3.0]])
    assert decide(succ, gain, current=0).chosen == 0
    d = decide(succ, gain, current=0, ties="mean")
    assert d.chosen == 1 and "tied in the mean" in d.reason and "+3.00" in d.reason
    better = np.array([[0, 1, 1], [2, 3, 3]])  # +2 on every seed
    assert decide(better, -gain, 0).chosen == decide(better, -gain, 0, ties="mean").chosen == 1
    with pytest.raises(ValueError, match="ties must be one of"):
        decide(succ, gain, current=0, ties="median")
    res = CliRunner().invoke(app, ["tune", "agent=epsilon_greedy", "--coord", "agent.alpha=0.5",
                                   "--ties", "median", "--dry-run"])
    assert res.exit_code == 2 and res.output.strip().splitlines() == [
        "error: --ties 'median': choose one of every_seed, mean"]


def test_the_committed_searches_under_both_readings_of_a_tie():
    """docs/tuning/fair_test.md section 10: re-deciding every coordinate of the five searches of
    section 2 (made under the every-seed reading), the two readings differ only at egp_full's
    coordinate 1 (alpha 0.8, 0 0 2 against 0 1 1, late gain +2.59 against an SE of 2.43); the
    search rerun with --ties mean took the other branch there and decides alike under both
    readings after it."""
    from pathlib import Path

    tuning = Path(__file__).resolve().parents[1] / "docs" / "tuning"
    differ = []
    for log in sorted(tuning.glob("fair_*.json")):
        reading = "mean" if log.stem.endswith("_mean_ties") else "every_seed"
        for c in json.loads(log.read_text())["coordinates"]:
            succ, gain = np.array(c["successes"]), np.array(c["late_gain"])
            chosen = {r: decide(succ, gain, 0, r).chosen for r in ("every_seed", "mean")}
            assert chosen[reading] == c["chosen"], (log.name, c["coordinate"])
            if chosen["mean"] != chosen["every_seed"]:
                differ.append((log.stem, c["coordinate"], chosen["every_seed"], chosen["mean"]))
    assert differ == [("fair_egp_full", 1, 0, 2), ("fair_egp_full_mean_ties", 1, 0, 2)]
    mean, se = paired_difference(gain_of("fair_egp_full", 1, tuning)[2],
                                 gain_of("fair_egp_full", 1, tuning)[0])
    assert round(mean, 2) == 2.59 and round(se, 2) == 2.43


def gain_of(stem: str, coordinate: int, tuning) -> np.ndarray:
    """(options, seeds) late gains of one coordinate of a committed search log."""
    log = json.loads((tuning / f"{stem}.json").read_text())
    return np.array(log["coordinates"][coordinate - 1]["late_gain"])


def _shared_constants_script():
    """scripts/shared_constants.py loaded as a module (scripts/ is not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "shared_constants.py"
    spec = importlib.util.spec_from_file_location("shared_constants", path)
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_protocol_a_shared_constants_under_both_readings_of_a_tie(capsys):
    """docs/tuning/fair_test.md sections 2b and 10: the shared constants over the five searches
    are alpha 0.8, gamma 0.97, today's lambda (a tie of 0.8 and 0.95 at mean rank 1.6) and ten
    times the fitted noise; with egp_full's search under the mean reading in place of its own
    (its explicit start values read as the defaults they were), lambda 0.95 wins (1.4 to 1.6)."""
    root = Path(__file__).resolve().parents[1]
    script = _shared_constants_script()
    tuning = root / "docs" / "tuning"
    others = [str(tuning / f"fair_{a}.json")
              for a in ("egp_greedy", "epsilon_greedy", "igp_full", "sparse_egp")]

    def chosen() -> dict[str, str]:
        lines = capsys.readouterr().out.strip().splitlines()
        return {ln.split(":")[0]: ln.rsplit("-> ", 1)[1] for ln in lines}

    script.main([str(tuning / "fair_egp_full.json"), *others])
    assert chosen() == {"agent.alpha": "0.8", "agent.gamma": "0.97",
                        "agent.lam": "default (tie)", "gp.noise_var": "2930.1585969019425"}
    script.main([str(tuning / "fair_egp_full_mean_ties.json"), *others],
                frozenset({"agent.alpha=0.5", "agent.gamma=0.9"}))
    assert chosen() == {"agent.alpha": "0.8", "agent.gamma": "0.97", "agent.lam": "0.95",
                        "gp.noise_var": "2930.1585969019425"}


def test_protocol_a_refuses_two_searches_of_one_learner():
    """The shared constants are a mean rank over the learners, one search each: the glob
    docs/tuning/fair_*.json also takes egp_full's second search (fair_egp_full_mean_ties.json),
    which would count egp_full twice, so two logs of one agent are refused in one line."""
    root = Path(__file__).resolve().parents[1]
    script = _shared_constants_script()
    logs = sorted(str(p) for p in (root / "docs" / "tuning").glob("fair_*.json"))
    assert any(p.endswith("fair_egp_full_mean_ties.json") for p in logs)
    with pytest.raises(SystemExit, match="two searches of egp_full"):
        script.main(logs)


def test_tune_dry_run_names_every_setting_it_counts(tmp_path):
    """The count and the list agree: the current setting is one of the settings run."""
    from soarbench.config import AgentConfig

    other = 0.15 if AgentConfig.alpha != 0.15 else 0.5
    res = CliRunner().invoke(app, ["tune", "agent=epsilon_greedy", "experiment=quick",
                                   "experiment.episodes=3", f"runs_dir={tmp_path / 'runs'}",
                                   "--coord", f"agent.alpha={other},{AgentConfig.alpha}",
                                   "--seeds", "1000..1001", "--episodes", "2..3", "--dry-run"])
    assert res.exit_code == 0, res.output
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("coordinate 1:")]
    assert line == (f"coordinate 1: 2 setting(s) x 2 seeds ((current) | agent.alpha={other})")
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
