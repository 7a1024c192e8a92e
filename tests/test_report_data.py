"""Synthetic run directories for the report tests, and the tests of reading and grouping them.

``write_runs`` builds runs/<sweep>/<job>/ exactly as docs/design.md section 4 describes: run.json,
.hydra/config.yaml, steps.parquet with every step-log column and episodes.parquet derived from the
steps (so every episode figure can be recomputed independently from the step log).
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from soarbench.config import AgentConfig, RunConfig
from soarbench.report.data import ReportError, load_runset

STEP_COLUMNS = [
    "run_id", "episode", "step", "x_m", "y_m", "alt_m", "airspeed_mps", "bank_rad", "gamma_rad",
    "heading_rad", "r_therm_m", "psi_therm_rad", "w_up_mps", "action", "roll_cmd", "pitch_cmd",
    "reward", "energy_jpkg", "energy_gain_jpkg", "stall", "crash", "termination", "q_value",
    "info_value", "omega", "n_obs", "decision_ms", "greedy_action", "info_action",
]
TERMS = np.array(["success", "crash", "lateral", "timeout"])


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def synth_steps(run_id: str, seed: int, n_episodes: int, shift: float) -> pd.DataFrame:
    """A step log: 2-7 steps per episode, random rewards shifted by ``shift``."""
    rng = np.random.default_rng([seed, int(shift * 10) % 1000])
    frames, n_obs = [], 0
    for ep in range(1, n_episodes + 1):
        n = int(rng.integers(2, 8))
        t = np.arange(1, n + 1)
        act = rng.integers(0, 9, n)
        term = np.full(n, "", dtype=object)
        term[-1] = TERMS[rng.integers(0, 4)]
        gain = rng.normal(shift, 5.0, n)
        crash = term == "crash"
        frames.append(pd.DataFrame({
            "run_id": run_id, "episode": ep, "step": t,
            "x_m": rng.uniform(0, 300, n), "y_m": rng.uniform(0, 300, n),
            "alt_m": rng.uniform(0, 300, n), "airspeed_mps": rng.uniform(9, 30, n),
            "bank_rad": 0.0, "gamma_rad": 0.0, "heading_rad": 0.0, "r_therm_m": 50.0,
            "psi_therm_rad": 0.0, "w_up_mps": 1.0, "action": act, "roll_cmd": act // 3 - 1,
            "pitch_cmd": act % 3 - 1, "reward": gain - 7225.56 * crash,
            "energy_jpkg": 1500.0 + np.cumsum(gain), "energy_gain_jpkg": gain,
            "stall": False, "crash": crash, "termination": term, "q_value": np.nan,
            "info_value": np.nan, "omega": np.nan, "n_obs": n_obs + t, "decision_ms": 1.0,
            "greedy_action": -1, "info_action": -1,
        }))
        n_obs += n
    return pd.concat(frames, ignore_index=True)[STEP_COLUMNS]


def episodes_from_steps(steps: pd.DataFrame, budget: int | None) -> pd.DataFrame:
    """The episode table of docs/design.md section 4, derived from a step log."""
    g = steps.groupby("episode")
    ep = pd.DataFrame({
        "run_id": g["run_id"].first(), "steps": g.size(), "total_reward": g["reward"].sum(),
        "mean_reward_per_step": g["reward"].mean(),
        "mean_energy_gain_per_step": g["energy_gain_jpkg"].mean(),
        "termination": g["termination"].last(), "n_obs": g["n_obs"].last(),
        "start_x_m": g["x_m"].first(), "start_y_m": g["y_m"].first(),
        "start_alt_m": g["alt_m"].first(), "wall_s": 0.01,
    }).reset_index()
    ep["bv_size"] = ep["n_obs"] if budget is None else np.minimum(ep["n_obs"], budget)
    return ep[["run_id", "episode", "steps", "total_reward", "mean_reward_per_step",
               "mean_energy_gain_per_step", "termination", "n_obs", "bv_size", "start_x_m",
               "start_y_m", "start_alt_m", "wall_s"]]


def write_run(root: Path, sweep: str, job: int, agent: str, seed: int, n_episodes: int = 12,
              status: str = "COMPLETED", kind: str = "gp_sarsa", shift: float = 0.0,
              budget: int | None = None, alpha: float = 0.5) -> Path:
    """One run directory; returns its path."""
    path = root / sweep / str(job)
    (path / ".hydra").mkdir(parents=True)
    cfg = OmegaConf.structured(RunConfig(seed=seed, agent=AgentConfig(name=agent, kind=kind,
                                                                       alpha=alpha)))
    (path / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    plain = OmegaConf.to_container(cfg)
    run_id = f"{agent}-{sweep}-{job}"
    steps = synth_steps(run_id, seed, n_episodes, shift)
    steps.to_parquet(path / "steps.parquet", index=False)
    episodes_from_steps(steps, budget).to_parquet(path / "episodes.parquet", index=False)
    record = {
        "run_id": run_id, "status": status, "agent": agent, "seed": seed,
        "config_hash": _hash(plain), "group_hash": _hash({**plain, "seed": None}),
        "episodes_done": n_episodes, "episodes_total": n_episodes, "wall_s": 1.0, "error": "",
    }
    (path / "run.json").write_text(json.dumps(record))
    return path


def write_runs(root: Path, agents=(("egp_full", 3, 20.0), ("epsilon_greedy", 3, 5.0)),
               n_episodes: int = 12, reference: tuple[str, ...] = ()) -> Path:
    """A sweep per agent: (name, n_trials, reward shift); reference policies with 2 trials."""
    for name, n, shift in agents:
        for s in range(n):
            write_run(root, f"sweep_{name}", s, name, s, n_episodes, shift=shift,
                      budget=10 if name == "sparse_egp" else None)
    for name in reference:
        for s in range(2):
            write_run(root, f"sweep_{name}", s, name, s, n_episodes, kind=name, shift=-3.0)
    return root


# ---------------------------------------------------------------------------------------------


def test_groups_by_group_hash_and_orders_trials_by_seed(tmp_path):
    write_runs(tmp_path, reference=("random",))
    # same agent, one config value changed: a separate group, never pooled
    for s in range(2):
        write_run(tmp_path, "sweep_alpha", s, "egp_full", s, alpha=0.1)
    rs = load_runset(tmp_path)
    labels = [g.label for g in rs.groups]
    assert len(rs.groups) == 4
    assert sorted(g.n_trials for g in rs.groups) == [2, 2, 3, 3]
    assert sum(lab.startswith("egp_full [") for lab in labels) == 2  # disambiguated by hash
    assert rs.groups[-1].agent == "random" and rs.groups[-1].reference
    for g in rs.groups:
        assert list(g.runs["seed"]) == sorted(g.runs["seed"])
        assert g.matrix("steps").shape == (g.n_trials, 12)
    assert sorted(g.config["alpha"] for g in rs.groups if g.agent == "egp_full") == [0.1, 0.5]


def test_matrix_rows_are_trials_in_seed_order(tmp_path):
    write_runs(tmp_path, agents=(("egp_full", 3, 0.0),))
    g = load_runset(tmp_path).groups[0]
    m = g.matrix("mean_reward_per_step")
    for i, path in enumerate(g.runs["path"]):
        steps = pd.read_parquet(Path(path) / "steps.parquet")
        np.testing.assert_allclose(m[i], steps.groupby("episode")["reward"].mean().to_numpy())


def test_empty_runs_directory_is_one_line_error(tmp_path):
    with pytest.raises(ReportError, match=r"^no runs in .*run\.json") as e:
        load_runset(tmp_path)
    assert "\n" not in str(e.value)
    with pytest.raises(ReportError, match="does not exist"):
        load_runset(tmp_path / "nope")


def _beating(path: Path) -> None:
    """Give a RUNNING record the heartbeat of a job alive on this host (this process's parent:
    the liveness rules count this process itself as the one starting the run)."""
    record = json.loads((path / "run.json").read_text())
    record.update(host=socket.gethostname(), pid=os.getppid(), heartbeat_unix=time.time())
    (path / "run.json").write_text(json.dumps(record))


def test_not_completed_runs_are_listed_and_left_out(tmp_path):
    write_runs(tmp_path, agents=(("egp_full", 3, 0.0),))
    write_run(tmp_path, "sweep_egp_full", 3, "egp_full", 3, status="FAILED")
    _beating(write_run(tmp_path, "sweep_egp_full", 4, "egp_full", 4, status="RUNNING"))
    write_run(tmp_path, "sweep_egp_full", 5, "egp_full", 5, status="RUNNING")  # no heartbeat
    rs = load_runset(tmp_path)
    g = rs.groups[0]
    assert g.n_trials == 3 and 3 not in set(g.runs["seed"])
    # the job of the last is gone: it waits for a train to resume it (as `runs` says), not
    # for its job to end
    assert g.excluded == ["egp_full-sweep_egp_full-3 (FAILED)",
                          "egp_full-sweep_egp_full-4 (RUNNING)",
                          "egp_full-sweep_egp_full-5 (RUNNING (dead))"]
    (note,) = rs.notes
    assert "left out 3 run(s)" in note and "3 trial(s) remain" in note and "\n" not in note


def test_a_running_run_that_ends_while_the_report_reads_is_not_called_dead(tmp_path,
                                                                         monkeypatch):
    """The records are read first, the COMPLETED runs' episodes next (minutes on a large
    database); a RUNNING run that finished meanwhile (its record COMPLETED now), or whose
    folder was removed, was named 'RUNNING (dead)' from its record read again: its job was
    never seen dead. It stays what the records said, RUNNING."""
    import shutil

    from soarbench.report import data

    write_runs(tmp_path, agents=(("egp_full", 3, 0.0),))
    finished = write_run(tmp_path, "sweep_egp_full", 3, "egp_full", 3, status="RUNNING")
    removed = write_run(tmp_path, "sweep_egp_full", 4, "egp_full", 4, status="RUNNING")
    _beating(finished)
    _beating(removed)
    read = data._read_episodes

    def meanwhile(*args, **kwargs):
        record = json.loads((finished / "run.json").read_text())
        (finished / "run.json").write_text(json.dumps({**record, "status": "COMPLETED"}))
        shutil.rmtree(removed)
        return read(*args, **kwargs)

    monkeypatch.setattr(data, "_read_episodes", meanwhile)
    g = load_runset(tmp_path).groups[0]
    assert g.excluded == ["egp_full-sweep_egp_full-3 (RUNNING)",
                          "egp_full-sweep_egp_full-4 (RUNNING)"]


def test_no_completed_run_at_all(tmp_path):
    write_run(tmp_path, "s", 0, "egp_full", 0, status="INTERRUPTED")
    with pytest.raises(ReportError, match=r"no COMPLETED runs .*1 INTERRUPTED"):
        load_runset(tmp_path)
    write_run(tmp_path, "s", 1, "egp_full", 1, status="RUNNING")  # its job died: no heartbeat
    _beating(write_run(tmp_path, "s", 2, "egp_full", 2, status="RUNNING"))
    with pytest.raises(ReportError, match=r"no COMPLETED runs .*\(3 run\(s\): ") as err:
        load_runset(tmp_path)
    counts = str(err.value).split("(3 run(s): ")[1].removesuffix(")").split(", ")
    assert sorted(counts) == ["1 INTERRUPTED", "1 RUNNING", "1 RUNNING (dead)"]


def test_single_trial_is_said(tmp_path):
    write_runs(tmp_path, agents=(("egp_full", 1, 0.0),))
    rs = load_runset(tmp_path)
    assert rs.notes == [f"egp_full [{rs.groups[0].group_hash[:8]}]: a single trial: no interval"]


def test_corrupt_parquet_is_named_or_skipped(tmp_path):
    write_runs(tmp_path, agents=(("egp_full", 3, 0.0),))
    bad = tmp_path / "sweep_egp_full" / "1" / "episodes.parquet"
    bad.write_bytes(bad.read_bytes()[:-40])  # torn footer, as after a kill mid-write
    with pytest.raises(ReportError, match=r"corrupt or unreadable Parquet file .*1/episodes"):
        load_runset(tmp_path)
    rs = load_runset(tmp_path, skip_bad=True)
    assert rs.groups[0].n_trials == 2
    assert "corrupt episodes.parquet, skipped" in rs.notes[0]


def test_completed_run_without_episode_rows(tmp_path):
    write_runs(tmp_path, agents=(("egp_full", 2, 0.0),), n_episodes=4)
    (tmp_path / "sweep_egp_full" / "1" / "episodes.parquet").unlink()
    with pytest.raises(ReportError, match=r"COMPLETED run\(s\) egp_full-sweep_egp_full-1 .*no "):
        load_runset(tmp_path)
    rs = load_runset(tmp_path, skip_bad=True)
    assert rs.groups[0].n_trials == 1
    assert rs.groups[0].excluded == ["egp_full-sweep_egp_full-1 (no episode rows, skipped)"]
