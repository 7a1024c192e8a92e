"""The slow tier of the run database's safety: kills at each write window, double launches, and
SIGTERM to a sweep's process group. Each test starts real processes (``pytest -m slow``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from soarbench import runner as rn
from soarbench import store as st
from soarbench.cli import expand_jobs

pytestmark = pytest.mark.slow

ARGS = ["agent=epsilon_greedy", "seed=0", "experiment=quick", "experiment.episodes=3",
        "experiment.max_steps=40"]


def _cfg(runs_dir: Path):
    (job,), _, _ = expand_jobs([*ARGS, f"runs_dir={runs_dir}"])
    return job.cfg


def _logs(run_dir: Path) -> list[pd.DataFrame]:
    return [pd.read_parquet(run_dir / f).drop(columns=list(st.TIMING_COLUMNS), errors="ignore")
            for f in ("steps.parquet", "episodes.parquet")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("ref") / "run"
    assert rn.run(_cfg(d.parent), d) == st.COMPLETED
    return d


# A child doing one run, which hangs (for the parent to SIGKILL) at one write: the n-th move of a
# file onto a path ending in TARGET, or, for run.json, the move of a record with WHEN's values.
_CHILD = """
import json, os, shutil, sys, time
from pathlib import Path
marker, target, nth, when, run_dir = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), \\
    json.loads(sys.argv[4]), Path(sys.argv[5])
seen = [0]

def hang_at(src, dst):
    if not str(dst).endswith(target):
        return
    if when:
        rec = json.loads(Path(src).read_text())
        if any(rec.get(k) != v for k, v in when.items()):
            return
    seen[0] += 1
    if seen[0] == nth:
        marker.touch()
        time.sleep(300)

def wrap(real):
    def move(src, dst, *a, **k):
        hang_at(src, dst)
        return real(src, dst, *a, **k)
    return move

os.replace, os.rename = wrap(os.replace), wrap(os.rename)
real_rmtree = shutil.rmtree
def rmtree(path, *a, **k):
    hang_at(None, path) if target == "/steps" else None
    return real_rmtree(path, *a, **k)
shutil.rmtree = rmtree
import soarbench.runner as rn
from soarbench.cli import expand_jobs
(job,), _, _ = expand_jobs(sys.argv[6:] + [f"runs_dir={run_dir.parent}"])
rn.run(job.cfg, run_dir)
"""

WINDOWS = [  # (name, TARGET, n, WHEN)
    ("step file of episode 2", "episode_0002.parquet", 1, {}),
    ("episode table after episode 2", "/episodes.parquet", 2, {}),
    # the arrays and agent.json are written straight into .checkpoint.tmp/, progress.json last
    # (in the commit, behind the next episode): hang as it joins them
    ("checkpoint's temporary folder half written", "/progress.json", 2, {}),
    ("the spare recycled as the temporary folder", "/.checkpoint.tmp", 1, {}),
    ("between the checkpoint's two renames", "/checkpoint", 2, {}),
    ("the checkpoint before made the spare", "/.checkpoint.spare", 1, {}),
    ("record after episode 2", "/run.json", 1, {"episodes_done": 2, "status": "RUNNING"}),
    ("compaction into steps.parquet", "/steps.parquet", 1, {}),
    ("record marked COMPLETED", "/run.json", 1, {"status": "COMPLETED"}),
    ("steps/ removed after COMPLETED", "/steps", 1, {}),
]


@pytest.mark.parametrize("name, target, nth, when", WINDOWS, ids=[w[0] for w in WINDOWS])
def test_a_kill_at_each_write_window_loses_nothing(reference, tmp_path, name, target, nth,
                                                   when):
    import json

    run_dir, marker = tmp_path / "runs" / "run", tmp_path / "at-window"
    run_dir.parent.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(marker), target, str(nth),
                             json.dumps(when), str(run_dir), *ARGS],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert marker.exists(), f"the child never reached the window: {proc.stderr.read()[-2000:]}"
    proc.kill()
    proc.wait()
    state = st.check_run(run_dir)
    assert state.problems == [], state.problems  # a killed run is unfinished, not damaged
    assert st.plan_run(state, force=False).action in (st.Action.RESUME, st.Action.SKIP)
    assert rn.run(_cfg(run_dir.parent), run_dir) == st.COMPLETED
    after = st.check_run(run_dir, deep=True)
    assert after.problems == [] and after.leftovers == [], (after.problems, after.leftovers)
    for a, b in zip(_logs(reference), _logs(run_dir), strict=True):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not (run_dir / st.LOCK_FILE).exists()


def test_two_identical_sweeps_started_together_write_one_set_of_rows(reference, tmp_path):
    """10 times: two `soarbench train` of the same two-job sweep at once, on one runs_dir."""
    sweep = [*ARGS[:1], "seed=0..1", *ARGS[2:], "hydra/launcher=basic"]
    contended = 0
    for attempt in range(10):
        runs = tmp_path / f"try{attempt}"
        procs = [subprocess.Popen([sys.executable, "-m", "soarbench.cli", "train", *sweep,
                                   f"runs_dir={runs}"], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True) for _ in range(2)]
        outs = [p.communicate(timeout=600)[0] for p in procs]
        assert [p.returncode for p in procs] == [0, 0], outs
        contended += any("running elsewhere" in o for o in outs)
        states = st.check_runs(runs, deep=True)
        assert len(states) == 2, [s.path for s in states]
        for s in states:
            assert s.problems == [] and s.status == st.COMPLETED, (attempt, s.problems)
            eps = pd.read_parquet(s.path / "episodes.parquet")
            assert list(eps.episode) == [1, 2, 3], (attempt, list(eps.episode))
            steps = pd.read_parquet(s.path / "steps.parquet")
            assert len(steps) == eps.steps.sum()
        seed0 = next(s.path for s in states if s.record["seed"] == 0)
        for a, b in zip(_logs(reference), _logs(seed0), strict=True):
            pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert contended, "the two commands never met on one run: the race was not exercised"


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _long_sweep(runs: Path, seeds: str) -> subprocess.Popen:
    """A joblib sweep of long epsilon_greedy runs in its own session, returned once both
    workers have finished an episode. SIGINT at its default: a job started in the background
    by a shell (nohup make test &) inherits it ignored, and Python then keeps it so."""
    long = ["agent=epsilon_greedy", f"seed={seeds}", "experiment=quick", "experiment.episodes=50",
            "experiment.max_steps=200", "hydra.launcher.n_jobs=2", f"runs_dir={runs}"]
    proc = subprocess.Popen([sys.executable, "-m", "soarbench.cli", "train", *long],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        # run folders sit at runs/<sweep>/<job>/; a recursive walk would step into the
        # checkpoint folders the running jobs swap and drop (.checkpoint.spare) and fail
        recs = [st.read_json(f) or {} for f in runs.glob("*/*/run.json")]
        if len(recs) == 2 and all(r.get("episodes_done", 0) >= 1 for r in recs):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep ended before it was signalled"
    return proc


def test_sigterm_to_a_sweeps_process_group_ends_every_worker_and_prints_the_summary(tmp_path):
    runs = tmp_path / "runs"
    proc = _long_sweep(runs, "0..1")
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    while _group_alive(proc.pid) and time.time() - t0 < 30:
        time.sleep(0.1)
    took = time.time() - t0
    assert not _group_alive(proc.pid) and took < 10, f"{took:.1f} s"
    assert proc.returncode == rn.EXIT_SIGTERM, (out[-2000:], err[-2000:])
    assert "results" in out and "2 of 2 run(s) did not complete" in err
    assert "Traceback" not in out + err
    for s in st.check_runs(runs):  # a worker killed outright too: its record marked after
        assert s.problems == [] and not s.alive
        assert s.status == st.INTERRUPTED


def test_sigint_to_the_launcher_alone_leaves_no_record_running(tmp_path):
    """joblib stops its workers outright when the launcher alone gets SIGINT (a kill -INT of
    its pid; Ctrl-C in a terminal signals the whole group): they cannot record their end, so the
    command marks their records INTERRUPTED before its summary. None looks RUNNING, none is
    damaged, and the next train resumes them."""
    runs = tmp_path / "runs"
    proc = _long_sweep(runs, "0..3")
    os.kill(proc.pid, signal.SIGINT)  # the launcher alone, not its group
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out[-2000:], err[-2000:])
    states = st.check_runs(runs)
    assert states, "no run was started"
    for s in states:
        assert s.problems == [] and not s.alive
        assert s.status in (st.INTERRUPTED, st.COMPLETED), (s.path, s.status)
    assert any(s.status == st.INTERRUPTED for s in states)
