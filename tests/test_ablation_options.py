"""The options that isolate the information term: gp.prior_mean and egp_full's zero-information
twin (agent.info_scale = 0), and eq. 9's integration box as a config value."""

from __future__ import annotations

import numpy as np
import pytest

from soarbench import store as st
from soarbench.build import check, make_agent, make_env
from soarbench.config import ConfigError
from tests._compose import compose


def cfg_of(*overrides: str):
    return check(compose("experiment=quick", *overrides))


def fly(cfg, episodes: int = 2):
    """(agent, decisions): each decision record with the action taken and the obs it saw."""
    env = make_env(cfg)
    agent = make_agent(cfg, env.unwrapped.lookahead_model())
    decisions = []
    for episode in range(1, episodes + 1):
        obs, info = env.reset(seed=cfg.seed, options={"episode": episode})
        action = agent.begin_episode(obs, info)
        while action is not None:
            decisions.append(dict(agent.last_decision, action=action))
            obs, reward, terminal, truncated, info = env.step(action)
            action = agent.observe(reward, obs, info, terminal, truncated)
    return agent, decisions


def test_prior_mean_by_hand_on_one_transition():
    """Empty GP: Qbar = m0 everywhere. After one terminal step with reward r from x, the stored
    target relative to m0 is alpha (r - m0), so
    Qbar(x) = m0 + k(x,x)/(k(x,x)+sn2) alpha (r - m0)."""
    m0, r = -55.0, 7.0
    cfg = cfg_of("agent=epsilon_greedy", "agent.epsilon=0.0", f"gp.prior_mean={m0}")
    env = make_env(cfg)
    agent = make_agent(cfg, env.unwrapped.lookahead_model())
    obs, info = env.reset(seed=cfg.seed, options={"episode": 1})
    assert np.all(agent.q_values(obs[None, :3]) == m0)
    action = agent.begin_episode(obs, info)
    assert agent.last_decision["q_value"] == m0
    assert agent.observe(r, obs, info, terminal=True, truncated=False) is None
    sf2, sn2, alpha = cfg.gp.signal_var, cfg.gp.noise_var, cfg.agent.alpha
    assert agent.gp.y[0] == pytest.approx(alpha * (r - m0), rel=1e-12)
    expected = m0 + sf2 / (sf2 + sn2) * alpha * (r - m0)
    assert agent.q_values(obs[None, :3])[0, action] == pytest.approx(expected, rel=1e-12)
    far = np.array([[1e6, 0.0, 25.0]])  # far from every training input: back to the prior
    assert agent.q_values(far)[0] == pytest.approx(np.full(9, m0), abs=1e-9)


def test_prior_mean_zero_is_the_paper_and_leaves_the_run_identity():
    base, explicit = cfg_of("seed=3"), cfg_of("seed=3", "gp.prior_mean=0.0")
    assert st.config_hash(base) == st.config_hash(explicit)
    assert st.config_hash(cfg_of("seed=3", "gp.prior_mean=-55")) != st.config_hash(base)


@pytest.mark.slow
def test_zero_information_twin_is_greedy_on_qbar_and_still_logs_the_information():
    _, twin = fly(cfg_of("agent=egp_full_noinfo", "seed=2"))
    assert len(twin) > 10
    untied = [d for d in twin if d["greedy_action"] >= 0]
    assert len(untied) >= len(twin) - 2  # Qbar ties only while the GP is (almost) empty
    assert all(d["action"] == d["greedy_action"] for d in untied)
    assert all(np.isfinite(d["info_value"]) and d["info_value"] > 0 for d in twin)
    # egp_full itself on the same seed is overruled by the information term at some steps
    _, full = fly(cfg_of("agent=egp_full", "seed=2"))
    assert any(d["greedy_action"] >= 0 and d["action"] != d["greedy_action"] for d in full)


def test_integration_box_from_the_config_reaches_the_gp():
    lo, hi = [0.0, -3.14159, 9.0, -1.0, -1.0], [150.0, 3.14159, 30.0, 1.0, 1.0]
    cfg = cfg_of(f"gp.box_lo={lo}", f"gp.box_hi={hi}")
    agent = make_agent(cfg, make_env(cfg).unwrapped.lookahead_model())
    assert agent.gp.box_lo.tolist() == lo and agent.gp.box_hi.tolist() == hi
    default = cfg_of()
    state_lo, state_hi = make_env(default).unwrapped.lookahead_model().state_box()
    agent = make_agent(default, make_env(default).unwrapped.lookahead_model())
    assert agent.gp.box_lo.tolist() == state_lo.tolist()
    assert agent.gp.box_hi.tolist() == state_hi.tolist()


@pytest.mark.parametrize("overrides, key", [
    (["gp.box_lo=[0,0,0,0,0]"], "gp.box_lo"),
    (["gp.box_lo=[0,0,0,0]", "gp.box_hi=[1,1,1,1]"], "gp.box_lo"),
    (["gp.box_lo=[0,0,0,0,0]", "gp.box_hi=[1,1,0,1,1]"], "gp.box_hi"),
    (["agent.info_scale=-1"], "agent.info_scale"),
    (["gp.prior_mean=nan"], "gp.prior_mean"),
])
def test_bad_values_of_the_new_options_are_one_line(overrides, key):
    with pytest.raises(ConfigError) as e:
        cfg_of(*overrides)
    assert str(e.value).startswith(f"{key}=") and "\n" not in str(e.value)


def test_figure7_fallback_adds_the_runs_prior_mean(tmp_path, monkeypatch):
    """The report's Figure-7 values from the GP's raw arrays (when the agent cannot be restored)
    equal the restored agent's own q_values, prior mean m0 = -55 included; a run.json without
    the field (a run older than it) gives its neutral 0."""
    import json

    from soarbench import build, runner
    from soarbench.report.value import load_q_values, stored_prior_mean

    cfg = cfg_of("agent=epsilon_greedy", "gp.prior_mean=-55")
    assert runner.run(cfg, tmp_path / "run") == "COMPLETED"
    rel = np.array([[20.0, 0.3, 15.0], [80.0, -2.0, 22.0], [1e6, 0.0, 25.0]])
    q_agent, why = load_q_values(tmp_path / "run")
    assert why == "" and q_agent(rel)[2] == pytest.approx(np.full(9, -55.0), abs=1e-9)

    def fail(run_path):
        raise RuntimeError("checkpoint older than the agent code")

    monkeypatch.setattr(build, "load_agent", fail)
    q_raw, why = load_q_values(tmp_path / "run")
    assert why == ""
    np.testing.assert_allclose(q_raw(rel), q_agent(rel), rtol=1e-12, atol=1e-9)
    assert not np.allclose(q_raw(rel)[:2], q_agent(rel)[:2] + 55.0)  # m0 is in both, once

    record = tmp_path / "run" / "run.json"
    data = json.loads(record.read_text())
    del data["config"]["gp"]["prior_mean"]
    record.write_text(json.dumps(data))
    assert stored_prior_mean(tmp_path / "run") == 0.0
