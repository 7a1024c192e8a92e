"""config.agent_fields_read against the agents themselves: a field it calls unread changes nothing.

``soarbench train`` refuses a command-line override of a field the agent does not read (it would
give the same computation a second run id). The oracle here is the code that runs: every field
the table calls unread is changed at once, and two short episodes must log the same actions,
states and decision values as with the preset's own values.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from soarbench import build
from soarbench.config import KIND_ONLY_FIELDS, AgentConfig, agent_fields_read, reads_gp
from tests._compose import compose

# a value other than every preset's for each field the table can call unread (the fields of
# config.KIND_ONLY_FIELDS are refused by validate outside their own kinds)
OTHER_VALUES = {
    "selection": "time", "rollout": "greedy", "gp_kind": "sparse", "alpha": 0.3, "gamma": 0.5,
    "lam": 0.3, "epsilon": 0.5, "tau_steps": 7.0, "time_clock": "trial", "gamma_r": 0.3,
    "gamma_thres": 0.05, "level_gain": "sum", "sparse_budget": 5, "beta_tol": 1e-3,
    "sparse_score": "eq22", "info_scale": 0.0,
}
# the labels, the expert's constants, and the fields only their own kinds may set
NOT_CHANGED_HERE = {"name", "kind", "params", *KIND_ONLY_FIELDS}
# (preset, overrides): the presets, and combinations no preset has (w_t without a look-ahead)
CASES = [(p, ()) for p in ("egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy",
                           "random", "expert", "constant_turn_up")] + [
    ("igp_full", ("agent.rollout=none",)), ("egp_full", ("agent.rollout=none",)),
    ("sparse_egp", ("agent.selection=epsilon",))]


def test_the_cases_fly_every_kind_that_make_agent_builds():
    """A new kind's preset goes in CASES (the oracle for the fields its rule calls unread); a kind
    without one would have its rule trusted unchecked."""
    kinds = {compose(f"agent={p}", *extra).agent.kind for p, extra in CASES}
    assert kinds == set(build.AGENT_BUILDERS), (
        f"kinds of build.AGENT_BUILDERS with no preset in CASES: "
        f"{sorted(set(build.AGENT_BUILDERS) - kinds)}")


def test_every_agent_field_has_a_value_to_change_it_to():
    """A field added to AgentConfig gets a row here (and in agent_fields_read), or the test
    below would never change it and the table could call it unread unchecked."""
    names = {f.name for f in dataclasses.fields(AgentConfig)}
    rowless = sorted(names - set(OTHER_VALUES) - NOT_CHANGED_HERE)
    assert names == set(OTHER_VALUES) | NOT_CHANGED_HERE, (
        f"AgentConfig fields with no row here: {rowless}"
        " (a field some agent reads: a value in OTHER_VALUES; a field of one kind only: its entry "
        "in soarbench.config.KIND_ONLY_FIELDS); rows of no field: "
        f"{sorted(set(OTHER_VALUES) - names)}")


@pytest.mark.parametrize("name", sorted(KIND_ONLY_FIELDS))
def test_a_kind_only_field_is_read_by_its_kinds_and_refused_for_every_other(name):
    """One entry in config.KIND_ONLY_FIELDS is the whole rule of such a field: its kinds read it,
    validate refuses it (one line, naming it and its kinds) for every other kind."""
    from pathlib import Path

    from soarbench.config import AGENT_KINDS, CONF_DIR, ConfigError, validate

    cfg = compose("agent=random")
    values = [getattr(compose(f"agent={f.stem}").agent, name)
              for f in sorted((Path(CONF_DIR) / "agent").glob("*.yaml"))]
    value = next(v for v in values if v is not None)  # a preset of its kinds sets it
    for kind in AGENT_KINDS:
        a = dataclasses.replace(AgentConfig(name=kind), kind=kind)
        assert (name in agent_fields_read(a)) == (kind in KIND_ONLY_FIELDS[name]), kind
        if kind in KIND_ONLY_FIELDS[name]:
            continue
        odd = dataclasses.replace(cfg, agent=dataclasses.replace(
            cfg.agent, kind=kind, **{name: value}))
        with pytest.raises(ConfigError) as e:
            validate(odd)
        msg = str(e.value)
        assert msg.startswith(f"agent.{name}=") and "\n" not in msg, msg
        assert f"only agent.kind={'|'.join(KIND_ONLY_FIELDS[name])} takes agent.{name}" in msg


def _flight(cfg, episodes: int = 2) -> tuple[list, list]:
    """(per-step actions and states, per-step decision values) of ``episodes`` episodes."""
    env, agent = build.make_env_and_agent(build.check(cfg))
    steps, values = [], []
    for episode in range(1, episodes + 1):
        obs, info = env.reset(seed=cfg.seed, options={"episode": episode})
        action = agent.begin_episode(obs, info)
        while action is not None:
            obs, reward, term, trunc, info = env.step(action)
            steps.append((action, *info["state"]))
            rec = getattr(agent, "last_decision", None) or {}
            values.append(tuple(rec.get(k, np.nan) for k in ("q_value", "info_value", "omega")))
            action = agent.observe(reward, obs, info, term, trunc)
    return steps, values


@pytest.mark.parametrize("preset, extra", CASES)
def test_fields_the_table_calls_unread_change_nothing_the_agent_does(preset, extra):
    cfg = compose(f"agent={preset}", *extra, "seed=3", "experiment.max_steps=12")
    read = agent_fields_read(cfg.agent)
    unread = {f.name for f in dataclasses.fields(AgentConfig)} - read
    changed = {k: v for k, v in OTHER_VALUES.items() if k in unread}
    assert changed  # every preset leaves some field unread
    other = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **changed))
    if not reads_gp(cfg.agent):
        other = dataclasses.replace(other, gp=dataclasses.replace(
            other.gp, noise_var=7.0 * other.gp.noise_var, length_scales=[
                2.0 * v for v in other.gp.length_scales]))
    steps, values = _flight(cfg)
    steps_other, values_other = _flight(other)
    assert np.array_equal(np.array(steps), np.array(steps_other)), sorted(changed)
    assert np.array_equal(np.array(values, dtype=float), np.array(values_other, dtype=float),
                          equal_nan=True), sorted(changed)


@pytest.mark.parametrize("preset, field, value, extra", [
    ("egp_full", "alpha", 0.3, ()), ("egp_full", "level_gain", "sum", ()),
    ("igp_full", "tau_steps", 7.0, ()), ("epsilon_greedy", "epsilon", 0.5, ()),
    ("sparse_egp", "sparse_budget", 5, ()), ("egp_greedy", "gamma_r", 0.3, ()),
    ("igp_full", "tau_steps", 7.0, ("agent.rollout=none",)),  # omega, the logged w_t, moves
])
def test_a_field_the_table_calls_read_does_change_the_flight(preset, field, value, extra):
    """The other direction, for one field of each rule: the table is not just permissive."""
    cfg = compose(f"agent={preset}", *extra, "seed=3", "experiment.max_steps=12")
    assert field in agent_fields_read(cfg.agent)
    other = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **{field: value}))
    assert _flight(cfg, episodes=3) != _flight(other, episodes=3)


def test_every_agent_kind_has_a_rule_and_an_unknown_one_is_refused():
    """A kind added to config.AGENT_KINDS without its rule in agent_fields_read (or its builder in
    build.AGENT_BUILDERS) is refused in one line, not run as a GP learner's fields or a GP learner.
    The unknown kind is a name no agent will take (a newcomer's "circle" once failed here)."""
    from soarbench.config import AGENT_KINDS, ConfigError

    for kind in AGENT_KINDS:
        agent_fields_read(dataclasses.replace(AgentConfig(name=kind), kind=kind))
    with pytest.raises(ConfigError, match="agent_fields_read"):
        agent_fields_read(AgentConfig(name="no_such_kind", kind="no_such_kind"))
    cfg = compose("agent=random", "experiment.max_steps=12")
    odd = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, kind="no_such_kind"))
    env = build.make_env(odd)
    with pytest.raises(ValueError, match="make_agent"):
        build.make_agent(odd, env.unwrapped.lookahead_model())


def test_every_agent_kind_has_a_builder_but_the_deep_rl_ones():
    """config.AGENT_KINDS (what validate admits) and build.AGENT_BUILDERS (what make_agent
    builds) live in two layers that may not import each other upwards: held equal here."""
    from soarbench.config import AGENT_KINDS, SB3_KINDS

    step_kinds = set(AGENT_KINDS) - set(SB3_KINDS)
    assert set(build.AGENT_BUILDERS) == step_kinds, (
        f"kinds without a builder in soarbench.build.AGENT_BUILDERS: "
        f"{sorted(step_kinds - set(build.AGENT_BUILDERS))}; builders of kinds missing from "
        f"soarbench.config.AGENT_KINDS: {sorted(set(build.AGENT_BUILDERS) - step_kinds)}")


def test_a_kind_without_a_builder_is_refused_before_anything_runs(monkeypatch, tmp_path):
    """A kind with its rule but no builder once passed every check, was listed `new` and then
    left a FAILED run with a traceback (exit 1); now train refuses it in one line, exit 2."""
    from typer.testing import CliRunner

    from soarbench.cli import app
    from soarbench.config import ConfigError

    monkeypatch.delitem(build.AGENT_BUILDERS, "random")
    with pytest.raises(ConfigError, match=r"agent.kind='random' has no builder in "
                                          r"soarbench.build.AGENT_BUILDERS"):
        build.check(compose("agent=random", "experiment.max_steps=12"))
    runs = tmp_path / "runs"
    res = CliRunner().invoke(app, ["train", "agent=random", "experiment=quick",
                                   f"runs_dir={runs}"])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith("error: agent.kind='random' has no builder")
    assert not runs.exists()


def test_every_built_agent_checkpoints_the_kind_of_its_config():
    """The checked loader compares a checkpoint's kind with the run's agent.kind: an agent class
    whose state_dict records another kind completes its runs and leaves them BROKEN. One preset
    of each kind of build.AGENT_BUILDERS is built and asked."""
    from pathlib import Path

    from soarbench.config import CONF_DIR, ConfigError

    built: dict[str, tuple[str, object]] = {}
    for f in sorted((Path(CONF_DIR) / "agent").glob("*.yaml")):
        cfg = compose(f"agent={f.stem}", "experiment.max_steps=12")
        if cfg.agent.kind not in build.AGENT_BUILDERS or cfg.agent.kind in built:
            continue
        try:
            cfg = build.check(cfg)
        except ConfigError:  # a preset that needs a value on the command line (agent=constant)
            continue
        built[cfg.agent.kind] = (f.stem, build.make_env_and_agent(cfg)[1])
    assert set(built) == set(build.AGENT_BUILDERS), (
        f"kinds with no preset in conf/agent/: {sorted(set(build.AGENT_BUILDERS) - set(built))}")
    for kind, (preset, agent) in built.items():
        got = agent.state_dict()[1].get("kind")
        assert got == kind, (f"agent={preset}: {type(agent).__name__}.state_dict() records kind "
                             f"{got!r}, its config's agent.kind is {kind!r}")
