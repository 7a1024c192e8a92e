"""Constant reference policies: one action at every step, chosen by ``agent.action``.

The flights are checked against geometry, not against the code's own numbers: heading at the
thermal centre, the straight constant's track stays on the line from its start through the centre
(the toroidal thermal's wind is radial, so it pushes along that line only); the turning constant
banks to the env's 45-degree limit and its heading grows (positive bank turns right).
"""

from __future__ import annotations

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from soarbench import build
from soarbench import store as st
from soarbench.config import CONF_DIR, ConfigError, hashed_dict, register_configs, validate


@pytest.fixture(scope="module")
def cfg_of():
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        yield lambda *ov: compose("config", overrides=list(ov))


def fly(cfg, episode=1):
    """(steps table as dict of arrays, termination) of one episode of ``cfg``'s agent."""
    c = build.check(cfg)
    env, agent = build.make_env_and_agent(c)
    obs, info = env.reset(seed=c.seed, options={"episode": episode})
    start = info["state"].copy()
    rows, action = [], agent.begin_episode(obs, info)
    while action is not None:
        obs, reward, term, trunc, info = env.step(action)
        rows.append((action, *info["state"]))
        action = agent.observe(reward, obs, info, term, trunc)
    return start, np.array(rows), info["termination"], agent


@pytest.mark.parametrize("preset, action", [("constant_straight", 4),
                                            ("constant_straight_up", 5),
                                            ("constant_turn_up", 8)])
def test_presets_name_their_action_and_take_it_at_every_step(cfg_of, preset, action):
    c = build.check(cfg_of(f"agent={preset}"))
    assert (c.agent.kind, c.agent.action) == ("constant", action)
    _, rows, _, agent = fly(cfg_of(f"agent={preset}", "seed=2"))
    assert set(rows[:, 0].astype(int)) == {action}
    assert agent.n_obs == len(rows) and agent.bv_size == 0
    assert np.isnan(agent.last_decision["q_value"]) and agent.last_decision["greedy_action"] == -1


def test_straight_flies_the_line_through_the_centre_and_leaves_by_a_side(cfg_of):
    for episode in (1, 7, 19):
        start, rows, end, _ = fly(cfg_of("agent=constant_straight", "seed=0"), episode)
        xy = rows[:, 1:3]
        centre = np.array([150.0, 150.0])
        u = (centre - start[:2]) / np.linalg.norm(centre - start[:2])
        cross_track_m = (xy - start[:2]) @ np.array([-u[1], u[0]])
        assert np.abs(cross_track_m).max() < 1e-6
        assert np.all(rows[:, 5] == 0.0)  # bank never leaves zero
        assert end == "lateral"
        # it went past the centre: the exit lies on the far side of the start
        assert (xy[-1] - centre) @ u > 0


def test_turn_up_banks_to_the_limit_and_turns_right(cfg_of):
    _, rows, _, _ = fly(cfg_of("agent=constant_turn_up", "seed=1"), 3)
    bank_deg = np.degrees(rows[:, 5])
    # 30 deg/s roll rate: 30 deg after one 1-s step, the 45-deg limit from the second on
    assert bank_deg[0] == pytest.approx(30.0, abs=1e-9)
    assert np.allclose(bank_deg[1:], 45.0, atol=1e-9)
    dheading = np.diff(np.unwrap(rows[:, 7]))
    assert np.all(dheading[1:] > 0)  # clockwise from north: a right turn


def test_action_is_required_in_range_and_only_for_constants(cfg_of):
    with pytest.raises(ConfigError, match=r"^agent\.action=None is out of range: .*0\.\.8"):
        build.check(cfg_of("agent=constant"))
    with pytest.raises(ConfigError, match=r"^agent\.action=9 is out of range"):
        build.check(cfg_of("agent=constant", "agent.action=9"))
    with pytest.raises(ConfigError, match=r"^agent\.action=4 is out of range: only"):
        validate(cfg_of("agent=egp_full", "agent.action=4"))
    assert build.check(cfg_of("agent=constant", "agent.action=7")).agent.action == 7


@pytest.mark.slow  # composes and hashes all nine constants and the learners (about 1 s)
def test_each_action_is_its_own_run_and_no_other_agent_hashes_it(cfg_of):
    ids = {st.run_id_of(st.config_hash(validate(cfg_of("agent=constant", f"agent.action={k}"))))
           for k in range(9)}
    assert len(ids) == 9
    plain = validate(cfg_of("agent=random"))
    assert "action" not in hashed_dict(plain)["agent"]


def test_checkpoint_round_trip(cfg_of):
    c = build.check(cfg_of("agent=constant_turn_up", "seed=4"))
    env, a = build.make_env_and_agent(c)
    _, b = build.make_env_and_agent(c)
    obs, info = env.reset(seed=4, options={"episode": 1})
    a.begin_episode(obs, info)
    obs, r, term, trunc, info = env.step(8)
    a.observe(r, obs, info, term, trunc)
    arrays, meta = a.state_dict()
    b.load_state_dict(arrays, meta)
    assert (b.n_obs, b.in_episode) == (1, True)
    assert b.observe(r, obs, info, False, False) == 8
