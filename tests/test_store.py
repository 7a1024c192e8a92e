"""Run database: schemas, atomic files, checkpoints, liveness, reading API (no Hydra, no env)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from soarbench import store as st
from soarbench.config import RunConfig
from soarbench.store.schemas import EPISODE_SCHEMA

# Typed out from docs/design.md section 4, not imported: the contract, independently of the code.
DESIGN_STEP_COLUMNS = (
    "run_id, episode, step, x_m, y_m, alt_m, airspeed_mps, bank_rad, gamma_rad, heading_rad, "
    "r_therm_m, psi_therm_rad, w_up_mps, action, roll_cmd, pitch_cmd, reward, energy_jpkg, "
    "energy_gain_jpkg, stall, crash, termination, q_value, info_value, omega, n_obs, decision_ms"
).split(", ")
# soarbench's additions, after the contract's columns so their positions stay (README, schema 2)
ADDED_STEP_COLUMNS = ["greedy_action", "info_action"]
DESIGN_EPISODE_COLUMNS = (
    "run_id, episode, steps, total_reward, mean_reward_per_step, mean_energy_gain_per_step, "
    "termination, n_obs, bv_size, start_x_m, start_y_m, start_alt_m, wall_s"
).split(", ")


def test_schemas_match_the_contract_and_carry_a_version():
    assert list(st.STEP_SCHEMA.names) == DESIGN_STEP_COLUMNS + ADDED_STEP_COLUMNS
    assert list(st.EPISODE_SCHEMA.names) == DESIGN_EPISODE_COLUMNS
    for schema in (st.STEP_SCHEMA, st.EPISODE_SCHEMA):
        assert schema.metadata[b"soarbench.schema_version"] == st.SCHEMA_VERSION.encode()


def _episode_row(k: int, run_id: str = "r") -> dict:
    return {"run_id": run_id, "episode": k, "steps": 3, "total_reward": -1.0 * k,
            "mean_reward_per_step": -k / 3, "mean_energy_gain_per_step": 0.5,
            "termination": "crash", "n_obs": 3 * k, "bv_size": 3 * k, "start_x_m": 1.0,
            "start_y_m": 2.0, "start_alt_m": 3.0, "wall_s": 0.1}


def _steps_table(k: int, n: int = 3, run_id: str = "r") -> pa.Table:
    cols = {}
    for f in st.STEP_SCHEMA:
        if f.name == "run_id":
            cols[f.name] = [run_id] * n
        elif f.name == "termination":
            cols[f.name] = [""] * (n - 1) + ["crash"]
        elif f.name == "episode":
            cols[f.name] = [k] * n
        elif f.name == "step":
            cols[f.name] = list(range(1, n + 1))
        elif pa.types.is_boolean(f.type):
            cols[f.name] = [False] * n
        else:
            cols[f.name] = [float(k * 100 + i) if pa.types.is_floating(f.type) else i
                            for i in range(n)]
    return pa.table(cols, schema=st.STEP_SCHEMA)


def test_atomic_write_leaves_only_the_final_file(tmp_path):
    t = _steps_table(1)
    st.write_parquet(t, tmp_path / "x.parquet")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.parquet"]
    back = pq.read_table(tmp_path / "x.parquet")
    assert back.equals(t) and back.schema.metadata == st.STEP_SCHEMA.metadata


def test_a_writer_killed_before_the_rename_leaves_the_old_file_intact(tmp_path):
    """A child is SIGKILLed after writing the whole temporary file, just before os.replace."""
    target, go = tmp_path / "f.bin", tmp_path / "go"
    st.atomic_write_bytes(target, b"old")
    code = ("import os, time, soarbench.store as st\n"
            f"def hang(a, b):\n    open({str(go)!r}, 'w').close(); time.sleep(60)\n"
            "os.replace = hang\n"
            f"st.atomic_write_bytes({str(target)!r}, b'new' * 1000)\n")
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 30
    while not go.exists() and time.time() < deadline:
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    assert go.exists() and target.read_bytes() == b"old"
    leftovers = [p.name for p in tmp_path.iterdir() if p.name not in ("f.bin", "go")]
    assert len(leftovers) == 1 and leftovers[0].startswith(".")  # hidden: readers skip it


def test_a_failed_atomic_write_removes_its_temporary_file(tmp_path, monkeypatch):
    """A write that fails after its temporary file exists (here the rename: a full disk or a
    signal alike) leaves the old file and nothing else; it used to leave the hidden file."""
    target = tmp_path / "f.bin"
    st.atomic_write_bytes(target, b"old")

    def refuse(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError, match="No space"):
        st.atomic_write_bytes(target, b"new")
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"] and target.read_bytes() == b"old"


def test_an_output_into_a_pipe_is_written_through_not_replaced(tmp_path):
    """``--out /dev/stdout`` (or a FIFO, /dev/null): a rename would put a regular file in the
    device's place (as root, /dev/null itself); the bytes go into the pipe, which stays one."""
    import stat
    import threading

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    st.write_output(fifo, b"table\n")
    reader.join(timeout=30)
    assert got == [b"table\n"] and stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["pipe"]
    st.write_output(tmp_path / "t.md", b"x")  # a regular file: atomically, as before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "t.md"]


def test_run_store_logs_truncate_and_compact(tmp_path):
    s = st.RunStore(tmp_path)
    for k in (1, 2, 3):
        s.write_episode_steps(k, _steps_table(k))
        s.append_episode(_episode_row(k))
    (tmp_path / "steps" / ".episode_0004.parquet.99.tmp").write_bytes(b"junk")
    assert s.read_steps().num_rows == 9  # hidden temp files are not read
    s.truncate(2)
    assert s.read_episodes().column("episode").to_pylist() == [1, 2]
    assert sorted(p.name for p in (tmp_path / "steps").iterdir()) == [
        "episode_0001.parquet", "episode_0002.parquet"]
    s.compact()
    whole = pq.read_table(tmp_path / "steps.parquet")
    assert whole.equals(pa.concat_tables([_steps_table(1), _steps_table(2)]))
    assert s.read_steps(["episode", "step"]).to_pydict() == {
        "episode": [1, 1, 1, 2, 2, 2], "step": [1, 2, 3, 1, 2, 3]}


def test_checkpoint_round_trip_keeps_only_the_latest(tmp_path):
    s = st.RunStore(tmp_path)
    assert s.load_checkpoint() is None
    rng = np.random.default_rng(0)
    for k in (1, 2):
        arrays = {"gp/X": rng.normal(size=(k + 2, 5)), "gp/n": np.array(k)}
        s.save_checkpoint(arrays, {"n_obs": k, "rng": {"state": 2**70 + k}}, {"episodes_done": k})
    got, meta, progress = s.load_checkpoint()
    assert progress["episodes_done"] == 2 and meta["rng"]["state"] == 2**70 + 2
    np.testing.assert_array_equal(got["gp/X"], arrays["gp/X"])  # bit for bit
    # the one before is kept as the spare, whose files the next checkpoint reuses
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.spare", "checkpoint"]
    s.drop_spare()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]


def test_large_arrays_go_to_npy_files_reused_in_place(tmp_path, monkeypatch):
    """Arrays of LARGE_BYTES or more: one .npy each (np.load reads it), written over the file
    of the checkpoint before last (the same inode), cut to a shorter length, and dropped when
    the array is gone; the small ones stay in agent.npz."""
    from soarbench.store import arrays as ck_arrays

    monkeypatch.setattr(ck_arrays, "LARGE_BYTES", 100)
    s = st.RunStore(tmp_path)
    rng = np.random.default_rng(1)
    big = {k: rng.normal(size=(n, n)) for k, n in ((1, 30), (2, 31), (3, 20), (4, 20))}
    inodes = {}
    for k in (1, 2, 3, 4):
        arrays = {"gp/Ki": big[k][:, :-1], "gp/n": np.array(k)}  # a strided view, as the GP's
        if k < 4:
            arrays["gp/B"] = 2 * big[k]
        s.save_checkpoint(arrays, {}, {"episodes_done": k})
        inodes[k] = (tmp_path / "checkpoint" / "gp.Ki.npy").stat().st_ino
        got, _, progress = s.load_checkpoint()
        assert set(got) == set(arrays)
        for key in arrays:
            np.testing.assert_array_equal(got[key], arrays[key])  # bit for bit
        np.testing.assert_array_equal(np.load(tmp_path / "checkpoint" / "gp.Ki.npy"),
                                      big[k][:, :-1])
        assert set(progress["large_arrays"]) == set(arrays) - {"gp/n"}
        assert "gp/n" in np.load(tmp_path / "checkpoint" / "agent.npz").files
    assert inodes[3] == inodes[1] and inodes[4] == inodes[2] and inodes[1] != inodes[2]
    assert not (tmp_path / "checkpoint" / "gp.B.npy").exists()  # gone with its array


def test_a_garbled_large_array_is_found_on_load_and_by_verify(tmp_path, monkeypatch):
    from soarbench.store import arrays as ck_arrays

    monkeypatch.setattr(ck_arrays, "LARGE_BYTES", 100)
    s = st.RunStore(tmp_path)
    s.save_checkpoint({"gp/Ki": np.arange(400.0).reshape(20, 20)}, {}, {"episodes_done": 1})
    f = tmp_path / "checkpoint" / "gp.Ki.npy"
    data = bytearray(f.read_bytes())
    data[-7] ^= 0x10  # one bit of the last element's data
    f.write_bytes(bytes(data))
    with pytest.raises(st.RunDamaged, match="gp.Ki.npy: not the array progress.json records"):
        s.load_checkpoint()
    from soarbench.store.arrays import array_problems

    problems = array_problems(tmp_path / "checkpoint", json.loads(
        (tmp_path / "checkpoint" / "progress.json").read_text()), deep=True)
    assert len(problems) == 1 and "XXH3-128" in problems[0]
    f.write_bytes(bytes(data[:-8]))  # torn: one element short
    with pytest.raises(st.RunDamaged, match="gp.Ki.npy: 3320 bytes, progress.json records 3328"):
        s.load_checkpoint()


def test_a_background_commit_is_joined_and_its_failure_raised_once(tmp_path, monkeypatch):
    from soarbench.store import rundir

    s = st.RunStore(tmp_path)
    s.write_record(run_id="r", checkpoint_s=0.0, episodes_done=0)
    s.save_checkpoint({"a": np.arange(3)}, {}, {"episodes_done": 1},
                      record={"episodes_done": 1}, background=True)
    s.wait_checkpoint()
    assert json.loads((tmp_path / "run.json").read_text())["episodes_done"] == 1
    assert s.load_checkpoint()[2]["episodes_done"] == 1
    assert s.record["checkpoint_s"] > 0

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rundir, "atomic_write_checked_json", disk_full)  # progress.json's write
    s.save_checkpoint({"a": np.arange(4)}, {}, {"episodes_done": 2},
                      record={"episodes_done": 2}, background=True)
    with pytest.raises(st.CheckpointError, match="commit failed .*No space left on device"):
        s.wait_checkpoint()
    s.wait_checkpoint()  # raised once
    monkeypatch.undo()
    assert s.load_checkpoint()[2]["episodes_done"] == 1  # the last committed one
    # a commit that fails behind the last episode turns the run's end into FAILED
    s._commit_checkpoint = disk_full  # type: ignore[method-assign]
    s.save_checkpoint({"a": np.arange(4)}, {}, {"episodes_done": 2},
                      record={"episodes_done": 2}, background=True)
    rec = s.finish(st.COMPLETED)
    assert rec["status"] == st.FAILED and "No space left on device" in rec["error"]
    assert rec["episodes_done"] == 1


def test_checkpoint_killed_between_the_two_renames_is_repaired(tmp_path):
    s = st.RunStore(tmp_path)
    s.save_checkpoint({"a": np.arange(3)}, {}, {"episodes_done": 1})
    s.save_checkpoint({"a": np.arange(4)}, {}, {"episodes_done": 2})
    # state right after `rename(checkpoint, .checkpoint.old)`: the new one is complete in .tmp
    os.rename(tmp_path / "checkpoint", tmp_path / ".checkpoint.old")
    (tmp_path / ".checkpoint.tmp").mkdir()
    for name in ("agent.npz", "agent.json", "progress.json"):
        src = tmp_path / ".checkpoint.old" / name
        (tmp_path / ".checkpoint.tmp" / name).write_bytes(src.read_bytes())
    (tmp_path / ".checkpoint.tmp" / "progress.json").write_text(json.dumps({"episodes_done": 3}))
    arrays, _, progress = s.load_checkpoint()
    assert progress["episodes_done"] == 3 and list(arrays["a"]) == [0, 1, 2, 3]


def test_liveness_rules():
    now = time.time()
    me = socket.gethostname()
    dead_pid = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout.strip()
    base = {"status": st.RUNNING, "heartbeat_unix": now, "host": me}
    assert st.is_alive(base | {"pid": os.getppid()}, now)  # fresh heartbeat, live process
    assert not st.is_alive(base | {"pid": int(dead_pid)}, now)  # process gone
    assert not st.is_alive(base | {"pid": os.getppid()}, now + st.STALE_S + 1)  # stale
    assert st.is_alive(base | {"host": "elsewhere", "pid": 1}, now)  # trust a foreign heartbeat
    assert not st.is_alive(base | {"status": st.FAILED, "pid": os.getppid()}, now)
    assert not st.is_alive(base | {"pid": "x"}, now)  # an edited record: no traceback, no job


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="zombies are read from /proc")
def test_a_zombie_job_is_dead():
    """A job killed under ``timeout`` stays a zombie until its parent reaps it: its pid answers
    signal 0, yet the job has ended, and its run must be resumable at once."""
    now = time.time()
    base = {"status": st.RUNNING, "heartbeat_unix": now, "host": socket.gethostname()}
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        deadline = time.time() + 30
        while time.time() < deadline:  # exited, not reaped (no wait yet): a zombie
            with open(f"/proc/{child.pid}/stat") as f:
                if f.read().rpartition(")")[2].split()[0] == "Z":
                    break
            time.sleep(0.01)
        os.kill(child.pid, 0)  # the pid is still there...
        assert not st.is_alive(base | {"pid": child.pid}, now)  # ...but the job is dead
    finally:
        child.wait()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert st.is_alive(base | {"pid": sleeper.pid}, now)  # a live child is alive
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_requeued_scheduler_job_sees_its_own_earlier_attempt_as_dead(monkeypatch):
    rec = {"status": st.RUNNING, "heartbeat_unix": time.time(), "host": "node7", "pid": 1,
           "scheduler_job_id": "123_4"}
    monkeypatch.delenv("SLURM_JOB_ID", raising=False)
    monkeypatch.delenv("SLURM_ARRAY_JOB_ID", raising=False)
    assert st.is_alive(rec)  # seen from outside the scheduler: a fresh foreign heartbeat
    monkeypatch.setenv("SLURM_ARRAY_JOB_ID", "123")
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "5")
    assert st.is_alive(rec)  # another task of the array
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "4")
    assert not st.is_alive(rec)  # this task, requeued


def test_heartbeat_thread_refreshes_the_record(tmp_path):
    s = st.RunStore(tmp_path)
    s.write_record(status=st.RUNNING)
    first = st.read_json(tmp_path / "run.json")["heartbeat_unix"]
    with st.Heartbeat(s, interval_s=0.05):
        time.sleep(0.3)
    assert st.read_json(tmp_path / "run.json")["heartbeat_unix"] > first


def test_hashes_ignore_runtime_keys_and_group_hash_ignores_seed():
    a = RunConfig(seed=1)
    a.agent.name = "x"
    b = RunConfig(seed=1, runs_dir="/elsewhere", force=True)
    b.agent.name = "x"
    c = RunConfig(seed=2)
    c.agent.name = "x"
    assert st.config_hash(a) == st.config_hash(b)
    assert st.config_hash(a) != st.config_hash(c)
    assert st.group_hash(a) == st.group_hash(c)
    c.agent.alpha = 0.25
    assert st.group_hash(a) != st.group_hash(c)


def _fake_run(root, sub, agent, seed, alpha, status=st.COMPLETED, episodes=2):
    d = root / sub
    d.mkdir(parents=True)
    cfg = RunConfig(seed=seed)
    cfg.agent.name, cfg.agent.alpha = agent, alpha
    s = st.RunStore(d)
    h = st.config_hash(cfg)
    s.write_record(run_id=h[:12], status=status, agent=agent, seed=seed, config_hash=h,
                   group_hash=st.group_hash(cfg), episodes_done=episodes, episodes_total=2,
                   config=st.config_dict(cfg), wall_s=1.0)
    for k in range(1, episodes + 1):
        s.write_episode_steps(k, _steps_table(k, run_id=h[:12]))
        s.append_episode(_episode_row(k, run_id=h[:12]))
    return h


def test_reading_api_filters_runs_episodes_and_steps(tmp_path):
    _fake_run(tmp_path, "s/0", "a", 0, 0.1)
    _fake_run(tmp_path, "s/1", "a", 1, 0.1)
    _fake_run(tmp_path, "t/0", "b", 0, 0.3, status=st.FAILED, episodes=1)
    runs = st.load_runs(tmp_path)
    assert len(runs) == 3 and {"agent.alpha", "gp.noise_var", "path"} <= set(runs.columns)
    assert list(st.load_runs(tmp_path, agent="a").seed) == [0, 1]
    assert list(st.load_runs(tmp_path, agent__alpha=0.3).agent) == ["b"]
    assert len(st.load_runs(tmp_path, seed=[1, 5])) == 1
    assert len(st.load_runs(tmp_path, status=lambda s: s != st.COMPLETED)) == 1
    eps = st.load_episodes(tmp_path, agent="a", episode=2)
    assert list(eps.seed) == [0, 1] and list(eps.total_reward) == [-2.0, -2.0]
    steps = st.load_steps(tmp_path, columns=["reward"], agent="b")
    assert list(steps.columns[:2]) == ["run_id", "reward"] and len(steps) == 3
    none = st.load_steps(tmp_path, columns=["reward"], agent="nobody")  # the same columns, empty
    assert none.empty and list(none.columns[:2]) == ["run_id", "reward"]
    assert "action" not in none.columns
    with pytest.raises(KeyError, match="unknown filter"):
        st.load_runs(tmp_path, nonsense=1)
    # a mistyped path is not an empty database, nor a misspelt column an Arrow schema dump
    with pytest.raises(FileNotFoundError, match="none does not exist: give the folder"):
        st.load_runs(tmp_path / "none")
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError, match="is a file, not the folder"):
        st.load_episodes(tmp_path / "file")
    with pytest.raises(KeyError, match="unknown step column\\(s\\) 'rewrd'; columns: run_id"):
        st.load_steps(tmp_path, columns=["rewrd"])


def test_a_filter_of_none_selects_the_null_values(tmp_path):
    # agent.beta_tol is null (sigma_n^2) in one run and 5.0 in the other; error null in both
    _fake_run(tmp_path, "s/0", "a", 0, 0.1)
    h = _fake_run(tmp_path, "s/1", "a", 1, 0.1)
    record = st.read_json(tmp_path / "s/1/run.json")
    record["config"]["agent"]["beta_tol"] = 5.0
    st.RunStore(tmp_path / "s/1").write_record(**record)
    assert list(st.load_runs(tmp_path, agent__beta_tol=None).seed) == [0]
    assert list(st.load_runs(tmp_path, agent__beta_tol=float("nan")).seed) == [0]
    assert list(st.load_runs(tmp_path, agent__beta_tol=[None, 5.0]).seed) == [0, 1]
    assert list(st.load_runs(tmp_path, agent__beta_tol=[5.0]).seed) == [1]
    assert list(st.load_runs(tmp_path, error=None).seed) == [0, 1]
    assert list(st.load_episodes(tmp_path, agent__beta_tol=None, episode=1).seed) == [0]
    assert set(st.load_steps(tmp_path, agent__beta_tol=[5.0]).run_id) == {h[:12]}


def test_an_incompatible_checkpoint_is_one_clear_error():
    from soarbench.build import restore_agent
    from soarbench.store import CheckpointError

    class Agent:
        def load_state_dict(self, arrays, meta):
            raise KeyError("nW")  # what an older GP checkpoint gave before this check

    with pytest.raises(CheckpointError, match="rerun with --force"):
        restore_agent(Agent(), {}, {}, "runs/x/0")


def test_plan_is_the_one_rule_for_an_existing_run(tmp_path):
    now = time.time()
    alive = {"status": st.RUNNING, "heartbeat_unix": now, "host": "elsewhere", "pid": 1,
             "episodes_done": 3}
    dead = alive | {"heartbeat_unix": now - st.STALE_S - 1}
    done = {"status": st.COMPLETED, "episodes_done": 5, "schema_version": st.SCHEMA_VERSION}
    old_schema = dead | {"schema_version": "1"}
    cases = [
        (None, False, st.Action.NEW, "new"),
        ({}, True, st.Action.NEW, "new"),
        (alive, False, st.Action.ELSEWHERE, "running elsewhere (left alone)"),
        (alive, True, st.Action.ELSEWHERE, "running elsewhere (left alone)"),  # even --force
        (done, False, st.Action.SKIP, "completed (skip)"),
        (done, True, st.Action.RECOMPUTE, "recompute (--force)"),
        (dead, False, st.Action.RESUME, "resume after episode 3"),
        (dead | {"episodes_done": 0}, False, st.Action.RESTART, "restart"),
        ({"status": st.FAILED, "episodes_done": 2}, False, st.Action.RESUME,
         "resume after episode 2"),
        (old_schema, True, st.Action.RECOMPUTE, "recompute (--force)"),
    ]
    for rec, force, action, text in cases:
        p = st.plan(rec, force, tmp_path)
        assert (p.action, str(p)) == (action, text), (rec, force)
    # a deep-RL run resumes at its checkpoint's step, mid-episode, even before its first
    # episode's end (it restarted from step 0 then, and said "resume after episode 3" for a
    # checkpoint at step 1,530 in episode 4)
    for steps, done_k, action, text in [
            (1530, 3, st.Action.RESUME, "resume at step 1530 (3 episode(s) done)"),
            (64, 0, st.Action.RESUME, "resume at step 64 (0 episode(s) done)"),
            (0, 0, st.Action.RESTART, "restart")]:
        p = st.plan(dead | {"episodes_done": done_k}, False, tmp_path, steps_done=steps)
        assert (p.action, str(p), p.computes) == (action, text, True), steps
    refused = st.plan(old_schema, False, tmp_path)
    assert refused.action is st.Action.REFUSE and not refused.computes
    assert "schema 1" in refused.reason and str(tmp_path) in refused.reason


def test_the_store_does_not_import_the_runner_agents_or_env():
    code = ("import sys, soarbench.store\n"
            "bad = [m for m in ('soarbench.runner', 'soarbench.agents', 'soarbench.env',"
            " 'soarbench.build') if m in sys.modules]\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def _other_process_lock(run_dir, **fields):
    """A lock file as another process writes it (its token is not this process's)."""
    holder = {"host": socket.gethostname(), "pid": os.getppid(), "token": "other",
              "scheduler_job_id": None, "heartbeat_unix": time.time(), **fields}
    (run_dir / st.LOCK_FILE).write_text(json.dumps(holder))


def test_one_writer_per_run_and_the_liveness_rules_free_a_dead_holders_lock(tmp_path,
                                                                              monkeypatch):
    a, b = st.RunLock(tmp_path), st.RunLock(tmp_path)
    assert a.acquire() and not b.acquire()  # one holder, even within one process
    assert st.read_json(tmp_path / st.LOCK_FILE)["pid"] == os.getpid()
    a.release()
    assert not (tmp_path / st.LOCK_FILE).exists() and b.acquire()
    b.release()
    _other_process_lock(tmp_path)  # a live process (our parent) holds it
    assert st.locked_elsewhere(tmp_path) and not st.RunLock(tmp_path).acquire()
    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout)
    for stale in ({"pid": dead},  # its process is gone
                  {"heartbeat_unix": time.time() - st.STALE_S - 1, "host": "elsewhere"},
                  {"host": "elsewhere", "scheduler_job_id": "77"}):  # this job, requeued
        monkeypatch.setenv("SLURM_JOB_ID", "77")
        monkeypatch.delenv("SLURM_ARRAY_JOB_ID", raising=False)
        _other_process_lock(tmp_path, **stale)
        assert not st.locked_elsewhere(tmp_path), stale
        c = st.RunLock(tmp_path)
        assert c.acquire(), stale
        assert st.read_json(tmp_path / st.LOCK_FILE)["token"] == c.token
        assert not st.RunLock(tmp_path).acquire()  # taken over: held again
        c.release()
    monkeypatch.delenv("SLURM_JOB_ID")
    _other_process_lock(tmp_path, host="elsewhere")  # a fresh foreign heartbeat: trusted
    assert not st.RunLock(tmp_path).acquire()


def test_a_brief_holder_is_waited_for_a_runs_holder_is_not(tmp_path):
    """A lock marked brief (verify --clean's) makes ``acquire(wait_brief_s)`` wait until it is
    released; a run's lock (the same live process, not brief) is refused at once, as before."""
    import threading

    brief = st.RunLock(tmp_path, brief=True)
    assert brief.acquire() and st.read_json(tmp_path / st.LOCK_FILE)["brief"] is True
    assert not st.RunLock(tmp_path).acquire()  # no wait asked: refused, as before
    threading.Timer(0.3, brief.release).start()
    t0 = time.monotonic()
    waiter = st.RunLock(tmp_path)
    assert waiter.acquire(wait_brief_s=10.0) and 0.2 < time.monotonic() - t0 < 5.0
    t0 = time.monotonic()
    assert not st.RunLock(tmp_path).acquire(wait_brief_s=10.0)  # a run's lock: not waited for
    assert time.monotonic() - t0 < 1.0
    waiter.release()
    stuck = st.RunLock(tmp_path, brief=True)
    assert stuck.acquire()
    t0 = time.monotonic()
    assert not st.RunLock(tmp_path).acquire(wait_brief_s=0.4)  # a brief holder that stays
    assert 0.4 <= time.monotonic() - t0 < 3.0
    stuck.release()


def test_a_lock_released_between_the_failed_take_and_the_read_of_its_holder_is_taken(
        tmp_path, monkeypatch):
    """The race CI found: the brief holder releases just after a waiter's exclusive create
    failed, so the waiter reads no holder at all; it tries again (it gave up, and the train left
    the run alone as running elsewhere), within its wait."""
    waiter = st.RunLock(tmp_path)
    real, calls = waiter._acquire, []

    def create() -> bool:  # the first create fails (the holder still had the file) ...
        calls.append(1)
        return len(calls) > 1 and real()

    monkeypatch.setattr(waiter, "_acquire", create)
    monkeypatch.setattr(waiter, "holder", lambda: None)  # ... and it is gone when read
    assert waiter.acquire(wait_brief_s=5.0) and len(calls) == 2
    assert st.read_json(tmp_path / st.LOCK_FILE)["token"] == waiter.token
    waiter.release()


def test_a_takeover_guard_left_by_a_killed_takeover_blocks_no_later_attempt(tmp_path):
    """The takeover holds an flock on ``.run.lock.takeover``: while another holds it (a takeover
    this instant) the lock is left alone; the file a killed takeover leaves behind, with no
    flock on it, blocks nothing (it used to block the run for 60 s and one more attempt)."""
    import fcntl

    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout)
    _other_process_lock(tmp_path, pid=dead)
    guard = tmp_path / f".{st.LOCK_FILE}.takeover"
    with open(guard, "w") as held:  # another takeover under way (a second open file: flock's
        fcntl.flock(held, fcntl.LOCK_EX)  # locks conflict even within one process)
        assert not st.RunLock(tmp_path).acquire()
    assert guard.exists()  # as a killed takeover leaves it: the file, no flock
    c = st.RunLock(tmp_path)
    assert c.acquire() and st.read_json(tmp_path / st.LOCK_FILE)["token"] == c.token
    c.release()
    from soarbench.store.check import leftover_files

    assert guard not in leftover_files(tmp_path, None)  # part of the lock, not a leftover


def test_a_refreshed_lock_stays_and_a_taken_over_one_is_not_released_by_its_old_holder(
        tmp_path):
    old = st.RunLock(tmp_path)
    assert old.acquire()
    first = st.read_json(tmp_path / st.LOCK_FILE)["heartbeat_unix"]
    time.sleep(0.01)
    old.refresh()
    assert st.read_json(tmp_path / st.LOCK_FILE)["heartbeat_unix"] > first
    _other_process_lock(tmp_path)  # as if another process had taken it over meanwhile
    old.release()
    assert st.read_json(tmp_path / st.LOCK_FILE)["token"] == "other"  # left in place


def test_a_checkpoint_of_the_earlier_layout_loads_and_the_next_one_is_written_anew(
        tmp_path, monkeypatch):
    """Runs checkpointed before the large arrays had files of their own (every array in
    agent.npz, no large_arrays in progress.json) resume; their next checkpoint splits."""
    from soarbench.store import arrays as ck_arrays
    from soarbench.store.atomic import atomic_write_checked_json, zip_crcs

    monkeypatch.setattr(ck_arrays, "LARGE_BYTES", 100)
    ck = tmp_path / "checkpoint"
    ck.mkdir()
    ki = np.arange(400.0).reshape(20, 20)
    np.savez(ck / "agent.npz", **{"gp/Ki": ki, "gp/n": np.array(20)})
    (ck / "agent.json").write_text("{}")
    atomic_write_checked_json(ck / "progress.json", {
        "episodes_done": 1, "arrays_bytes": (ck / "agent.npz").stat().st_size,
        "arrays_crc32": zip_crcs(ck / "agent.npz")})
    s = st.RunStore(tmp_path)
    arrays, _, progress = s.load_checkpoint()
    np.testing.assert_array_equal(arrays["gp/Ki"], ki)
    s.save_checkpoint({"gp/Ki": 2 * ki, "gp/n": np.array(21)}, {}, {"episodes_done": 2})
    assert (ck / "gp.Ki.npy").exists() and "gp/Ki" not in np.load(ck / "agent.npz").files
    np.testing.assert_array_equal(s.load_checkpoint()[0]["gp/Ki"], 2 * ki)


def test_a_lock_that_reads_back_wrong_for_a_moment_is_still_ours_a_gone_one_is_not(tmp_path):
    lock = st.RunLock(tmp_path)
    assert lock.acquire()
    lock.ensure_held()  # the file names it
    good = (tmp_path / st.LOCK_FILE).read_text()
    (tmp_path / st.LOCK_FILE).write_text("{")  # unreadable now (a transient error): trusted
    lock.ensure_held()
    (tmp_path / st.LOCK_FILE).write_text(good)
    _other_process_lock(tmp_path)  # taken over: another token
    with pytest.raises(st.LockLost, match="took this run over"):
        lock.ensure_held()
    lock2 = st.RunLock(tmp_path / "b")
    (tmp_path / "b").mkdir()
    assert lock2.acquire()
    (tmp_path / "b" / st.LOCK_FILE).unlink()  # released by a new holder that finished
    with pytest.raises(st.LockLost):
        lock2.ensure_held()


def test_rows_sha256_follows_the_rows_not_the_parquet_bytes(tmp_path):
    rows = [{name: None for name in EPISODE_SCHEMA.names} for _ in range(3)]
    for i, r in enumerate(rows):
        r.update(run_id="abc", episode=i + 1, total_reward=0.1 * (i + 1))
    table = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA)
    digest = st.rows_sha256(table, EPISODE_SCHEMA)
    for i, opts in enumerate(({}, {"compression": "gzip"}, {"use_dictionary": False})):
        pq.write_table(table, tmp_path / f"t{i}.parquet", **opts)
        assert st.rows_sha256(pq.read_table(tmp_path / f"t{i}.parquet"), EPISODE_SCHEMA) == digest
    assert len({(tmp_path / f"t{i}.parquet").read_bytes() for i in range(3)}) == 3
    changed = table.set_column(table.schema.get_field_index("total_reward"), "total_reward",
                               pa.array([0.1, 0.2, 0.3]))  # 0.1 * 3 is 0.30000000000000004
    assert st.rows_sha256(changed, EPISODE_SCHEMA) != digest  # one ulp of one value
    assert st.rows_sha256(table.drop_columns(["episode"]), EPISODE_SCHEMA) is None
    extra = table.append_column("note", pa.array(["a", "b", "c"]))
    assert st.rows_sha256(extra, EPISODE_SCHEMA) is None  # an extra column is no match
    reordered = table.select(list(reversed(EPISODE_SCHEMA.names)))
    assert st.rows_sha256(reordered, EPISODE_SCHEMA) is None


def test_a_table_kept_at_resume_is_recorded_by_its_bytes_on_disk(tmp_path):
    """A resume that finds nothing to drop keeps the table as it is; if another pyarrow wrote it
    (other bytes, the same rows) the next checkpoint must record those bytes, not the earlier
    checkpoint's digest of a file no longer there (a deep-RL run may checkpoint before it
    appends again)."""
    import hashlib

    s = st.RunStore(tmp_path)
    for k in (1, 2):
        s.append_episode(_episode_row(k))
    s.save_checkpoint({"x": np.zeros(2)}, {}, {"episodes_done": 2})
    f = tmp_path / st.EPISODES_FILE
    pq.write_table(pq.read_table(f), f, compression="gzip")  # as another pyarrow would
    again = st.RunStore(tmp_path)
    again.load_checkpoint()
    again.truncate(2)  # nothing to drop
    again.save_checkpoint({"x": np.zeros(2)}, {}, {"episodes_done": 2})
    progress = st.read_json(tmp_path / "checkpoint" / "progress.json")
    assert progress["episodes_sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()
    assert progress["episodes_rows_sha256"] == st.rows_sha256(pq.read_table(f), EPISODE_SCHEMA)


def test_chosen_copies_reads_each_run_from_its_best_copy():
    """One row per run id: a COMPLETED copy before any other, then the most episodes done,
    then the first path; an avoided (damaged) copy only when every copy is."""
    runs = pd.DataFrame({
        "run_id": ["a", "a", "b", "b", "b", "c", "d", "d"],
        "status": ["RUNNING", "COMPLETED", "INTERRUPTED", "RUNNING", "INTERRUPTED",
                   "COMPLETED", "COMPLETED", "COMPLETED"],
        "episodes_done": [40, 50, 3, 7, 7, 50, 50, 50],
        "path": ["r/1", "r/2", "r/3", "r/4", "r/0", "r/5", "r/7", "r/6"],
    })
    got = st.chosen_copies(runs)
    assert list(got["path"]) == ["r/2", "r/0", "r/5", "r/6"]  # the input's order kept
    assert list(got.index) == [1, 4, 5, 7]
    got = st.chosen_copies(runs, avoid=frozenset({"r/2", "r/6", "r/5"}))
    assert list(got["path"]) == ["r/1", "r/0", "r/5", "r/7"]  # c has no other copy
    unique = runs.drop_duplicates("run_id")
    assert st.chosen_copies(unique) is unique  # nothing to choose: the frame itself
    # records without a run id (an old or hand-made record) are nobody's copies: all kept
    odd = pd.concat([runs, pd.DataFrame({"run_id": [None, None], "status": "COMPLETED",
                                         "episodes_done": 50, "path": ["r/8", "r/9"]})],
                    ignore_index=True)
    assert list(st.copied(odd)) == [True] * 5 + [False] + [True] * 2 + [False] * 2
    assert list(st.chosen_copies(odd)["path"]) == ["r/2", "r/0", "r/5", "r/6", "r/8", "r/9"]


def test_damaged_runs_names_a_record_too_damaged_to_tell_its_status(tmp_path):
    """A COMPLETED run whose record lost its status, or whose status was edited (its checksum
    then differs), is named: the readers of COMPLETED runs would leave it out without a word.
    A run whose intact record says it is unfinished is not (such readers leave it out whole)."""
    db = tmp_path / "db"
    for name, status in (("lost", None), ("edited", st.INTERRUPTED), ("dead", st.RUNNING)):
        run = db / name
        run.mkdir(parents=True)
        rec = {"run_id": name, "config_hash": name * 4, "status": st.COMPLETED, "seed": 0,
               "episodes_done": 0, "episodes_total": 0}
        if name == "dead":  # intact: written with its status, and a log it lacks
            rec.update(status=status, episodes_done=1, episodes_total=2)
            st.atomic_write_checked_json(run / st.RECORD, rec)
            continue
        st.atomic_write_checked_json(run / st.RECORD, rec)
        rec = json.loads((run / st.RECORD).read_text())
        if status is None:
            del rec["status"]
        else:
            rec["status"] = status
        (run / st.RECORD).write_text(json.dumps(rec))
    states = {s.path.name: s for s in st.check_runs(db)}
    assert all(s.broken for s in states.values()), {n: s.reason() for n, s in states.items()}
    assert sorted(p.rsplit(os.sep, 1)[-1] for p in st.damaged_runs(db)) == ["edited", "lost"]
