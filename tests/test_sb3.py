"""Deep-RL baselines (stable-baselines3 PPO and DQN) as soarbench runs.

Tiny budgets (a few hundred steps): the logs follow the documented schemas, training episode k
starts where the env's episode k of the trial starts, the evaluation flies the held-out starts,
two runs of one config are equal, and a run killed with SIGKILL and resumed equals an
uninterrupted one. Skipped, with the reason, where the ``rl`` extra is not installed.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hydra import compose, initialize_config_dir

from soarbench import build, sb3_runner
from soarbench import runner as rn
from soarbench import store as st
from soarbench.config import CONF_DIR, ConfigError, hashed_dict, register_configs

MISSING = build.sb3_missing_reason()
needs_rl = pytest.mark.skipif(MISSING is not None, reason=str(MISSING))

TINY = {
    "ppo": ["agent=ppo", "+agent.sb3.hyperparams.n_steps=64",
            "+agent.sb3.hyperparams.batch_size=32"],
    "dqn": ["agent=dqn", "+agent.sb3.hyperparams.learning_starts=50",
            "+agent.sb3.hyperparams.target_update_interval=100"],
}
BUDGET = ["agent.sb3.total_steps=400", "agent.sb3.eval_every=150", "agent.sb3.checkpoint_every=150",
          "agent.sb3.eval_starts=4", "agent.sb3.final_eval_starts=6"]


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def tiny(kind: str, seed: int = 0) -> list[str]:
    return [*TINY[kind], *BUDGET, f"seed={seed}"]


def logs(run_dir: Path) -> dict[str, pd.DataFrame]:
    out = {}
    for name in (st.STEPS_FILE, st.EPISODES_FILE, st.EVALS_FILE):
        df = pd.read_parquet(run_dir / name)
        out[name] = df.drop(columns=[c for c in st.TIMING_COLUMNS if c in df])
    return out


def assert_same_logs(a: Path, b: Path) -> None:
    la, lb = logs(a), logs(b)
    for name in la:
        assert len(la[name]) > 0, name
        pd.testing.assert_frame_equal(la[name], lb[name], check_exact=True, obj=name)


def test_without_the_extra_the_config_check_says_what_to_install(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "stable_baselines3" else real(name, *a))
    # torch is named first where it is missing too (a venv without the extra)
    with pytest.raises(ConfigError, match=r"^agent\.kind='ppo' .*(torch|stable-baselines3) is "
                                          r"not installed.*\.\[rl\]"):
        build.check(compose_cfg("agent=ppo"))


@pytest.mark.parametrize("override, key", [("agent.sb3.total_steps=0", "agent.sb3.total_steps"),
                                           ("agent.sb3.eval_trial_seed=0",
                                            "agent.sb3.eval_trial_seed")])
def test_bad_budget_or_eval_seed_is_one_line(override, key):
    with pytest.raises(ConfigError, match=rf"^{key}=\S+ is out of range"):
        build.check(compose_cfg("agent=ppo", "seed=0", override))


@needs_rl  # the command's check builds the deep-RL config
@pytest.mark.parametrize("args, seed, held_out", [
    (["agent=ppo", "seed=1000000"], 1000000, 1000000),  # the default held-out trial
    (["agent=dqn", "seed=999999..1000000"], 1000000, 1000000),
    (["agent=ppo", "seed=0..3", "agent.sb3.eval_trial_seed=2"], 2, 2),
])
def test_a_seed_that_is_the_held_out_trial_stops_the_command_in_one_line(tmp_path, args, seed,
                                                                         held_out):
    """The jobs of a seed sweep share one config checked at its default seed (0): a job whose
    seed is the held-out trial's passed the command's check, was launched, and failed with a
    traceback (exit 1, its folder written). Each seed is checked with the config now."""
    from typer.testing import CliRunner

    from soarbench.cli import app

    runs = tmp_path / "r"
    res = CliRunner().invoke(app, ["train", *args, f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 2, res.output
    (line,) = res.output.strip().splitlines()
    assert line == (f"error: agent.sb3.eval_trial_seed={held_out} is out of range: must be an "
                    f"integer >= 0 other than seed={seed} (held-out starts)"), line
    assert not runs.exists()


@needs_rl  # the command's check builds the deep-RL config
@pytest.mark.parametrize("args", [["agent=ppo", "seed=1", "agent.sb3.eval_trial_seed=0"],
                                  ["agent=dqn", "seed=3..4", "agent.sb3.eval_trial_seed=0"]])
def test_a_held_out_trial_seed_of_0_is_taken_beside_other_seeds(tmp_path, args):
    """Held-out trial 0 beside training seeds other than 0 is a config validate accepts; the
    command refused it, checking the seeds' shared config at seed 0."""
    from typer.testing import CliRunner

    from soarbench.cli import app

    res = CliRunner().invoke(app, ["train", *args, f"runs_dir={tmp_path / 'r'}", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "new" in res.output


@needs_rl
def test_hyperparams_must_be_keywords_of_the_algorithm_that_a_run_may_set():
    with pytest.raises(ConfigError, match=r"^agent\.sb3\.hyperparams\.n_stpes is not a keyword "
                                          r"argument of stable-baselines3's PPO.*n_steps"):
        build.check(compose_cfg("agent=ppo", "+agent.sb3.hyperparams.n_stpes=512"))
    with pytest.raises(ConfigError, match=r"hyperparams\.seed .* DQN.*the runner sets.*seed"):
        build.check(compose_cfg("agent=dqn", "+agent.sb3.hyperparams.seed=3"))
    ok = build.check(compose_cfg("agent=ppo", "+agent.sb3.hyperparams.n_steps=512"))
    assert ok.agent.sb3 is not None and ok.agent.sb3.hyperparams["n_steps"] == 512
    # a keyword SB3 takes that would write outside the run folder (and, a path in the config,
    # give the same values another run id): the check let it through, the run wrote there
    for kind in ("ppo", "dqn"):
        with pytest.raises(ConfigError, match=r"^agent\.sb3\.hyperparams\.tensorboard_log is "
                                              r"not taken: .*outside the run folder"):
            build.check(compose_cfg(f"agent={kind}", "+agent.sb3.hyperparams.tensorboard_log=tb"))
        # and the list of what is allowed does not offer it
        with pytest.raises(ConfigError, match="allowed: ") as err:
            build.check(compose_cfg(f"agent={kind}", "+agent.sb3.hyperparams.foo=1"))
        allowed = str(err.value).split("allowed: ")[1].split(" (the runner")[0].split(", ")
        assert "learning_rate" in allowed and "tensorboard_log" not in allowed, allowed


@needs_rl
@pytest.mark.parametrize("kind, override, why", [
    ("ppo", "+agent.sb3.hyperparams.n_steps=-4", r"n_steps \* n_envs. must be greater than 1"),
    ("ppo", "+agent.sb3.hyperparams.batch_size=1", r"batch_size. must be greater than 1"),
    ("dqn", "+agent.sb3.hyperparams.learning_rate=abc", r"learning rate schedule")])
def test_a_hyperparameter_value_sb3_refuses_is_one_line_before_any_run(kind, override, why):
    """A value the algorithm's constructor refuses fails the config check, not the run (which
    wrote a FAILED record with a traceback), and the check leaves the generators as they were."""
    import random

    import torch

    torch_before, np_before, py_before = (torch.get_rng_state().clone(), np.random.get_state(),
                                          random.getstate())
    with pytest.raises(ConfigError, match=rf"^agent\.sb3\.hyperparams \(.*\) are refused by "
                                          rf"stable-baselines3's {kind.upper()}: .*{why}"):
        build.check(compose_cfg(f"agent={kind}", override))
    build.check(compose_cfg(*tiny(kind)))  # accepted values: a model is built and thrown away
    assert torch.equal(torch.get_rng_state(), torch_before)
    assert np.array_equal(np.random.get_state()[1], np_before[1])
    assert random.getstate() == py_before


@needs_rl
@pytest.mark.parametrize("kind, override, why", [
    ("dqn", "+agent.sb3.hyperparams.train_freq=0", r"Should at least collect one step"),
    ("ppo", "+agent.sb3.hyperparams.gamma=abc", r"multiply"),  # VecNormalize's returns
    # taken by the constructor and the first step, refused by the first update: the run FAILED
    # a rollout (PPO) or learning_starts (DQN) into training
    ("ppo", "+agent.sb3.hyperparams.n_epochs=2.5", r"'float' object cannot be interpreted"),
    ("ppo", "+agent.sb3.hyperparams.ent_coef=abc", r"only integer tensors"),
    ("dqn", "+agent.sb3.hyperparams.max_grad_norm=abc", r"could not convert string"),
])
def test_a_hyperparameter_value_sb3_refuses_as_learning_starts_is_one_line(tmp_path, kind,
                                                                          override, why):
    """SB3's constructor takes these; its first step or its first update does not. They passed
    the check and the run FAILED (exit 1, a traceback in its record, the run folder written);
    the check's throwaway model now runs SB3's loop through its first update, on the env
    wrapped as the run wraps it, and the command stops in one line, exit 2, nothing written."""
    from typer.testing import CliRunner

    from soarbench.cli import app

    with pytest.raises(ConfigError, match=rf"^agent\.sb3\.hyperparams \(.*\) are refused by "
                                          rf"stable-baselines3's {kind.upper()} in its first "
                                          rf"rollout or update: .*({why})"):
        build.check(compose_cfg(f"agent={kind}", override))
    runs = tmp_path / "r"
    res = CliRunner().invoke(app, ["train", f"agent={kind}", override, "experiment=quick",
                                   "agent.sb3.total_steps=200", "agent.sb3.eval_starts=2",
                                   "agent.sb3.final_eval_starts=2", "hydra/launcher=basic",
                                   f"runs_dir={runs}"])
    assert res.exit_code == 2, res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert not runs.exists()


def test_runs_shows_a_deep_rl_runs_steps_so_a_killed_one_never_reads_whole():
    """A deep-RL record counts its episodes done as the total: the runs table showed a run
    killed at step 512 of 3000 as "15/15"; it shows the steps of the budget."""
    from soarbench.cli.console import episodes_text as _episodes_text

    killed = {"episodes_done": 15, "episodes_total": 15, "steps_done": 512, "steps_total": 3000}
    assert _episodes_text(killed) == "15 (512/3000 steps)"
    assert _episodes_text({"episodes_done": 3, "episodes_total": 50}) == "3/50"  # a GP run
    assert _episodes_text({}) == "?/?"


@needs_rl
def test_a_deep_rl_sweep_with_an_sb3_override_runs_the_runs_of_one_agent_per_command(tmp_path):
    """Every job of `agent=ppo,dqn agent.sb3.total_steps=300` composes, but Hydra composes the
    sweep's base config with the default agent (no sb3 node) first: it stopped at launch
    ("Ambiguous value", exit 1, no run). The sweep now runs, and its runs are those of one agent
    per command (which Hydra's base never stopped): the same run ids, each COMPLETED with the
    overrides in its config."""
    from typer.testing import CliRunner

    from soarbench.cli import app

    runs = tmp_path / "r"
    tiny = ["agent.sb3.total_steps=300", "agent.sb3.eval_every=300", "agent.sb3.eval_starts=2",
            "agent.sb3.final_eval_starts=2", "+agent.sb3.hyperparams.batch_size=32",
            f"runs_dir={runs}"]
    # the basic launcher (in this process): Hydra composes the base config before any launcher
    res = CliRunner().invoke(app, ["train", "agent=ppo,dqn", "hydra/launcher=basic", *tiny])
    assert res.exit_code == 0, res.output
    done = st.load_runs(str(runs)).set_index("run_id")
    assert sorted(done["agent"]) == ["dqn", "ppo"] and set(done["status"]) == {st.COMPLETED}
    for kind in ("ppo", "dqn"):
        alone = CliRunner().invoke(app, ["train", f"agent={kind}", *tiny, "--dry-run"])
        assert alone.exit_code == 0 and "completed (skip)" in alone.output, alone.output
        rid = done.index[done["agent"] == kind][0]
        assert rid in alone.output
        sb3 = st.read_json(runs / done.loc[rid, "path"] / st.RECORD)["config"]["agent"]["sb3"]
        assert sb3["total_steps"] == 300 and sb3["hyperparams"] == {"batch_size": 32}


@needs_rl
@pytest.mark.parametrize("value, handed", [
    ("null", None),  # choice(null) does not parse: the launch stopped with Hydra's error
    ("'1'", None),  # choice('1') gives its jobs 1, an int: other run ids than the plan's
    ("'true'", None),  # True, a bool
    ("'a b'", "choice('a b')"),  # a string either way: handed over
])
def test_a_one_value_sweep_is_handed_to_hydra_only_where_its_jobs_get_the_planned_value(
        tmp_path, monkeypatch, value, handed):
    """The fixed overrides that fail on Hydra's base config go to the launch as key=choice(v);
    where that changes the value the jobs get (or does not parse), the command is refused in one
    line, as before the one-value sweeps, instead of launching other runs than those planned."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from soarbench.cli import UsageError, expand_jobs

    # tensorboard_log is the one keyword of both algorithms that takes a string; a run may not
    # set it (its own test), but how a one-value sweep carries a string is what is tested here
    monkeypatch.setattr(build, "SB3_REFUSED_KWARGS", {})
    ov = f"+agent.sb3.hyperparams.tensorboard_log={value}"
    args = ["agent=ppo,dqn", "agent.sb3.total_steps=300", ov, f"runs_dir={tmp_path}"]
    if handed is None:
        with pytest.raises(UsageError, match=r"tensorboard_log=.*one value of the sweep per"):
            expand_jobs(args)
        return
    jobs, hydra_ov, launch = expand_jobs(args)
    assert f"+agent.sb3.hyperparams.tensorboard_log={handed}" in launch
    parser = OverridesParser.create()
    batches = BasicSweeper.split_arguments(parser.parse_overrides(launch), None)[0]
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        launched = [build.check(compose("config", overrides=[*hydra_ov, *b])) for b in batches]
    assert [c.agent.name for c in launched] == ["ppo", "dqn"]
    assert [st.config_hash(c) for c in launched] == [j.config_hash for j in jobs]
    assert {c.agent.sb3.hyperparams["tensorboard_log"] for c in launched} == {"a b"}


def test_a_deep_rl_run_reads_neither_the_episode_count_nor_blas_threads():
    """A deep-RL run trains for agent.sb3.total_steps (no episode count) and its products are
    torch's on one thread: experiment.episodes=7 and blas_threads=2 gave the same logs in every
    column as the defaults under another run id; they are refused as unread, as agent.alpha is
    for agent=random. A GP learner still reads both."""
    from soarbench.config import unread_override, validate

    for kind in ("ppo", "dqn"):
        c = validate(compose_cfg(f"agent={kind}"))
        for override in ("experiment.episodes=7", "blas_threads=2"):
            line = unread_override(c, override)
            assert line and f"no agent of this command reads {override.split('=')[0]} (" in line
        assert "agent.sb3.total_steps" in unread_override(c, "experiment.episodes=7")
        assert unread_override(c, "experiment.max_steps=30") is None  # the env's step cap
    gp = validate(compose_cfg("agent=egp_full"))
    assert unread_override(gp, "experiment.episodes=7") is None
    assert unread_override(gp, "blas_threads=2") is None


@needs_rl  # the command's check builds the deep-RL config
@pytest.mark.parametrize("args, key", [
    (["agent=ppo", "experiment.episodes=7"], "experiment.episodes"),
    (["agent=dqn", "blas_threads=2"], "blas_threads"),
    (["agent=ppo,dqn", "experiment.episodes=7", "seed=0..1"], "experiment.episodes"),
])
def test_an_override_no_deep_rl_run_reads_stops_the_command(tmp_path, args, key):
    from typer.testing import CliRunner

    from soarbench.cli import app

    runs = tmp_path / "r"
    res = CliRunner().invoke(app, ["train", *args, f"runs_dir={runs}", "--dry-run"])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and f"no agent of this command reads {key} (" in lines[0], res.output
    assert not runs.exists()


def test_gp_agents_do_not_hash_the_sb3_node_and_ppo_dqn_differ():
    gp = hashed_dict(compose_cfg("agent=egp_full"))
    assert "sb3" not in gp["agent"]
    ids = {st.config_hash(compose_cfg(f"agent={k}")) for k in ("ppo", "dqn", "egp_full")}
    assert len(ids) == 3


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    if MISSING:
        pytest.skip(MISSING)
    run_dir = tmp_path_factory.mktemp("ppo") / "run"
    assert rn.run(compose_cfg(*tiny("ppo", seed=3)), run_dir) == st.COMPLETED
    return run_dir


def _garble_evals(run: Path) -> None:
    """evals.parquet rewritten as valid Parquet, the same rows, one value changed: only the
    recorded SHA-256 can tell."""
    df = pd.read_parquet(run / st.EVALS_FILE)
    df.loc[df.index[-1], "total_reward"] += 1.0
    st.write_parquet(pa.Table.from_pandas(df, preserve_index=False, schema=st.EVAL_SCHEMA),
                     run / st.EVALS_FILE)
    assert len(pd.read_parquet(run / st.EVALS_FILE)) == len(df)


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_the_evaluation_table_is_trusted_only_as_its_sha256_records(ppo_run, tmp_path):
    """As the step and episode logs: run.json of a COMPLETED run and progress.json of a
    checkpoint keep evals.parquet's SHA-256; a garbled, missing or replaced table is found and
    train refuses the run; a record from before the key is checked without it."""
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    rec = st.read_json(run / st.RECORD)
    progress = st.read_json(run / st.CHECKPOINT / "progress.json")
    sha = hashlib.sha256((run / st.EVALS_FILE).read_bytes()).hexdigest()
    assert rec["evals_sha256"] == progress["evals_sha256"] == sha
    assert not st.check_run(run).broken
    _garble_evals(run)
    found = st.check_run(run)
    assert any("evals.parquet: garbled or replaced" in p and "run.json" in p
               for p in found.problems), found.problems
    with pytest.raises(st.RunDamaged, match="SHA-256"):
        rn.run(compose_cfg(*tiny("ppo", seed=3)), run)
    # the same table in a run killed after its last checkpoint (RUNNING, its process gone)
    st.atomic_write_checked_json(run / st.RECORD, {**rec, "status": st.RUNNING, "pid": 2**22 + 7,
                                                   "heartbeat_unix": 0.0})
    found = st.check_run(run)
    assert any("evals.parquet: garbled or replaced" in p and "progress.json" in p
               for p in found.problems), found.problems
    (run / st.EVALS_FILE).unlink()
    found = st.check_run(run)
    assert any("evals.parquet: missing" in p for p in found.problems), found.problems
    # a run finished before evals_sha256 existed: checked without it (schema evolution)
    shutil.copy(ppo_run / st.EVALS_FILE, run / st.EVALS_FILE)
    _garble_evals(run)
    old = {k: v for k, v in rec.items() if k not in ("evals_sha256", "record_sha256")}
    st.atomic_write_checked_json(run / st.RECORD, old)
    assert not st.check_run(run).broken


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_logs_have_the_documented_schemas(ppo_run):
    assert pq.read_schema(ppo_run / st.STEPS_FILE).equals(st.STEP_SCHEMA, check_metadata=False)
    assert pq.read_schema(ppo_run / st.EPISODES_FILE).equals(st.EPISODE_SCHEMA,
                                                             check_metadata=False)
    assert pq.read_schema(ppo_run / st.EVALS_FILE).equals(st.EVAL_SCHEMA, check_metadata=False)
    rec = st.read_json(ppo_run / st.RECORD)
    eps = pd.read_parquet(ppo_run / st.EPISODES_FILE)
    assert rec["status"] == st.COMPLETED and rec["steps_total"] == 400
    assert rec["episodes_done"] == rec["episodes_total"] == len(eps)


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_training_episodes_are_the_envs_episodes_of_the_trial(ppo_run):
    eps = pd.read_parquet(ppo_run / st.EPISODES_FILE)
    steps = pd.read_parquet(ppo_run / st.STEPS_FILE)
    env = build.make_env(build.check(compose_cfg("agent=ppo", "seed=3")))
    assert list(eps.episode) == list(range(1, len(eps) + 1))
    for row in eps.itertuples():  # the env's start of (seed 3, episode k), drawn independently
        start = env.unwrapped.start_state(3, row.episode)
        assert (row.start_x_m, row.start_y_m, row.start_alt_m) == tuple(start[:3])
    # every transition is logged once, in order; n_obs counts the training steps
    assert list(steps.n_obs) == list(range(1, len(steps) + 1))
    assert list(steps.groupby("episode").size()) == list(eps.steps)
    last = steps.groupby("episode").tail(1)
    assert list(last.termination) == list(eps.termination)
    assert set(eps.termination) <= {"success", "crash", "lateral", "timeout"}
    assert steps.q_value.isna().all() and (steps.greedy_action == -1).all()
    # PPO finishes its rollout under way: 64-step rollouts reach 448 >= 400; the episode under
    # way at the end is not logged
    assert len(steps) <= 448


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_evaluations_fly_the_held_out_starts_at_the_schedule(ppo_run):
    ev = pd.read_parquet(ppo_run / st.EVALS_FILE)
    periodic = ev[~ev.final]
    assert sorted(set(periodic.steps)) == [0, 150, 300]
    assert (periodic.groupby("steps").size() == 4).all()
    final = ev[ev.final]
    assert set(final.steps) == {448} and list(final.eval_episode) == list(range(1, 7))
    env = build.make_env(build.check(compose_cfg("agent=ppo")))
    train_starts = {tuple(env.unwrapped.start_state(3, k)[:3]) for k in range(1, 200)}
    for row in final.itertuples():
        start = tuple(env.unwrapped.start_state(1_000_000, row.eval_episode)[:3])
        assert (row.start_x_m, row.start_y_m, row.start_alt_m) == start
        assert start not in train_starts


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_the_final_evaluation_is_the_checkpointed_policy_flown_by_hand(ppo_run):
    """Load the final model from the checkpoint and fly held-out start 2 in a loop of our own."""
    import io

    from stable_baselines3 import PPO

    arrays, meta, progress = st.RunStore(ppo_run).load_checkpoint()
    model = PPO.load(io.BytesIO(arrays["model_zip"].tobytes()), device="cpu")
    mean, var = arrays["norm_obs_rms_mean"], arrays["norm_obs_rms_var"]
    env = build.make_env(build.check(compose_cfg("agent=ppo")))
    obs, info = env.reset(seed=1_000_000, options={"episode": 2})
    e0, n = info["energy_jpkg"], 0
    while True:  # VecNormalize's defaults: (obs - mean) / sqrt(var + 1e-8), clipped to +-10
        o = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(np.float32)
        action, _ = model.predict(o[None, :], deterministic=True)
        obs, _, term, trunc, info = env.step(int(action[0]))
        n += 1
        if term or trunc:
            break
    row = pd.read_parquet(ppo_run / st.EVALS_FILE).query("final and eval_episode == 2").iloc[0]
    assert (row.eval_steps, row.termination) == (n, info["termination"])
    assert row.energy_gain_jpkg == pytest.approx(info["energy_jpkg"] - e0, abs=1e-9)
    assert progress["steps_done"] == 448


_KILLABLE = """
import sys, time
from pathlib import Path
from soarbench import store as st
marker, calls = Path(sys.argv[1]), []
real = st.RunStore.save_checkpoint
def save_checkpoint(self, *args, **kwargs):
    calls.append(1)
    if len(calls) == 2:  # the second checkpoint: its logs are written, the checkpoint is not
        marker.touch()
        time.sleep(300)
    return real(self, *args, **kwargs)
st.RunStore.save_checkpoint = save_checkpoint
from soarbench.cli import app
app(sys.argv[2:])
"""


@needs_rl
@pytest.mark.slow  # two trainings and a killed one, about 10 s each
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path, kind):
    """The uninterrupted run is made in this process, the killed one in a child: equal logs show
    both the resume and that one config and seed give one computation."""
    ref = tmp_path / "ref"
    assert rn.run(compose_cfg(*tiny(kind)), ref) == st.COMPLETED
    eps = pd.read_parquet(ref / st.EPISODES_FILE)  # the replay fill, as the README says it
    assert list(eps.bv_size) == (list(eps.n_obs - 2) if kind == "dqn" else [0] * len(eps))
    killed = tmp_path / "killed"
    marker = tmp_path / "hung"
    # killed in its second checkpoint, after the logs up to it were written: PPO's checkpoints
    # fall on rollout boundaries (steps 192, 384), DQN's every 4 steps (152, 304)
    proc = subprocess.Popen([sys.executable, "-c", _KILLABLE, str(marker), "train",
                             *tiny(kind), "hydra/launcher=basic", f"runs_dir={killed}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 180
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert marker.exists(), "the child never reached its second checkpoint"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    (run_dir,) = [Path(p) for p in st.load_runs(killed).path]
    progress = st.read_json(run_dir / "checkpoint" / "progress.json")
    assert progress["steps_done"] == {"ppo": 192, "dqn": 152}[kind]
    rec = st.read_json(run_dir / st.RECORD)
    assert rec["status"] == st.RUNNING and rec["steps_done"] == progress["steps_done"]
    logged = pd.read_parquet(run_dir / st.EPISODES_FILE)
    assert logged.episode.max() > progress["episodes_done"] + 1  # logs past the checkpoint
    state = st.check_run(run_dir)
    assert not state.broken, state.reason()  # the checked loader takes them as resumable
    assert state.episodes_done == progress["episodes_done"]
    assert rn.run(compose_cfg(*tiny(kind), f"runs_dir={killed}"), run_dir) == st.COMPLETED
    assert st.read_json(run_dir / st.RECORD)["attempts"] == 2
    assert_same_logs(ref, run_dir)
    for d in (ref, run_dir):
        state = st.check_run(d, deep=True)
        assert not state.broken, state.reason()
    from soarbench.compare import compare_run_dirs

    assert compare_run_dirs(ref, killed)["equal"].tolist() == [True]
    ev = pd.read_parquet(ref / st.EVALS_FILE)  # one evaluation's ending changed: compare says so
    ev.loc[3, "termination"] = "timeout" if ev.loc[3, "termination"] != "timeout" else "crash"
    st.write_parquet(pa.Table.from_pandas(ev, preserve_index=False, schema=st.EVAL_SCHEMA),
                     ref / st.EVALS_FILE)
    rec = st.read_json(ref / st.RECORD)  # as if the run had computed it: its checksum recorded
    rec["evals_sha256"] = hashlib.sha256((ref / st.EVALS_FILE).read_bytes()).hexdigest()
    st.atomic_write_checked_json(ref / st.RECORD, rec)
    (row,) = compare_run_dirs(ref, killed).itertuples()
    assert not row.equal and row.first_difference.startswith("evals: termination at row 3")


@needs_rl
@pytest.mark.slow  # a short PPO training, stopped before its second checkpoint
def test_an_evaluation_table_ahead_of_its_checkpoint_is_held_to_the_rows_it_marked_done(
        tmp_path, monkeypatch):
    """A kill after the logs, before the checkpoint, leaves evaluations past the checkpoint (the
    usual deep-RL kill). Those the checkpoint covers are kept by the resume; a value changed in
    one of them went unseen (verify found nothing, the resume kept it, the run COMPLETED with
    it). They are held to the rows' SHA-256 the checkpoint records, as the episode table's."""
    run = tmp_path / "run"
    calls: list[int] = []
    real_save = st.RunStore.save_checkpoint

    def stop_before_second(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # its logs are written, the checkpoint is not
        return real_save(self, *args, **kwargs)

    monkeypatch.setattr(st.RunStore, "save_checkpoint", stop_before_second)
    with pytest.raises(KeyboardInterrupt):
        rn.run(compose_cfg(*tiny("ppo", seed=3)), run)
    monkeypatch.undo()
    done = st.read_json(run / "checkpoint" / "progress.json")["steps_done"]
    ev = pd.read_parquet(run / st.EVALS_FILE)
    assert done == 192 and ev.steps.max() > done  # ahead of its checkpoint
    assert not st.check_run(run).broken  # as the kill left it: resumable
    ev.loc[0, "total_reward"] += 1.0  # the evaluation at step 0, which the checkpoint covers
    st.write_parquet(pa.Table.from_pandas(ev, preserve_index=False, schema=st.EVAL_SCHEMA),
                     run / st.EVALS_FILE)
    found = st.check_run(run)
    assert any("evals.parquet: garbled or replaced" in p and "first 8 rows" in p
               for p in found.problems), found.problems
    with pytest.raises(st.RunDamaged, match="evals.parquet"):
        rn.run(compose_cfg(*tiny("ppo", seed=3)), run)


@needs_rl
@pytest.mark.slow  # a short PPO training, stopped at its second checkpoint and resumed
@pytest.mark.parametrize("where", ["after the commit", "between the swap's renames"])
def test_a_run_stopped_before_its_record_counts_the_checkpoint_resumes_from_it(
        ppo_run, tmp_path, monkeypatch, where):
    """The record counts a checkpoint only after its commit (PPO's second, at step 384, holds
    episodes the first, at 192, does not). A SIGTERM or SIGKILL in between (or between the
    swap's two renames, checkpoint/ gone, the whole new one in .checkpoint.tmp) left a record
    several episodes behind the checkpoint, which the checked loader took for damage: BROKEN,
    train refused it (exit 2) and only --force-run, recomputing it all, got it going. It resumes
    from the checkpoint and equals the uninterrupted run."""
    import os as _os

    from soarbench.store import rundir
    from soarbench.store.check import checkpoint_dir

    run = tmp_path / "run"
    calls: list[int] = []
    if where == "after the commit":
        real_save = st.RunStore.save_checkpoint

        def save_then_stop(self, *args, **kwargs):
            real_save(self, *args, **kwargs)
            calls.append(1)
            if len(calls) == 2:
                raise KeyboardInterrupt  # as SIGTERM's Interrupted, before the record is written

        monkeypatch.setattr(st.RunStore, "save_checkpoint", save_then_stop)
    else:
        real_rename = _os.rename

        def rename_then_stop(src, dst, *args, **kwargs):
            real_rename(src, dst, *args, **kwargs)
            if Path(src).name == st.CHECKPOINT and Path(dst).name == ".checkpoint.old":
                calls.append(1)
                if len(calls) == 1:  # the first checkpoint had none to move aside
                    raise KeyboardInterrupt

        monkeypatch.setattr(rundir.os, "rename", rename_then_stop)
    with pytest.raises(KeyboardInterrupt):
        rn.run(compose_cfg(*tiny("ppo", seed=3)), run)
    monkeypatch.undo()
    rec = st.read_json(run / st.RECORD)
    progress = st.read_json(checkpoint_dir(run) / "progress.json")
    assert rec["status"] == st.INTERRUPTED and progress["steps_done"] == 384
    assert rec["episodes_done"] < progress["episodes_done"] - 1  # the record one checkpoint behind
    state = st.check_run(run)
    assert not state.broken, state.reason()
    assert state.episodes_done == progress["episodes_done"]
    # the plan train prints: where the run resumes (it said "resume after episode k")
    assert str(st.plan_run(state, False)) == (
        f"resume at step 384 ({progress['episodes_done']} episode(s) done)")
    assert rn.run(compose_cfg(*tiny("ppo", seed=3)), run) == st.COMPLETED
    assert_same_logs(ppo_run, run)
    assert not st.check_run(run, deep=True).broken


@needs_rl
@pytest.mark.slow  # two short PPO trainings and a stopped one (about 5 s)
def test_a_checkpoint_before_the_first_episodes_end_is_resumed_not_restarted(tmp_path,
                                                                             monkeypatch):
    """PPO rollouts of 8 steps put the first checkpoint at step 8, inside episode 1. The plan
    counted episodes alone: "restart", and the run began again at step 0 (the same logs, all
    recomputed). It resumes at the checkpoint's step, says so, and equals an uninterrupted run;
    its record keeps the first attempt's wall time and code (the steps it made are kept)."""
    from soarbench import sb3_runner
    from soarbench.store import rundir

    cfg = ["agent=ppo", "+agent.sb3.hyperparams.n_steps=8", "+agent.sb3.hyperparams.batch_size=8",
           *BUDGET, "agent.sb3.checkpoint_every=1", "seed=0"]
    run, ref = tmp_path / "run", tmp_path / "ref"
    real_checkpoint = sb3_runner._Loop.checkpoint

    def checkpoint_then_stop(self):
        real_checkpoint(self)  # the checkpoint, then the record counting it
        raise KeyboardInterrupt  # as SIGTERM's Interrupted, after the first checkpoint

    monkeypatch.setattr(sb3_runner._Loop, "checkpoint", checkpoint_then_stop)
    monkeypatch.setattr(rundir, "git_commit", lambda: ("a" * 40, False))
    with pytest.raises(KeyboardInterrupt):
        rn.run(compose_cfg(*cfg), run)
    monkeypatch.undo()
    first_wall_s = st.read_json(run / st.RECORD)["wall_s"]
    assert first_wall_s > 0
    state = st.check_run(run)
    assert not state.broken and state.episodes_done == 0
    assert str(st.plan_run(state, False)) == "resume at step 8 (0 episode(s) done)"
    # a copy whose checkpoint lost its step (an edit with its checksum redone) is damaged: it
    # cannot say where to resume (it was planned by episodes, and its resume FAILED)
    import shutil

    from soarbench.store.check import checkpoint_dir

    edited = tmp_path / "edited"
    shutil.copytree(run, edited)
    f = checkpoint_dir(edited) / "progress.json"
    st.atomic_write_checked_json(f, {k: v for k, v in st.read_json(f).items()
                                     if k != "steps_done"})
    problems = st.check_run(edited).problems
    assert any(p.endswith("no steps_done (a deep-RL checkpoint records the step it resumes at)")
               for p in problems), problems
    loaded: list[int] = []
    real_load = st.RunStore.load_checkpoint

    def load(self, *args, **kwargs):
        out = real_load(self, *args, **kwargs)
        loaded.append(int(out[2]["steps_done"]))
        return out

    real_start = st.RunStore.start
    started: list[dict] = []

    def start(self, *args, **kwargs):
        started.append(dict(real_start(self, *args, **kwargs)))
        return started[-1]

    monkeypatch.setattr(st.RunStore, "load_checkpoint", load)
    monkeypatch.setattr(st.RunStore, "start", start)
    monkeypatch.setattr(rundir, "git_commit", lambda: ("b" * 40, False))
    assert rn.run(compose_cfg(*cfg), run) == st.COMPLETED
    assert loaded == [8]  # resumed from the checkpoint, not from step 0
    monkeypatch.undo()
    assert started[0]["wall_s"] == first_wall_s  # the resume starts from the first attempt's
    history = st.read_json(run / st.RECORD)["code_history"]
    assert [h["git_commit"][0] for h in history] == ["a", "b"]  # both attempts' code
    assert rn.run(compose_cfg(*cfg), ref) == st.COMPLETED
    assert_same_logs(ref, run)


@needs_rl
@pytest.mark.slow  # imports torch and builds both models (about 3 s)
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_an_evaluation_draws_from_no_generator(kind):
    """So evaluating every eval_every steps leaves the training run as it would be without."""
    import random

    import torch
    from stable_baselines3 import DQN, PPO

    from soarbench.sb3_runner import evaluate

    cfg = build.check(compose_cfg(f"agent={kind}"))
    model = {"ppo": PPO, "dqn": DQN}[kind]("MlpPolicy", build.make_env(cfg), seed=0,
                                            device="cpu")
    torch_before, np_before = torch.get_rng_state().clone(), np.random.get_state()
    py_before, space_before = random.getstate(), model.action_space.np_random.bit_generator.state
    rows = evaluate(model, None, [build.make_env(cfg) for _ in range(3)], 1_000_000)
    assert [r["eval_episode"] for r in rows] == [1, 2, 3]
    assert torch.equal(torch.get_rng_state(), torch_before)
    np_after = np.random.get_state()
    assert np_after[0] == np_before[0] and np.array_equal(np_after[1], np_before[1])
    assert np_after[2:] == np_before[2:]
    assert random.getstate() == py_before
    assert model.action_space.np_random.bit_generator.state == space_before


@needs_rl
@pytest.mark.parametrize("kind", ["ppo", "dqn"])
def test_a_deep_rl_run_and_its_check_write_nothing_outside_the_run_folder(tmp_path, monkeypatch,
                                                                          kind):
    """SB3 configures its own logger at each learn() and, at verbose=0, makes an empty
    SB3-<date> folder in the system's temporary directory: every run attempt left one, and the
    hyperparameter check's first step one per check. Both use a logger without a folder."""
    import tempfile

    tmp = tmp_path / "systmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    cfg = compose_cfg(*TINY[kind], "experiment=quick", "agent.sb3.total_steps=100",
                      "agent.sb3.eval_starts=2", "agent.sb3.final_eval_starts=2")
    build.check(cfg)  # its hyperparameters make the check take a training step
    assert rn.run(cfg, tmp_path / "run") == st.COMPLETED
    # (torch makes its own compiler cache there once, at an import: not a run's)
    assert [p.name for p in tmp.iterdir() if p.name.startswith("SB3-")] == []


@needs_rl
def test_a_deep_rl_run_whose_lock_was_taken_over_writes_nothing_more(tmp_path, monkeypatch):
    """As for the GP agents (tests/test_runner.py): the lock changes hands right after the first
    episode rows are written, before that write's evaluations (evals.parquet); the run stops, and
    not one file changes after that."""
    import json
    import socket

    run_dir = tmp_path / "run"
    seen: dict[str, dict[str, bytes]] = {}
    real_append = st.RunStore.append_episodes

    def append_then_take_over(self, rows):
        real_append(self, rows)
        if "files" not in seen:
            holder = {"host": socket.gethostname(), "pid": os.getppid(), "token": "other",
                      "scheduler_job_id": None, "heartbeat_unix": time.time()}
            (self.path / st.LOCK_FILE).write_text(json.dumps(holder))
            seen["files"] = {str(p.relative_to(run_dir)): p.read_bytes() for p in
                             run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}

    monkeypatch.setattr(st.RunStore, "append_episodes", append_then_take_over)
    assert rn.run(compose_cfg(*tiny("ppo", seed=4)), run_dir) == st.RUNNING
    now = {str(p.relative_to(run_dir)): p.read_bytes()
           for p in run_dir.rglob("*") if p.is_file() and p.name != st.LOCK_FILE}
    assert now == seen["files"] and st.read_json(run_dir / st.LOCK_FILE)["token"] == "other"


@needs_rl
@pytest.mark.slow  # the ppo_run fixture: a short PPO training
def test_load_evals_reads_the_evaluation_tables_with_the_run_columns(ppo_run):
    ev = pd.read_parquet(ppo_run / st.EVALS_FILE)
    got = st.load_evals(ppo_run.parent, final=True)
    assert len(got) == int(ev.final.sum()) == 6  # final_eval_starts of tiny()
    assert set(got.agent) == {"ppo"} and set(got.seed) == {3} and set(got.status) == {"COMPLETED"}
    assert st.load_evals(ppo_run.parent, agent="dqn").empty


@needs_rl  # build.check of agent=dqn asks for the extra
def test_the_replay_fill_logged_by_an_episode_survives_a_resume():
    """An episode that ends on the first step after a resume logs the loop's last reading of
    the replay fill (DQN); the env wrapper's checkpoint keeps it (it was 0 after a resume)."""
    from soarbench.sb3_runner import LoggedEnv

    cfg = build.check(compose_cfg(*tiny("dqn")))
    a = LoggedEnv(build.make_env(cfg), "r", 0, cfg.experiment.max_steps)
    a.reset()
    a.step(4)
    a.bv_size = 999
    arrays, meta = a.state_dict()
    b = LoggedEnv(build.make_env(cfg), "r", 0, cfg.experiment.max_steps)
    b.load_state_dict(arrays, meta)
    assert b.bv_size == 999
    del meta["bv_size"]  # a checkpoint from before the key: left for train to read off the buffer
    b.load_state_dict(arrays, meta)
    assert b.bv_size is None


@needs_rl
@pytest.mark.slow  # a short PPO training, killed at its end and resumed
def test_a_run_killed_after_its_final_checkpoint_resumes_without_redoing_it(ppo_run, tmp_path,
                                                                            monkeypatch):
    """Killed between its final checkpoint and the compaction: the resume keeps the final
    evaluation the checkpoint committed (it used to drop and redo it, and a second kill in that
    window left an evaluation table its checkpoint did not record: a run train refused)."""
    run = tmp_path / "run"
    real_compact = st.RunStore.compact

    def killed_compact(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(st.RunStore, "compact", killed_compact)
    with pytest.raises(KeyboardInterrupt):
        rn.run(compose_cfg(*tiny("ppo", seed=3)), run)
    monkeypatch.setattr(st.RunStore, "compact", real_compact)
    evals_before = (run / st.EVALS_FILE).read_bytes()
    assert not st.check_run(run).broken
    evaluated = []
    real_evaluate = sb3_runner._Loop.evaluate
    monkeypatch.setattr(sb3_runner._Loop, "evaluate",
                        lambda self, steps, final: (evaluated.append(steps),
                                                    real_evaluate(self, steps, final)))
    assert rn.run(compose_cfg(*tiny("ppo", seed=3)), run) == st.COMPLETED
    assert evaluated == [] and (run / st.EVALS_FILE).read_bytes() == evals_before
    assert not st.check_run(run, deep=True).broken
    assert_same_logs(ppo_run, run)


@needs_rl
def test_a_budget_that_ends_inside_the_first_episode_is_a_whole_run_of_no_episodes(tmp_path):
    """total_steps=1 (a valid budget) ends inside episode 1: the run is COMPLETED with 0
    episodes and an empty episode table, and the checked loader passes it (the table was never
    written, so the COMPLETED run read as damaged, and --force-run made it again)."""
    cfg = compose_cfg("agent=dqn", "agent.sb3.total_steps=1", "agent.sb3.eval_starts=2",
                      "agent.sb3.final_eval_starts=2", "seed=0")
    assert rn.run(cfg, tmp_path / "run") == st.COMPLETED
    state = st.check_run(tmp_path / "run", deep=True)
    assert state.problems == [] and state.record["episodes_done"] == 0, state.problems
    assert len(pd.read_parquet(tmp_path / "run" / st.EPISODES_FILE)) == 0
    assert len(pd.read_parquet(tmp_path / "run" / st.EVALS_FILE)) > 0  # its evaluations stand
    # fit-hypers on a deep-RL run: one line, exit 2 (it was a traceback from load_agent)
    from typer.testing import CliRunner

    from soarbench.cli import app

    res = CliRunner().invoke(app, ["fit-hypers", str(tmp_path / "run")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert "a deep-RL run (dqn) holds no GP training set" in lines[0]


def test_a_deep_rl_record_has_no_episode_total_from_its_start(tmp_path):
    """A deep-RL run killed before its first checkpoint showed 0/50 episodes (the experiment's
    count, which a step budget does not read): from the first write its record counts the
    episodes done as both, as the README says."""
    cfg = compose_cfg("agent=ppo", "seed=0")
    rec = st.RunStore(tmp_path).start(cfg, st.config_hash(cfg), st.group_hash(cfg), [], 0)
    assert rec["episodes_total"] == rec["episodes_done"] == 0
    assert (rec["steps_done"], rec["steps_total"]) == (0, cfg.agent.sb3.total_steps)
    from soarbench.cli.console import episodes_text

    assert episodes_text(rec) == f"0 (0/{cfg.agent.sb3.total_steps} steps)"  # never "0/0"
    gp = compose_cfg("agent=random", "seed=0")  # an episode budget keeps its total
    (tmp_path / "gp").mkdir()
    rec = st.RunStore(tmp_path / "gp").start(gp, st.config_hash(gp), st.group_hash(gp), [], 0)
    assert rec["episodes_total"] == gp.experiment.episodes
