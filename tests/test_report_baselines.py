"""The baselines section: the net climb-out rate on hand-made episode tables, the budget cuts.

The tables mimic what each kind of policy does on the protocol's 500 starts (seeds 0-9, episodes
1-50): the constants' counts and energy gains as measured there, the expert's and the learners'
as in the protocol report (docs/results):
the orderings the measure promises are checked on them, beside the paper's energy gain per step,
which gets them wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from soarbench import store as st
from soarbench.report import baselines as bl
from soarbench.report.data import Group, RunSet

N = 500  # episodes per policy: 10 trials x 50


def table(name: str, n_success: int, n_crash: int, gain: float, trials: int = 10,
          n_timeout: int = 0, steps: int = 40) -> pd.DataFrame:
    """Episodes of one policy: the given counts of each ending (the rest lateral exits), spread
    over ``trials`` trials in order, each with the same energy gain per step."""
    ends = (["success"] * n_success + ["crash"] * n_crash + ["timeout"] * n_timeout)
    ends += ["lateral"] * (N - len(ends))
    run = np.repeat([f"{name}-{t}" for t in range(trials)], N // trials)
    rng = np.random.default_rng(0)
    ends = list(rng.permutation(ends))  # mixed across trials, counts kept
    return pd.DataFrame({"run_id": run, "episode": np.tile(np.arange(1, N // trials + 1), trials),
                         "termination": ends, "mean_energy_gain_per_step": gain,
                         "steps": steps})


# name: (successes, crashes, energy gain per step J/kg) over 500 episodes
POLICIES = {
    "expert": (500, 0, 16.4),
    "egp_full": (129, 14, 8.3),  # a climbing learner (the protocol's successes and crashes)
    "sparse_egp": (29, 12, -2.1),  # a weak one: climbs out 29 times, loses energy on average
    "constant_straight": (0, 0, 6.1),  # a pass through the core, then out by a side
    "constant_straight_up": (0, 0, 7.1),
    "constant_turn_up": (118, 378, -2.5),  # 23.6 % out through the top, 75.6 % crashes
    "random": (2, 17, -4.6),
}
CLIMBERS = ("egp_full", "sparse_egp")
TRIVIAL = ("constant_straight", "constant_straight_up", "constant_turn_up", "random")


def ncr_of(name: str) -> float:
    return bl._summary(bl.trial_scores(table(name, *POLICIES[name])))["ncr"]


def test_net_climb_out_rate_by_hand():
    assert bl.net_climb_out_rate(["success", "crash", "lateral", "timeout"]) == 0.0
    assert bl.net_climb_out_rate(["success", "success", "lateral", "crash"]) == 0.25
    assert bl.net_climb_out_rate(["crash"]) == -1.0
    assert np.isnan(bl.net_climb_out_rate([]))
    # mean over trials of (s - c) / n: with equal trial sizes, (129 - 14) / 500 overall
    assert ncr_of("egp_full") == pytest.approx((129 - 14) / 500, abs=1e-12)
    assert ncr_of("constant_turn_up") == pytest.approx((118 - 378) / 500, abs=1e-12)


def test_the_orderings_the_measure_promises():
    score = {name: ncr_of(name) for name in POLICIES}
    for c in CLIMBERS:
        assert score["expert"] > score[c]
        for t in TRIVIAL:
            assert score[c] > score[t], (c, t)
    for t in TRIVIAL:
        assert score["expert"] > score[t]
    assert score["constant_straight"] == score["constant_straight_up"] == 0.0


def test_the_papers_energy_gain_gets_them_wrong_on_the_same_tables():
    gain = {n: bl._summary(bl.trial_scores(table(n, *v)))["energy_gain_per_step"]
            for n, v in POLICIES.items()}
    assert gain["constant_straight_up"] > gain["constant_straight"] > gain["sparse_egp"]
    head = pd.DataFrame([{"algorithm": n, "role": "learner" if n in CLIMBERS else "reference",
                          **bl._summary(bl.trial_scores(table(n, *v)))}
                         for n, v in POLICIES.items()])
    note = bl.misleading_note(head)
    assert "constant_straight (+6.1 J/kg per step, NCR +0.00) above sparse_egp (-2.1" in note
    assert "constant_turn_up" not in note  # it does climb out: not a never-climbs case


def test_crashes_count_against_and_staying_out_of_trouble_is_not_enough():
    base = ncr_of("egp_full")
    more_crashes = bl._summary(bl.trial_scores(table("x", 129, 40, 8.3)))["ncr"]
    assert more_crashes < base
    timeouts = bl._summary(bl.trial_scores(table("y", 0, 0, 1.0, n_timeout=500)))["ncr"]
    assert timeouts == 0.0  # circling to the step cap without climbing out earns nothing


@pytest.mark.slow  # flies whole episodes of several policies (about 3 s)
def test_any_policy_climbing_out_more_than_crashing_beats_any_that_never_climbs_out():
    rng = np.random.default_rng(1)
    for _ in range(200):
        s = int(rng.integers(1, 500))
        c = int(rng.integers(0, min(s, 500 - s)))  # fewer crashes than successes
        never_crash = int(rng.integers(0, 500))
        climber = bl._summary(bl.trial_scores(table("a", s, c, rng.normal())))["ncr"]
        never = bl._summary(bl.trial_scores(table("b", 0, never_crash, 50 + rng.normal())))["ncr"]
        assert climber > never


def _group(name, kind, episodes, config, paths=None) -> Group:
    runs = pd.DataFrame({"run_id": sorted(episodes.run_id.unique())})
    runs["seed"] = range(len(runs))
    runs["path"] = paths if paths is not None else ""
    runs["wall_s"] = 60.0
    eps = episodes.assign(wall_s=1.0)
    return Group(f"h-{name}", name, kind, name, runs, eps, config)


def test_budget_cuts_training_episodes_and_picks_the_evaluations(tmp_path):
    # GP learner: 2 trials of 3 episodes, 100 + 200 + 300 steps each: budget 600 steps
    gp = pd.DataFrame({"run_id": ["g0"] * 3 + ["g1"] * 3, "episode": [1, 2, 3] * 2,
                       "steps": [100, 200, 300] * 2,
                       "termination": ["lateral", "success", "success", "crash", "lateral",
                                       "success"], "mean_energy_gain_per_step": 1.0})
    # deep RL: ragged trials; within 600 steps: p0 has episodes 1-3 (250 + 250 + 100 = 600),
    # p1 episodes 1-2 (300 + 300); the rest lies beyond
    rl = pd.DataFrame({"run_id": ["p0"] * 5 + ["p1"] * 4,
                       "episode": [1, 2, 3, 4, 5, 1, 2, 3, 4],
                       "steps": [250, 250, 100, 400, 50, 300, 300, 10, 10],
                       "termination": ["crash", "lateral", "success", "success", "success",
                                       "lateral", "crash", "success", "success"],
                       "mean_energy_gain_per_step": 2.0})
    paths = []
    for run_id in ("p0", "p1"):
        d = tmp_path / run_id
        d.mkdir()
        rows = []
        for steps, final, ends in ((0, False, ["crash", "crash"]),
                                   (500, False, ["success", "crash"]),
                                   (1000, False, ["success", "success"]),
                                   (1010, True, ["success", "success", "success", "lateral"])):
            rows += [{"run_id": run_id, "steps": steps, "episodes_done": 0, "final": final,
                      "eval_episode": k + 1, "start_x_m": 0.0, "start_y_m": 0.0,
                      "start_alt_m": 100.0, "eval_steps": 50, "total_reward": 0.0,
                      "mean_energy_gain_per_step": 3.0, "energy_gain_jpkg": 0.0,
                      "termination": e} for k, e in enumerate(ends)]
        st.RunStore(d).append_evals(rows)
        paths.append(str(d))
    runset = RunSet(tmp_path, pd.DataFrame(), [_group("egp_full", "gp_sarsa", gp, {})], [],
                    [_group("ppo", "ppo", rl, {"sb3": {"total_steps": 1000}}, paths)])
    assert bl.gp_budget_steps(runset) == (600.0, "")
    t = bl.budget_table(runset).set_index(["agent", "budget", "measured_on"])
    at_budget = t.loc[("ppo", "GP budget (600 steps)", "training episodes")]
    # p0: crash, lateral, success -> 0; p1: lateral, crash -> -1/2; mean -1/4
    assert at_budget["ncr"] == pytest.approx(-0.25)
    assert at_budget["episodes_per_trial"] == 2.5
    assert at_budget["wall_min_per_trial"] == pytest.approx(2.5 / 60.0)  # 1 s per episode
    ev = t.loc[("ppo", "GP budget (600 steps)",
                "held-out starts, deterministic (last evaluation within)")]
    assert ev["ncr"] == pytest.approx(0.0) and ev["steps_per_trial"] == 500  # the step-500 one
    final = t.loc[("ppo", "full (1,000 steps)", "held-out starts, deterministic (final "
                                                "evaluation)")]
    assert final["ncr"] == pytest.approx(0.75) and final["episodes_per_trial"] == 4
    full = t.loc[("ppo", "full (1,000 steps)", "training episodes")]
    assert full["ncr"] == pytest.approx(np.mean([(3 - 1) / 5, (2 - 1) / 4]))
    head = bl.headline_table(bl.budget_table(runset))
    # egp_full over its last (here: all 3) episodes: g0 (2 - 0) / 3, g1 (1 - 1) / 3
    assert head.set_index("algorithm").loc["egp_full", "ncr"] == pytest.approx(1 / 3)
    assert list(head.algorithm) == ["ppo", "egp_full"]  # 0.75 above 1/3
    curves = bl.efficiency_curves(runset)
    assert set(curves.source) == {"training episodes", "held-out evaluation"}
    assert 0 not in set(curves[curves.source == "held-out evaluation"].steps)  # log axis


def test_egp_full_under_two_configurations_gives_no_gp_budget_but_names_them():
    """Two egp_full groups (a sweep beside the protocol: 600 and 1200 steps per trial): no
    budget is taken (neither one, nor the pooled 900), the reason names both labels, and the
    budget table keeps only the full-budget rows."""
    def gp(steps):
        return pd.DataFrame({"run_id": [f"g{steps}"] * 2, "episode": [1, 2],
                             "steps": [steps // 2] * 2, "termination": ["lateral", "success"],
                             "mean_energy_gain_per_step": 1.0})
    a, b = _group("egp_full", "gp_sarsa", gp(600), {}), _group("egp_full", "gp_sarsa", gp(1200), {})
    a.group_hash, b.group_hash = "aaaa1111ffff", "bbbb2222ffff"
    a.label, b.label = "egp_full [aaaa1111]", "egp_full [bbbb2222]"
    rl = pd.DataFrame({"run_id": ["p0"], "episode": [1], "steps": [300],
                       "termination": ["crash"], "mean_energy_gain_per_step": 2.0})
    runset = RunSet(Path("."), pd.DataFrame(), [a, b], [],
                    [_group("ppo", "ppo", rl, {"sb3": {"total_steps": 300}})])
    budget, why = bl.gp_budget_steps(runset)
    assert budget is None and "egp_full [aaaa1111], egp_full [bbbb2222]" in why
    single = RunSet(Path("."), pd.DataFrame(), [a], [], [])
    assert bl.gp_budget_steps(single) == (600.0, "")
    t = bl.budget_table(runset)
    assert not t["budget"].str.startswith("GP budget").any()
    assert set(t[t.agent == "ppo"]["budget"]) == {"full (300 steps)"}


def test_a_zero_ncr_left_as_rounding_noise_neither_outranks_zero_nor_climbs_out():
    # per-trial NCRs 0.1, 0.2, -0.3: their mean is 0, but the floating-point mean is 1.85e-17
    scores = pd.DataFrame({"run_id": ["a", "b", "c"], "episodes": 10,
                           "success_rate": [0.2, 0.3, 0.0], "crash_rate": [0.1, 0.1, 0.3],
                           "ncr": [0.1, 0.2, -0.3], "energy_gain_per_step": 0.3, "steps": 400})
    noisy = bl._summary(scores)
    assert 0 < noisy["ncr"] < 1e-15  # the noise this guards against
    budget = pd.DataFrame([
        {"algorithm": "learner_at_zero", "role": "learner",
         "measured_on": "training episodes 41-50", **noisy},
        {"algorithm": "straight", "role": "reference", "measured_on": "its episodes",
         "trials": 10, "ncr": 0.0, "ncr_ci_lo": 0.0, "ncr_ci_hi": 0.0, "success_rate": 0.0,
         "crash_rate": 0.0, "energy_gain_per_step": 6.1},
    ])
    head = bl.headline_table(budget).set_index("algorithm")
    assert head.loc["learner_at_zero", "rank_ncr"] == head.loc["straight", "rank_ncr"] == 1.0
    assert bl.misleading_note(bl.headline_table(budget)) == ""  # it does not climb out, net


def test_sample_efficiency_bins_hold_every_episode():
    # a first episode that crashes after 20 steps (below the first bin's 30) and a trial of
    # exactly 5,000 steps (where geomspace's last edge rounds to 4999.999...): both were dropped
    e = pd.DataFrame({"run_id": ["a"] * 3 + ["b"] * 2, "episode": [1, 2, 3, 1, 2],
                      "steps": [20, 2480, 2500, 100, 200],
                      "termination": ["crash", "lateral", "success", "lateral", "success"],
                      "mean_energy_gain_per_step": [1.0, 2.0, 3.0, 4.0, 5.0]})
    runset = RunSet(Path("."), pd.DataFrame(), [_group("egp_full", "gp_sarsa", e, {})], [])
    curves = bl.efficiency_curves(runset)
    assert curves["n_episodes"].sum() == 5
    assert curves["crash_rate"].max() == 1.0  # the 20-step crash has its own bin
    assert (curves["success_rate"] * curves["n_episodes"]).sum() == 2.0
    # pooled means over the bins equal the plain mean of the five episodes' gains
    assert (curves["energy_gain_per_step"] * curves["n_episodes"]).sum() == pytest.approx(15.0)
