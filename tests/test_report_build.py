"""build_report end to end on synthetic runs: tables against the logs, figures against tables."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.container import ErrorbarContainer
from scipy import stats as sst

from soarbench import store as st
from soarbench.report import ReportError, build_report, figures
from tests.test_report_data import write_run, write_runs

SHARED_REF = Path(__file__).resolve().parents[2] / "shared" / "reference"
N_EP = 12


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    return write_runs(root, agents=(("egp_full", 3, 20.0), ("sparse_egp", 2, -5.0),
                                    ("epsilon_greedy", 1, 5.0)),
                      n_episodes=N_EP, reference=("random",))


@pytest.fixture(scope="module")
def report(runs, tmp_path_factory):
    """The report, with every figure it drew kept (figures.save is wrapped)."""
    drawn: dict[str, matplotlib.figure.Figure] = {}
    original = figures.save
    mp = pytest.MonkeyPatch()

    def keep(fig, out_dir, name):
        drawn[name] = fig
        return original(fig, out_dir, name)

    mp.setattr(figures, "save", keep)
    out = tmp_path_factory.mktemp("out")
    try:
        res = build_report(runs, out, n_resamples=500)
    finally:
        mp.undo()
    return res, drawn


def _steps_by_run(runs: Path) -> dict[str, pd.DataFrame]:
    """Each run's step log and agent, read directly from the files (independent of the report)."""
    out = {}
    for p in sorted(runs.glob("*/*/steps.parquet")):
        out[str(p.parent)] = pd.read_parquet(p)
    return out


def _agent_of(run_path: str) -> str:
    return Path(run_path).parent.name.removeprefix("sweep_")


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_table2_counts_equal_the_termination_counts_in_the_logs(runs, report):
    res, _ = report
    t2 = pd.read_csv(res.out_dir / "table2_terminations.csv").set_index("agent")
    expected: dict[str, dict[str, int]] = {}
    for path, steps in _steps_by_run(runs).items():
        ends = steps.loc[steps["termination"] != "", "termination"]  # one end row per episode
        assert len(ends) == N_EP
        acc = expected.setdefault(_agent_of(path), {})
        for t, n in ends.value_counts().items():
            acc[t] = acc.get(t, 0) + int(n)
    for agent, counts in expected.items():
        for t in ("success", "crash", "lateral", "timeout"):
            assert t2.loc[agent, t] == counts.get(t, 0), (agent, t)
        assert t2.loc[agent, "episodes"] == sum(counts.values())
    # the paper's Table 2: eGP full rollout 256 successes, sparse-eGP 58 crashes
    assert t2.loc["egp_full", "paper_success"] == 256
    assert t2.loc["sparse_egp", "paper_crash"] == 58
    assert np.isnan(t2.loc["random", "paper_success"])  # reference row: no paper value
    assert t2.loc["random", "role"] == "reference"


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_table1_is_the_last_episode_row_averaged_over_trials(runs, report):
    res, _ = report
    t1 = pd.read_csv(res.out_dir / "table1_observations.csv").set_index("agent")
    last: dict[str, list[int]] = {}
    for path, steps in _steps_by_run(runs).items():
        last.setdefault(_agent_of(path), []).append(int(steps["n_obs"].iloc[-1]))
    for agent, vals in last.items():
        assert t1.loc[agent, "n_obs_mean"] == pytest.approx(np.mean(vals))
        assert t1.loc[agent, "trials"] == len(vals)
        if len(vals) > 1:
            lo, hi = sst.t.interval(0.95, len(vals) - 1, loc=np.mean(vals), scale=sst.sem(vals))
            assert (t1.loc[agent, "n_obs_ci_lo"], t1.loc[agent, "n_obs_ci_hi"]) == \
                pytest.approx((lo, hi))
        else:
            assert np.isnan(t1.loc[agent, "n_obs_ci_lo"])  # single trial: no interval
    # the sparse agent's budget of 10 points shows as bv_size, below n_obs
    assert t1.loc["sparse_egp", "bv_size_mean"] == 10
    # the paper's Table 1: sparse-eGP 1264 observations, 829 kept
    assert (t1.loc["sparse_egp", "paper_n_obs"], t1.loc["sparse_egp", "paper_bv_size"]) == (1264,
                                                                                           829)
    md = (res.out_dir / "table1_observations.md").read_text()
    assert "random (not learning)" in md and "Chung" not in md.splitlines()[2]
    tex = (res.out_dir / "table1_observations.tex").read_text()
    assert r"\begin{tabular}" in tex and r"sparse\_egp" in tex


@pytest.mark.skipif(not SHARED_REF.is_dir(), reason="../shared/reference not beside the project")
@pytest.mark.parametrize("name", ["paper_table1_observations.csv",
                                  "paper_table2_terminations.csv"])
def test_reference_copy_equals_the_shared_tables(name):
    ours = Path(__file__).resolve().parents[1] / "soarbench" / "paper_values" / name
    pd.testing.assert_frame_equal(pd.read_csv(ours), pd.read_csv(SHARED_REF / name))


def _independent_curve(runs: Path, agent: str, column: str) -> np.ndarray:
    """(trials, episodes) of a per-episode figure computed from the step logs alone."""
    rows = []
    for path, steps in sorted(_steps_by_run(runs).items()):
        if _agent_of(path) != agent:
            continue
        g = steps.groupby("episode")
        per_ep = {"reward": g["reward"].mean(), "energy": g["energy_gain_jpkg"].mean(),
                  "cumsteps": g.size().cumsum()}[column]
        rows.append(per_ep.to_numpy(dtype=float))
    return np.array(rows)


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
@pytest.mark.parametrize("key,num", [("reward", 4), ("energy", 5), ("cumsteps", 6)])
def test_curve_tables_match_the_logs_and_figures_draw_the_tables(runs, report, key, num):
    res, drawn = report
    curves = pd.read_csv(res.out_dir / f"curves_{key}.csv", keep_default_na=True)
    # 1. the table equals a t-interval computed from the step logs
    for agent in ("egp_full", "sparse_egp", "epsilon_greedy", "random"):
        x = _independent_curve(runs, agent, key)
        c = curves[curves["agent"] == agent].sort_values("episode")
        np.testing.assert_allclose(c["centre"], x.mean(axis=0), rtol=1e-12)
        if len(x) > 1:
            lo, hi = sst.t.interval(0.95, len(x) - 1, loc=x.mean(axis=0),
                                    scale=sst.sem(x, axis=0))
            np.testing.assert_allclose(c["ci_lo"], lo, rtol=1e-10)
            np.testing.assert_allclose(c["ci_hi"], hi, rtol=1e-10)
        else:
            assert c["ci_lo"].isna().all()
    # 2. the figure draws exactly the table: lines, then the error bars
    ax = drawn[f"figure{num}_{key}"].axes[0]
    for j, (name, c) in enumerate(curves.groupby("algorithm", sort=False)):
        (line,) = [ln for ln in ax.lines if ln.get_gid() == f"centre:{name}"]
        np.testing.assert_array_equal(line.get_xdata(), c["episode"])
        np.testing.assert_allclose(line.get_ydata(), c["centre"], rtol=1e-12)
        assert line.get_linestyle() == ("--" if "(not learning)" in name else "-")
        bars = [b for b in ax.containers if isinstance(b, ErrorbarContainer)
                and b.get_label() == f"_interval:{name}"]
        if c["ci_lo"].isna().all():
            assert bars == []  # single trial: nothing drawn
            continue
        (bar,) = bars
        segs = np.array(bar.lines[2][0].get_segments())  # (k, 2 ends, (x, y))
        shown = c[c["show_interval"]]
        np.testing.assert_array_equal(segs[:, 0, 0], shown["episode"])
        np.testing.assert_allclose(segs[:, 0, 1], shown["ci_lo"], rtol=1e-12)
        np.testing.assert_allclose(segs[:, 1, 1], shown["ci_hi"], rtol=1e-12)
        # every 5 episodes, offset by one per agent (order of the legend), all at the last
        first = 5 + j % 5
        assert list(shown["episode"]) == sorted({*range(first, N_EP + 1, 5), N_EP})


@pytest.mark.slow
def test_bootstrap_view_centres_on_the_iqm(runs, tmp_path):
    res = build_report(runs, tmp_path, ci="bootstrap", n_resamples=300)
    curves = pd.read_csv(tmp_path / "curves_reward.csv")
    x = _independent_curve(runs, "egp_full", "reward")
    c = curves[curves["agent"] == "egp_full"].sort_values("episode")
    np.testing.assert_allclose(c["centre"], sst.trim_mean(x, 0.25, axis=0))
    assert (c["ci_lo"] <= c["centre"] + 1e-9).all() and (c["centre"] <= c["ci_hi"] + 1e-9).all()
    assert set(curves["interval"]) == {"bootstrap"}
    assert "IQM, 95 % BCa bootstrap" in (tmp_path / "index.md").read_text()
    assert res.out_dir == tmp_path


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_final_episode_table_beside_both_statistics(runs, report):
    res, _ = report
    fin = pd.read_csv(res.out_dir / "final_episode.csv")
    x = _independent_curve(runs, "egp_full", "energy")[:, -1]
    row = fin[(fin["agent"] == "egp_full") & fin["metric"].str.contains("energy")].iloc[0]
    assert row["mean"] == pytest.approx(x.mean()) and row["iqm"] == pytest.approx(
        sst.trim_mean(x, 0.25))
    lo, hi = sst.t.interval(0.95, 2, loc=x.mean(), scale=sst.sem(x))
    assert (row["t_lo"], row["t_hi"]) == pytest.approx((lo, hi))
    assert row["boot_lo"] <= row["iqm"] <= row["boot_hi"]


def test_checkpoint_share_is_blank_unless_every_run_recorded_it():
    from soarbench.report.tables import _checkpoint_share

    wall_s = np.array([10.0, 30.0])
    both = pd.DataFrame({"checkpoint_s": [1.0, 4.0]})
    assert _checkpoint_share(both, wall_s) == pytest.approx(5.0 / 45.0)
    assert np.isnan(_checkpoint_share(pd.DataFrame({"checkpoint_s": [1.0, None]}), wall_s))
    assert np.isnan(_checkpoint_share(pd.DataFrame({"other": [1, 2]}), wall_s))


@pytest.mark.slow
def test_compute_table_from_hand_set_wall_and_decision_times(tmp_path):
    import json

    for job, (wall_s, checkpoint_s) in enumerate(((60.0, 6.0), (180.0, 2.0), (90.0, 25.0))):
        path = write_run(tmp_path, "sweep_egp", job, "egp_full", job, n_episodes=4)
        rec = json.loads((path / "run.json").read_text())
        # with its checksum, as the runner writes a record holding checkpoint_s
        st.atomic_write_checked_json(path / "run.json", {**rec, "wall_s": wall_s,
                                                          "checkpoint_s": checkpoint_s})
        steps = pd.read_parquet(path / "steps.parquet")
        steps["decision_ms"] = 2.0 * steps["n_obs"] + job  # known function of N
        steps.to_parquet(path / "steps.parquet", index=False)
    res = build_report(tmp_path, tmp_path / "out", n_resamples=200)
    assert (tmp_path / "out" / "compute.md") in res.files
    row = pd.read_csv(tmp_path / "out" / "compute.csv").iloc[0]
    steps = pd.concat([pd.read_parquet(p)
                       for p in sorted(tmp_path.glob("sweep_egp/*/steps.parquet"))])
    assert row["trial_wall_min_median"] == pytest.approx(1.5)  # median(1, 3, 1.5) minutes
    assert row["trial_wall_min_max"] == pytest.approx(3.0)
    assert row["core_min_total"] == pytest.approx(5.5)
    assert row["steps_per_trial"] == pytest.approx(len(steps) / 3)
    n_max = steps["n_obs"].max()
    assert row["n_obs_max"] == n_max
    top = steps[steps["n_obs"] >= 0.95 * n_max]
    assert row["decision_ms_median_at_max_n"] == pytest.approx(np.median(top["decision_ms"]))
    assert row["decision_ms_mean"] == pytest.approx(steps["decision_ms"].mean())
    # decisions' share of the wall time: total decision seconds over 330 s of wall
    assert row["decision_share"] == pytest.approx(steps["decision_ms"].sum() / 1e3 / 330.0)
    # checkpoints' share of episodes plus checkpoints: 33 s of 330 + 33
    assert row["checkpoint_share"] == pytest.approx(33.0 / 363.0)
    final_n = [pd.read_parquet(p)["n_obs"].iloc[-1]
               for p in sorted(tmp_path.glob("sweep_egp/*/episodes.parquet"))]
    assert row["n_obs_final_mean"] == pytest.approx(np.mean(final_n))


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_trajectory_figures_draw_the_step_log(runs, report):
    res, drawn = report
    path = runs / "sweep_egp_full" / "0"  # the default trial: lowest seed of egp_full
    steps = pd.read_parquet(path / "steps.parquet")
    eps = pd.read_parquet(path / "episodes.parquet").set_index("episode")
    top, d3 = drawn["figure9_paths_top"], drawn["figure8_paths3d"]
    assert len(top.axes) == 2  # 12 episodes: episodes 1 and 12 (the last stands in for 50)
    for ax2, ax3, ep in zip(top.axes, d3.axes, (1, N_EP), strict=True):
        s = steps[steps["episode"] == ep]
        x = np.r_[eps.loc[ep, "start_x_m"], s["x_m"]]  # start state, then after each step
        y = np.r_[eps.loc[ep, "start_y_m"], s["y_m"]]
        h = np.r_[eps.loc[ep, "start_alt_m"], s["alt_m"]]
        (ln,) = [ln for ln in ax2.lines if ln.get_gid() == f"path:{ep}"]
        np.testing.assert_allclose(ln.get_xdata(), x)
        np.testing.assert_allclose(ln.get_ydata(), y)
        (ln3,) = [ln for ln in ax3.lines if ln.get_gid() == f"path:{ep}"]
        np.testing.assert_allclose(np.array(ln3.get_data_3d()), [x, y, h])
        (ring,) = [ln for ln in ax2.lines if ln.get_gid() == "thermal:ring"]
        r = np.hypot(ring.get_xdata() - 150.0, ring.get_ydata() - 150.0)
        np.testing.assert_allclose(r, 100.0)  # the config's thermal radius about its centre
        assert ax2.get_title().startswith(f"episode {ep}: {len(s)} steps, ")


def test_still_air_trajectories_draw_no_thermal_ring_only_the_anchor():
    """thermal=none has no core and no ring (they were drawn at the schema's radius); its
    centre, the relative state's anchor, is still marked; the torus keeps its ring."""
    from soarbench.report.figures import trajectory_figures

    steps = pd.DataFrame({"episode": [1, 1], "step": [1, 2], "x_m": [10.0, 12.0],
                          "y_m": [20.0, 21.0], "alt_m": [100.0, 99.0],
                          "termination": ["", "crash"]})
    base = {"centre_x_m": 150.0, "centre_y_m": 150.0, "radius_m": 100.0}
    for kind, ring in (("none", False), ("toroidal", True)):
        f3, f2 = trajectory_figures(steps, [1], {**base, "kind": kind}, 300.0, "t")
        gids = {ln.get_gid() for ln in f2.axes[0].lines} | {ln.get_gid() for ln in f3.axes[0].lines}
        assert ("thermal:ring" in gids) is ring and ("thermal:core" in gids) is ring
        assert ("thermal:anchor" in gids) is not ring
        assert ("still air" in f3._suptitle.get_text()) is not ring


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_success_rate_per_episode_is_the_fraction_of_trials_climbing_out(runs, report):
    res, drawn = report
    curves = pd.read_csv(res.out_dir / "curves_success.csv")
    for agent in ("egp_full", "sparse_egp", "epsilon_greedy", "random"):
        rows = [(steps.groupby("episode")["termination"].last() == "success").to_numpy(float)
                for path, steps in sorted(_steps_by_run(runs).items())
                if _agent_of(path) == agent]
        x = np.array(rows)  # (trials, episodes) of 0/1 from the step logs alone
        c = curves[curves["agent"] == agent].sort_values("episode")
        np.testing.assert_allclose(c["centre"], x.mean(axis=0), rtol=1e-12)
        if len(x) > 1:  # mean +- t sem, zero wide where every trial ended alike
            half = sst.t.ppf(0.975, len(x) - 1) * x.std(axis=0, ddof=1) / np.sqrt(len(x))
            np.testing.assert_allclose(c["ci_hi"] - c["centre"], half, rtol=1e-10, atol=1e-15)
    ax = drawn["figure_success"].axes[0]
    assert {ln.get_gid() for ln in ax.lines} >= {f"centre:{a}" for a in curves["algorithm"]}


@pytest.mark.slow  # the report fixture: build_report with 500 resamples
def test_index_is_self_contained_and_states_groups(report):
    res, _ = report
    page = (res.out_dir / "index.html").read_text()
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    pngs = sorted(res.out_dir.glob("figure*.png"))
    # Figures 4-6, 8, 9 (7 skipped: no checkpoint), success rate, sample efficiency
    assert len(imgs) == len(pngs) == 7
    assert base64.b64decode(imgs[0]) == (res.out_dir / "figure4_reward.png").read_bytes()
    assert not re.search(r'src="(?!data:)', page)  # nothing fetched from outside
    md = (res.out_dir / "index.md").read_text()
    assert "| egp_full |" in md and "mean, 95 % Student-t across trials" in md
    assert "none (single trial)" in md  # epsilon_greedy has one trial
    assert "Figure 7 skipped: no agent checkpoint" in md
    assert "selection=energy" in md  # the config's agent fields
    for p in res.files:
        assert p.exists()
    assert all((res.out_dir / f"figure{n}.pdf").exists() for n in
               ("4_reward", "5_energy", "6_cumsteps", "8_paths3d", "9_paths_top"))


def test_value_grid_is_max_over_actions():
    # Q(r, psi, V, a) = -r / 10 + cos(psi) + V / 10 + a: the best action is always a = 8
    def q(rel):
        base = -rel[:, 0] / 10 + np.cos(rel[:, 1]) + rel[:, 2] / 10
        return base[:, None] + np.arange(9.0)[None, :] * np.array([1, -1, 1, 1, 1, 1, 1, 1, 1])

    r, psi = np.array([0.0, 10.0, 20.0]), np.array([-1.0, 0.0, 2.0])
    g = figures.value_grid(q, r, psi, 30.0)
    for i, p in enumerate(psi):
        for j, rv in enumerate(r):
            assert g[i, j] == pytest.approx(-rv / 10 + np.cos(p) + 3.0 + 8.0)
    fig = figures.value_figure({30.0: g}, r, psi, "t")
    (mesh,) = [c for c in fig.axes[0].images if c.get_gid() == "value:30.0"]
    np.testing.assert_allclose(np.asarray(mesh.get_array()), g)  # row = bearing, col = distance


@pytest.mark.slow
def test_figure7_from_a_checkpointed_gp(runs, tmp_path):
    import soarbench.gp as gpmod

    kernel = gpmod.SquaredExponential([25.0, 0.8, 3.0, 0.8, 0.8], 1e6, [None, 2 * np.pi, None,
                                                                         None, None])
    gp = gpmod.ExactGP(kernel, 900.0, [0, -np.pi, 9.54, -1, -1], [212.1, np.pi, 36.6, 1, 1])
    rng = np.random.default_rng(0)
    for _ in range(30):
        x = np.r_[rng.uniform(0, 200), rng.uniform(-3, 3), rng.uniform(10, 36), rng.integers(
            -1, 2, 2)]
        gp.add(x, float(rng.normal(0, 300)))
    ck = runs / "sweep_egp_full" / "1" / "checkpoint"
    ck.mkdir(exist_ok=True)
    np.savez(ck / "agent.npz", **{f"gp/{k}": v for k, v in gp.state_dict().items()},
             trace=np.zeros(gp.n))
    # a whole checkpoint of this run (the report checks its identity before reading it)
    (ck / "progress.json").write_text(json.dumps(
        {"episodes_done": N_EP, "run_id": "egp_full-sweep_egp_full-1", "seed": 1}))
    (ck / "agent.json").write_text(json.dumps({"kind": "gp_sarsa"}))
    drawn = {}
    original = figures.save
    try:
        figures.save = lambda fig, d, n: drawn.setdefault(n, fig) and original(fig, d, n)
        res = build_report(runs, tmp_path, figure7_run="egp_full-sweep_egp_full-1",
                           n_resamples=200)
    finally:
        figures.save = original
        shutil.rmtree(ck)
    assert "Figure 7" not in res.skipped
    fig = drawn["figure7_value"]
    panels = [a for a in fig.axes if a.images and a.get_title().startswith("V = ")]
    assert [a.get_title() for a in panels] == ["V = 10 m/s", "V = 20 m/s", "V = 30 m/s",
                                               "V = 36.6 m/s"]
    vals = np.asarray(panels[3].images[0].get_array())
    # brute force at one grid point: max over the 9 actions of single predictions
    r_max = np.hypot(150.0, 150.0)
    r = np.linspace(0, r_max, 61)
    psi = np.linspace(-np.pi, np.pi, 73)
    i, j = 40, 7
    best = max(gp.predict(np.array([[r[j], psi[i], 36.6, a // 3 - 1, a % 3 - 1]]))[0][0]
               for a in range(9))
    assert vals.shape == (73, 61) and vals[i, j] == pytest.approx(best, rel=1e-9)


# --- edge cases: one clear line each ---------------------------------------------------------


def test_empty_runs_directory(tmp_path):
    with pytest.raises(ReportError, match=r"^no runs in "):
        build_report(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing written


@pytest.mark.slow
def test_runs_not_completed_are_listed_and_left_out(tmp_path):
    write_runs(tmp_path / "r", agents=(("egp_full", 3, 0.0),), n_episodes=6)
    write_run(tmp_path / "r", "sweep_egp_full", 7, "egp_full", 7, n_episodes=3, status="FAILED")
    res = build_report(tmp_path / "r", tmp_path / "o", n_resamples=100)
    (note,) = [n for n in res.notes if "left out" in n]
    assert "egp_full-sweep_egp_full-7 (FAILED)" in note and "3 trial(s) remain" in note
    t2 = pd.read_csv(tmp_path / "o" / "table2_terminations.csv")
    assert t2.loc[0, "trials"] == 3 and t2.loc[0, "episodes"] == 18
    assert "egp_full-sweep_egp_full-7 (FAILED)" in (tmp_path / "o" / "index.md").read_text()


@pytest.mark.slow
def test_corrupt_parquet_stops_unless_skip_bad(tmp_path):
    write_runs(tmp_path / "r", agents=(("egp_full", 3, 0.0),), n_episodes=6)
    bad = tmp_path / "r" / "sweep_egp_full" / "2" / "episodes.parquet"
    bad.write_bytes(b"PAR1 torn")
    with pytest.raises(ReportError, match=r"corrupt .*sweep_egp_full/2/episodes\.parquet") as e:
        build_report(tmp_path / "r", tmp_path / "o")
    assert "\n" not in str(e.value)
    assert not (tmp_path / "o").exists()
    proc = subprocess.run([sys.executable, "-m", "soarbench.report", str(tmp_path / "r"),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "episodes.parquet" in proc.stderr
    res = build_report(tmp_path / "r", tmp_path / "o", skip_bad=True, n_resamples=100)
    assert any("corrupt episodes.parquet, skipped" in n and "2 trial(s) remain" in n
               for n in res.notes)


def test_bad_arguments(runs, tmp_path):
    with pytest.raises(ReportError, match="ci must be one of t, bootstrap"):
        build_report(runs, tmp_path, ci="normal")
    with pytest.raises(ReportError, match="figure7_run 'nope' is not a COMPLETED run"):
        build_report(runs, tmp_path / "o", figure7_run="nope")
    random_id = st.load_runs(runs, agent="random")["run_id"].iloc[0]
    with pytest.raises(ReportError, match="a run of random, a reference policy: it has no value "
                                          "function for Figure 7"):
        build_report(runs, tmp_path / "o", figure7_run=random_id)
    assert not (tmp_path / "o").exists()


def test_curve_figure_ticks_whole_episodes_on_a_short_run():
    """Episodes are counted: two of them get ticks 1 and 2 (matplotlib's default put ticks at
    1.2, 1.4, ...)."""
    curves = pd.DataFrame({"algorithm": "egp_full", "role": "learner", "episode": [1, 2],
                           "centre": [0.5, 1.5], "show_interval": False, "ci_lo": np.nan,
                           "ci_hi": np.nan, "statistic": "mean", "interval": "t"})
    fig = figures.curve_figure(curves, "reward", "Figure 4")
    lo, hi = fig.axes[0].get_xlim()
    ticks = [t for t in fig.axes[0].get_xticks() if lo <= t <= hi]
    assert ticks and all(float(t).is_integer() for t in ticks), ticks
    assert {1.0, 2.0} <= set(ticks)
