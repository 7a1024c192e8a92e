"""The runner: row semantics, resume after SIGKILL, launchers, failures, liveness, start states."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soarbench import build
from soarbench import runner as rn
from soarbench import store as st
from soarbench.cli import app
from soarbench.config import RunConfig
from tests._compose import compose

cli = CliRunner()
QUICK = ["experiment=quick"]


def _train(*args: str):
    res = cli.invoke(app, ["train", *args])
    return res


def _logs(run_dir) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(steps, episodes) of a finished run without the timing columns."""
    s = pd.read_parquet(Path(run_dir) / "steps.parquet")
    e = pd.read_parquet(Path(run_dir) / "episodes.parquet")
    return (s.drop(columns=[c for c in st.TIMING_COLUMNS if c in s]),
            e.drop(columns=[c for c in st.TIMING_COLUMNS if c in e]))


def _assert_same_logs(a_dir, b_dir) -> None:
    for a, b in zip(_logs(a_dir), _logs(b_dir), strict=True):
        assert len(a) > 0
        pd.testing.assert_frame_equal(a, b, check_exact=True)


def _by_run_id(runs_dir) -> dict[str, str]:
    df = st.load_runs(runs_dir)
    assert set(df.status) == {st.COMPLETED}, df[["run_id", "status", "error"]]
    return dict(zip(df.run_id, df.path, strict=True))


# ---------------------------------------------------------------------------------------------
# Row semantics, with a throwaway scripted agent (test-only)
# ---------------------------------------------------------------------------------------------

class ScriptedAgent:
    """Decision j of the run takes action j % 9 and reports q_value = j: rows are checkable."""

    def __init__(self):
        self.j, self.n_obs, self.bv_size = 0, 0, 0
        self.last_decision: dict = {}

    def _decide(self) -> int:
        self.j += 1
        self.last_decision = {"q_value": float(self.j), "info_value": -float(self.j),
                              "omega": 0.5, "decision_ms": 0.0}
        return self.j % 9

    def begin_episode(self, obs, info) -> int:
        return self._decide()

    def observe(self, reward, obs, info, terminal, truncated):
        self.n_obs += 1
        return None if terminal or truncated else self._decide()

    def state_dict(self):
        return {"counts": np.array([self.j, self.n_obs])}, {"kind": "scripted"}

    def load_state_dict(self, arrays, meta):
        self.j, self.n_obs = (int(v) for v in arrays["counts"])


def test_step_rows_pair_each_action_with_the_decision_that_chose_it(tmp_path, monkeypatch):
    monkeypatch.setattr(build, "make_agent", lambda cfg, lookahead: ScriptedAgent())
    cfg = compose("agent=random", "agent.name=scripted", "seed=4", f"runs_dir={tmp_path}",
                  "experiment.episodes=2", "experiment.max_steps=12")
    assert rn.run(cfg, tmp_path / "r") == st.COMPLETED
    s = pd.read_parquet(tmp_path / "r" / "steps.parquet")
    assert list(s.q_value) == list(range(1, len(s) + 1))  # decisions in order, none skipped
    assert list(s.action) == [j % 9 for j in range(1, len(s) + 1)]
    assert list(s.info_value) == list(-s.q_value) and (s.omega == 0.5).all()
    assert list(s.n_obs) == list(range(1, len(s) + 1))  # read after observe()
    # The state columns are the state after the transition: replay it with a fresh env.
    env = build.make_env(cfg)
    for k, grp in s.groupby("episode"):
        env.reset(seed=4, options={"episode": int(k)})
        for _, row in grp.iterrows():
            _, reward, *_, info = env.step(int(row.action))
            assert reward == row.reward and list(info["state"][:3]) == [row.x_m, row.y_m,
                                                                        row.alt_m]


# ---------------------------------------------------------------------------------------------
# Resume after SIGKILL
# ---------------------------------------------------------------------------------------------

_KILLABLE = """
import sys, threading, time
from pathlib import Path
import soarbench.build as b
marker, real = Path(sys.argv[1]), b.make_agent
def make_agent(cfg, lookahead):
    agent, at = real(cfg, lookahead), {"episode": 0, "step": 0}
    begin, observe = agent.begin_episode, agent.observe
    def begin_episode(obs, info):
        at["episode"] += 1
        at["step"] = 0
        return begin(obs, info)
    def hang_then_observe(*args):
        at["step"] += 1
        if at["episode"] == 2 and at["step"] == 3:
            # once episode 1's checkpoint is committed (its commit runs behind episode 2)
            while any(t.name == "checkpoint-commit" for t in threading.enumerate()):
                time.sleep(0.01)
            marker.touch()
            time.sleep(300)
        return observe(*args)
    agent.begin_episode, agent.observe = begin_episode, hang_then_observe
    return agent
b.make_agent = make_agent
from soarbench.cli import app
app(sys.argv[2:])
"""


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["epsilon_greedy", "sparse_egp", "egp_full"])
def test_sigkill_mid_episode_then_resume_equals_an_uninterrupted_run(tmp_path, agent):
    args = [f"agent={agent}", "seed=0", *QUICK, "experiment.episodes=3"]
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    assert _train(*args, f"runs_dir={ref}").exit_code == 0

    marker = tmp_path / "in-episode-2"
    proc = subprocess.Popen([sys.executable, "-c", _KILLABLE, str(marker), "train", *args,
                             f"runs_dir={killed}"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert marker.exists(), "the child never reached episode 2"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    (run_dir,) = [Path(p) for p in st.load_runs(killed).path]
    rec = st.read_json(run_dir / "run.json")
    assert rec["status"] == st.RUNNING and not st.is_alive(rec)  # dead, not stale yet
    assert rec["episodes_done"] == 1
    checkpoint_s = rec["checkpoint_s"]  # the first episode's checkpoint write
    assert 0 < checkpoint_s < 60
    assert sorted(p.name for p in (run_dir / "steps").iterdir()) == ["episode_0001.parquet"]
    assert "RUNNING (dead)" in cli.invoke(app, ["runs", str(killed)]).output

    res = _train(*args, f"runs_dir={killed}")
    assert res.exit_code == 0 and "resume after episode 1" in res.output
    rec = st.read_json(run_dir / "run.json")
    assert rec["status"] == st.COMPLETED and rec["attempts"] == 2
    assert rec["checkpoint_s"] > checkpoint_s  # the resumed attempt adds its two writes
    assert not (run_dir / "steps").exists()
    _assert_same_logs(_by_run_id(ref)[rec["run_id"]], run_dir)


@pytest.mark.slow
def test_sigterm_records_interrupted_and_the_rerun_resumes(tmp_path):
    args = ["agent=random", "seed=0", *QUICK, f"runs_dir={tmp_path / 'runs'}"]
    marker = tmp_path / "in-episode-2"
    proc = subprocess.Popen([sys.executable, "-c", _KILLABLE, str(marker), "train", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert marker.exists(), "the child never reached episode 2"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == rn.EXIT_SIGTERM == 143  # the README's exit-code table
    assert "Traceback" not in out + err and "interrupted (SIGTERM)" in err
    assert "INTERRUPTED" in out and "1 of 1 run(s) did not complete" in err  # the summary
    (rec,) = [st.read_json(Path(p) / "run.json") for p in st.load_runs(tmp_path / "runs").path]
    assert rec["status"] == st.INTERRUPTED and "signal 15" in rec["error"]
    assert rec["episodes_done"] == 1
    assert not list((tmp_path / "runs").rglob(st.LOCK_FILE))  # released
    res = _train(*args)
    assert res.exit_code == 0 and "resume after episode 1" in res.output


# ---------------------------------------------------------------------------------------------
# Launchers and start states
# ---------------------------------------------------------------------------------------------

SWEEP = ["agent=epsilon_greedy,random,expert", "seed=0..1", *QUICK]


@pytest.fixture(scope="module")
def basic_sweep(tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("basic") / "runs"
    res = _train(*SWEEP, "hydra/launcher=basic", f"runs_dir={runs}")
    assert res.exit_code == 0, res.output
    return runs


@pytest.mark.slow
def test_joblib_sweep_writes_the_same_logs_as_the_basic_launcher(basic_sweep, tmp_path):
    runs = tmp_path / "runs"
    res = _train("agent=epsilon_greedy,random", "seed=0..1", *QUICK, f"runs_dir={runs}")
    assert res.exit_code == 0, res.output
    assert "4 job(s)" in res.output and "Joblib" in res.output  # the default for a sweep
    basic, joblib = _by_run_id(basic_sweep), _by_run_id(runs)
    assert len(joblib) == 4
    for run_id, path in joblib.items():
        _assert_same_logs(basic[run_id], path)
        cfg = st.load_config(path)  # from the run's .hydra/config.yaml
        assert st.run_id_of(st.config_hash(cfg)) == run_id


@pytest.mark.slow
def test_submitit_local_runs_a_two_job_sweep(basic_sweep, tmp_path):
    runs = tmp_path / "runs"
    res = _train("agent=random", "seed=0..1", *QUICK, "hydra/launcher=submitit_local",
                 f"runs_dir={runs}")
    assert res.exit_code == 0, res.output
    basic, sub = _by_run_id(basic_sweep), _by_run_id(runs)
    assert len(sub) == 2
    for run_id, path in sub.items():
        _assert_same_logs(basic[run_id], path)


@pytest.mark.slow
def test_the_same_seed_gives_every_agent_the_same_start_states(basic_sweep):
    e = st.load_episodes(basic_sweep)
    cols = ["start_x_m", "start_y_m", "start_alt_m"]
    assert set(e.agent) == {"epsilon_greedy", "random", "expert"}
    for _, grp in e.groupby(["seed", "episode"]):
        assert len(grp) == 3 and (grp[cols].nunique() == 1).all(), grp
    firsts = e[e.agent == "random"].set_index(["seed", "episode"])[cols]
    assert not np.allclose(firsts.loc[0].to_numpy(), firsts.loc[1].to_numpy())  # seeds differ
    # start ranges: docs/physics.md section 5
    assert firsts[["start_x_m", "start_y_m"]].stack().between(20, 280).all()
    assert firsts["start_alt_m"].between(50, 250).all()


# ---------------------------------------------------------------------------------------------
# Failures, liveness, force
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_failing_job_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    real = build.make_agent

    def flaky(cfg, lookahead):
        if cfg.seed == 0:
            raise RuntimeError("boom in seed 0")
        return real(cfg, lookahead)

    monkeypatch.setattr(build, "make_agent", flaky)
    runs = tmp_path / "runs"
    res = _train("agent=random", "seed=0..1", *QUICK, "hydra/launcher=basic",
                 f"runs_dir={runs}")
    assert res.exit_code == 1
    df = st.load_runs(runs).set_index("seed")
    assert df.loc[0, "status"] == st.FAILED and df.loc[1, "status"] == st.COMPLETED
    assert "Traceback" in df.loc[0, "error"] and "boom in seed 0" in df.loc[0, "error"]
    monkeypatch.setattr(build, "make_agent", real)
    res = _train("agent=random", "seed=0..1", *QUICK, "hydra/launcher=basic",
                 f"runs_dir={runs}")
    assert res.exit_code == 0 and set(st.load_runs(runs).status) == {st.COMPLETED}


def _cfg(tmp_path) -> RunConfig:
    return compose("agent=random", "seed=2", f"runs_dir={tmp_path}", "experiment.episodes=2",
                   "experiment.max_steps=10")


def test_a_stale_running_record_is_resumed_a_live_one_left_alone(tmp_path):
    cfg = _cfg(tmp_path)
    d = tmp_path / "r"
    d.mkdir()
    s = st.RunStore(d)
    s.start(cfg, st.config_hash(cfg), st.group_hash(cfg), [], 0)  # as a job starting it does
    s.write_record(host="another-host", pid=1)
    assert rn.run(cfg, d) == st.RUNNING  # fresh heartbeat elsewhere: alive
    rec = st.read_json(d / "run.json")
    rec["heartbeat_unix"] -= st.STALE_S + 1
    st.atomic_write_checked_json(d / "run.json", rec)  # as a job writes it
    assert rn.run(cfg, d) == st.COMPLETED  # stale: dead, so resumed


def test_a_run_whose_lock_verify_clean_holds_for_a_moment_is_run_not_skipped(tmp_path):
    """verify --clean takes a run's lock to remove its leftovers (store.clean_leftovers): a train
    that finds it held waits for it rather than leave the run alone as "running elsewhere" (it
    had exited 0 with the run not done); a run's own live lock is still left alone."""
    cfg = _cfg(tmp_path)
    d = tmp_path / "r"
    d.mkdir()
    brief = st.RunLock(d, brief=True)  # as clean_leftovers holds it
    assert brief.acquire()
    build.check(cfg)  # warm: the run below reaches its lock well within the 2 s hold
    threading.Timer(2.0, brief.release).start()
    assert rn.run(cfg, d) == st.COMPLETED
    other = st.RunLock(d)  # a train's lock
    assert other.acquire()
    assert rn.run(dataclasses.replace(cfg, force=True), d) == st.RUNNING
    other.release()


def test_checkpoint_time_is_kept_on_resume_and_unknown_for_runs_from_before_it(tmp_path):
    cfg = _cfg(tmp_path)
    (tmp_path / "r").mkdir()
    s = st.RunStore(tmp_path / "r")
    ids = (cfg, st.config_hash(cfg), st.group_hash(cfg), [])
    assert s.start(*ids, 0)["checkpoint_s"] == 0.0  # a new attempt from episode 0
    s.write_record(episodes_done=1, checkpoint_s=2.5)
    assert s.start(*ids, 1)["checkpoint_s"] == 2.5  # a resume adds to it
    s.record.pop("checkpoint_s")  # a record written before the field existed
    assert s.start(*ids, 1)["checkpoint_s"] is None  # not a partial sum taken for the whole


def test_force_recomputes_a_completed_run(tmp_path):
    cfg = _cfg(tmp_path)
    d = tmp_path / "r"
    assert rn.run(cfg, d) == st.COMPLETED
    first = _logs(d)
    assert rn.run(cfg, d) == st.COMPLETED and st.read_json(d / "run.json")["attempts"] == 1
    cfg.force = True
    assert rn.run(cfg, d) == st.COMPLETED and st.read_json(d / "run.json")["attempts"] == 2
    for a, b in zip(first, _logs(d), strict=True):
        pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_a_run_started_under_another_log_schema_is_not_resumed(tmp_path):
    cfg = _cfg(tmp_path)
    d = tmp_path / "r"
    assert rn.run(cfg, d) == st.COMPLETED
    rec = st.read_json(d / "run.json")
    rec.update(status=st.INTERRUPTED, schema_version="1")  # as if killed under schema 1
    st.atomic_write_checked_json(d / "run.json", rec)  # as a job writes it
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    with pytest.raises(st.CheckpointError, match=f"schema 1.*schema {st.SCHEMA_VERSION}.*--force"):
        rn.run(cfg, d)
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before  # nothing written
    cfg.force = True
    assert rn.run(cfg, d) == st.COMPLETED
    assert st.read_json(d / "run.json")["schema_version"] == st.SCHEMA_VERSION


@pytest.mark.parametrize("after", ["episode_row", "checkpoint", "commit_start"])
def test_a_writer_whose_lock_was_taken_over_writes_nothing_more(tmp_path, monkeypatch, after):
    """A writer paused past its heartbeat (SIGSTOP) whose run another process took over must
    not overwrite the new holder's files when it wakes: simulated by the lock file changing
    hands after episode 1's row (or its checkpoint) is written, or as episode 1's checkpoint
    starts its commit in the background thread (its arrays written, not yet its progress.json
    nor the swap)."""
    import json
    import socket

    run_dir = tmp_path / "run"
    cfg = compose("agent=epsilon_greedy", "seed=1", f"runs_dir={tmp_path}",
                  "experiment.episodes=3", "experiment.max_steps=10")
    seen: dict[str, dict[str, bytes]] = {}

    def take_over(store) -> None:
        holder = {"host": socket.gethostname(), "pid": os.getppid(), "token": "other",
                  "scheduler_job_id": None, "heartbeat_unix": time.time()}
        (store.path / st.LOCK_FILE).write_text(json.dumps(holder))
        seen["files"] = {str(p.relative_to(run_dir)): p.read_bytes()
                         for p in run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}

    if after == "episode_row":
        real = st.RunStore.append_episodes

        def append_then_take_over(self, rows):
            real(self, rows)
            if rows[-1]["episode"] == 1:
                take_over(self)

        monkeypatch.setattr(st.RunStore, "append_episodes", append_then_take_over)
    elif after == "checkpoint":
        real_save = st.RunStore.save_checkpoint

        def save_then_take_over(self, arrays, meta, progress, record=None, background=False):
            real_save(self, arrays, meta, progress, record, background=False)
            if progress["episodes_done"] == 1:
                take_over(self)

        monkeypatch.setattr(st.RunStore, "save_checkpoint", save_then_take_over)
    else:
        real_commit = st.RunStore._commit_checkpoint
        threads: list[str] = []

        def take_over_then_commit(self, tmp, files, progress, record):
            if progress["episodes_done"] == 1:
                threads.append(threading.current_thread().name)
                take_over(self)
            real_commit(self, tmp, files, progress, record)

        monkeypatch.setattr(st.RunStore, "_commit_checkpoint", take_over_then_commit)
    assert rn.run(cfg, run_dir) == st.RUNNING  # left to the process that took it over
    if after == "commit_start":
        assert threads == ["checkpoint-commit"]  # the background commit, as a run makes it
    now = {str(p.relative_to(run_dir)): p.read_bytes()
           for p in run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}
    assert now == seen["files"]  # not one byte written after the takeover
    assert st.read_json(run_dir / st.LOCK_FILE)["token"] == "other"  # and its lock left alone
    assert st.read_json(run_dir / st.RECORD)["status"] == st.RUNNING


def test_ctrl_c_after_the_lock_was_taken_over_still_ends_the_process_as_ctrl_c(tmp_path,
                                                                             monkeypatch):
    """Ctrl-C (or SIGTERM) arriving once the lock is lost: nothing is written (not even the
    INTERRUPTED record), and the interrupt goes on, so the process ends with its exit code."""
    import json
    import socket

    run_dir = tmp_path / "run"
    cfg = compose("agent=epsilon_greedy", "seed=1", f"runs_dir={tmp_path}",
                  "experiment.episodes=3", "experiment.max_steps=10")
    seen: dict[str, dict[str, bytes]] = {}
    real_save = st.RunStore.save_checkpoint

    def save_take_over_then_ctrl_c(self, arrays, meta, progress, record=None, background=False):
        real_save(self, arrays, meta, progress, record, background=False)
        holder = {"host": socket.gethostname(), "pid": os.getppid(), "token": "other",
                  "scheduler_job_id": None, "heartbeat_unix": time.time()}
        (self.path / st.LOCK_FILE).write_text(json.dumps(holder))
        seen["files"] = {str(p.relative_to(run_dir)): p.read_bytes()
                         for p in run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}
        raise KeyboardInterrupt

    monkeypatch.setattr(st.RunStore, "save_checkpoint", save_take_over_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        rn.run(cfg, run_dir)
    now = {str(p.relative_to(run_dir)): p.read_bytes()
           for p in run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}
    assert now == seen["files"] and st.read_json(run_dir / st.RECORD)["status"] == st.RUNNING


@pytest.mark.parametrize("during", ["steps_cleanup", "spare_cleanup"])
def test_ctrl_c_after_completed_is_written_leaves_the_run_completed(tmp_path, monkeypatch,
                                                                    during):
    """A Ctrl-C or SIGTERM landing once COMPLETED is on disk, while steps/ or the spare
    checkpoint is being deleted, used to rewrite the record INTERRUPTED with step files gone (a
    BROKEN run that train refused); now the run stays COMPLETED and whole, the leftovers are
    verify's, and the interrupt still ends the process."""
    run_dir = tmp_path / "run"
    cfg = compose("agent=epsilon_greedy", "seed=2", f"runs_dir={tmp_path}",
                  "experiment.episodes=3", "experiment.max_steps=10")
    if during == "steps_cleanup":
        real_rmtree = rn.shutil.rmtree

        def rmtree_interrupted(path, *args, **kwargs):
            if Path(path).name != st.STEPS_DIR:
                return real_rmtree(path, *args, **kwargs)
            next(iter(sorted(Path(path).glob("*.parquet")))).unlink()  # one step file, then ^C
            raise KeyboardInterrupt

        monkeypatch.setattr(rn.shutil, "rmtree", rmtree_interrupted)
    else:
        def drop_spare_interrupted(self):
            raise KeyboardInterrupt

        monkeypatch.setattr(st.RunStore, "drop_spare", drop_spare_interrupted)
    with pytest.raises(KeyboardInterrupt):
        rn.run(cfg, run_dir)
    monkeypatch.undo()
    assert st.read_json(run_dir / st.RECORD)["status"] == st.COMPLETED
    state = st.check_run(run_dir, deep=True)
    assert not state.broken, state.reason()
    assert rn.run(cfg, run_dir) == st.COMPLETED  # a rerun skips it, nothing recomputed
    assert len(pd.read_parquet(run_dir / st.STEPS_FILE)) == sum(
        pd.read_parquet(run_dir / st.EPISODES_FILE).steps)


class _SigtermInFinaliser:
    """An object whose finaliser is where SIGTERM arrives (as in pyarrow's ParquetWriter when
    the garbage collector ran it): Python runs the handler there and drops its exception."""

    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100):  # bytecodes, between which the handler runs
            pass


def test_a_sigterm_dropped_inside_a_finaliser_is_raised_at_the_next_check(monkeypatch):
    """It was printed ("Exception ignored in ... Traceback") and lost: the run went on. Now the
    next check raises it and it is not reported as unraisable; other finalisers' errors still
    reach the hook that was in place (here a recording one, standing in for Python's print)."""
    from soarbench.signals import raise_if_interrupted

    seen: list[BaseException] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda info: seen.append(info.exc_value))
    before = signal.getsignal(signal.SIGTERM), sys.unraisablehook

    class Broken:
        def __del__(self) -> None:
            raise ValueError("a finaliser's own error")

    with rn.sigterm_as_exception():
        obj = _SigtermInFinaliser()
        del obj  # the Interrupted raised in its finaliser does not leave it
        assert seen == []
        broken = Broken()
        del broken
        assert [type(e) for e in seen] == [ValueError]
        with pytest.raises(rn.Interrupted, match="signal 15"):
            raise_if_interrupted()
        raise_if_interrupted()  # raised once: no longer pending
    assert (signal.getsignal(signal.SIGTERM), sys.unraisablehook) == before
    # dropped after the body's last check (the run's context nested in train's, as under
    # Hydra's basic launcher): raised as the inner body ends, not lost on its way out
    with pytest.raises(rn.Interrupted), rn.sigterm_as_exception():
        with rn.sigterm_as_exception():
            obj = _SigtermInFinaliser()
            del obj
        pytest.fail("the inner context ended without raising it")
    with pytest.raises(rn.Interrupted), rn.sigterm_as_exception():
        obj = _SigtermInFinaliser()
        del obj
    assert (signal.getsignal(signal.SIGTERM), sys.unraisablehook) == before
    raise_if_interrupted()  # outside: nothing pending


class _SigintInFinaliser:
    """A Ctrl-C (SIGINT) arriving in a finaliser: Python's own handler raises KeyboardInterrupt
    there, and Python drops it as it drops any exception of a finaliser."""

    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100):
            pass


def test_a_ctrl_c_dropped_inside_a_finaliser_is_raised_at_the_next_check(monkeypatch):
    """It was printed ("Exception ignored in ...") and lost, as a SIGTERM was: the run went
    on. Now the next check raises it once, and it is not reported as unraisable."""
    from soarbench.signals import raise_if_interrupted

    seen: list[BaseException] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda info: seen.append(info.exc_value))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with rn.sigterm_as_exception():
        obj = _SigintInFinaliser()
        del obj
        assert seen == []
        with pytest.raises(KeyboardInterrupt):
            raise_if_interrupted()
        raise_if_interrupted()  # raised once
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt), rn.sigterm_as_exception():  # at the body's end
        obj = _SigintInFinaliser()
        del obj
    raise_if_interrupted()  # outside: nothing pending


def test_a_sigint_handler_other_than_pythons_default_is_left_in_place(monkeypatch):
    """A launcher's own SIGINT handler (or SIG_IGN) is not replaced inside the context."""
    calls: list[int] = []

    def own(signum, frame) -> None:
        calls.append(signum)

    old = signal.signal(signal.SIGINT, own)
    try:
        with rn.sigterm_as_exception():
            assert signal.getsignal(signal.SIGINT) is own
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100):
                pass
        assert calls == [signal.SIGINT]
        assert signal.getsignal(signal.SIGINT) is own
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize(("signal_name", "raised", "error"), [
    ("SIGTERM", rn.Interrupted, "signal 15"), ("SIGINT", KeyboardInterrupt, None)],
    ids=["sigterm", "ctrl_c"])
def test_a_run_whose_signal_a_finaliser_dropped_ends_interrupted_after_that_step(
        tmp_path, monkeypatch, signal_name, raised, error):
    """The SIGTERM or Ctrl-C arrives in a finaliser at step 3 of episode 2: the run stops at
    that step and records INTERRUPTED with one episode done (it had run on to COMPLETED)."""
    from soarbench.env import SoaringEnv

    dropping = {"SIGTERM": _SigtermInFinaliser, "SIGINT": _SigintInFinaliser}[signal_name]
    cfg = _cfg(tmp_path)
    step = SoaringEnv.step

    def stepped(self, action):
        out = step(self, action)
        if self.episode == 2 and self.steps == 3:
            dropping()  # collected at once (no reference kept)
        return out

    monkeypatch.setattr(SoaringEnv, "step", stepped)
    monkeypatch.setattr(sys, "unraisablehook", lambda info: None)
    d = tmp_path / "r"
    with pytest.raises(raised):
        rn.run(cfg, d)
    rec = st.read_json(d / "run.json")
    assert rec["status"] == st.INTERRUPTED and rec["episodes_done"] == 1
    if error is not None:
        assert error in rec["error"]


def test_nested_contexts_keep_a_sigterm_a_finaliser_dropped(monkeypatch):
    """train's context runs Hydra's basic launcher, which runs each run's own context in the
    same process. A SIGTERM dropped in a finaliser after a run's last check, or in the launcher
    between two runs, was cleared by the run's context (on its exit, on the next one's entry):
    the launcher went on to the next job and train ended 0, nothing printed either."""
    from soarbench.signals import raise_if_interrupted

    monkeypatch.setattr(sys, "unraisablehook", lambda info: None)
    with rn.sigterm_as_exception():  # train's, around the launcher
        with pytest.raises(rn.Interrupted, match="signal 15"), rn.sigterm_as_exception():
            obj = _SigtermInFinaliser()  # a run's: after its last check
            del obj
        obj = _SigtermInFinaliser()  # the launcher's, before the next run
        del obj
        with pytest.raises(rn.Interrupted, match="signal 15"), rn.sigterm_as_exception():
            raise_if_interrupted()  # the next run's first step
        raise_if_interrupted()  # each was raised once
    raise_if_interrupted()


@pytest.mark.parametrize(("signal_name", "raised"), [
    ("SIGTERM", rn.Interrupted), ("SIGINT", KeyboardInterrupt)], ids=["sigterm", "ctrl_c"])
def test_a_signal_that_propagated_out_of_a_nested_context_is_not_raised_again(signal_name,
                                                                              raised):
    """Not dropped: it left the inner context as an exception and the outer body caught it.
    It stayed pending in the outer context (cleared only at the outermost's exit), so the next
    check and the outer context's end raised the handled signal a second time."""
    from soarbench.signals import raise_if_interrupted

    caught: list[BaseException] = []
    with rn.sigterm_as_exception():  # train's, around the launcher
        try:
            with rn.sigterm_as_exception():  # a run's
                os.kill(os.getpid(), getattr(signal, signal_name))
                for _ in range(100):
                    pass
                pytest.fail("the signal did not raise")
        except raised as exc:
            caught.append(exc)
        assert len(caught) == 1
        raise_if_interrupted()  # handled: nothing pending
    raise_if_interrupted()


def test_a_sigterm_a_finaliser_dropped_after_the_last_step_interrupts_the_run(tmp_path,
                                                                              monkeypatch):
    """Dropped while the run compacts its logs (after the last step's check, inside the run's
    context): the run recorded COMPLETED and train's check after Hydra found nothing (the run's
    context had cleared it), so a sweep on the basic launcher went on. Now the run records
    INTERRUPTED and the Interrupted reaches train."""
    cfg = _cfg(tmp_path)
    compact = st.RunStore.compact

    def compacting(self):
        _SigtermInFinaliser()  # collected at once
        compact(self)

    monkeypatch.setattr(st.RunStore, "compact", compacting)
    monkeypatch.setattr(sys, "unraisablehook", lambda info: None)
    d = tmp_path / "r"
    with pytest.raises(rn.Interrupted), rn.sigterm_as_exception():  # train's context
        rn.run(cfg, d)
    assert st.read_json(d / "run.json")["status"] == st.INTERRUPTED


def test_a_worker_threads_check_leaves_the_pending_sigterm_to_the_main_thread(monkeypatch):
    """A run in a worker thread (a threading launcher) stops at its check, and the main
    thread's context still raises the SIGTERM on its way out."""
    import threading

    from soarbench.signals import raise_if_interrupted

    monkeypatch.setattr(sys, "unraisablehook", lambda info: None)
    seen: list[BaseException] = []

    def worker() -> None:
        try:
            raise_if_interrupted()
        except rn.Interrupted as exc:
            seen.append(exc)

    with pytest.raises(rn.Interrupted), rn.sigterm_as_exception():
        obj = _SigtermInFinaliser()
        del obj
        t = threading.Thread(target=worker)
        t.start()
        t.join()
        assert len(seen) == 1
