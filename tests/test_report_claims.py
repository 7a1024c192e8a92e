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
