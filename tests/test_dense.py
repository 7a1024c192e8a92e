"""The dense agent (soarbench/agents/dense.py) against the fast one on recorded trajectories.

The fast GPSarsaAgent is built from the shipped configs and flies the real env for a few short
episodes; its actions, decision records, TD targets y and the Qbar / I_total vectors of every
decision are recorded. The same transitions are then fed to the dense agent, which must choose
the same actions and reach the same values:

- actions, greedy_action and info_action: exactly. Both agents use the same tie tolerance and
  draw their generator (same seed) in the same order, so even random tie-breaks agree. A near-tie
  (a gap between two normalised objectives within about 1e-13 of the tie tolerance) could still
  split them; none occurs on these trajectories, and a failure would name the step.
- Qbar, y: within RTOL of the largest magnitude of the vector (eq. 13's scale); I_total: within
  RTOL elementwise (all positive); omega: within 1e-12. Measured: 1e-14, 3e-16 and 1e-13.

The two paths share only the kernel (gp/kernel.py) and the look-ahead model: the fast one keeps an
incremental inverse and integrates eq. 11 in closed form, the dense one refactorises every step
and integrates the variance by quadrature.
"""

import json

import numpy as np
import pytest

from soarbench.agents.dense import DenseGPSarsa
from soarbench.build import agent_rng, make_agent, make_env
from soarbench.config import validate
from soarbench.gp import SquaredExponential
from tests._compose import compose

RTOL = 1e-8
SHORT = ("experiment.episodes=3", "experiment.max_steps=12")  # 3 episodes, ~35 steps
CASES = {
    "egp_full": ("agent=egp_full", *SHORT),
    "igp_full": ("agent=igp_full", *SHORT),
    "egp_greedy": ("agent=egp_greedy", *SHORT),
    "epsilon_greedy": ("agent=epsilon_greedy", *SHORT),
    # many exploring draws: the generator must stay in step through both kinds of draw
    "epsilon_0.3": ("agent=epsilon_greedy", "agent.epsilon=0.3", *SHORT),
    # the "sum" level gain and the trial clock of eq. 15, on one short episode
    "igp_sum_trial": ("agent=igp_full", "agent.level_gain=sum", "agent.time_clock=trial",
                      "experiment.episodes=1", "experiment.max_steps=6"),
}


def case_config(name: str):
    return validate(compose("experiment=quick", *CASES[name]))


def dense_agent(cfg, lookahead) -> DenseGPSarsa:
    """The dense agent of ``cfg``, read from the config itself (not from the fast agent)."""
    g, a = cfg.gp, cfg.agent
    kernel = SquaredExponential(list(g.length_scales), g.signal_var,
                                periods=[None, 2.0 * np.pi, None, None, None], periodic=g.periodic)
    return DenseGPSarsa(
        kernel=kernel, noise_var=g.noise_var, lookahead=lookahead, alpha=a.alpha, gamma=a.gamma,
        lam=a.lam, selection=a.selection, rollout=a.rollout, epsilon=a.epsilon,
        tau_steps=a.tau_steps, time_clock=a.time_clock, gamma_r=a.gamma_r,
        gamma_thres=a.gamma_thres, level_gain=a.level_gain, rng=agent_rng(cfg.seed))


def spy(agent, method: str) -> list:
    """Record (Qbar, I_total, weight) of every decision the agent makes, changing nothing."""
    calls = []
    inner = getattr(agent, method)

    def recorded(obs, info):
        out = inner(obs, info)
        calls.append(tuple(np.array(v, dtype=float) for v in out[:3]))
        return out

    setattr(agent, method, recorded)
    return calls


def record(cfg):
    """Fly the fast agent: [(event, args, action, decision, y)] and its decisions' values."""
    env = make_env(cfg)
    fast = make_agent(cfg, env.unwrapped.lookahead_model())
    values = spy(fast, "evaluate")
    steps = []
    for episode in range(1, cfg.experiment.episodes + 1):
        obs, info = env.reset(seed=cfg.seed, options={"episode": episode})
        action = fast.begin_episode(obs, info)
        steps.append(("begin", (obs, info), action, dict(fast.last_decision), None))
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(action)
            action = fast.observe(reward, obs, info, terminated, truncated)
            steps.append(("observe", (reward, obs, info, terminated, truncated), action,
                          dict(fast.last_decision), fast.gp.y.copy()))
            done = terminated or truncated
    return env, steps, values


def replay(agent, steps):
    """Feed the recorded transitions; yield (index, action, y) after each call."""
    for i, (event, args, _, _, _) in enumerate(steps):
        action = agent.begin_episode(*args) if event == "begin" else agent.observe(*args)
        yield i, action, agent.y.copy()


# The fast tier keeps egp_full (the main learner, about 2 s) and the two epsilon cases (0.3 s);
# the other learners' cases cost 1-2 s each and run in make test.
FAST_CASES = ("egp_full", "epsilon_greedy", "epsilon_0.3")


@pytest.fixture(scope="module", params=[
    name if name in FAST_CASES else pytest.param(name, marks=pytest.mark.slow) for name in CASES])
def recorded(request):
    cfg = case_config(request.param)
    env, steps, values = record(cfg)
    return cfg, env, steps, values


def test_dense_agent_makes_the_fast_agents_choices_with_its_values(recorded):
    cfg, env, steps, fast_values = recorded
    dense = dense_agent(cfg, env.unwrapped.lookahead_model())
    dense_values = spy(dense, "values")
    for i, action, y in replay(dense, steps):
        event, _, want_action, want_decision, want_y = steps[i]
        assert action == want_action, f"step {i} ({event}): action {action} != {want_action}"
        if want_y is not None:  # TD targets after lines 28-32
            scale = np.max(np.abs(want_y))
            np.testing.assert_allclose(y, want_y, rtol=RTOL, atol=RTOL * scale,
                                       err_msg=f"targets after step {i}")
        if action is not None:  # the decision record of the action now taken
            got = dense.last_decision
            for key in ("greedy_action", "info_action", "n_train"):
                assert got[key] == want_decision[key], f"step {i}: {key}"
            for key in ("q_value", "info_value", "omega"):
                np.testing.assert_allclose(got[key], want_decision[key], rtol=RTOL,
                                           atol=RTOL * abs(want_decision["q_value"]),
                                           err_msg=f"step {i}: {key}")
    assert len(dense_values) == len(fast_values) > 5
    for j, ((q, info, w), (q_want, info_want, w_want)) in enumerate(
            zip(dense_values, fast_values, strict=True)):
        np.testing.assert_allclose(q, q_want, rtol=RTOL, atol=RTOL * np.max(np.abs(q_want)),
                                   err_msg=f"Qbar of decision {j}")
        np.testing.assert_allclose(info, info_want, rtol=RTOL, err_msg=f"I_total of decision {j}")
        np.testing.assert_allclose(w, w_want, rtol=1e-12, err_msg=f"weight of decision {j}")
    assert dense.n_obs == dense.bv_size == len(steps) - cfg.experiment.episodes
    # the run learned something: targets and values are not all zero
    assert np.ptp(dense.y) > 0 and np.ptp(fast_values[-1][0]) > 0


def test_dense_agent_save_restore_continues_bit_for_bit():
    # the exploring baseline: generator draws at every step, so a lost generator state shows
    cfg = case_config("epsilon_0.3")
    env, steps, _ = record(cfg)
    lookahead = env.unwrapped.lookahead_model()
    first = dense_agent(cfg, lookahead)
    half = len(steps) // 2
    assert steps[half][0] == "observe" and steps[half - 1][2] is not None  # mid-episode
    for _ in replay(first, steps[:half]):
        pass
    arrays, meta = first.state_dict()
    meta = json.loads(json.dumps(meta))  # what a checkpoint file holds
    second = dense_agent(cfg, lookahead)
    second.load_state_dict({k: np.array(v) for k, v in arrays.items()}, meta)
    rest = steps[half:]
    for (i, a1, y1), (_, a2, y2) in zip(replay(first, rest), replay(second, rest), strict=True):
        assert a1 == a2 == rest[i][2] and np.array_equal(y1, y2)
    assert first.rng.bit_generator.state == second.rng.bit_generator.state
    assert first.n_obs == second.n_obs == len(steps) - cfg.experiment.episodes
