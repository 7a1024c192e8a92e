"""The tuning objective on a hand-built episode table."""

import numpy as np
import pandas as pd

from soarbench.report.sweep import run_objectives


def test_objective_is_the_window_mean_and_unfinished_runs_have_none():
    eps = pd.DataFrame({
        "run_id": ["a"] * 5 + ["b"] * 3,
        "episode": [1, 2, 3, 4, 5, 1, 2, 3],
        "mean_energy_gain_per_step": [-9.0, 1.0, 2.0, 4.0, 9.0, 5.0, 5.0, 5.0],
    })
    got = run_objectives(eps, first=3, last=5)
    # run a: mean of episodes 3-5 = (2 + 4 + 9) / 3 = 5; run b stops at episode 3: no objective
    assert list(got.index) == ["a"]
    assert np.isclose(got["a"], 5.0)
