"""The command line: range expansion, bad input, the main train command, runs and report."""

from __future__ import annotations

import os

import numpy as np
import pyarrow.parquet as pq
import pytest
from omegaconf import OmegaConf
from typer.testing import CliRunner

from soarbench import store as st
from soarbench.cli import UsageError, app, expand_ranges
from soarbench.config import GPConfig, validate
from tests._compose import compose

runner = CliRunner()


def test_expand_ranges():
    assert expand_ranges(["seed=0..3", "agent=random"]) == ["seed=0,1,2,3", "agent=random"]
    assert expand_ranges(["seed=-1..1"]) == ["seed=-1,0,1"]
    assert expand_ranges(["seed=4..4"]) == ["seed=4"]
    assert expand_ranges(["runs_dir=../runs"]) == ["runs_dir=../runs"]  # a path, not a range
    with pytest.raises(UsageError, match="a <= b"):
        expand_ranges(["seed=3..1"])
    with pytest.raises(UsageError, match="integers"):
        expand_ranges(["agent.alpha=0.1..0.5"])


@pytest.mark.parametrize("args, words", [
    (["agent=nope"], ["unknown agent 'nope'", "epsilon_greedy"]),
    (["nokey=1"], ["unknown config key 'nokey'", "seed"]),
    (["agent.nokey=1"], ["unknown config key 'agent.nokey'", "alpha"]),
    (["+agent.nokey=1"], ["unknown config key 'agent.nokey'", "alpha"]),
    (["seed=one"], ["seed=one", "Integer"]),
    (["seed=0-9"], ["seed=0-9", "Integer", "seed=0..9"]),
    (["seed=3..1"], ["seed=3..1", "a <= b"]),
    (["experiment.episodes=0"], ["experiment.episodes=0", ">= 1"]),
    (["gp.length_scales=[25,0.8,-3,0.8,0.8]"], ["gp.length_scales", "> 0"]),
    (["seed=0,1", "experiment.episodes=1,0"], ["experiment.episodes=0"]),  # a later job's value
    (["agent.gamma_r=0.9", "agent.gamma_thres=0.01"], ["agent.gamma_thres", "deeper than 3"]),
    # depth 4: refused for the full look-ahead (it was OOM-killed on a 24 GB machine), not for
    # the greedy one (below)
    (["agent.gamma_r=0.7"], ["agent.gamma_thres=0.2", "full look-ahead deeper than 3 levels",
                             "more than 24 GB"]),
    (["agent=egp_greedy", "agent.gamma_r=0.9", "agent.gamma_thres=0.01"],
     ["agent.gamma_thres", "look-ahead deeper than 4 levels"]),
    (["env.substep_s=0.3"], ["env.substep_s", "whole number of RK4 substeps"]),
    (["experiment.max_steps=10000000"], ["experiment.max_steps", "[1, 1000000]"]),
    (["agent=expert", "+agent.params.nope=1"], ["agent.params", "capture_radius_m"]),
    # a deep-RL node set for an agent that has none (OmegaConf says only "Unexpected type")
    (["agent.sb3.total_steps=100"], ["'agent.sb3.total_steps'", "agent=egp_full",
                                     "agent.sb3 is null", "agent=ppo"]),
    (["agent=random,ppo", "agent.sb3.total_steps=100"], ["agent=random", "agent.sb3 is null"]),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, words):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", *args, "experiment=quick", f"runs_dir={runs}"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ")
    for w in words:
        assert w in lines[0]
    assert not runs.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_an_unfinished_run_of_another_log_schema_is_refused_before_launch(tmp_path):
    from soarbench import store as st

    runs = tmp_path / "runs"
    args = ["train", "agent=random", "seed=0", "experiment=quick", f"runs_dir={runs}"]
    assert runner.invoke(app, args).exit_code == 0
    (rec_file,) = runs.rglob("run.json")
    rec = st.read_json(rec_file)
    rec.update(status=st.INTERRUPTED, schema_version="1")  # as if killed under schema 1
    st.atomic_write_checked_json(rec_file, rec)  # as a job writes it
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "schema 1" in lines[0] and "--force" in lines[0]
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_a_runs_path_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "runs"
    f.write_text("not a folder")
    res = runner.invoke(app, ["train", "agent=random", f"runs_dir={f}"])
    assert res.exit_code == 2 and "is a file" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"] and f.read_text()
    res = runner.invoke(app, ["runs", str(f)])
    assert res.exit_code == 2


@pytest.mark.slow
def test_dry_run_prints_the_expanded_job_list(tmp_path):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=random,expert", "seed=0..2", "experiment=quick",
                              f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "6 job(s)" in res.output
    for agent in ("random", "expert"):
        for seed in range(3):
            assert f"agent={agent} seed={seed}" in res.output
    assert not runs.exists()


def test_a_sweep_over_any_config_values_is_their_product(tmp_path):
    res = runner.invoke(app, ["train", "agent=epsilon_greedy", "agent.alpha=0.1,0.3",
                              "gp.noise_var=0.01,0.1", f"runs_dir={tmp_path / 'r'}",
                              "--dry-run"])
    assert res.exit_code == 0 and "4 job(s)" in res.output
    for a in ("0.1", "0.3"):
        for v in ("0.01", "0.1"):
            assert f"agent.alpha={a} gp.noise_var={v}" in res.output


@pytest.mark.parametrize("args, key", [
    (["agent=random", "agent.alpha=0.3"], "agent.alpha"),  # a reference has no learner
    (["agent=expert", "gp=round4"], "gp"),  # nor a GP
    (["agent=egp_full", "agent.epsilon=0.5"], "agent.epsilon"),  # energy selection
    (["agent=egp_greedy", "agent.level_gain=sum"], "agent.level_gain"),  # a greedy look-ahead
    (["agent=egp_full", "agent.tau_steps=30"], "agent.tau_steps"),  # w_e, not w_t
    (["agent=egp_full", "agent.beta_tol=2.0"], "agent.beta_tol"),  # an exact GP
    (["agent=epsilon_greedy", "agent.gamma_r=0.3"], "agent.gamma_r"),  # no look-ahead
    (["agent=random,expert", "agent.alpha=0.5", "seed=0..1"], "agent.alpha"),  # no job reads it
])
def test_an_override_the_agent_does_not_read_stops_the_command(tmp_path, args, key):
    """It could only give the same computation a second run id (the hash covers every key)."""
    runs = tmp_path / "r"
    res = runner.invoke(app, ["train", *args, f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and f"no agent of this command reads {key} (" in lines[0], res.output
    assert not runs.exists()


def test_a_thermal_field_still_air_does_not_read_stops_the_command(tmp_path):
    """thermal=none reads only its centre (the relative state's anchor): thermal.k=50 would give
    the same run another run id; under the torus it is read, and the centre under both."""
    runs = tmp_path / "r"
    res = runner.invoke(app, ["train", "agent=random", "thermal=none", "thermal.k=50",
                              f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "error: thermal.k=50: no run of this command reads thermal.k (thermal.kind=none reads "
        "centre_x_m, centre_y_m, centre_alt_m)"), res.output
    assert not runs.exists()
    for args in (["thermal.k=50"], ["thermal=none", "thermal.centre_x_m=120"]):
        ok = runner.invoke(app, ["train", "agent=random", *args, f"runs_dir={runs}", "--dry-run"])
        assert ok.exit_code == 0 and "1 job(s)" in ok.output, ok.output


@pytest.mark.parametrize("args", [
    ["agent=epsilon_greedy", "agent.epsilon=0.1"], ["agent=igp_full", "agent.tau_steps=30"],
    ["agent=sparse_egp", "agent.beta_tol=2.0"], ["agent=egp_full", "agent.level_gain=sum"],
    ["agent=constant", "agent.action=3"], ["agent=random", "thermal.w_core_mps=2.0"],
    ["agent=igp_full", "agent.rollout=none", "agent.tau_steps=30"],  # w_t is still logged
])
def test_an_override_the_agent_reads_is_taken(tmp_path, args):
    res = runner.invoke(app, ["train", *args, f"runs_dir={tmp_path / 'r'}", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "1 job(s)" in res.output


def test_two_jobs_that_differ_in_keys_their_agent_does_not_read_stop_the_command(tmp_path):
    """agent=egp_full,random agent.alpha=0.3,0.5: egp_full reads alpha, but the two random jobs
    of each seed would be one computation under two run ids."""
    runs = tmp_path / "r"
    res = runner.invoke(app, ["train", "agent=egp_full,random", "agent.alpha=0.3,0.5",
                              "seed=0..1", f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 2, res.output
    line = res.output.strip()
    assert ("are one computation: agent=random (thermal.kind=toroidal) does not read "
            "agent.alpha=") in line, line
    assert len(line.splitlines()) == 1 and not runs.exists()


def test_a_key_one_agent_of_a_sweep_reads_is_set_for_all_as_before(tmp_path):
    """agent=egp_full,random agent.alpha=0.5: egp_full reads alpha; the random jobs keep the
    run ids such sweeps always gave them (the earlier protocols' reference runs)."""
    from soarbench import store as st
    from tests._compose import compose

    res = runner.invoke(app, ["train", "agent=egp_full,random", "agent.alpha=0.5", "seed=0..1",
                              f"runs_dir={tmp_path / 'r'}", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "4 job(s)" in res.output
    rid = st.run_id_of(st.config_hash(compose("agent=random", "agent.alpha=0.5", "seed=1")))
    assert rid in res.output


EXPECTED_STEP_TYPES = {  # the README's "Run database" table, typed out
    "run_id": "string", "episode": "int32", "step": "int32", "action": "int8",
    "roll_cmd": "int8", "pitch_cmd": "int8", "stall": "bool", "crash": "bool",
    "termination": "string", "n_obs": "int64", "greedy_action": "int8", "info_action": "int8",
}


@pytest.mark.slow
def test_train_epsilon_greedy_two_seeds_quick(tmp_path):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=epsilon_greedy", "seed=0..1", "experiment=quick",
                              f"runs_dir={runs}"])
    assert res.exit_code == 0, res.output
    assert "2 job(s)" in res.output
    df = st.load_runs(runs)
    assert sorted(df.seed) == [0, 1] and set(df.status) == {st.COMPLETED}
    assert set(df.agent) == {"epsilon_greedy"} and set(df.episodes_done) == {2}
    for path in df.path:
        steps = pq.read_table(f"{path}/steps.parquet")
        assert steps.schema.names == list(st.STEP_COLUMNS)
        for name, typ in EXPECTED_STEP_TYPES.items():
            assert str(steps.schema.field(name).type) == typ, name
        others = set(steps.schema.names) - set(EXPECTED_STEP_TYPES)
        assert all(str(steps.schema.field(n).type) == "double" for n in others)
        s = steps.to_pandas()
        eps = pq.read_table(f"{path}/episodes.parquet").to_pandas()
        assert list(eps.columns) == list(st.EPISODE_COLUMNS) and list(eps.episode) == [1, 2]
        for k, grp in s.groupby("episode"):
            assert list(grp.step) == list(range(1, len(grp) + 1))  # steps count from 1
            assert (grp.termination.iloc[:-1] == "").all()
            assert grp.termination.iloc[-1] in ("success", "crash", "lateral", "timeout")
            row = eps[eps.episode == k].iloc[0]
            assert row.steps == len(grp) and row.termination == grp.termination.iloc[-1]
            assert row.total_reward == pytest.approx(grp.reward.sum())
        assert list(s.n_obs) == list(range(1, len(s) + 1))  # exact GP: one point per transition
        assert ((s.action // 3 - 1) == s.roll_cmd).all()  # docs/physics.md section 4 ordering
        assert ((s.action % 3 - 1) == s.pitch_cmd).all()
        assert np.isfinite(s.q_value).all() and (s.info_value.isna() | (s.info_value == 0)).all()
        assert (s.info_action == -1).all() and s.greedy_action.between(-1, 8).all()
    # The same command again: nothing recomputed.
    files = sorted(runs.rglob("*.parquet")) + sorted(runs.rglob("run.json"))
    mtimes = [os.stat(f).st_mtime_ns for f in files]
    res = runner.invoke(app, ["train", "agent=epsilon_greedy", "seed=0..1", "experiment=quick",
                              f"runs_dir={runs}"])
    assert res.exit_code == 0 and "nothing to do" in res.output
    assert [os.stat(f).st_mtime_ns for f in files] == mtimes
    res = runner.invoke(app, ["runs", str(runs)])
    assert res.exit_code == 0
    rows = [ln for ln in res.output.splitlines() if "COMPLETED" in ln]
    assert len(rows) == 2 and all("epsilon_greedy" in r and "2/2" in r for r in rows)

    # fit-hypers on the final training set: YAML that is a valid gp config of the schema.
    out = tmp_path / "fitted.yaml"
    res = runner.invoke(app, ["fit-hypers", df.path[0], "--n-starts", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    fitted = OmegaConf.merge(OmegaConf.structured(GPConfig), OmegaConf.load(out))
    cfg = compose("agent=egp_full")
    cfg.gp = OmegaConf.to_object(fitted)
    validate(cfg)  # five positive length scales, positive variances
    assert cfg.gp.name == f"fit-{df.run_id[0]}" and f"fit-hypers {df.path[0]}" in res.output
    # two runs pooled: one set of hyperparameters for both training sets
    res = runner.invoke(app, ["fit-hypers", df.path[0], df.path[1], "--n-starts", "1"])
    assert res.exit_code == 0 and "summed over 2 training set(s)" in res.output
    assert res.output.count("# Run ") == 2
    res = runner.invoke(app, ["fit-hypers", df.path[0], "--n-starts", "0"])
    assert res.exit_code == 2 and "--n-starts=0" in res.output


def test_report_is_wired_and_its_errors_exit_2(tmp_path, monkeypatch):
    import soarbench.report as report

    calls = []

    def fake(runs_dir, out_dir, ci="t", skip_bad=False):
        calls.append((str(runs_dir), str(out_dir), ci, skip_bad))
        if ci == "bootstrap":
            raise report.ReportError("no runs to report")

    monkeypatch.setattr(report, "build_report", fake)
    runs = tmp_path / "runs"
    runs.mkdir()
    res = runner.invoke(app, ["report", str(runs), "--out", str(tmp_path / "o"), "--skip-bad"])
    assert res.exit_code == 0 and calls[-1] == (str(runs), str(tmp_path / "o"), "t", True)
    res = runner.invoke(app, ["report", str(runs), "--ci", "bootstrap"])
    assert res.exit_code == 2 and "no runs to report" in res.output
    res = runner.invoke(app, ["report", "--ci", "nonsense"])
    assert res.exit_code == 2


def test_fit_hypers_refuses_a_folder_that_is_not_a_run(tmp_path):
    res = runner.invoke(app, ["fit-hypers", str(tmp_path)])
    assert res.exit_code == 2 and "not a run folder" in res.output


def _one_error_line(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


@pytest.mark.parametrize("args, words", [
    (["hydra.launcher.n_jobs=0"], ["n_jobs=0", "non-zero integer"]),
    (["hydra.launcher.n_jobs=two"], ["n_jobs=two", "Integer"]),
    (["seed=0..1000000"], ["1000001 values", "at most 10000 jobs"]),
    (["seed=0..99", "agent=random,expert", "agent.alpha=0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,"
      "1.0,0.15,0.25,0.35,0.45,0.55,0.65,0.75,0.85,0.95,0.05,0.01,0.02,0.03,0.04,0.06,0.07,"
      "0.08,0.09,0.11,0.12,0.13,0.14,0.16,0.17,0.18,0.19,0.21,0.22,0.23,0.24,0.26,0.27,0.28,"
      "0.29,0.31,0.32,0.33,0.34,0.36,0.37,0.38"], ["10200 jobs", "at most 10000"]),
    (["seed=-1"], ["seed=-1", "[0, 9223372036854775807]"]),
    (["seed=99999999999999999999"], ["seed=99999999999999999999", "64-bit"]),
    (["runs_dir=a,b", "agent=random"], ["runs_dir"]),
    (["agent=random", "seed=range(3,0)"], ["no job", "range(3,0)"]),
    (["agent=random", "hydra.sweep.subdir=../../escape"], ["hydra.sweep.subdir", "job number"]),
    (["agent=glob(egp*)"], ["glob() sweeps are not supported", "key=a,b"]),
    (["agent=random", "seed=5,5"], ["jobs 0 and 1 have the same config", "seed=5",
                                    "drop the repeated sweep value"]),
    # each value within its own range, together no finite flight: found before any run
    (["agent=random", "airframe.cd0=100"], ["no finite flight", "out of any physical range"]),
    (["agent=random", "thermal.w_core_mps=1e5"], ["no finite flight"]),
    (["agent=random", "airframe.max_airspeed_mps=1e300", "env.start_airspeed_mps=1e299"],
     ["no finite flight", "OverflowError"]),
    # float64's limits of the GP, found before any run (they failed at its first decision)
    (["agent=egp_full", "gp.noise_var=1e-300"], ["gp.noise_var=1e-300 is out of range",
                                                 "must not vanish beside gp.signal_var"]),
    (["agent=sparse_egp", "env.box_m=1e308"], ["the GP box of r_therm", "1.41421e+308",
                                               "at most 83881 length scales wide"]),
    (["agent=egp_greedy", "gp.length_scales=[25,0.8,3,1e-6,0.8]"],
     ["the GP box of roll_cmd, [-1, 1]", "gp.length_scales[3]=1e-06"]),
    # J = ceil(8.84 l / (2 pi) - 0.5) images per side: 1.407e9 at l = 1e9 (at most 512, so
    # l <= 512.5 * 2 pi / 8.84 = 364.2684 rad, shown rounded down: 364.3 needs 513); it
    # failed when the agent was built
    (["agent=egp_full", "gp.length_scales=[25,1e9,3,0.8,0.8]"],
     ["gp.length_scales[1]=1000000000.0 (psi_therm", "1.41e+09 images per side, at most 512",
      "at most 364.26 rad"]),
    (["agent=egp_full", "gp.signal_var=1e101", "gp.noise_var=1e90"],
     ["gp.signal_var=1e+101 is out of range", "at most 1e+100"]),
    # a key given twice: Hydra keeps the last silently (the sweep seed=0..1 would be dropped)
    (["seed=0..1", "seed=2"], ["seed is given twice (seed=0,1 and seed=2)", "give it once"]),
    (["agent=random", "agent=expert"], ["agent is given twice"]),
    (["--bogus"], ["no such option --bogus", "--force-run", "key=value"]),
    (["seed=0..1,5"], ["seed=0..1", "key=a..b alone", "key=v1,v2"]),
    (["hydra/launcher=ray"], ["unknown hydra/launcher 'ray'", "pip install -e '.[ray]'"]),
])
def test_more_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, words):
    res = runner.invoke(app, ["train", "experiment=quick", f"runs_dir={tmp_path / 'runs'}",
                              *args])
    line = _one_error_line(res)
    for w in words:
        assert w in line, line
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_folder_outside_runs_dir_is_refused_inside_honoured(tmp_path):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=random", "experiment=quick", f"runs_dir={runs}",
                              f"hydra.sweep.dir={tmp_path / 'elsewhere'}"])
    assert "outside runs_dir" in _one_error_line(res) and list(tmp_path.iterdir()) == []
    res = runner.invoke(app, ["train", "agent=random", "experiment=quick", f"runs_dir={runs}",
                              f"hydra.sweep.dir={runs / 'mine'}"])
    assert res.exit_code == 0, res.output
    (rec,) = list(runs.rglob("run.json"))
    assert rec.parent.parent == runs / "mine" and st.read_json(rec)["status"] == st.COMPLETED


@pytest.mark.skipif(os.access("/sys", os.W_OK) and not os.path.ismount("/sys"),
                    reason="needs a folder nobody can write (/sys)")
def test_an_unwritable_runs_dir_or_out_is_refused(tmp_path):
    try:  # as root, permission bits do not stop a write: /sys does
        open("/sys/soarbench-probe", "w").close()
        pytest.skip("/sys is writable here")
    except OSError:
        pass
    res = runner.invoke(app, ["train", "agent=random", "runs_dir=/sys/soarbench-runs"])
    assert "is not writable" in _one_error_line(res)
    res = runner.invoke(app, ["report", str(tmp_path), "--out", "/sys/soarbench-report"])
    assert "is not writable" in _one_error_line(res)


def test_runs_report_and_fit_hypers_refuse_bad_paths(tmp_path):
    res = runner.invoke(app, ["runs", str(tmp_path / "missing")])
    assert "does not exist" in _one_error_line(res)
    f = tmp_path / "file"
    f.write_text("x")
    res = runner.invoke(app, ["report", str(tmp_path), "--out", str(f / "report")])
    assert "lies under the file" in _one_error_line(res)
    res = runner.invoke(app, ["fit-hypers", str(tmp_path), "--n-starts", "0"])
    assert "--n-starts=0 is out of range" in _one_error_line(res)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    res = runner.invoke(app, ["fit-hypers", str(run), "--out", str(f / "gp.yaml")])
    assert "lies under the file" in _one_error_line(res)
    res = runner.invoke(app, ["fit-hypers", str(run)])
    assert "is damaged" in _one_error_line(res) and "incomplete" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "run"]


@pytest.mark.slow  # trains, kills and resumes a sweep (about 10 s)
def test_the_printed_plan_is_what_the_runner_does(tmp_path):
    runs = tmp_path / "runs"
    args = ["train", "agent=random", "seed=0..2", "experiment=quick", f"runs_dir={runs}"]
    assert runner.invoke(app, [*args[:2], "seed=0", *args[3:]]).exit_code == 0  # seed 0 done
    (rec_file,) = runs.rglob("run.json")
    res = runner.invoke(app, [*args, "--dry-run"])
    assert res.exit_code == 0
    states = [ln.split("│")[-2].strip() for ln in res.output.splitlines()
              if ln.count("│") > 5 and "random" in ln]
    assert states == ["completed (skip)", "new", "new"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0
    assert st.read_json(rec_file)["attempts"] == 1  # skipped, as printed
    assert len(st.load_runs(runs)) == 3
    # the runtime key force=true is --force: the plan says so and the runner does it
    res = runner.invoke(app, [*args[:2], "seed=0", *args[3:], "force=true", "--dry-run"])
    assert res.exit_code == 0 and "recompute (--force)" in res.output, res.output
    res = runner.invoke(app, [*args[:2], "seed=0", *args[3:], "force=true"])
    assert res.exit_code == 0
    assert st.read_json(rec_file)["attempts"] == 2  # recomputed, as printed


@pytest.mark.parametrize("args, words", [
    (["report", "runs", "--ci", "boot"], ["'--ci'", "'boot'", "bootstrap"]),
    (["compare", "a"], ["Missing argument", "runs_b"]),
    (["runs", "--nope"], ["No such option", "--nope"]),
    (["nosuchcommand"], ["No such command"]),
    (["sweep-table", "runs", "--episodes", "2..1"], ["--episodes 2..1", "empty range"]),
    (["sweep-table", "runs", "--episodes", "0..5"], ["--episodes 0..5", "numbered from 1"]),
])
def test_click_usage_errors_are_one_line_exit_2(tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    line = _one_error_line(runner.invoke(app, args))
    for w in words:
        assert w in line, line
    assert list(tmp_path.iterdir()) == []


def test_no_arguments_print_the_help_and_no_error_line():
    res = runner.invoke(app, [])
    assert res.exit_code == 2 and "Usage" in res.output and "error:" not in res.output
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0 and "train" in res.output


def test_help_reflows_a_commands_description_to_the_terminal():
    """The docstring's source line breaks are not the help's: rich markup mode kept them, so at
    any width `train --help` broke "sweeps the integers a to b" from its "(seed=0..9)"."""
    wide = CliRunner(env={"COLUMNS": "140"})  # (TERMINAL_WIDTH is read once, at import)
    res = wide.invoke(app, ["train", "--help"])
    assert res.exit_code == 0
    assert "sweeps the integers a to b (seed=0..9). Example: soarbench train" in res.output


def test_runs_says_which_filter_matched_nothing(tmp_path):
    runs = tmp_path / "runs"
    assert runner.invoke(app, ["train", "agent=random", "experiment=quick",
                               "experiment.episodes=1", "experiment.max_steps=5",
                               f"runs_dir={runs}"]).exit_code == 0
    res = runner.invoke(app, ["runs", str(runs), "--agent", "nope"])
    assert res.exit_code == 0 and f"no runs under {runs} match --agent nope" in res.output


def test_output_paths_are_checked_before_any_work(tmp_path):
    """A bad --out is one line before the search or table is computed (tune used to run the
    whole search, then fail writing its log); the report is never written into the database."""
    f = tmp_path / "afile.txt"
    f.write_text("x")
    runs = tmp_path / "runs"
    runs.mkdir()
    bad = str(f / "x.md")
    res = runner.invoke(app, ["sweep-table", str(runs), "--out", bad])
    assert "lies under the file" in _one_error_line(res)
    res = runner.invoke(app, ["tune", "agent=random", "experiment=quick", f"runs_dir={runs}",
                              "--coord", "agent.alpha=0.1,0.2", "--seeds", "1000..1001",
                              "--episodes", "1..2", "--out", bad])
    assert "lies under the file" in _one_error_line(res)
    assert list(runs.iterdir()) == []  # no trial was run
    res = runner.invoke(app, ["fit-hypers", str(runs), "--seed", "-1"])
    assert "--seed=-1" in _one_error_line(res)
    res = runner.invoke(app, ["report", str(runs), "--out", str(runs)])
    assert "is the run database" in _one_error_line(res)
    run = runs / "sweep" / "0"
    run.mkdir(parents=True)
    (run / st.RECORD).write_text("{}")
    for out in (run, run / "sub"):
        res = runner.invoke(app, ["report", str(runs), "--out", str(out)])
        # the run folder named, not the database
        assert f"lies inside the run folder {run.resolve()} of {runs}" in _one_error_line(res)
    assert sorted(p.name for p in runs.rglob("*")) == ["0", st.RECORD, "sweep"]
    res = runner.invoke(app, ["report", str(f)])
    assert "is a file, not a folder" in _one_error_line(res)


@pytest.mark.parametrize("args, words", [
    (["--coord", "seed=1,2"], ["seed is not a setting of the learner"]),
    (["--coord", "runs_dir=a,b"], ["runs_dir is not a setting"]),
    (["--coord", "agent.alpha=0.5,0.5"], ["listed twice"]),
    (["seed=3", "--coord", "agent.alpha=0.4,0.5"], ["drop seed="]),
])
def test_tune_refuses_coordinates_that_are_not_the_learners(tmp_path, args, words):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["tune", "agent=epsilon_greedy", "experiment=quick",
                              f"runs_dir={runs}", "--seeds", "1000..1001", "--episodes", "1..2",
                              *args])
    line = _one_error_line(res)
    assert all(w in line for w in words), line
    assert not runs.exists()


def test_sweep_table_of_a_folder_without_runs_says_so(tmp_path):
    assert "no COMPLETED run under" in _one_error_line(
        runner.invoke(app, ["sweep-table", str(tmp_path)]))
    assert "an empty key" in _one_error_line(
        runner.invoke(app, ["sweep-table", str(tmp_path), "--by", "agent.alpha,"]))


def test_bench_writes_where_it_is_told(tmp_path, monkeypatch):
    """`soarbench bench [OUT_DIR] [--quick]` hands run_all its own arguments (it once read the
    command's argv, and wrote into ./bench)."""
    import benchmarks.run_all as run_all

    calls = []
    monkeypatch.setattr(run_all, "main", lambda argv=None: calls.append(argv))
    assert runner.invoke(app, ["bench", str(tmp_path / "b"), "--quick"]).exit_code == 0
    assert runner.invoke(app, ["bench"]).exit_code == 0
    assert calls == [[str(tmp_path / "b"), "--quick"], ["bench_results"]]


def test_bench_outside_a_source_checkout_is_bad_input(tmp_path, monkeypatch):
    """Run where benchmarks/ cannot be imported, `soarbench bench` is bad input like any other:
    one error line and exit code 2 (README, exit codes), nothing written (it exited 1)."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "benchmarks.run_all" else real(name, *a))
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["bench", str(tmp_path / "b")])
    assert res.exit_code == 2, res.output
    line = _one_error_line(res)
    assert "benchmarks are not importable from here" in line, line
    assert list(tmp_path.iterdir()) == []


def test_tune_from_a_sweep_is_one_line(tmp_path):
    res = runner.invoke(app, ["tune", "agent=epsilon_greedy,random", "experiment=quick",
                              f"runs_dir={tmp_path / 'runs'}", "--coord", "agent.alpha=0.5,0.8",
                              "--seeds", "1000..1001", "--episodes", "1..2", "--dry-run"])
    line = _one_error_line(res)
    assert "sweeps a value (2 jobs); tune searches from one config" in line, line
    assert list(tmp_path.iterdir()) == []


def test_verify_of_a_folder_without_runs_is_one_line(tmp_path):
    """An empty or mistyped database path is not a database without problems."""
    line = _one_error_line(runner.invoke(app, ["verify", str(tmp_path)]))
    assert line == f"error: no run under {tmp_path}: give the folder of the run database"


def test_a_sweep_folder_named_as_a_runs_own_folder_is_refused(tmp_path):
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=random", "experiment=quick", f"runs_dir={runs}",
                              f"hydra.sweep.dir={runs / 'a' / 'steps'}"])
    line = _one_error_line(res)
    assert "a folder named 'steps' holds a run's own files" in line, line
    assert list(tmp_path.iterdir()) == []


def test_tune_keeps_the_plus_of_a_key_its_base_adds():
    from soarbench.cli.tune import _with

    assert _with(["+k=1", "agent=x"], ["k=2"]) == ["agent=x", "+k=2"]
    assert _with(["k=1", "agent=x"], ["k=2"]) == ["agent=x", "k=2"]
    assert _with(["~k", "a=1"], ["+k=3"]) == ["a=1", "+k=3"]


def test_a_thermal_kind_registered_but_not_built_stops_train_before_any_run(tmp_path,
                                                                          monkeypatch):
    """A newcomer's kind in config.THERMAL_KINDS without its branch in build.make_thermal: one
    line, exit 2, nothing written (it used to run, COMPLETED, in still air)."""
    from soarbench import config

    monkeypatch.setattr(config, "THERMAL_KINDS", (*config.THERMAL_KINDS, "ridge"))
    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=random", "thermal.kind=ridge", "experiment=quick",
                              f"runs_dir={runs}"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: thermal.kind='ridge' has no branch")
    assert not runs.exists()


@pytest.mark.slow
def test_fit_hypers_is_deterministic_and_its_header_is_the_whole_command(tmp_path):
    """The same inputs print the same bytes; the header's command gives them back (it left a
    --name out, so rerunning it gave another label)."""
    import yaml

    runs = tmp_path / "runs"
    res = runner.invoke(app, ["train", "agent=epsilon_greedy", "seed=1000", "experiment=quick",
                              f"runs_dir={runs}"])
    assert res.exit_code == 0, res.output
    (run,) = [p.parent for p in runs.glob(f"*/*/{st.RECORD}")]
    args = ["fit-hypers", str(run), "--name", "my set", "--n-starts", "2", "--seed", "3"]
    first, second = runner.invoke(app, args), runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert first.output == second.output
    assert first.output.splitlines()[0] == (
        f"# Fitted by: soarbench fit-hypers {run} --name 'my set' --n-starts 2 --seed 3")
    assert yaml.safe_load(first.output)["name"] == "my set"


def test_a_ctrl_c_no_command_handles_exits_130_and_an_out_pipe_is_written_into(tmp_path,
                                                                                monkeypatch):
    """Ctrl-C inside any command (here while `runs` reads the database) ends it with exit code
    130, the code the README gives for it: Typer 0.2x maps it to 130 itself; older Typer (the
    pin allows 0.12) turned it into Click's Abort, which printed "Aborted!" and exited 1, a
    failure's code; both are checked. `sweep-table --out` into a pipe (as `/dev/stdout`) writes
    the table into it and leaves the pipe in place (the atomic rename put a regular file
    there)."""
    import stat
    import threading

    from soarbench import store as st

    runs = tmp_path / "runs"
    assert runner.invoke(app, ["train", "agent=random", "experiment=quick",
                               "experiment.episodes=1", "experiment.max_steps=5",
                               f"runs_dir={runs}"]).exit_code == 0
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    res = runner.invoke(app, ["sweep-table", str(runs), "--by", "agent", "--episodes", "1..1",
                              "--out", str(fifo)])
    reader.join(timeout=30)
    assert res.exit_code == 0, res.output
    assert got and got[0].decode().strip() in res.output and "random" in got[0].decode()
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    # tune writes its JSON beside its --out: not beside a device (/dev/stdout.json, as root)
    res = runner.invoke(app, ["tune", "agent=random", "experiment=quick", f"runs_dir={runs}",
                              "--coord", "agent.alpha=0.1,0.2", "--out", str(fifo)])
    assert res.exit_code == 2 and "the .json file goes beside it" in _one_error_line(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "runs"]

    import typer

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    def older_typers_ctrl_c(*args, **kwargs):  # what Typer < 0.2x raised for a Ctrl-C
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise typer.Abort() from exc

    monkeypatch.setattr(st, "check_runs", ctrl_c)
    assert runner.invoke(app, ["runs", str(runs)]).exit_code == 130
    monkeypatch.setattr(st, "check_runs", older_typers_ctrl_c)
    res = runner.invoke(app, ["runs", str(runs)])
    assert res.exit_code == 130 and res.output.strip().splitlines()[-1] == "interrupted"
