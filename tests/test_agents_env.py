"""The five learners of the paper fly the soaring env end to end (short episodes)."""

import numpy as np
import pytest

from soarbench.build import make_agent
from soarbench.env import SoaringEnv

LEARNERS = ["egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy"]


@pytest.mark.slow  # about 3 s for the five; the golden runs fly two learners in the fast tier
@pytest.mark.parametrize("name", LEARNERS)
def test_learner_completes_two_episodes(name, compose):
    env = SoaringEnv(max_steps=30)
    cfg = compose(f"agent={name}", "seed=11")
    agent = make_agent(cfg, env.lookahead_model())
    exact = cfg.agent.gp_kind == "exact"
    total_steps = 0
    for episode in (1, 2):
        obs, info = env.reset(seed=cfg.seed, options={"episode": episode})
        action = agent.begin_episode(obs, info)
        done = False
        while not done:
            d = agent.last_decision
            assert np.isfinite(d["q_value"]) and d["decision_ms"] >= 0
            if cfg.agent.selection == "epsilon":
                assert np.isnan(d["info_value"]) and np.isnan(d["omega"])
                assert d["info_action"] == -1
            else:
                assert d["info_value"] > 0 and 0 < d["omega"] <= 1
                assert -1 <= d["info_action"] <= 8  # -1: tied (mirror-image actions early on)
                if d["greedy_action"] == d["info_action"] >= 0:  # both terms agree: so does J
                    assert action == d["greedy_action"]
            if cfg.agent.selection == "time":  # w_t of the step within the episode
                assert d["omega"] == pytest.approx(1 / (1 + env.steps / 100))
            if cfg.agent.selection == "energy":
                w = (2 / np.pi) * np.arctan(100 * info["alt_m"] / 300) * (
                    info["energy_jpkg"] / info["energy_max_jpkg"])
                assert d["omega"] == pytest.approx(w, rel=1e-12)
            before = agent.n_obs, agent.bv_size
            obs, reward, terminated, truncated, info = env.step(action)
            action = agent.observe(reward, obs, info, terminated, truncated)
            total_steps += 1
            done = terminated or truncated
            assert (action is None) == done
            assert agent.n_obs == before[0] + 1
            if exact:
                assert agent.bv_size == before[1] + 1 == agent.n_obs
            else:
                assert agent.bv_size <= agent.n_obs
    assert agent.n_obs == total_steps
    assert np.all(np.isfinite(agent.gp.y)) and np.ptp(agent.gp.y) > 0
