"""SoaringEnv: Gymnasium contract, reproducible starts, reward, the four episode ends, expert."""

import dataclasses
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from omegaconf import OmegaConf

from soarbench.agents.expert import expert_action
from soarbench.config import CONF_DIR
from soarbench.env import ENV_ID, EnvParams, LookaheadModel, SoaringEnv, relative_state
from soarbench.physics.glider import Airframe, GliderModel
from soarbench.physics.thermal import ToroidalThermal

# The expert's constants, read from their one home (conf/agent/expert.yaml).
EXPERT = dict(OmegaConf.load(Path(CONF_DIR) / "agent" / "expert.yaml").params)

G = 9.81
R_STALL = -0.25 * 0.5 * 9.54**2  # paper eq. 24: -11.38 J/kg
R_CRASH = -2.0 * (G * 300.0 + 0.5 * 36.6**2)  # paper eq. 25: -7225.56 J/kg


def _energy(state):
    return G * state[2] + 0.5 * state[3] ** 2


def _run(env, actions, seed, episode=None):
    options = None if episode is None else {"episode": episode}
    obs, info = env.reset(seed=seed, options=options)
    rows = [np.r_[obs, info["state"], 0.0]]
    for a in actions:
        obs, reward, term, trunc, info = env.step(int(a))
        rows.append(np.r_[obs, info["state"], reward])
        if term or trunc:
            break
    return np.array(rows), info


# ---------------------------------------------------------------------------- Gymnasium contract
def test_check_env_and_make_with_defaults():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures too
        check_env(gym.make(ENV_ID).unwrapped)
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, SoaringEnv)
    assert env.action_space == gym.spaces.Discrete(9)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.dtype == np.float64
    expected_keys = {
        "state", "energy_jpkg", "energy_max_jpkg", "alt_m", "box_m", "stall", "crash",
        "termination", "w_up_mps", "r_therm_m", "psi_therm_rad", "energy_gain_jpkg",
    }  # fmt: skip
    assert set(info) == expected_keys
    assert info["energy_gain_jpkg"] == 0.0 and info["termination"] == ""
    assert info["energy_max_jpkg"] == pytest.approx(3612.78)
    obs, reward, term, trunc, info = env.step(4)
    assert set(info) == expected_keys and info["state"].shape == (7,)
    assert env.unwrapped.thermal.w_core_mps == 3.0 and env.unwrapped.max_steps == 500


def test_observation_is_the_relative_state():
    env = SoaringEnv()
    obs, info = env.reset(seed=5)
    x, y, _, v, _, _, heading = info["state"]
    assert obs[0] == pytest.approx(np.hypot(150.0 - x, 150.0 - y))
    assert obs[1] == pytest.approx(0.0, abs=1e-12)  # the start heads at the centre
    assert obs[2] == v == 15.0
    # A glider east of the centre heading north has the centre on its left: negative bearing.
    rel = relative_state(np.array([200.0, 150.0, 100.0, 12.0, 0.0, 0.0, 0.0]), (150.0, 150.0))
    assert rel[0] == pytest.approx(50.0) and rel[1] == pytest.approx(-np.pi / 2)
    rel = relative_state(np.array([100.0, 150.0, 100.0, 12.0, 0.0, 0.0, 0.1]), (150.0, 150.0))
    assert rel[1] == pytest.approx(np.pi / 2 - 0.1)
    behind = relative_state(np.array([150.0, 100.0, 100.0, 12.0, 0.0, 0.0, np.pi]), (150, 150))
    assert behind[1] == pytest.approx(np.pi)  # wrapped to (-pi, pi]


# ---------------------------------------------------------------------------- reproducibility
def test_same_seed_same_trajectory_bytes():
    actions = np.random.default_rng(20).integers(0, 9, 60)
    a, _ = _run(SoaringEnv(), actions, seed=3)
    b, _ = _run(SoaringEnv(), actions, seed=3)
    c, _ = _run(SoaringEnv(), actions, seed=4)
    assert a.tobytes() == b.tobytes()
    assert a.shape != c.shape or a.tobytes() != c.tobytes()


def test_start_state_depends_on_seed_and_episode_only():
    env = SoaringEnv()
    rng = np.random.default_rng(21)
    run_a, _ = _run(env, rng.integers(0, 9, 30), seed=7, episode=4)
    run_b, _ = _run(env, rng.integers(0, 9, 30), seed=7, episode=4)
    assert run_a[0].tobytes() == run_b[0].tobytes()
    assert run_a[1:].tobytes() != run_b[1:].tobytes()  # the actions did differ
    # The counter: reset(seed=s) is episode 1, plain reset() the next episode of the same trial.
    starts = [env.reset(seed=7)[1]["state"]] + [env.reset()[1]["state"] for _ in range(4)]
    for k, start in enumerate(starts, start=1):
        direct = SoaringEnv().reset(seed=7, options={"episode": k})[1]["state"]
        assert start.tobytes() == direct.tobytes()
    assert len({s.tobytes() for s in starts}) == 5
    # Independently: the documented generator and distribution.
    draw = np.random.default_rng([7, 4])
    x, y = draw.uniform(20.0, 280.0, 2)
    alt = draw.uniform(50.0, 250.0)
    heading = np.mod(np.arctan2(150.0 - x, 150.0 - y), 2 * np.pi)
    np.testing.assert_array_equal(run_a[0, 3:10], [x, y, alt, 15.0, 0.0, 0.0, heading])


def test_start_distribution_bounds():
    env = SoaringEnv()
    starts = np.array([env.start_state(s, k) for s in range(20) for k in range(1, 11)])
    assert starts[:, :2].min() >= 20.0 and starts[:, :2].max() <= 280.0
    assert starts[:, 2].min() >= 50.0 and starts[:, 2].max() <= 250.0
    assert np.ptp(starts[:, 0]) > 200.0 and np.ptp(starts[:, 2]) > 150.0
    assert np.all(starts[:, 3] == 15.0) and not starts[:, 4:6].any()


# ---------------------------------------------------------------------------- reward and ends
def test_reward_is_energy_change_plus_penalties():
    env = SoaringEnv()
    rng = np.random.default_rng(22)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        for _ in range(80):
            before = info["state"]
            obs, reward, term, trunc, info = env.step(int(rng.integers(0, 9)))
            gain = _energy(info["state"]) - _energy(before)
            assert info["energy_gain_jpkg"] == pytest.approx(gain, abs=1e-9)
            assert info["energy_jpkg"] == pytest.approx(_energy(info["state"]))
            assert info["stall"] == (info["state"][3] < 9.54)
            expected = gain + info["stall"] * R_STALL + info["crash"] * R_CRASH
            assert reward == pytest.approx(expected, abs=1e-9)
            if term or trunc:
                break


def test_stall_penalty_is_applied_and_recoverable():
    env = SoaringEnv(params=EnvParams(start_airspeed_mps=9.0))
    obs, info = env.reset(seed=1)
    e0 = info["energy_jpkg"]
    obs, reward, term, trunc, info = env.step(4)
    assert info["stall"] and not term and not trunc
    assert reward == pytest.approx(info["energy_jpkg"] - e0 + R_STALL, abs=1e-9)
    assert R_STALL == pytest.approx(-11.38, abs=0.01)


def test_crash_end_and_penalty():
    env = SoaringEnv(params=EnvParams(start_alt_min_m=3.0, start_alt_max_m=3.0))
    run, info = _run(env, [3] * 10, seed=0)  # pitch down
    assert info["termination"] == "crash" and info["crash"] and info["state"][2] <= 0.0
    assert run[-1, -1] == pytest.approx(
        info["energy_gain_jpkg"] + R_CRASH + info["stall"] * R_STALL
    )
    assert R_CRASH == pytest.approx(-7225.56, abs=0.01)
    assert np.all(run[:-1, 5] > 0.0)  # every earlier state was airborne


def test_success_end():
    env = SoaringEnv(params=EnvParams(start_alt_min_m=297.0, start_alt_max_m=297.0))
    run, info = _run(env, [5] * 10, seed=0)  # pitch up
    assert info["termination"] == "success" and not info["crash"]
    assert info["state"][2] >= 300.0 and run[-1, -1] == pytest.approx(info["energy_gain_jpkg"])


def test_lateral_end():
    # A thermal centre outside the box: the start heading (at the centre) leads out of the side.
    thermal = ToroidalThermal(centre_m=(-2000.0, 150.0, 150.0))
    env = SoaringEnv(thermal=thermal, params=EnvParams(start_xy_min_m=20.0, start_xy_max_m=40.0))
    run, info = _run(env, [4] * 10, seed=0)
    assert info["termination"] == "lateral" and info["state"][0] < 0.0
    assert 0.0 < info["state"][2] < 300.0 and not info["crash"]


def test_timeout_is_truncation():
    env = SoaringEnv(max_steps=3)
    env.reset(seed=0)
    ends = [env.step(4)[2:] for _ in range(3)]
    assert [e[:2] for e in ends] == [(False, False), (False, False), (False, True)]
    assert ends[-1][2]["termination"] == "timeout"
    with pytest.raises(RuntimeError):
        env.step(4)


def test_episode_end_precedence():
    env = SoaringEnv(max_steps=10)
    s = np.array([150.0, 150.0, 100.0, 12.0, 0.0, 0.0, 0.0])

    def at(x=150.0, y=150.0, alt=100.0):
        return np.r_[x, y, alt, s[3:]]

    assert env.episode_end(at(x=-1.0, alt=0.0), 10) == "crash"  # crash beats lateral, timeout
    assert env.episode_end(at(y=301.0, alt=300.0), 10) == "success"  # success beats lateral
    assert env.episode_end(at(x=300.5), 10) == "lateral"  # lateral beats timeout
    assert env.episode_end(at(), 10) == "timeout"
    assert env.episode_end(at(), 9) == ""
    assert env.episode_end(at(x=300.0, y=0.0), 9) == ""  # the box is closed


# ---------------------------------------------------------------------------- look-ahead model
def test_lookahead_model_contract():
    env = SoaringEnv()
    look = env.unwrapped.lookahead_model()
    assert isinstance(look, LookaheadModel) and look.n_actions == 9
    assert look.action_commands.shape == (9, 2)
    for a, (roll, pitch) in enumerate(look.action_commands):
        assert a == 3 * (roll + 1) + (pitch + 1)
    lo, hi = look.state_box()
    np.testing.assert_allclose(lo, [0.0, -np.pi, 9.54, -1.0, -1.0])
    np.testing.assert_allclose(hi, [150.0 * np.sqrt(2.0), np.pi, 36.6, 1.0, 1.0])
    rng = np.random.default_rng(23)
    states = np.array([env.start_state(0, k) for k in range(1, 31)])
    actions = rng.integers(0, 9, 30)
    still = GliderModel(Airframe(), EnvParams(), wind=None).step(states, actions)
    assert look.step(states, actions).tobytes() == still.tobytes()
    # relative state by hand: distance, compass bearing of the centre minus heading in (-pi, pi]
    dx, dy = 150.0 - states[:, 0], 150.0 - states[:, 1]
    bearing = np.arctan2(dx, dy) - states[:, 6]
    bearing = np.pi - np.mod(np.pi - bearing, 2 * np.pi)
    want = np.column_stack([np.hypot(dx, dy), bearing, states[:, 3]])
    np.testing.assert_allclose(look.relative_state(states), want, atol=1e-12)
    # Off-centre thermal: the box corner distance moves with it.
    moved = SoaringEnv(thermal=ToroidalThermal(centre_m=(100.0, 120.0, 150.0)))
    assert moved.lookahead_model().state_box()[1][0] == pytest.approx(np.hypot(200.0, 180.0))


# ---------------------------------------------------------------------------- expert pilot
def test_expert_climbs_out_through_the_top():
    # docs/physics.md section 6: the scripted pilot leaves through the top in most random starts.
    # All 60 episodes (3 seeds x 20) fly as one batch of the env's own model; one is replayed
    # through the env API to show the batch is the same flight.
    env = SoaringEnv()
    starts = np.array([env.start_state(s, k) for s in range(3) for k in range(1, 21)])
    states, steps = starts.copy(), np.zeros(60, int)
    ends = np.array([""] * 60, dtype=object)
    first_actions = []
    for step in range(1, env.max_steps + 1):
        live = np.flatnonzero(ends == "")
        if live.size == 0:
            break
        actions = np.array([expert_action(states[i], env.centre_xy_m, env.params, **EXPERT)
                            for i in live])
        if ends[0] == "":
            first_actions.append(actions[0])
        states[live] = env.model.step(states[live], actions)
        for i in live:
            ends[i] = env.episode_end(states[i], step)
            steps[i] = step
    success = ends == "success"
    assert success.mean() >= 0.8
    assert np.all(steps[success] < 250)
    replay, info = _run(env, first_actions, seed=0, episode=1)
    assert info["termination"] == ends[0]
    assert replay[-1, 3:10].tobytes() == states[0].tobytes()


def test_expert_action_rules():
    p = EnvParams()
    centre = (150.0, 150.0)
    # Far away, centre dead ahead, wings level, fast: hold the bank, pitch up (trade speed).
    far = np.array([150.0, 20.0, 100.0, 16.0, 0.0, 0.0, 0.0])
    assert expert_action(far, centre, p, **EXPERT) == 3 * 1 + 2
    # Centre to the right: roll right.
    right = np.array([20.0, 150.0, 100.0, 12.0, 0.0, -2 * np.pi / 180, 0.0])
    assert expert_action(right, centre, p, **EXPERT) // 3 == 2
    # Inside the capture radius: roll right toward 45 deg bank even with the centre on the left.
    near = np.array([180.0, 150.0, 100.0, 12.0, 0.0, -2 * np.pi / 180, 0.0])
    assert expert_action(near, centre, p, **EXPERT) // 3 == 2
    # Slow: pitch down; a lower reference airspeed turns it into pitch up.
    slow = np.array([150.0, 20.0, 100.0, 10.0, 0.0, 0.0, 0.0])
    assert expert_action(slow, centre, p, **EXPERT) % 3 == 0
    assert expert_action(slow, centre, p, **(EXPERT | {"v_ref_mps": 5.0})) % 3 == 2
    assert dataclasses.is_dataclass(p)


def test_observe_state_equals_what_reset_returns_and_leaves_the_env_alone():
    env = SoaringEnv()
    obs, info = env.reset(seed=3, options={"episode": 2})
    other = np.array([40.0, 260.0, 120.0, 17.0, 0.3, -0.1, 4.0])
    before = env.state.copy()
    o2, i2 = env.observe_state(other)
    assert np.array_equal(env.state, before)  # the env's own state is untouched
    np.testing.assert_array_equal(o2, relative_state(other, env.centre_xy_m))
    assert i2["alt_m"] == 120.0 and np.array_equal(i2["state"], other)
    o3, i3 = env.observe_state(info["state"])  # at the start state: what reset returned
    np.testing.assert_array_equal(o3, obs)
    assert i3.keys() == info.keys()
    for k, v in info.items():
        assert np.array_equal(i3[k], v), k


def test_import_soarbench_registers_the_id_and_loads_the_physics_lazily():
    import subprocess
    import sys

    code = ("import sys, gymnasium, soarbench\n"
            "assert 'soarbench.env' not in sys.modules and 'numba' not in sys.modules\n"
            "env = gymnasium.make('soarbench/ThermalSoaring-v0')\n"
            "obs, info = env.reset(seed=0)\n"
            "assert 'soarbench.env' in sys.modules and obs.shape == (3,)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_a_state_that_is_no_longer_finite_stops_the_episode_with_one_line():
    """A 1e300 m/s thermal core (a magnitude no range check bounds) used to give a COMPLETED run
    of NaN states and rewards; the env now raises at the first non-finite state."""
    env = SoaringEnv(thermal=ToroidalThermal(w_core_mps=1e300))
    env.reset(seed=0)
    with pytest.raises(FloatingPointError, match="not finite after step 1"):
        for _ in range(5):
            env.step(4)
