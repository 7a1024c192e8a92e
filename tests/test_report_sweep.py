"""The tuning objective and the sweep table, on hand-built episode tables."""

import shutil

import numpy as np
import pandas as pd

from soarbench import store as st
from soarbench.config import RunConfig
from soarbench.report.sweep import run_objectives, sweep_table
from tests.test_store import _episode_row, _steps_table


def test_objective_is_the_window_mean_and_unfinished_runs_have_none():
    eps = pd.DataFrame({
        "run_id": ["a"] * 5 + ["b"] * 3,
        "episode": [1, 2, 3, 4, 5, 1, 2, 3],
        "mean_energy_gain_per_step": [-9.0, 1.0, 2.0, 4.0, 9.0, 5.0, 5.0, 5.0],
    })
    got = run_objectives(eps, first=3, last=5)
    # run a: mean of episodes 3-5 = (2 + 4 + 9) / 3 = 5; run b stops at episode 3: no objective
    assert list(got.index) == ["a"]
    assert np.isclose(got["a"], 5.0)


def _run(root, sub: str, seed: int, beta_tol: float | None, gain: float,
         agent: str = "sparse_egp") -> None:
    """A COMPLETED sparse run of two episodes (agent ``agent``), each with energy gain ``gain``
    per step."""
    cfg = RunConfig(seed=seed)
    cfg.agent.name, cfg.agent.gp_kind, cfg.agent.beta_tol = agent, "sparse", beta_tol
    h = st.config_hash(cfg)
    (root / sub).mkdir(parents=True)
    s = st.RunStore(root / sub)
    s.write_record(run_id=h[:12], status=st.COMPLETED, agent=agent, seed=seed,
                   config_hash=h, group_hash=st.group_hash(cfg), episodes_done=2,
                   episodes_total=2, config=st.config_dict(cfg), wall_s=1.0)
    for k in (1, 2):
        s.write_episode_steps(k, _steps_table(k, run_id=h[:12]))
        s.append_episode(_episode_row(k, run_id=h[:12]) | {"mean_energy_gain_per_step": gain})
    s.compact()  # a run's end, as the runner's: steps.parquet joined, then the record
    s.finish(st.COMPLETED)
    shutil.rmtree(root / sub / "steps")
    assert st.check_run(root / sub).problems == []  # a whole run: the table's checks pass it


def test_a_null_setting_is_a_row_of_the_sweep_table(tmp_path):
    # agent.beta_tol null (sigma_n^2, the default) in two runs, 5.0 in one: the default's runs
    # were dropped by groupby, and the table showed the 5.0 row alone
    _run(tmp_path, "s/0", 0, None, 1.0)
    _run(tmp_path, "s/1", 1, None, 3.0)
    _run(tmp_path, "s/2", 0, 5.0, -4.0)
    got = sweep_table(str(tmp_path), ["agent.beta_tol"], first=1, last=2)
    assert list(got["runs"]) == [2, 1]
    assert np.isnan(got["agent.beta_tol"][0]) and got["agent.beta_tol"][1] == 5.0
    assert np.allclose(got["objective"], [2.0, -4.0])  # (1 + 3) / 2, then the one run's
    assert np.allclose(got["objective_sparse_egp"], [2.0, -4.0])


def test_a_sweep_table_by_agent_ranks_the_agents(tmp_path):
    # --by agent: the per-agent columns grouped by agent twice (groupby raised "The name agent
    # occurs multiple times", a traceback; pivot_table before it "Grouper for 'agent' not
    # 1-dimensional"); each row is one agent, its objective the mean of its runs'
    _run(tmp_path, "s/0", 0, None, 1.0)
    _run(tmp_path, "s/1", 1, None, 3.0)
    _run(tmp_path, "s/2", 0, None, -4.0, agent="other")
    got = sweep_table(str(tmp_path), ["agent"], first=1, last=2)
    assert list(got["agent"]) == ["sparse_egp", "other"]
    assert list(got["runs"]) == [2, 1]
    assert np.allclose(got["objective"], [2.0, -4.0])  # (1 + 3) / 2, then the one run's
