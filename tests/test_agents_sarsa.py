"""GP-SARSA(lambda), Algorithm 1: hand-computed TD(lambda), a dense transcription, look-ahead.

The agent is driven along fixed trajectories (observations that do not depend on its actions) so
that every target and every choice can be computed independently. The look-ahead uses a small
kinematic stand-in for the no-wind model (defined here; the dynamics are not under test).
"""

import copy
import dataclasses
import json

import numpy as np
import pytest

from soarbench.agents.rollout import full_information_values, gp_inputs
from soarbench.build import make_agent
from soarbench.config import AgentConfig, GPConfig, RunConfig
from tests._compose import compose
from tests.test_dense import dense_agent

CENTRE = np.array([150.0, 150.0])
COMMANDS = np.array([[r, p] for r in (-1, 0, 1) for p in (-1, 0, 1)], dtype=int)
E_MAX = 9.81 * 300 + 0.5 * 36.6**2


class StubLookahead:
    """A kinematic glider: bank and flight-path angle step by the commands, no drag, no wind."""

    n_actions = 9
    action_commands = COMMANDS

    def step(self, states, actions):
        s = np.array(states, dtype=float)
        c = COMMANDS[np.asarray(actions)]
        s[:, 4] = np.clip(s[:, 4] + np.deg2rad(30.0) * c[:, 0], -np.pi / 4, np.pi / 4)
        s[:, 5] = np.clip(s[:, 5] + np.deg2rad(10.0) * c[:, 1], -0.87, 0.87)
        s[:, 3] = np.maximum(s[:, 3] - 9.81 * np.sin(s[:, 5]), 5.0)
        s[:, 6] = np.mod(s[:, 6] + 9.81 * np.tan(s[:, 4]) / s[:, 3], 2 * np.pi)
        v = s[:, 3] * np.cos(s[:, 5])
        s[:, 0] += v * np.sin(s[:, 6])
        s[:, 1] += v * np.cos(s[:, 6])
        s[:, 2] += s[:, 3] * np.sin(s[:, 5])
        return s

    def relative_state(self, states):
        s = np.atleast_2d(states)
        east, north = CENTRE[0] - s[:, 0], CENTRE[1] - s[:, 1]
        psi = np.arctan2(east, north) - s[:, 6]
        psi = np.pi - np.mod(np.pi - psi, 2 * np.pi)
        return np.stack([np.hypot(east, north), psi, s[:, 3]], axis=1)

    def state_box(self):
        lo = np.array([0.0, -np.pi, 9.54, -1.0, -1.0])
        hi = np.array([150.0 * np.sqrt(2.0), np.pi, 36.6, 1.0, 1.0])
        return lo, hi


MODEL = StubLookahead()


def config(seed=0, gp=None, **agent):
    fields = {"name": "test", "selection": "energy", "rollout": "full", "gp_kind": "exact"}
    fields |= agent
    return RunConfig(seed=seed, agent=AgentConfig(**fields), gp=gp or GPConfig())


def info_of(state):
    return {
        "state": state,
        "alt_m": float(state[2]),
        "box_m": 300.0,
        "energy_jpkg": 9.81 * state[2] + 0.5 * state[3] ** 2,
        "energy_max_jpkg": E_MAX,
    }


def trajectory(n, start, actions_seed=0):
    """n + 1 full states flown by the stub under a fixed random action sequence."""
    rng = np.random.default_rng(actions_seed)
    states = [np.asarray(start, dtype=float)]
    for _ in range(n):
        states.append(MODEL.step(states[-1][None], rng.integers(9, size=1))[0])
    return states


def run_episode(agent, states, rewards, terminal=True, truncated=False):
    """Feed one fixed episode; returns the actions the agent chose."""
    obs = MODEL.relative_state(states[0])[0]
    actions = [agent.begin_episode(obs, info_of(states[0]))]
    for t, r in enumerate(rewards):
        last = t == len(rewards) - 1
        s = states[t + 1]
        a = agent.observe(r, MODEL.relative_state(s)[0], info_of(s), terminal and last,
                          truncated and last)
        if a is None:
            assert last
        else:
            actions.append(a)
    return actions


# ---------------------------------------------------------------- hand-computed TD(lambda)
ISOLATED = GPConfig(length_scales=[0.01, 0.001, 0.001, 0.01, 0.01], signal_var=1.0,
                    noise_var=1e-6)


def isolated_states(r_values):
    # far apart in r_therm (1 m steps, length scale 1 cm): no two points interact
    return [np.array([150.0, 150.0 - r, 100.0, 15.0, 0.0, 0.0, 0.0]) for r in r_values]


def test_chain_targets_equal_hand_computed_td_lambda():
    agent = make_agent(config(gp=ISOLATED, selection="epsilon", rollout="none", epsilon=0.0,
                              alpha=0.5, gamma=0.9, lam=0.8), MODEL)
    # episode 1: s0..s4 at r = 10, 11, 12, 13 and the terminal s4 = s0 (a bootstrap would see
    # the stored point at s0, so the hand values only hold if the terminal step does not bootstrap)
    states = isolated_states([10.0, 11.0, 12.0, 13.0, 10.0])
    run_episode(agent, states, [1.0, 2.0, -3.0, 4.0], terminal=True)
    # Every Q_a and every bootstrap Qbar(s', a') is 0 (unvisited, isolated), so delta_t = r_t and
    # y_k = alpha * sum_{t >= k} (gamma lambda)^(t - k) r_t, gamma lambda = 0.72:
    hand = [0.5 * (1 + 0.72 * 2 - 0.72**2 * 3 + 0.72**3 * 4),  # 1.188896
            0.5 * (2 - 0.72 * 3 + 0.72**2 * 4),  # 0.9568
            0.5 * (-3 + 0.72 * 4),  # -0.06
            0.5 * 4]  # 2.0
    np.testing.assert_allclose(agent.gp.y, hand, rtol=1e-9, atol=1e-12)
    assert agent.n_obs == agent.bv_size == 4

    # episode 2, truncated: traces restart, so episode-1 targets move only through the
    # bootstrap. The last s' is s0 of episode 1: the greedy a' is the stored action there, with
    # Qbar = y1 sf2 / (sf2 + sn2) (one isolated point), and truncation bootstraps on it.
    states2 = isolated_states([20.0, 21.0, 10.0])
    run_episode(agent, states2, [5.0, -1.0], terminal=False, truncated=True)
    q_boot = hand[0] / (1.0 + 1e-6)
    d2 = -1.0 + 0.9 * q_boot  # delta of the second (truncated) step
    hand2 = [0.5 * (5.0 + 0.72 * d2), 0.5 * d2]
    np.testing.assert_allclose(agent.gp.y[:4], hand, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(agent.gp.y[4:], hand2, rtol=1e-9, atol=1e-12)
    assert agent.n_obs == 6


# ---------------------------------------------------------------- dense transcription
# The bearing kernel in its paper-literal wrapped form (with a few points it is positive
# definite); tests/test_dense.py covers the default periodic-images form on the real env.
INTERACTING = GPConfig(length_scales=[50.0, 0.8, 5.0, 1.5, 1.5], signal_var=1.0e6,
                       noise_var=900.0, periodic="wrapped")


def test_interacting_points_match_dense_transcription():
    # soarbench/agents/dense.py: Algorithm 1 by fresh Cholesky solves and quadrature volumes
    cfg = config(gp=INTERACTING, alpha=0.6, gamma=0.95, lam=0.7)
    agent = make_agent(cfg, MODEL)
    dense = dense_agent(cfg, MODEL)
    _match_dense(cfg, agent, dense)  # one BLAS thread (conftest): the solves are small


def _match_dense(cfg, agent, dense):
    states = trajectory(7, [140.0, 120.0, 180.0, 15.0, 0.2, 0.0, 0.4])
    rewards = [-5.5, 3.0, 12.0, -7.0, 20.0, 1.0, -2.0]

    obs = MODEL.relative_state(states[0])[0]
    assert agent.begin_episode(obs, info_of(states[0])) == dense.begin_episode(
        obs, info_of(states[0]))
    for t, r in enumerate(rewards):
        terminal = t == len(rewards) - 1
        s = states[t + 1]
        args = (r, MODEL.relative_state(s)[0], info_of(s), terminal, False)
        a = agent.observe(*args)
        assert dense.observe(*args) == a
        np.testing.assert_allclose(agent.gp.y, dense.y, rtol=1e-9, atol=1e-9)
        if not terminal:
            # the wrapped kernel has a kink at the antipode, where the dense agent's bearing
            # quadrature is only second order: measured agreement 3.5e-10
            assert agent.last_decision["info_value"] == pytest.approx(
                dense.last_decision["info_value"], rel=1e-8)
    assert agent.n_obs == dense.n_obs == len(rewards)
    # the points interact: the targets are far from the isolated-point TD(lambda) formula
    gl = cfg.agent.gamma * cfg.agent.lam
    isolated = [cfg.agent.alpha * sum(gl ** (t - k) * rewards[t] for t in range(k, len(rewards)))
                for k in range(len(rewards))]
    assert np.max(np.abs(agent.gp.y - isolated)) > 0.1  # isolated points would agree to 1e-9


# ---------------------------------------------------------------- look-ahead through the GP API
@pytest.fixture(scope="module")
def trained_agent():
    agent = make_agent(config(gp=INTERACTING), MODEL)
    states = trajectory(12, [100.0, 150.0, 150.0, 15.0, 0.0, 0.0, 1.0], actions_seed=3)
    run_episode(agent, states, list(np.linspace(-10, 10, 12)))
    return agent


def test_depth_zero_is_single_point_gain(trained_agent):
    gp = trained_agent.gp
    state = np.array([130.0, 160.0, 120.0, 16.0, 0.1, 0.05, 1.2])
    got, _ = full_information_values(gp, MODEL, state, depth=0, gamma_r=0.5)
    want = gp.information_gain(gp_inputs(MODEL.relative_state(state), COMMANDS))
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_depth_one_adds_discounted_joint_gain_of_next_level(trained_agent):
    gp = trained_agent.gp
    state = np.array([130.0, 160.0, 120.0, 16.0, 0.1, 0.05, 1.2])
    single = gp.information_gain(gp_inputs(MODEL.relative_state(state), COMMANDS))
    want = np.empty(9)
    for j in range(9):  # one subtree at a time, one set per call
        nxt = MODEL.step(state[None], [j])
        level1 = gp_inputs(MODEL.relative_state(nxt), COMMANDS)
        want[j] = single[j] + 0.5 * gp.joint_information_gain(level1, np.zeros(9, int), 1)[0]
    got, _ = full_information_values(gp, MODEL, state, depth=1, gamma_r=0.5)
    np.testing.assert_allclose(got, want, rtol=1e-9)
    # the same through an agent whose (gamma_r, gamma_thres) give p = 1
    agent = make_agent(config(gp=INTERACTING, gamma_r=0.5, gamma_thres=0.3), MODEL)
    agent.gp = gp
    assert agent.depth == 1
    _, info_values, _, _ = agent.evaluate(MODEL.relative_state(state)[0], info_of(state))
    np.testing.assert_allclose(info_values, want, rtol=1e-9)
    # "sum" level gain: the single gains of the level added up
    summed, _ = full_information_values(gp, MODEL, state, depth=1, gamma_r=0.5, level_gain="sum")
    want_sum = single + 0.5 * np.array([
        gp.information_gain(gp_inputs(MODEL.relative_state(MODEL.step(state[None], [j])),
                                      COMMANDS)).sum() for j in range(9)])
    np.testing.assert_allclose(summed, want_sum, rtol=1e-9)


def test_shared_state_q_values_equal_gp_mean(trained_agent):
    rel = MODEL.relative_state(trajectory(5, [120.0, 140.0, 100.0, 14.0, 0.0, 0.0, 2.0])[-1])
    rel = np.vstack([rel, [[30.0, -3.1, 12.0], [60.0, 3.1, 20.0]]])  # across the psi wrap
    got = trained_agent.q_values(rel)
    want, _ = trained_agent.gp.predict(gp_inputs(rel, COMMANDS))
    np.testing.assert_allclose(got.ravel(), want, rtol=1e-9, atol=1e-6)
    assert np.ptp(want) > 1.0  # not all zero


def test_decision_logs_the_argmax_of_each_term_alone(trained_agent):
    agent = copy.deepcopy(trained_agent)  # begin_episode changes the agent; the fixture is shared
    state = np.array([130.0, 160.0, 120.0, 16.0, 0.1, 0.05, 1.2])
    obs = MODEL.relative_state(state)[0]
    q_want, _ = agent.gp.predict(gp_inputs(obs[None], COMMANDS))  # the GP mean, direct
    info_want, _ = full_information_values(agent.gp, MODEL, state, 2, 0.5)
    action = agent.begin_episode(obs, info_of(state))
    d = agent.last_decision
    assert d["greedy_action"] == int(np.argmax(q_want))
    assert d["info_action"] == int(np.argmax(info_want))
    w = d["omega"]
    j = q_want / np.abs(q_want).max() + w * info_want / np.abs(info_want).max()  # eq. 17
    assert action == int(np.argmax(j))


# ---------------------------------------------------------------- greedy look-ahead
def test_greedy_rollout_follows_eq20_path(trained_agent):
    from soarbench.agents.rollout import greedy_information_values

    gp = trained_agent.gp
    state = np.array([130.0, 160.0, 120.0, 16.0, 0.1, 0.05, 1.2])
    w = 0.4
    got, _ = greedy_information_values(gp, MODEL, state, 2, 0.5, w, trained_agent.q_values,
                                       np.random.default_rng(0))
    want = np.empty(9)
    for j in range(9):  # walk each path by hand with eq. 20
        total = gp.information_gain(gp_inputs(MODEL.relative_state(state), COMMANDS))[j]
        s = MODEL.step(state[None], [j])
        for k in (1, 2):
            X = gp_inputs(MODEL.relative_state(s), COMMANDS)
            g = gp.information_gain(X)
            q, _ = gp.predict(X)
            J = q / np.abs(q).max() + w * g / np.abs(g).max()
            b = int(np.argmax(J))
            total += 0.5**k * g[b]
            s = MODEL.step(s, [b])
        want[j] = total
    np.testing.assert_allclose(got, want, rtol=1e-9)


# ---------------------------------------------------------------- save, restore, continue
def roundtrip(agent):
    arrays, meta = agent.state_dict()
    meta = json.loads(json.dumps(meta))  # what the checkpoint files hold
    arrays = {k: np.array(v) for k, v in arrays.items()}
    return arrays, meta


@pytest.mark.parametrize("preset", ["egp_full", "egp_greedy", "epsilon_greedy", "sparse_egp"])
def test_save_restore_continue_is_bit_for_bit(preset):
    # epsilon 0.3: many random draws to desynchronise
    cfg = compose(f"agent={preset}", "seed=5", "agent.epsilon=0.3")
    cfg.gp = INTERACTING
    if preset == "sparse_egp":
        cfg.agent.sparse_budget = 6
    states = trajectory(16, [120.0, 110.0, 200.0, 15.0, 0.0, 0.0, 0.7], actions_seed=4)
    rewards = list(np.sin(np.arange(16)) * 10)
    a = make_agent(cfg, MODEL)
    run_episode(a, states[:9], rewards[:8])  # episode 1
    # episode 2, stopped half-way
    obs = MODEL.relative_state(states[8])[0]
    a.begin_episode(obs, info_of(states[8]))
    for t in range(8, 11):
        a.observe(rewards[t], MODEL.relative_state(states[t + 1])[0], info_of(states[t + 1]),
                  False, False)
    b = make_agent(cfg, MODEL)
    b.load_state_dict(*roundtrip(a))
    for t in range(11, 16):
        s = states[t + 1]
        args = (rewards[t], MODEL.relative_state(s)[0], info_of(s), t == 15, False)
        assert a.observe(*args) == b.observe(*args)
        for k in ("q_value", "info_value", "omega", "n_train"):
            assert a.last_decision[k] == b.last_decision[k] or (
                np.isnan(a.last_decision[k]) and np.isnan(b.last_decision[k]))
    assert np.array_equal(a.gp.y, b.gp.y) and np.array_equal(a.gp.X, b.gp.X)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    assert a.n_obs == b.n_obs and a.bv_size == b.bv_size


@pytest.mark.parametrize("name, differs", [
    ("egp_full", {}),
    ("igp_full", {"selection": "time"}),
    ("egp_greedy", {"rollout": "greedy"}),
    ("sparse_egp", {"gp_kind": "sparse"}),
    ("epsilon_greedy", {"selection": "epsilon", "rollout": "none"}),
])
def test_each_learner_config_differs_from_egp_full_in_its_paper_variable_only(name, differs):
    """Paper section 8: the learners are eGP-SARSA(lambda) with one part changed each."""
    base = dataclasses.asdict(compose("agent=egp_full").agent)
    got = dataclasses.asdict(compose(f"agent={name}").agent)
    assert got["name"] == name and base["name"] == "egp_full"
    assert (base["kind"], base["selection"], base["rollout"], base["gp_kind"]) == (
        "gp_sarsa", "energy", "full", "exact")
    changed = {k: v for k, v in got.items() if k != "name" and v != base[k]}
    assert changed == differs


def test_sparse_rejected_state_action_is_not_stored_and_its_credit_is_dropped():
    cfg = config(gp=ISOLATED, selection="epsilon", rollout="none", epsilon=0.0, gp_kind="sparse",
                 alpha=0.5, gamma=0.9, lam=0.8)
    agent = make_agent(cfg, MODEL)
    s0, s1, s2, s3 = isolated_states([10.0, 11.0, 12.0, 13.0])
    run_episode(agent, [s0, s1], [5.0], terminal=True)
    run_episode(agent, [s1, s2], [1.0], terminal=True)
    y0 = 0.5 * 5.0  # (s0, a0), isolated: delta = r
    assert agent.bv_size == 2 and agent.n_obs == 2
    # Episode 2 of interest: s2 -> s0 -> s3. At s0 the greedy action is the stored a0 (its Q > 0,
    # every other action's is 0), so (s0, a0) is offered again: its noise-free posterior variance
    # is 0 < beta_tol, so it is rejected, has no trace, and its own TD credit is dropped.
    q0 = y0 / (1.0 + 1e-6)  # Qbar(s0, a0) of one isolated point
    ys = agent.gp.y.copy()
    run_episode(agent, [s2, s0, s3], [0.0, -4.0], terminal=True)
    assert agent.n_obs == 4 and agent.bv_size == 3 and agent.gp.n_seen == 4
    d1 = 0.0 + 0.9 * q0  # (s2, a2) -> s0, bootstrap on the stored (s0, a0)
    d2 = -4.0 - q0  # (s0, a0) -> s3, terminal; offered and rejected
    np.testing.assert_allclose(agent.gp.y[:2], ys, rtol=1e-12)  # nothing moves the rejected one
    np.testing.assert_allclose(agent.gp.y[2], 0.5 * d1 + 0.5 * d2 * 0.72, rtol=1e-9)


def test_time_weight_clock_episode_or_trial():
    states = trajectory(6, [140.0, 120.0, 180.0, 15.0, 0.2, 0.0, 0.4])
    for clock in ("episode", "trial"):
        agent = make_agent(config(gp=INTERACTING, selection="time", rollout="none",
                                  time_clock=clock, tau_steps=4.0), MODEL)
        run_episode(agent, states[:4], [1.0, 2.0, 3.0])  # 3 steps
        obs = MODEL.relative_state(states[3])[0]
        agent.begin_episode(obs, info_of(states[3]))
        i = 0 if clock == "episode" else 3
        assert agent.last_decision["omega"] == pytest.approx(1 / (1 + i / 4.0))
        agent.observe(0.0, MODEL.relative_state(states[4])[0], info_of(states[4]), False, False)
        assert agent.last_decision["omega"] == pytest.approx(1 / (1 + (i + 1) / 4.0))


def test_first_decision_on_empty_gp_is_a_seeded_random_tie_break():
    obs = MODEL.relative_state(np.array([100.0, 150.0, 150.0, 15.0, 0.0, 0.0, 1.0]))[0]
    state = np.array([100.0, 150.0, 150.0, 15.0, 0.0, 0.0, 1.0])
    firsts = [make_agent(config(seed=s, selection="epsilon", rollout="none"), MODEL)
              .begin_episode(obs, info_of(state)) for s in range(40)]
    # every Qbar is 0: the choice is uniform over 9 (never index order), reproducible per seed
    assert len(set(firsts)) >= 6
    again = [make_agent(config(seed=s, selection="epsilon", rollout="none"), MODEL)
             .begin_episode(obs, info_of(state)) for s in range(40)]
    assert firsts == again


def test_diverged_values_stop_the_run_instead_of_flying_action_zero(trained_agent):
    # a GP whose weights are not finite must not make argmax fall back to index 0 (a dive)
    agent = copy.deepcopy(trained_agent)
    agent.gp.alpha[:] = np.nan
    state = np.array([120.0, 140.0, 100.0, 14.0, 0.0, 0.0, 2.0])
    assert np.isnan(agent.q_values(MODEL.relative_state(state))).all()
    with pytest.raises(FloatingPointError, match="not finite"):
        agent._decide(MODEL.relative_state(state)[0], info_of(state))
