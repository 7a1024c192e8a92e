"""Reference policies (docs/design.md section 3): the scripted expert soars, the random pilot
does not.

Many episodes are flown side by side: each episode has its own agent, and all episodes step
together through the env's own windy model in one batched call, with the env's own start states
and episode-end rule. One episode per policy is also flown through ``SoaringEnv.step`` to show the
batched flight is the same flight.
"""

import numpy as np
import pytest

from soarbench.build import make_agent
from soarbench.env import SoaringEnv, relative_state
from soarbench.physics.glider import specific_energy_jpkg
from tests._compose import compose

SEEDS = (0, 1, 2)
EPISODES = 20
MAX_STEPS = 500


def agent_for(kind, seed):
    env = SoaringEnv(max_steps=MAX_STEPS)
    cfg = compose(f"agent={kind}")  # one composition per policy (cached), then the seed
    cfg.seed = seed
    return make_agent(cfg, env.lookahead_model())


def info_of(env, state, gain):
    return {"state": state, "energy_jpkg": float(specific_energy_jpkg(state)),
            "energy_max_jpkg": env.energy_max_jpkg, "alt_m": float(state[2]),
            "box_m": env.params.box_m, "energy_gain_jpkg": gain}


def fly(kind, seed, episodes=EPISODES):
    """All episodes of one trial side by side. Returns terminations, steps, mean gain per step."""
    env = SoaringEnv(max_steps=MAX_STEPS)
    # one agent per episode; the random pilots get distinct streams (seed, episode)
    agents = [agent_for(kind, 1000 * seed + k) for k in range(1, episodes + 1)]
    states = np.array([env.start_state(seed, k) for k in range(1, episodes + 1)])
    obs = relative_state(states, env.centre_xy_m)
    actions = np.array([ag.begin_episode(o, info_of(env, s, 0.0))
                        for ag, o, s in zip(agents, obs, states, strict=True)])
    live = np.ones(episodes, bool)
    steps = np.zeros(episodes, int)
    gain_sum = np.zeros(episodes)
    ends = [""] * episodes
    while live.any():
        idx = np.flatnonzero(live)
        before = specific_energy_jpkg(states[idx])
        states[idx] = env.model.step(states[idx], actions[idx])
        gains = specific_energy_jpkg(states[idx]) - before
        rel = relative_state(states[idx], env.centre_xy_m)
        for j, i in enumerate(idx):
            steps[i] += 1
            gain_sum[i] += gains[j]
            ends[i] = env.episode_end(states[i], steps[i])
            terminal = ends[i] in ("crash", "success", "lateral")
            a = agents[i].observe(gains[j], rel[j], info_of(env, states[i], gains[j]), terminal,
                                  ends[i] == "timeout")
            if a is None:
                live[i] = False
            else:
                actions[i] = a
    assert all(ag.n_obs == s for ag, s in zip(agents, steps, strict=True))
    return ends, steps, gain_sum / steps


def fly_env(kind, seed, episode):
    """One episode through SoaringEnv.step, for comparison with the batched flight."""
    env = SoaringEnv(max_steps=MAX_STEPS)
    agent = agent_for(kind, 1000 * seed + episode)
    obs, info = env.reset(seed=seed, options={"episode": episode})
    a, steps, gains = agent.begin_episode(obs, info), 0, 0.0
    while a is not None:
        obs, r, term, trunc, info = env.step(a)
        steps += 1
        gains += info["energy_gain_jpkg"]
        a = agent.observe(r, obs, info, term, trunc)
    return info["termination"], steps, gains / steps


@pytest.fixture(scope="module")
def flights():
    return {kind: [fly(kind, s) for s in SEEDS] for kind in ("expert", "random")}


@pytest.mark.slow  # the flights fixture: 120 episodes
def test_batched_flight_is_the_env_flight(flights):
    for kind, episode in (("expert", 3), ("random", 5)):
        ends, steps, gain = flights[kind][0]
        end, n, g = fly_env(kind, 0, episode)
        assert (ends[episode - 1], steps[episode - 1]) == (end, n)
        assert gain[episode - 1] == pytest.approx(g, rel=1e-9)


@pytest.mark.slow  # the flights fixture: 120 episodes
def test_expert_soars(flights):
    ends = [e for seed_ends, _, _ in flights["expert"] for e in seed_ends]
    success = np.mean([e == "success" for e in ends])
    print(f"expert: success {success:.0%} of {len(ends)} episodes")
    assert success >= 0.8
    gains = np.concatenate([g for _, _, g in flights["expert"]])
    assert gains.mean() > 0.0


@pytest.mark.slow  # the flights fixture: 120 episodes
def test_random_pilot_exits_or_crashes_and_never_beats_expert(flights):
    ends = [e for seed_ends, _, _ in flights["random"] for e in seed_ends]
    lateral_or_crash = np.mean([e in ("lateral", "crash") for e in ends])
    print(f"random: lateral or crash in {lateral_or_crash:.0%} of {len(ends)} episodes")
    assert lateral_or_crash >= 0.8
    assert np.mean([e == "success" for e in ends]) < 0.1
    for (_, _, g_rand), (_, _, g_exp) in zip(flights["random"], flights["expert"], strict=True):
        # every window of 10 consecutive episodes of the same trial (same start states)
        win_r = np.convolve(g_rand, np.ones(10) / 10, mode="valid")
        win_e = np.convolve(g_exp, np.ones(10) / 10, mode="valid")
        assert np.all(win_r < win_e)


def test_reference_agents_protocol_and_checkpoint():
    env = SoaringEnv(max_steps=5)
    for kind in ("random", "expert"):
        a, b = agent_for(kind, 3), agent_for(kind, 3)
        obs, info = env.reset(seed=3, options={"episode": 1})
        act = a.begin_episode(obs, info)
        assert np.isnan(a.last_decision["q_value"]) and np.isnan(a.last_decision["omega"])
        assert np.isnan(a.last_decision["info_value"]) and a.last_decision["decision_ms"] >= 0
        obs, r, term, trunc, info = env.step(act)
        a.observe(r, obs, info, term, trunc)
        arrays, meta = a.state_dict()
        b.load_state_dict(arrays, meta)
        assert a.n_obs == b.n_obs == 1 and a.bv_size == b.bv_size == 0
        seq_a = [a.observe(r, obs, info, False, False) for _ in range(20)]
        seq_b = [b.observe(r, obs, info, False, False) for _ in range(20)]
        assert seq_a == seq_b
        if kind == "random":
            assert len(set(seq_a)) > 3  # it does draw, from its own restored stream


def test_a_reference_class_without_its_own_kind_is_refused_when_defined(monkeypatch):
    """A subclass that inherits the base's kind wrote checkpoints of another kind than its
    config's: its runs completed, then were BROKEN. It now fails where it is written. So does
    one whose kind is missing from config.REFERENCE_KINDS: the report drew it as a learner
    (solid, in the claims), and nothing failed."""
    from soarbench import config
    from soarbench.agents.reference import _ReferenceAgent

    with pytest.raises(TypeError, match="CircleAgent must set its class attribute kind"):
        type("CircleAgent", (_ReferenceAgent,), {"_act": lambda self, obs, info: 7})
    with pytest.raises(TypeError, match="'circle' is not in soarbench.config.REFERENCE_KINDS"):
        type("CircleAgent", (_ReferenceAgent,), {"kind": "circle", "_act": lambda s, o, i: 7})
    monkeypatch.setattr(config, "REFERENCE_KINDS", (*config.REFERENCE_KINDS, "circle"))
    ok = type("CircleAgent", (_ReferenceAgent,), {"kind": "circle", "_act": lambda s, o, i: 7})
    assert ok(np.random.default_rng(0)).state_dict()[1]["kind"] == "circle"
