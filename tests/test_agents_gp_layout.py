"""The GP layout each learner chooses: look-ahead learners group K_y^-1 and B by command and
fold their buffer every 32 adds; epsilon-greedy keeps no B (it never asks for a gain)."""

import numpy as np
import pytest

from soarbench.agents.sarsa import LOOKAHEAD_FOLD_EVERY
from soarbench.build import make_env_and_agent


@pytest.mark.parametrize("name", ["egp_full", "igp_full", "egp_greedy", "sparse_egp"])
def test_lookahead_learners_group_by_command_and_fold_every_32(name, compose):
    env, agent = make_env_and_agent(compose(f"agent={name}", "seed=0"))
    gp = getattr(agent.gp, "gp", agent.gp)  # the exact GP inside a sparse one
    assert gp.group_dims == (3, 4) and gp.flush_every == LOOKAHEAD_FOLD_EVERY
    obs, info = env.reset(seed=0, options={"episode": 1})
    a = agent.begin_episode(obs, info)
    for _ in range(40):
        obs, r, term, trunc, info = env.step(a)
        a = agent.observe(r, obs, info, term, trunc)
        if a is None:
            obs, info = env.reset(seed=0, options={"episode": 2})
            a = agent.begin_episode(obs, info)
    assert gp.tracks_information
    # the slots group the points by their commands, each group in insertion order
    n0 = gp._n0
    slots = np.argsort(gp._slot[:n0])  # point of each slot
    keys = [tuple(x) for x in gp.X[slots, 3:]]
    firsts = list(dict.fromkeys(keys))
    assert keys == sorted(keys, key=firsts.index)
    for key in firsts:
        pts = [p for p, k in zip(slots, keys, strict=True) if k == key]
        assert pts == sorted(pts)


def test_epsilon_greedy_keeps_no_information_matrix(compose):
    env, agent = make_env_and_agent(compose("agent=epsilon_greedy", "seed=0"))
    assert agent.gp.group_dims is None and agent.gp.flush_every == 128
    obs, info = env.reset(seed=0, options={"episode": 1})
    a = agent.begin_episode(obs, info)
    for _ in range(30):
        obs, r, term, trunc, info = env.step(a)
        a = agent.observe(r, obs, info, term, trunc)
        if a is None:
            break
    arrays, _ = agent.state_dict()
    assert not agent.gp.tracks_information
    assert "gp/Ki" in arrays and "gp/B" not in arrays and "gp/W" not in arrays
