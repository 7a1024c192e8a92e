"""Config groups, the typed schema, range checks and where the YAML lives."""

from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

import soarbench
from soarbench.config import CONF_DIR, ConfigError, RunConfig, register_configs, validate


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


@pytest.mark.parametrize("name", ["egp_full", "igp_full", "egp_greedy", "sparse_egp",
                                  "epsilon_greedy", "random", "expert"])
def test_agent_yaml_equals_the_preset(compose_cfg, name):
    from soarbench.agents import AGENT_PRESETS

    composed = OmegaConf.to_container(compose_cfg(f"agent={name}").agent, resolve=True)
    assert composed == AGENT_PRESETS[name]


def test_schema_defaults_equal_the_yaml_groups(compose_cfg):
    """The YAML groups restate the dataclass defaults; a drift between them would be silent."""
    c = validate(compose_cfg())
    ref = RunConfig()
    for group in ("thermal", "airframe", "gp", "env", "experiment"):
        assert getattr(c, group) == getattr(ref, group), group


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
])
def test_range_checks_name_the_key_and_what_is_allowed(compose_cfg, override, key):
    cfg = compose_cfg(override)
    with pytest.raises(ConfigError) as e:
        validate(cfg)
    msg = str(e.value)
    assert msg.startswith(f"{key}=") and "\n" not in msg
    assert any(w in msg for w in ("must", "choose one of"))


def test_every_group_option_passes_validation(compose_cfg):
    for group in ("agent", "thermal", "airframe", "gp", "experiment"):
        for f in sorted((Path(CONF_DIR) / group).glob("*.yaml")):
            validate(compose_cfg(f"{group}={f.stem}"))


def test_launcher_presets_compose():
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        default = compose("config", return_hydra_config=True).hydra
        slurm = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    assert default.launcher._target_.endswith("JoblibLauncher") and default.launcher.n_jobs == -1
    assert default.job.env_set.OPENBLAS_NUM_THREADS == "1"
    launcher = slurm.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher") and launcher.cpus_per_task == 1
