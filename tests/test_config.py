"""Config groups, the typed schema, range checks and where the YAML lives."""

from __future__ import annotations

import dataclasses
import fnmatch
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import MISSING, OmegaConf

import soarbench
from soarbench.config import (
    CONF_DIR,
    RUNTIME_KEYS,
    AgentConfig,
    AirframeConfig,
    ConfigError,
    ExperimentConfig,
    GPConfig,
    RunConfig,
    ThermalConfig,
    added_later,
    fill_neutral,
    hashed_dict,
    register_configs,
    validate,
)


@pytest.fixture()
def compose_cfg():
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        yield lambda *ov: compose("config", overrides=list(ov))


def test_conf_ships_inside_the_package_as_package_data():
    pkg = Path(soarbench.__file__).parent
    assert Path(CONF_DIR) == pkg / "conf"
    globs = tomllib.loads((pkg.parent / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["soarbench"]
    yamls = sorted(p.relative_to(pkg).as_posix() for p in (pkg / "conf").rglob("*.yaml"))
    assert len(yamls) >= 14
    for y in yamls:  # every YAML is picked up by a package-data glob
        assert any(fnmatch.fnmatch(y, g) for g in globs), y


def test_defaults_are_the_paper_protocol(compose_cfg):
    c = validate(compose_cfg())
    assert (c.experiment.name, c.experiment.episodes, c.experiment.max_steps) == ("paper", 50, 500)
    assert c.agent.name == "egp_full" and c.thermal.kind == "toroidal"
    q = validate(compose_cfg("experiment=quick"))
    assert (q.experiment.episodes, q.experiment.max_steps) == (2, 30)


# Run ids of the protocol's seeds 0-1, as recorded by `soarbench train seed=0..1 agent=...` at
# commit d35c459, before the agent YAMLs were cut down to their differences from the schema: the
# resolved configs, and so every run's identity, must not move. The fair test changed the
# defaults since (values, so ids, move); the earlier protocol is these overrides.
EARLIER_PROTOCOL = ("gp=fitted", "agent.alpha=0.5", "agent.gamma=0.9")
RECORDED_RUN_IDS = {
    ("egp_full", 0): "230df7a04ada", ("egp_full", 1): "065830dd6763",
    ("igp_full", 0): "c0d71af48fa9", ("igp_full", 1): "c5aca98b563f",
    ("egp_greedy", 0): "cbe77d6cdaa4", ("egp_greedy", 1): "6c3eea89bbf3",
    ("sparse_egp", 0): "45a7ef426ec5", ("sparse_egp", 1): "2256b1d1c25f",
    ("epsilon_greedy", 0): "80bd3ce29fae", ("epsilon_greedy", 1): "5556aad48106",
    ("random", 0): "20fc5041b854", ("random", 1): "6e990503ab7c",
    ("expert", 0): "85ba6a972895", ("expert", 1): "b260ec8aa0aa",
}


@pytest.mark.parametrize("agent, seed", sorted(RECORDED_RUN_IDS))
def test_run_ids_of_the_protocol_are_those_recorded_before(compose_cfg, agent, seed):
    from soarbench import store as st

    c = validate(compose_cfg(f"agent={agent}", f"seed={seed}", *EARLIER_PROTOCOL))
    assert st.run_id_of(st.config_hash(c)) == RECORDED_RUN_IDS[agent, seed]


def _schema_defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        elif f.default is not MISSING:
            out[f.name] = f.default
    return out


@pytest.mark.parametrize("group, schema", [
    ("agent", AgentConfig), ("thermal", ThermalConfig), ("airframe", AirframeConfig),
    ("experiment", ExperimentConfig), ("gp", GPConfig)])
def test_group_yamls_hold_only_what_differs_from_the_schema(group, schema):
    """One home per default: a preset restating a schema default would drift from it silently."""
    defaults = _schema_defaults(schema)
    for f in sorted((Path(CONF_DIR) / group).glob("*.yaml")):
        data = OmegaConf.to_container(OmegaConf.load(f))
        restated = [k for k, v in data.items() if k != "name" and k in defaults
                    and defaults[k] == v]
        assert not restated, f"{f.name} restates schema defaults: {restated}"


@pytest.mark.parametrize("group", ["agent", "airframe", "experiment", "gp"])
def test_every_preset_names_itself(group):
    """A group's ``name`` labels its runs (load_runs(airframe__name=...), the run folder's
    experiment and agent parts); a preset that leaves it out inherits the schema's (a new
    conf/airframe/heavy.yaml without ``name: heavy`` would label every run of it ``sbxc``)."""
    for f in sorted((Path(CONF_DIR) / group).glob("*.yaml")):
        assert OmegaConf.load(f).get("name") == f.stem, f"{group}/{f.name}: name must be {f.stem}"


# The schema-evolution rule, on a schema grown by one field the way a later version would grow it.
@dataclasses.dataclass
class _AgentV2(AgentConfig):
    prior_mean: float = added_later(neutral=0.0)  # a field added after runs existed


@dataclasses.dataclass
class _RunV2(RunConfig):
    agent: _AgentV2 = dataclasses.field(default_factory=_AgentV2)


def test_a_field_added_later_leaves_the_hash_unchanged_while_neutral(compose_cfg):
    from soarbench import store as st

    old = validate(compose_cfg("agent=egp_full", "seed=3"))
    grown = _RunV2(seed=3, agent=_AgentV2(**dataclasses.asdict(old.agent)), gp=old.gp)
    assert hashed_dict(grown) == hashed_dict(old)
    assert st.config_hash(grown) == st.config_hash(old)
    grown.agent.prior_mean = -55.0
    assert hashed_dict(grown)["agent"]["prior_mean"] == -55.0
    assert st.config_hash(grown) != st.config_hash(old)


@dataclasses.dataclass
class _AgentV3(AgentConfig):
    decay: float = added_later(neutral=1.0, default=0.5)  # new runs get another value


@dataclasses.dataclass
class _RunV3(RunConfig):
    agent: _AgentV3 = dataclasses.field(default_factory=_AgentV3)


def test_a_config_stored_before_a_field_existed_reads_it_as_neutral(compose_cfg):
    """A run written before ``decay`` existed computed what decay=1.0 computes: read back, it
    holds 1.0 (and keeps its hash), not the default 0.5 that a new run gets."""
    from soarbench import store as st

    old = validate(compose_cfg("agent=egp_full", "seed=3"))
    stored = OmegaConf.to_container(OmegaConf.structured(old))
    filled = fill_neutral(_RunV3, stored)
    assert filled["agent"]["decay"] == 1.0 and "decay" not in stored["agent"]
    grown = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(_RunV3), filled))
    assert st.config_hash(grown) == st.config_hash(old)
    assert _RunV3().agent.decay == 0.5  # a new run still gets the new default


def test_hashed_dict_leaves_out_the_runtime_keys_only(compose_cfg):
    c = validate(compose_cfg("runs_dir=elsewhere", "blas_threads=2"))
    d = hashed_dict(c)
    assert not set(RUNTIME_KEYS) & set(d)
    assert set(d) == {f.name for f in dataclasses.fields(RunConfig)} - set(RUNTIME_KEYS)


def test_blas_threads_is_part_of_the_run_identity_when_not_one(compose_cfg):
    """OpenBLAS's threaded kernels sum in another order: at blas_threads=2 the egp_full demo's
    info_value differs from the third step on (2.3e-12 relative) and epsilon_greedy's q_value
    (5.6e-10), so a run at 2 threads is another computation and must not share a run id with
    (nor resume) one at 1. At 1, the default, the hash is the one runs always had."""
    from soarbench import store as st

    one = validate(compose_cfg("agent=egp_full", "seed=3"))
    same = validate(compose_cfg("agent=egp_full", "seed=3", "blas_threads=1"))
    two = validate(compose_cfg("agent=egp_full", "seed=3", "blas_threads=2"))
    assert "blas_threads" not in hashed_dict(one)
    assert st.config_hash(same) == st.config_hash(one)
    assert hashed_dict(two)["blas_threads"] == 2
    assert st.config_hash(two) != st.config_hash(one)


def test_blas_threads_on_a_reference_policy_is_refused_as_unread(compose_cfg):
    from soarbench.config import unread_override

    assert unread_override(validate(compose_cfg("agent=random")), "blas_threads=2")
    assert unread_override(validate(compose_cfg("agent=egp_full")), "blas_threads=2") is None


@pytest.mark.parametrize("override", ["nonsense=1", "agent.nonsense=1", "seed=abc",
                                      "agent.alpha=fast", "env.stall_guard=maybe"])
def test_unknown_keys_and_wrong_types_fail_at_composition(compose_cfg, override):
    with pytest.raises(ConfigCompositionException):
        compose_cfg(override)


@pytest.mark.parametrize("override, key", [
    ("seed=-1", "seed"),
    ("experiment.episodes=0", "experiment.episodes"),
    ("experiment.max_steps=0", "experiment.max_steps"),
    ("gp.length_scales=[25,-0.8,3,0.8,0.8]", "gp.length_scales"),
    ("gp.length_scales=[25,0.8,3]", "gp.length_scales"),
    ("gp.noise_var=0", "gp.noise_var"),
    ("agent.alpha=0", "agent.alpha"),
    ("agent.gamma=1.5", "agent.gamma"),
    ("agent.selection=greedy", "agent.selection"),
    ("agent.gamma_r=1.0", "agent.gamma_r"),
    ("thermal.kind=ridge", "thermal.kind"),
    ("env.substep_s=2.0", "env.substep_s"),
    ("env.start_alt_max_m=400", "env.start_alt_max_m"),
    ("airframe.stall_speed_mps=40", "airframe.stall_speed_mps"),
    ("airframe.stall_speed_mps=8.7", "airframe.stall_speed_mps"),  # below the CL_max stall, 8.71
    ("airframe.mass_kg=10", "airframe.stall_speed_mps"),  # its CL_max stall is 11.81 m/s
    ("env.start_airspeed_mps=5", "env.start_airspeed_mps"),  # below the stall speed
    ("env.start_airspeed_mps=40", "env.start_airspeed_mps"),  # above the maximum airspeed
    ("seed=9223372036854775808", "seed"),  # 2^63: beyond the logs' int64
    ("env.roll_rate_cmd_dps=100", "env.roll_rate_cmd_dps"),  # beyond the platform's 30 deg/s
    ("env.bank_limit_deg=80", "env.bank_limit_deg"),  # beyond its 60 deg
    ("env.gamma_limit_deg=60", "env.gamma_limit_deg"),  # beyond its 50 deg climb angle
])
def test_range_checks_name_the_key_and_what_is_allowed(compose_cfg, override, key):
    cfg = compose_cfg(override)
    with pytest.raises(ConfigError) as e:
        validate(cfg)
    msg = str(e.value)
    assert msg.startswith(f"{key}=") and "\n" not in msg
    assert any(w in msg for w in ("must", "choose one of"))


@pytest.mark.slow  # composes every option of every group (about 3 s)
def test_the_stall_speed_check_is_the_cl_max_stall_by_hand(compose_cfg):
    """SBXC (Appendix table): sqrt(2 x 5.44 x 9.81 / (1.225 x 0.95677 x 1.2)) = 8.711 m/s, under
    the table's 9.54 (its 1-g stall at CL = 1.0); at 10 kg, 11.81 m/s. Both ends by hand."""
    validate(compose_cfg("airframe.stall_speed_mps=8.72", "env.start_airspeed_mps=15"))
    with pytest.raises(ConfigError, match=r"= 8\.71 m/s"):
        validate(compose_cfg("airframe.stall_speed_mps=8.71"))
    with pytest.raises(ConfigError, match=r"= 11\.81 m/s"):
        validate(compose_cfg("airframe.mass_kg=10"))
    validate(compose_cfg("airframe.mass_kg=10", "airframe.stall_speed_mps=11.82"))


@pytest.mark.slow  # composes every option of every group (about 3 s)
def test_every_group_option_passes_validation(compose_cfg):
    for group in ("agent", "thermal", "airframe", "gp", "experiment"):
        for f in sorted((Path(CONF_DIR) / group).glob("*.yaml")):
            validate(compose_cfg(f"{group}={f.stem}"))


def test_the_noise_floor_is_where_it_stops_changing_the_diagonal(compose_cfg):
    """sigma_n^2 is refused exactly where sigma_f^2 + sigma_n^2 rounds to sigma_f^2 (by hand:
    half an ulp of sigma_f^2 = 1 is 2^-53 and rounds to even, so 2^-53 vanishes, 2^-52 not)."""
    validate(compose_cfg("gp.signal_var=1.0", f"gp.noise_var={2.0**-52!r}"))
    with pytest.raises(ConfigError, match=r"^gp.noise_var=1.1102230246251565e-16 is out"):
        validate(compose_cfg("gp.signal_var=1.0", f"gp.noise_var={2.0**-53!r}"))


def test_the_gp_box_check_admits_the_widest_box_its_tables_hold(compose_cfg):
    """At the defaults the box-factor tables hold a few thousand nodes; a box 83,000 length
    scales wide passes (its table: 83,000 x 50 + 257 < 2^22 nodes), 84,000 is refused. The
    count the check uses is never below the table's own length, whatever the box's ends."""
    from soarbench.build import check
    from soarbench.gp.tables import MAX_TABLE_NODES, box_factor_nodes, box_factor_table

    rng = np.random.default_rng(3)
    for l, lo, width in zip(rng.uniform(0.5, 30, 40), rng.uniform(-500, 500, 40),
                            rng.uniform(1, 3000, 40), strict=True):
        nodes = box_factor_table(l, lo, lo + width, lo, lo + width)[2].shape[0]
        assert nodes <= box_factor_nodes(l, lo, lo + width) <= nodes + 2 * 64 + 1
    # the worst case (each end just past a block's edge, h = 1): nodes from q = -64 to
    # 4 * 64 + 64 = 320, 385 of them; the count was width + 193 = 321.002, now + 257
    lo, hi = 64.0 - 1e-3, 192.0 + 1e-3
    assert box_factor_table(50.0, lo, hi, lo, hi)[2].shape[0] == 385
    assert box_factor_nodes(50.0, lo, hi) == pytest.approx(385.002)
    for width, ok in ((83_000, True), (84_000, False)):
        box = ["gp.box_lo=[0,-3.2,8,-1,-1]", f"gp.box_hi=[{width * 25.0},3.2,30,1,1]"]
        assert (box_factor_nodes(25.0, 0.0, width * 25.0) <= MAX_TABLE_NODES) is ok
        if ok:
            check(compose_cfg("agent=egp_full", "gp.length_scales=[25,0.8,3,0.8,0.8]", *box))
        else:
            with pytest.raises(ConfigError, match="^the GP box of r_therm"):
                check(compose_cfg("agent=egp_full", "gp.length_scales=[25,0.8,3,0.8,0.8]",
                                  *box))


def test_launcher_presets_compose():
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        default = compose("config", return_hydra_config=True).hydra
        slurm = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    assert default.launcher._target_.endswith("JoblibLauncher") and default.launcher.n_jobs == -1
    assert default.job.env_set.OPENBLAS_NUM_THREADS == "1"
    launcher = slurm.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher") and launcher.cpus_per_task == 1


@pytest.mark.parametrize("override, key", [
    ("agent.gamma_thres=0.01", "agent.gamma_thres"),  # a look-ahead deeper than MAX_DEPTH
    ("agent.params.v_ref_mps=-3", "agent.params.v_ref_mps"),
    ("agent.params.steer_gain=nan", "agent.params.steer_gain"),
    ("agent.params.capture_radius_m=far", "agent.params.capture_radius_m"),
    ("+agent.params.wing_flex=1", "agent.params"),
    ("~agent.params.v_ref_mps", "agent.params"),
])
def test_agent_checks_of_build_name_the_key(compose_cfg, override, key):
    from soarbench.build import check

    agent = "agent=expert" if "params" in override else "agent=egp_full"
    with pytest.raises(ConfigError) as e:
        check(compose_cfg(agent, override))
    msg = str(e.value)
    assert msg.startswith(f"{key}=") and "\n" not in msg and "must" in msg


def test_a_full_look_ahead_of_depth_4_is_refused_and_a_greedy_one_is_not(compose_cfg):
    """gamma_r = 0.7 at gamma_thres = 0.2 gives eq. 12's depth 4 (0.7^4 = 0.24 > 0.2 >= 0.7^5):
    a full look-ahead that deep was killed for memory on a 24 GB machine (it passed every check),
    so it is refused before any run, and by the agent itself; the greedy look-ahead (9 candidates
    a level) keeps depth 4, and depth 3 (gamma_r = 0.6: 0.216 > 0.2) stays allowed."""
    from soarbench.agents.rollout import check_full_depth, rollout_depth
    from soarbench.build import check, make_env_and_agent

    assert rollout_depth(0.7, 0.2) == 4 and rollout_depth(0.6, 0.2) == 3
    with pytest.raises(ConfigError, match="full look-ahead deeper than 3 levels"):
        check(compose_cfg("agent=egp_full", "agent.gamma_r=0.7"))
    with pytest.raises(ValueError, match="depth 4 is above 3"):
        check_full_depth(4)
    greedy = check(compose_cfg("agent=egp_greedy", "agent.gamma_r=0.7"))
    assert make_env_and_agent(greedy)[1].depth == 4
    full_3 = check(compose_cfg("agent=egp_full", "agent.gamma_r=0.6"))
    assert make_env_and_agent(full_3)[1].depth == 3
    full_4 = dataclasses.replace(full_3, agent=dataclasses.replace(full_3.agent, gamma_r=0.7))
    with pytest.raises(ValueError, match="depth 4 is above 3"):  # the agent, built unchecked
        make_env_and_agent(full_4)


def test_option_lists_of_the_config_are_the_ones_the_agents_accept():
    """The schema's allowed values (checked before a run) and the agents' own checks (at build
    time) are written in two layers that may not import each other: held equal here, so a value
    added to one and not the other fails this test, not a run half-way through a sweep."""
    from soarbench import config
    from soarbench.agents import dense, sarsa
    from soarbench.gp import sparse

    for module in (sarsa, dense):
        assert module.SELECTIONS == config.SELECTIONS
        assert module.ROLLOUTS == config.ROLLOUTS
        assert module.CLOCKS == config.TIME_CLOCKS
        assert module.LEVEL_GAINS == config.LEVEL_GAINS
    assert sparse.SCORES == config.SPARSE_SCORES


def test_every_thermal_kind_has_its_wind_field_in_build():
    """config.THERMAL_KINDS (what validate admits) and the branches of build.make_thermal (what a
    run builds) are two lists in two layers; each kind must build a field the glider flies."""
    from soarbench.build import make_thermal
    from soarbench.config import THERMAL_KINDS
    from soarbench.physics.thermal import check_wind_kind

    built = {kind: make_thermal(ThermalConfig(kind=kind)) for kind in THERMAL_KINDS}
    assert type(built["toroidal"]).__name__ == "ToroidalThermal"
    assert type(built["none"]).__name__ == "StillAir"
    for field in built.values():
        check_wind_kind(*field.jit_params())


def test_still_air_is_anchored_at_the_configured_centre(compose_cfg):
    """thermal=none's relative state is measured from thermal.centre_*, the point the expert
    steers to (it was always the box middle, whatever the config said): the first observation's
    r_therm is the start's distance to (100, 220) m, computed here from the start state."""
    from soarbench.build import check, make_env

    env = make_env(check(compose_cfg("agent=random", "thermal=none", "thermal.centre_x_m=100",
                                     "thermal.centre_y_m=220")))
    obs, info = env.reset(seed=3)
    x_m, y_m = info["state"][0], info["state"][1]
    assert obs[0] == pytest.approx(((100.0 - x_m) ** 2 + (220.0 - y_m) ** 2) ** 0.5, rel=1e-12)


def test_a_thermal_kind_without_a_build_branch_is_refused_in_one_line(compose_cfg, monkeypatch):
    """A kind added to config.THERMAL_KINDS but not to build.make_thermal was built as still air
    (every kind but toroidal was) and ran, COMPLETED, under the new kind's run id."""
    from soarbench import config
    from soarbench.build import check

    monkeypatch.setattr(config, "THERMAL_KINDS", (*config.THERMAL_KINDS, "ridge"))
    with pytest.raises(ConfigError) as e:
        check(compose_cfg("agent=random", "thermal.kind=ridge"))
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("thermal.kind='ridge' has no branch in soarbench.build.make_thermal")


def test_a_thermal_whose_field_the_glider_cannot_fly_is_refused_in_one_line(compose_cfg,
                                                                            monkeypatch):
    """The field's kind number needs a branch in the compiled physics.thermal.wind_at too."""
    from soarbench import build

    class Unflown:
        centre_m = (150.0, 150.0, 150.0)

        def jit_params(self):
            return 99, [3.0, 100.0]

    monkeypatch.setattr(build, "make_thermal", lambda t: Unflown())
    with pytest.raises(ConfigError) as e:
        build.check(compose_cfg("agent=random"))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("thermal.kind='toroidal' builds a Unflown whose "
                                              "wind kind 99 has no branch in")
