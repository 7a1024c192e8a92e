"""The paper's claims checked on tiny hand-built tables whose answers are known."""

import numpy as np
import pandas as pd

from soarbench.report import claims

AGENTS = ["egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy"]


def _t1(obs):
    return pd.DataFrame({"agent": AGENTS + ["random"], "role": ["learner"] * 5 + ["reference"],
                         "n_obs_mean": obs + [99999.0]})


def _t2(success, crash):
    return pd.DataFrame({"agent": AGENTS + ["expert"], "role": ["learner"] * 5 + ["reference"],
                         "success": success + [500], "crash": crash + [0]})


SCALES = (1.0, 1.1, 0.9, 1.2, 0.8, 1.3)  # per-episode width factors, shared by all agents


def _curves(final, widths, n_episodes=6):
    """Curves over n episodes: centre = final at every episode, half-width per agent; plus a
    random reference policy below every learner (the claims must ignore it)."""
    rows = []
    for a, f, w in zip([*AGENTS, "random"], [*final, -99.0], [*widths, 1.0], strict=True):
        for e, scale in zip(range(1, n_episodes + 1), SCALES, strict=False):
            rows.append({"agent": a, "role": "reference" if a == "random" else "learner",
                         "episode": e, "centre": f,
                         "ci_lo": f - w * scale, "ci_hi": f + w * scale})
    return pd.DataFrame(rows)


def test_the_paper_pattern_holds_and_reference_rows_are_ignored():
    t1 = _t1([3448, 2702, 2118, 1264, 2072])
    t2 = _t2([256, 141, 78, 8, 82], [33, 77, 18, 58, 22])
    reward = _curves([10, 0, 8, -3, 7], [2, 5, 3, 4, 6])
    energy = _curves([12, 3, 5, -5.5, 6], [1, 5, 3, 4, 4])
    out = claims.check_claims(t1, t2, reward, energy).set_index("claim")["holds"]
    assert list(out) == ["yes"] * 7


def test_each_claim_can_fail():
    t1 = _t1([2000, 2702, 2118, 1264, 2072])  # egp_full not the most observations
    t2 = _t2([100, 141, 78, 8, 82], [33, 17, 18, 58, 22])  # igp_full not the most crashes
    reward = _curves([10, 0, 8, -3, 7], [2, 5, 7, 4, 6])  # egp_greedy wider than eps-greedy
    energy = _curves([-12, 3, 5, -5.5, 6], [4, 5, 3, 4, 4])  # egp_full lowest; not narrower
    out = claims.check_claims(t1, t2, reward, energy)["holds"].tolist()
    assert out == ["no"] * 7


def test_missing_agents_are_not_applicable():
    t1 = _t1([3448, 2702, 2118, 1264, 2072]).query("agent != 'sparse_egp'")
    energy = _curves([12, 3, 5, -5.5, 6], [1, 5, 3, 4, 4]).query("agent != 'sparse_egp'")
    holds, why = claims.lowest_final_energy(energy, "sparse_egp")
    assert holds == "n/a" and "sparse_egp" in why
    assert claims._argmax_claim(t1, "n_obs_mean", "sparse_egp", "obs")[0] == "n/a"


def test_significance_uses_the_paired_wilcoxon_test():
    # 4 paired episodes, all narrower: the exact one-sided p-value is 1 / 2^4 = 0.0625 > 0.05
    energy = _curves([12, 3, 5, -5.5, 6], [1, 5, 3, 4, 4], n_episodes=4)
    holds, why = claims.significantly_narrower(energy, "egp_full", ["egp_greedy"])
    assert holds == "no" and "p = 0.0625" in why
    # 6 episodes, all narrower: p = 1 / 2^6 = 0.015625 < 0.05
    more = _curves([12, 3, 5, -5.5, 6], [1, 5, 3, 4, 4], n_episodes=6)
    holds, why = claims.significantly_narrower(more, "egp_full", ["egp_greedy"])
    assert holds == "yes" and np.isclose(float(why.split("p = ")[1]), 1 / 64, rtol=5e-3)


def test_a_tie_for_the_most_is_not_a_win():
    t2 = _t2([256, 256, 78, 8, 82], [33, 77, 18, 58, 22])
    assert claims._argmax_claim(t2, "success", "egp_full", "successes")[0] == "no"


def _episodes(agent, seed, terminations, gains):
    return pd.DataFrame({"agent": agent, "seed": seed, "episode": range(1, len(gains) + 1),
                         "termination": terminations, "mean_energy_gain_per_step": gains})


def test_per_trial_counts_successes_and_averages_the_late_episodes():
    e = pd.concat([
        _episodes("egp_full", 0, ["success", "crash", "success", "lateral"], [1.0, 2.0, 3.0, 5.0]),
        _episodes("egp_full", 1, ["lateral", "lateral", "lateral", "success"], [0.0, 0, 0, 8.0]),
    ])
    t = claims.per_trial(e, late=2).set_index("seed")
    assert list(t.successes) == [2, 1]
    assert list(t.energy_late) == [4.0, 4.0]  # (3 + 5) / 2 and (0 + 8) / 2


def test_paired_claim_by_hand():
    # differences a - b per seed: 4, 5, 6 -> mean 5, sd 1, sem 1 / sqrt(3); t(0.975, 2) = 4.30265
    # (tables), so the interval is 5 -+ 2.484 = [+2.52, +7.48]: above zero, below the paper's 17.4
    trials = pd.DataFrame({"agent": ["a"] * 3 + ["b"] * 3 + ["a"],
                           "seed": [0, 1, 2, 0, 1, 2, 9],  # seed 9 has no partner: left out
                           "successes": [14, 15, 16, 10, 10, 10, 99]})
    d = claims.paired_differences(trials, "a", "b", "successes")
    assert list(d.index) == [0, 1, 2] and list(d) == [4.0, 5.0, 6.0]
    holds, evidence = claims.paired_claim(trials, "a", "b", "successes", "successes",
                                          paper=17.4)
    assert holds == "yes"
    assert "3 trials paired by seed" in evidence and "mean +5.00" in evidence
    assert "[+2.52, +7.48]" in evidence and "excludes 0: yes" in evidence
    assert "excludes the paper's +17.4: yes" in evidence
    assert "per trial: +4, +5, +6" in evidence


def test_paired_claim_does_not_hold_when_the_interval_holds_zero():
    trials = pd.DataFrame({"agent": ["a"] * 3 + ["b"] * 3, "seed": [0, 1, 2] * 2,
                           "successes": [10, 12, 8, 11, 10, 10]})  # differences -1, 2, -2
    holds, evidence = claims.paired_claim(trials, "a", "b", "successes", "successes")
    assert holds == "no" and "excludes 0: no" in evidence
    assert claims.paired_claim(trials.iloc[:1], "a", "b", "successes", "s")[0] == "n/a"


# Student-t quantiles t(0.975, df) from printed tables: df = 9 and df = 19
T975_9, T975_19 = 2.262157, 2.093024


def test_totals_of_unequal_trial_counts_are_compared_per_trial():
    # crashes 51 over 20 trials (2.55 each) against 40 over 10 (4.00): igp_full crashes most per
    # trial, though egp_full's total is the largest
    t2 = _t2([41, 14, 16, 38, 128], [51, 40, 25, 28, 26])
    holds, why = claims._argmax_claim(t2, "crash", "igp_full", "crashes", totals=True)
    assert holds == "no" and "(most: egp_full)" in why  # no trial counts: totals as given
    t2["trials"] = [20, 10, 10, 10, 20, 10]
    holds, why = claims._argmax_claim(t2, "crash", "igp_full", "crashes", totals=True)
    assert holds == "yes" and "igp_full 4.00" in why and "egp_full 2.55" in why
    assert "per trial" in why and "egp_full 20" in why
    # successes per trial: 41 / 20 = 2.05 against epsilon_greedy's 128 / 20 = 6.40
    holds, why = claims._argmax_claim(t2, "success", "egp_full", "successes", totals=True)
    assert holds == "no" and "epsilon_greedy 6.40" in why
    # equal counts: the totals, as before (Table 1's means are never divided)
    t2["trials"] = 10
    assert claims._argmax_claim(t2, "crash", "igp_full", "crashes", totals=True)[0] == "no"


def _t_curves(spread, n_trials, n_episodes=6):
    """Student-t curves of agents a, b: each episode's interval 2 t(n - 1) s / sqrt(n) wide for a
    spread s across trials (``spread`` (2,) times the shared episode factors)."""
    t_of = {10: T975_9, 20: T975_19}
    rows = []
    for a, s, n in zip(["a", "b"], spread, n_trials, strict=True):
        for e, scale in zip(range(1, n_episodes + 1), SCALES, strict=False):
            half = t_of[n] * s * scale / np.sqrt(n)
            rows.append({"agent": a, "role": "learner", "episode": e, "n_trials": n,
                         "centre": 0.0, "ci_lo": -half, "ci_hi": half})
    return pd.DataFrame(rows)


def test_interval_widths_of_unequal_trial_counts_are_rescaled():
    # the same spread on 20 and on 10 trials: equal widths once rescaled to 10 trials
    # (2 t(9) s / sqrt(10) = 1.4307 s each), though the raw 20-trial width is 0.9360 s
    # (the shared episode factors average 1.05: mean widths 1.50 s)
    same = _t_curves([1.0, 1.0], [20, 10])
    holds, why = claims.wider_interval(same, "a", ["b"])
    assert "a 1.5, b 1.5" in why and "rescaled to 10 trials" in why
    # a 10 % larger spread on 20 trials: wider once rescaled (raw: 1.03 s against 1.43 s)
    assert claims.wider_interval(_t_curves([1.1, 1.0], [20, 10]), "a", ["b"])[0] == "yes"
    wa = claims._widths(same, "a", 10)
    wb = claims._widths(same, "b", 10)
    assert np.allclose(wa, wb, rtol=1e-6)  # the t quantiles above have 7 digits
    assert np.isclose(claims._widths(same, "a").iloc[0], 2 * T975_19 / np.sqrt(20), rtol=1e-12)
    # a 20 % larger spread on twice the trials: narrower raw intervals (1.12 against 1.43 per
    # unit), wider rescaled ones: not significantly narrower
    wider = _t_curves([1.2, 1.0], [20, 10])
    holds, why = claims.significantly_narrower(wider, "a", ["b"])
    assert holds == "no" and "rescaled to 10 trials" in why
    # a 10 % smaller spread: narrower at every one of 6 episodes, p = 1 / 2^6
    narrower = _t_curves([0.9, 1.0], [20, 10])
    holds, why = claims.significantly_narrower(narrower, "a", ["b"])
    assert holds == "yes" and "p = 0.0156" in why
    # equal counts: widths as they are, no note
    equal = _t_curves([0.9, 1.0], [10, 10])
    holds, why = claims.significantly_narrower(equal, "a", ["b"])
    assert holds == "yes" and "rescaled" not in why


def _labelled(df):
    """A table as the report builds it: each group's display label in ``algorithm``."""
    return df.assign(algorithm=df["agent"])


def _two_configs_of_egp_full(df):
    """The table with egp_full's rows twice, labelled as two groups of one agent."""
    egp = df["agent"] == "egp_full"
    return pd.concat([df[~egp].assign(algorithm=df.loc[~egp, "agent"]),
                      df[egp].assign(algorithm="egp_full [00ff00ff]"),
                      df[egp].assign(algorithm="egp_full [abcd1234]")], ignore_index=True)


def test_an_agent_under_two_configurations_is_not_applicable_not_a_crash():
    # the report's tables when egp_full ran under two configs (two groups, labels with a hash):
    # every claim naming egp_full is n/a (which config is the paper's is the user's call); the
    # others are still checked, on the labels. Before: ValueError (a Series' truth value)
    t1, t2, reward, energy = (_two_configs_of_egp_full(df) for df in (
        _t1([3448, 2702, 2118, 1264, 2072]), _t2([256, 141, 78, 8, 82], [33, 77, 18, 58, 22]),
        _curves([10, 0, 8, -3, 7], [2, 5, 3, 4, 6]), _curves([12, 3, 5, -5.5, 6], [1, 5, 3, 4, 4])))
    out = claims.check_claims(t1, t2, reward, energy)
    naming = [0, 1, 5, 6]  # the claims on egp_full (row 5: "either eGP agent")
    assert list(out["holds"]) == ["n/a", "n/a", "yes", "yes", "yes", "n/a", "n/a"]
    for i in naming:
        assert "egp_full ran under 2 configurations (egp_full [00ff00ff], egp_full " \
               "[abcd1234])" in out.loc[i, "evidence"]


def test_undefined_numbers_are_not_applicable_not_no():
    # single trials: every interval NaN; the widths cannot say which is larger
    reward = _curves([10, 0, 8, -3, 7], [np.nan] * 5)
    holds, why = claims.wider_interval(reward, "epsilon_greedy", ["egp_full", "egp_greedy"])
    assert holds == "n/a" and "no interval for" in why
    # a NaN final energy gain (a NaN in the logs): not the lowest, not "no"
    energy = _curves([12, 3, 5, np.nan, 6], [1, 5, 3, 4, 4])
    assert claims.lowest_final_energy(energy, "sparse_egp")[0] == "n/a"
    assert claims.only_below_zero(energy, "sparse_egp")[0] == "n/a"
    t2 = _t2([256, 141, 78, 8, np.nan], [33, 77, 18, 58, 22])
    assert claims._argmax_claim(t2, "success", "egp_full", "successes")[0] == "n/a"


def test_a_tie_is_named_as_a_tie_in_the_evidence():
    t2 = _t2([0, 0, 0, 0, 0], [1, 0, 0, 0, 1])
    holds, why = claims._argmax_claim(t2, "success", "egp_full", "successes")
    assert holds == "no"
    assert "most: tie of egp_full, igp_full, egp_greedy, sparse_egp, epsilon_greedy" in why
