"""The report on runs written by the real runner (tiny budget): the store, config and checkpoint
formats of soarbench train, end to end, including Figure 7 from the restored agent."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from soarbench.report import build_report, figures
from tests._compose import compose

pytestmark = pytest.mark.slow  # four real runs and a report: about 5 s
EPISODES, MAX_STEPS = 3, 12


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory):
    from soarbench import runner

    root = tmp_path_factory.mktemp("runs")
    for j, (agent, seed) in enumerate([("egp_full", 0), ("egp_full", 1), ("random", 0),
                                       ("random", 1)]):
        cfg = compose(f"agent={agent}", f"seed={seed}", "experiment.name=tiny",
                      f"experiment.episodes={EPISODES}", f"experiment.max_steps={MAX_STEPS}")
        assert runner.run(cfg, root / "sweep" / str(j)) == "COMPLETED"
    return root


def test_report_of_real_runs(real_runs, tmp_path, monkeypatch):
    drawn = {}
    original = figures.save
    monkeypatch.setattr(figures, "save",
                        lambda fig, d, n: drawn.setdefault(n, fig) and original(fig, d, n))
    res = build_report(real_runs, tmp_path, n_resamples=200)
    assert res.skipped == {}  # Figure 7 came from the restored agent
    t2 = pd.read_csv(tmp_path / "table2_terminations.csv").set_index("agent")
    eps = pd.concat([pd.read_parquet(p) for p in real_runs.glob("sweep/[01]/episodes.parquet")])
    for t in ("success", "crash", "lateral", "timeout"):
        assert t2.loc["egp_full", t] == int((eps["termination"] == t).sum())
    assert t2.loc["egp_full", "episodes"] == 2 * EPISODES
    assert t2.loc["random", "role"] == "reference"
    # Figure 7 equals the restored agent's own action values, max over actions
    from soarbench.build import load_agent

    agent = load_agent(real_runs / "sweep" / "0")
    fig = drawn["figure7_value"]
    (panel,) = [a for a in fig.axes if a.get_title() == "V = 20 m/s"]
    vals = np.asarray(panel.images[0].get_array())
    r = np.linspace(0.0, np.hypot(150.0, 150.0), vals.shape[1])
    psi = np.linspace(-np.pi, np.pi, vals.shape[0])
    i, j = 30, 11
    q = agent.q_values(np.array([[r[j], psi[i], 20.0]]))
    assert vals[i, j] == pytest.approx(q.max(), rel=1e-9, abs=1e-9)
    assert np.ptp(vals) > 0  # the agent learned something: not a flat prior
