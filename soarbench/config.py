"""Typed configuration schemas: the single description of every config value.

Hydra composes YAML from ``soarbench/conf/`` onto these dataclasses (registered in its ConfigStore
by :func:`register_configs`), so an unknown key or a wrong type fails at composition. Ranges are
checked in code by :func:`validate` before any job starts. Every field has a one-line doc; a field
marked DECISION is a choice the paper does not make (the README's "Where the paper is silent" table
lists them with their defaults).

Only :mod:`soarbench.build` reads these objects: it turns them into plain constructor arguments
for the env and the agents, so no model reads a config node.

## Schema evolution

A field added after runs exist must not orphan them. Such a field is declared with
:func:`added_later` and a *neutral* value, the value under which the code computes exactly what it
did before the field existed. While a field holds its neutral value it is left out of the config
hash (:func:`hashed_dict`), so every earlier run keeps its identity; any other value is hashed
like every field. A nested config that only one agent kind uses (``None`` for the others) follows
the same rule with ``None`` as its neutral value. Test: ``tests/test_config.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from omegaconf import MISSING

NEUTRAL = "hash_neutral"  # field metadata key: the value that leaves the config hash unchanged


def added_later(neutral: Any, default: Any = MISSING) -> Any:
    """A dataclass field added after runs existed: hashed only when it differs from ``neutral``.

    ``neutral`` is the value under which the code computes what it did before the field existed;
    ``default`` (``neutral`` unless given) is what a new run gets.
    """
    value = neutral if default is MISSING else default
    if isinstance(value, list | dict):
        return field(default_factory=lambda: type(value)(value), metadata={NEUTRAL: neutral})
    return field(default=value, metadata={NEUTRAL: neutral})


@dataclass
class ThermalConfig:
    """The wind field (docs/physics.md section 2)."""

    kind: str = "toroidal"  # "toroidal" (Lawrance & Sukkarieh 2011) or "none" (still air)
    w_core_mps: float = 3.0  # core updraft speed at the thermal's centre height (paper 7.1)
    radius_m: float = 100.0  # major radius R of the torus (paper 7.1)
    k: float = 100.0  # elliptical factor; large k makes the field a vertical column (paper 7.1)
    centre_x_m: float = 150.0  # thermal centre, east (DECISION: the middle of the box)
    centre_y_m: float = 150.0  # thermal centre, north (DECISION: the middle of the box)
    centre_alt_m: float = 150.0  # thermal centre height (DECISION; immaterial for k = 100)


@dataclass
class AirframeConfig:
    """The glider platform: the paper's Appendix Table 3 (RnR SBXC)."""

    name: str = "sbxc"  # airframe label
    cd0: float = 0.012  # parasitic drag coefficient
    wing_area_m2: float = 0.95677  # wing reference area
    aspect_ratio: float = 19.54  # wing aspect ratio
    oswald: float = 0.85  # Oswald's efficiency factor
    mass_kg: float = 5.44  # vehicle mass
    n_max: float = 2.0  # maximum positive load factor
    n_min: float = 0.0  # maximum negative load factor (0: no negative lift)
    cl_max: float = 1.2  # maximum lift coefficient
    max_roll_rate_dps: float = 30.0  # maximum roll rate (deg/s): bounds env.roll_rate_cmd_dps
    max_bank_deg: float = 60.0  # platform maximum roll angle: bounds env.bank_limit_deg (45)
    max_climb_angle_deg: float = 50.0  # maximum climb angle: bounds env.gamma_limit_deg
    stall_speed_mps: float = 9.54  # stall speed (1-g stall at CL = 1.0)
    max_airspeed_mps: float = 36.6  # maximum allowable airspeed


@dataclass
class EnvConfig:
    """The task: box, actions, limits, reward and episode ends (docs/physics.md sections 4-5)."""

    box_m: float = 300.0  # side of the cubic flight box (x, y, altitude in [0, box_m])
    dt_s: float = 1.0  # one RL step (DERIVED from the paper's 5.50 J/kg per timestep)
    substep_s: float = 0.05  # RK4 substep inside a step (DECISION)
    roll_rate_cmd_dps: float = 30.0  # roll-rate command magnitude (DECISION: the platform maximum)
    pitch_rate_cmd_dps: float = 2.5  # flight-path-rate command magnitude (DECISION: docs/tuning)
    bank_limit_deg: float = 45.0  # bank saturation (paper 7.2)
    gamma_limit_deg: float = 50.0  # flight-path-angle saturation (paper 7.2)
    stall_guard: bool = True  # zero a pitch-up command while below stall speed (DECISION)
    rho_kgpm3: float = 1.225  # air density, constant (DECISION)
    g_mps2: float = 9.81  # gravity
    start_xy_min_m: float = 20.0  # start x, y drawn uniformly from [min, max] (DECISION)
    start_xy_max_m: float = 280.0  # upper end of the start x, y range (DECISION)
    start_alt_min_m: float = 50.0  # start altitude drawn uniformly from [min, max] (DECISION)
    start_alt_max_m: float = 250.0  # upper end of the start altitude range (DECISION)
    start_airspeed_mps: float = 15.0  # start airspeed, wings level, heading at centre (DECISION)
    stall_penalty_frac: float = 0.25  # r_stall = -frac * v_stall^2 / 2 (paper eq. 24)
    crash_penalty_mult: float = 2.0  # r_crash = -mult * E_max / m (paper eq. 25)


@dataclass
class GPConfig:
    """Gaussian-process value function (paper section 3, eq. 8)."""

    # The defaults are the starting guesses of the initial run (gp=default; DECISION). The
    # protocol's set is gp=tuned (conf/gp/tuned.yaml: the last round of paper 3.1's fixed-point
    # fit, conf/gp/round4.yaml, with the noise the fair test tuned; docs/tuning/fair_test.md);
    # gp=fitted is the earlier protocol's. `soarbench fit-hypers` writes new sets there.
    name: str = "default"  # label of the hyperparameter set (and where it came from)
    # order: r_therm (m), psi_therm (rad), V_a (m/s), roll_cmd, pitch_cmd
    length_scales: list[float] = field(default_factory=lambda: [25.0, 0.8, 3.0, 0.8, 0.8])  # SE
    signal_var: float = 1.0e6  # sigma_f^2 in (J/kg)^2
    noise_var: float = 900.0  # sigma_n^2 in (J/kg)^2 (gp=tuned: 10 x its fit; see its comments)
    prior_mean: float = added_later(neutral=0.0)  # m0 in J/kg: the GP models y - m0 and Qbar
    # adds m0 back (DECISION; 0 is Algorithm 1 line 1, an optimistic prior where Q is negative)
    box_lo: list[float] | None = added_later(neutral=None)  # lower corner of eq. 9's integration
    # box over the 5 inputs (DECISION; None: the state box, 0 m, -pi, stall speed, -1, -1)
    box_hi: list[float] | None = added_later(neutral=None)  # upper corner (None: the farthest
    # box corner's distance, pi, the maximum airspeed, 1, 1)
    periodic: str = "images"  # bearing kernel: "images" (sum over 2 pi shifts, positive definite;
    # DECISION) or "wrapped" (squared wrapped difference, the paper's wording; can go indefinite)
    check_every: int = 0  # refactor from scratch and compare every K adds (0: never)


@dataclass
class SB3Config:
    """A deep-RL baseline (stable-baselines3 PPO or DQN, ``agent.kind=ppo|dqn``): budget, schedule
    and the algorithm's keyword arguments. Untuned: ``hyperparams`` empty means SB3's defaults."""

    total_steps: int = 200_000  # training budget in env steps (SB3 ends the rollout under way)
    eval_every: int = 10_000  # env steps between evaluations of the deterministic policy
    eval_starts: int = 50  # held-out starts per evaluation: episodes 1..n of trial eval_trial_seed
    final_eval_starts: int = 500  # held-out starts of the evaluation after the last step
    eval_trial_seed: int = 1_000_000  # trial seed of the held-out starts (no protocol run uses it)
    checkpoint_every: int = 10_000  # env steps between checkpoints (PPO: at a rollout's end)
    normalize: bool = True  # SB3's VecNormalize on observations and rewards, its defaults
    hyperparams: dict[str, Any] = field(default_factory=dict)  # SB3 keyword arguments


@dataclass
class AgentConfig:
    """A learner or reference policy (paper sections 2, 4-6; docs/design.md section 3)."""

    name: str = MISSING  # config name of the preset, conf/agent/NAME.yaml (e.g. egp_full)
    kind: str = "gp_sarsa"  # one of AGENT_KINDS: "gp_sarsa" (Algorithm 1), REFERENCE_KINDS
    # (not learning), SB3_KINDS (deep-RL baselines, stable-baselines3: their settings are agent.sb3)
    selection: str = "energy"  # "energy" (w_e, eqs. 17-19), "time" (w_t, eq. 15) or "epsilon"
    rollout: str = "full"  # "full" (eq. 12), "greedy" (eq. 20) or "none"
    gp_kind: str = "exact"  # "exact" or "sparse" (Csato-Opper, section 6.2)
    # alpha, gamma, lam shared by all learners: protocol (a) of the fair test, the best mean rank
    # over the five learners' equal-budget searches (DECISION: docs/tuning/fair_test.md)
    alpha: float = 0.8  # SARSA step size (DECISION; 0.5 before the fair test)
    gamma: float = 0.97  # discount (DECISION; 0.9 before the fair test)
    lam: float = 0.8  # trace decay lambda (DECISION)
    epsilon: float = 0.01  # epsilon-greedy exploration rate (paper 8)
    tau_steps: float = 100.0  # time-weight constant tau (eq. 15)
    time_clock: str = "episode"  # w_t clock: "episode" (restarts) or "trial" (DECISION)
    gamma_r: float = 0.5  # rollout discount (DECISION)
    gamma_thres: float = 0.2  # rollout depth threshold: p = max k with gamma_r^k > thres (DECISION)
    level_gain: str = "joint"  # "joint" gain of each level or "sum" of single gains (DECISION)
    sparse_budget: int = 1000  # basis-vector budget of the sparse GP (paper 8)
    beta_tol: float | None = None  # novelty threshold; None means sigma_n^2 (paper 8)
    sparse_score: str = "loo"  # deletion score: "loo" = |alpha_i| / (K_y^-1)_ii (DECISION) or
    # "eq22" = |alpha_i| / (Q_ii - (K_y^-1)_ii), the paper's eq. 22 with Q the noise-free inverse
    info_scale: float = added_later(neutral=1.0)  # multiplies the information weight w_e or w_t
    # (0: the zero-information twin, greedy on Qbar with the same look-ahead logged)
    params: dict[str, Any] = field(default_factory=dict)  # extra constants of reference policies
    action: int | None = added_later(neutral=None)  # agent.kind=constant's one action, 0..8
    # (3 * roll_index + pitch_index; None for every other kind)
    sb3: SB3Config | None = added_later(neutral=None)  # agent.kind=ppo|dqn only


@dataclass
class ExperimentConfig:
    """The protocol: how many episodes, how long each may last."""

    name: str = "paper"  # preset label
    episodes: int = 50  # episodes per trial (paper 8)
    max_steps: int = 500  # step cap per episode, logged as timeout (DECISION)


@dataclass
class RunConfig:
    """The root config of one job."""

    seed: int = 0  # trial seed: start states and every generator derive from it
    agent: AgentConfig = field(default_factory=AgentConfig)  # the learner or policy (agent/)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)  # episodes, step cap
    thermal: ThermalConfig = field(default_factory=ThermalConfig)  # the wind field (thermal/)
    airframe: AirframeConfig = field(default_factory=AirframeConfig)  # the glider (airframe/)
    env: EnvConfig = field(default_factory=EnvConfig)  # the task: box, step, starts, rewards
    gp: GPConfig = field(default_factory=GPConfig)  # the value GP's hyperparameters (gp/)
    runs_dir: str = "runs"  # root of the run database
    force: bool = False  # recompute even a COMPLETED run (runtime flag: not in the config hash)
    # BLAS threads inside the job. Not a runtime key: OpenBLAS's threaded kernels sum in
    # another order, so 2 threads change q_value and info_value from the first decisions on
    # (docs/design.md section 6); hashed when it is not 1, so the runs made at 1 keep their ids
    blas_threads: int = added_later(neutral=1)


# ---------------------------------------------------------------------------------------------
# Registration and range checks
# ---------------------------------------------------------------------------------------------

CONF_DIR = str(Path(__file__).resolve().parent / "conf")  # YAML shipped as package data
SCHEMA_NAME = "run_schema"  # name of the typed root schema in Hydra's ConfigStore
RUNTIME_KEYS = ("runs_dir", "force")  # say how to run, not what: never hashed

SB3_KINDS = ("ppo", "dqn")  # deep-RL baselines: a step budget, their own loop (sb3_runner)
# reference policies (not learning): dashed, "(not learning)" and reference rows in the report
REFERENCE_KINDS = ("random", "expert", "constant")
AGENT_KINDS = ("gp_sarsa", *REFERENCE_KINDS, *SB3_KINDS)  # a new kind: a rule in agent_fields_read
# and a builder in build.AGENT_BUILDERS (build.check refuses a kind missing from either)
# agent.* fields that only the kinds named take, None for every other (declared added_later with
# neutral None, so no other run's hash moves): validate refuses them elsewhere, agent_fields_read
# counts them read by their kinds; their ranges are validate's or build.check's
KIND_ONLY_FIELDS: dict[str, tuple[str, ...]] = {"action": ("constant",), "sb3": SB3_KINDS}
SELECTIONS = ("energy", "time", "epsilon")
ROLLOUTS = ("full", "greedy", "none")
GP_KINDS = ("exact", "sparse")
TIME_CLOCKS = ("episode", "trial")
LEVEL_GAINS = ("joint", "sum")
SPARSE_SCORES = ("loo", "eq22")  # leave-one-out |alpha_i| / (K_y^-1)_ii; the paper's eq. 22
PERIODIC_FORMS = ("images", "wrapped")
# the thermal.* fields each kind reads besides its kind: an override of another would only give
# the same run another run id (train refuses it, as an agent field the agent does not read)
THERMAL_FIELDS_READ = {
    "toroidal": ("w_core_mps", "radius_m", "k", "centre_x_m", "centre_y_m", "centre_alt_m"),
    "none": ("centre_x_m", "centre_y_m", "centre_alt_m"),  # the centre anchors the relative state
}
THERMAL_KINDS = tuple(THERMAL_FIELDS_READ)
GP_INPUT_NAMES = ("r_therm", "psi_therm", "V_a", "roll_cmd", "pitch_cmd")  # the GP's inputs
N_GP_INPUTS = len(GP_INPUT_NAMES)
GP_PERIODIC_INPUT = 1  # psi_therm (rad), period 2 pi: the one periodic input
MAX_STEPS_CAP = 1_000_000  # the step log preallocates one row per allowed step
SIGNAL_VAR_MAX = 1e100  # sigma_f^2 (J/kg)^2: sigma_f^4 x a box's volume stays finite
SEED_MAX = 2**63 - 1  # seeds are int64 in the logs and the report's tables


class ConfigError(ValueError):
    """A config value out of range; the message is one line: what is wrong and what is allowed."""


def register_configs() -> None:
    """Store the typed root schema so the primary config (``conf/config.yaml``) extends it.

    Every group YAML is then merged onto a typed node: an unknown key or a wrong type fails at
    composition, before any job starts. Safe to call more than once.
    """
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=SCHEMA_NAME, node=RunConfig)


def as_run_config(cfg: Any) -> RunConfig:
    """A ``RunConfig`` object from a DictConfig (with or without the ``hydra`` node) or itself."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, RunConfig):
        return cfg
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    data = fill_neutral(RunConfig, {k: v for k, v in dict(cfg).items() if k != "hydra"})
    merged = OmegaConf.merge(OmegaConf.structured(RunConfig), data)
    run = OmegaConf.to_object(merged)
    assert isinstance(run, RunConfig)
    return run


def fill_neutral(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a config of schema ``cls`` as plain data) with every :func:`added_later` field
    it lacks set to its neutral value, nested nodes included (a copy; ``data`` is unchanged).

    A config written before a field existed computed what the neutral value computes, so that is
    its value, not the field's ``default`` (which may differ: what a new run gets). Without this
    an earlier run read back would show the new default and hash to another run id.
    """
    out = dict(data)
    template = cls()
    for f in fields(cls):
        if f.name not in out:
            if NEUTRAL in f.metadata:
                out[f.name] = f.metadata[NEUTRAL]
        else:
            node = getattr(template, f.name)
            if is_dataclass(node) and isinstance(out[f.name], dict):
                out[f.name] = fill_neutral(type(node), out[f.name])
    return out


def hashed_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain data, as hashed into a run's identity.

    The runtime keys (how to run, not what) are left out, and so is every field declared with
    :func:`added_later` while it holds its neutral value (the schema-evolution rule above).
    """
    from omegaconf import OmegaConf

    c = as_run_config(cfg)
    data: dict[str, Any] = OmegaConf.to_container(  # type: ignore[assignment]
        OmegaConf.structured(c), resolve=True)
    _drop_neutral(c, data)
    for key in RUNTIME_KEYS:
        data.pop(key, None)
    return data


def _drop_neutral(node: Any, data: dict[str, Any]) -> None:
    for f in fields(node):
        value = getattr(node, f.name)
        if NEUTRAL in f.metadata and value == f.metadata[NEUTRAL]:
            data.pop(f.name, None)
        elif is_dataclass(value):
            _drop_neutral(value, data[f.name])


def _finite(x: float) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def _check(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is out of range: {allowed}")


def _one_of(key: str, value: Any, options: tuple[str, ...]) -> None:
    _check(value in options, key, value, "choose one of " + ", ".join(options))


def _positive(key: str, value: float) -> None:
    _check(_finite(value) and value > 0, key, value, "must be a finite number > 0")


def _non_negative(key: str, value: float) -> None:
    _check(_finite(value) and value >= 0, key, value, "must be a finite number >= 0")


def _unit(key: str, value: float, lo_open: bool = False) -> None:
    ok = _finite(value) and (0 < value if lo_open else 0 <= value) and value <= 1
    _check(ok, key, value, "must lie in " + ("(0, 1]" if lo_open else "[0, 1]"))


def _validate_sb3(seed: int, b: SB3Config) -> None:
    for key in ("total_steps", "eval_every", "eval_starts", "final_eval_starts",
                "checkpoint_every"):
        v = getattr(b, key)
        _check(isinstance(v, int) and v >= 1, f"agent.sb3.{key}", v, "must be an integer >= 1")
    _check(b.eval_trial_seed >= 0 and b.eval_trial_seed != seed, "agent.sb3.eval_trial_seed",
           b.eval_trial_seed, f"must be an integer >= 0 other than seed={seed} (held-out starts)")


def agent_fields_read(a: AgentConfig) -> frozenset[str]:
    """The ``agent.*`` fields that a run of agent ``a`` reads (the rest cannot change what it
    computes, only its config hash). The references read their own few; a learner reads its
    selection rule's and, when it looks ahead, the look-ahead's; ``agent.sb3`` is the deep-RL
    baselines' whole config."""
    common = {"name", "kind"} | {f for f, kinds in KIND_ONLY_FIELDS.items() if a.kind in kinds}
    if a.kind in ("random", "constant", *SB3_KINDS):  # their own fields (KIND_ONLY_FIELDS) only
        return frozenset(common)
    if a.kind == "expert":
        return frozenset(common | {"params"})
    if a.kind != "gp_sarsa":  # a kind added to AGENT_KINDS without its rule here
        raise ConfigError(f"agent.kind={a.kind!r} has no rule in soarbench.config."
                          "agent_fields_read: add the agent.* fields its agent reads")
    read = common | {"alpha", "gamma", "lam", "selection", "gp_kind"}
    if a.gp_kind == "sparse":
        read |= {"sparse_budget", "beta_tol", "sparse_score"}
    if a.selection == "epsilon":  # greedy on Qbar or uniform: no information value at all
        return frozenset(read | {"epsilon"})
    read.add("rollout")
    if a.selection == "time":  # w_t is logged (omega) even with no look-ahead to weigh
        read |= {"tau_steps", "time_clock"}
    if a.rollout != "none":  # with no look-ahead the information value is zero
        read |= {"gamma_r", "gamma_thres", "info_scale"}
        if a.rollout == "full":
            read.add("level_gain")
    return frozenset(read)


def reads_gp(a: AgentConfig) -> bool:
    """Whether a run of agent ``a`` has a value GP, so reads ``gp.*`` (the learners only)."""
    return a.kind == "gp_sarsa"


def unread_override(cfg: RunConfig, override: str) -> str | None:
    """The line saying that run ``cfg`` does not read the key ``override`` sets
    (``agent.alpha=0.3`` with ``agent=random``, ``gp=round4`` with ``agent=expert``,
    ``thermal.k=50`` with ``thermal=none``, ``experiment.episodes=10`` with ``agent=ppo``), or
    None when it reads it (or the key is not an ``agent.*``, ``gp``, ``thermal.*``,
    ``blas_threads`` or ``experiment.episodes`` one)."""
    a = cfg.agent
    key = override.split("=", 1)[0].lstrip("+~")
    parts = key.split(".")
    t = cfg.thermal
    if (parts[0] == "thermal" and len(parts) > 1 and parts[1] != "kind"
            and parts[1] not in THERMAL_FIELDS_READ.get(t.kind, (parts[1],))):
        return (f"{override}: no run of this command reads thermal.{parts[1]} (thermal.kind="
                f"{t.kind} reads {', '.join(THERMAL_FIELDS_READ[t.kind]) or 'none'}); it would "
                "only give the same run another run id: drop it")
    if parts[0] == "agent" and len(parts) > 1 and parts[1] not in agent_fields_read(a):
        field_name = f"agent.{parts[1]}"
    elif parts[0] == "gp" and not reads_gp(a):
        field_name = "gp"
    elif key == "blas_threads" and a.kind in (*REFERENCE_KINDS, *SB3_KINDS):
        # a reference policy does no BLAS work; a deep-RL run's products are torch's, on one
        # thread whatever blas_threads says (sb3_runner)
        field_name = "blas_threads"
    elif key == "experiment.episodes" and a.kind in SB3_KINDS:
        field_name = "experiment.episodes"  # a step budget (agent.sb3.total_steps) instead
    else:
        return None
    why = f"agent.kind={a.kind}"
    if field_name == "experiment.episodes":
        why += ", trained for agent.sb3.total_steps env steps"
    if a.kind == "gp_sarsa":
        why += f", agent.selection={a.selection}, agent.rollout={a.rollout}, " \
               f"agent.gp_kind={a.gp_kind}"
    return (f"{override}: no agent of this command reads {field_name} (agent={a.name}: {why}); "
            "it would only give the same run another run id: drop it")


def validate(cfg: Any) -> RunConfig:
    """Check every range the schema's types cannot express; return the config as a RunConfig.

    Raises :class:`ConfigError` with one line naming the first bad key, its value and what is
    allowed. Types and unknown keys are the schema's job (at composition), not this function's;
    checks that need the agents' code are :func:`soarbench.build.check`'s.
    """
    c = as_run_config(cfg)
    _check(isinstance(c.seed, int) and 0 <= c.seed <= SEED_MAX, "seed", c.seed,
           f"must be an integer in [0, {SEED_MAX}] (it is stored as a 64-bit integer)")
    _check(c.experiment.episodes >= 1, "experiment.episodes", c.experiment.episodes,
           "must be an integer >= 1")
    _check(1 <= c.experiment.max_steps <= MAX_STEPS_CAP, "experiment.max_steps",
           c.experiment.max_steps, f"must be an integer in [1, {MAX_STEPS_CAP}]")
    _check(bool(c.runs_dir), "runs_dir", c.runs_dir, "must be a non-empty path")
    _check(c.blas_threads >= 1, "blas_threads", c.blas_threads, "must be an integer >= 1")

    a = c.agent
    _check(bool(a.name), "agent.name", a.name, "must be a non-empty label")
    _one_of("agent.kind", a.kind, AGENT_KINDS)
    _one_of("agent.selection", a.selection, SELECTIONS)
    _one_of("agent.rollout", a.rollout, ROLLOUTS)
    _one_of("agent.gp_kind", a.gp_kind, GP_KINDS)
    _unit("agent.alpha", a.alpha, lo_open=True)
    _unit("agent.gamma", a.gamma)
    _unit("agent.lam", a.lam)
    _unit("agent.epsilon", a.epsilon)
    _positive("agent.tau_steps", a.tau_steps)
    _one_of("agent.time_clock", a.time_clock, TIME_CLOCKS)
    _check(_finite(a.gamma_r) and 0 < a.gamma_r < 1, "agent.gamma_r", a.gamma_r,
           "must lie in (0, 1)")
    _check(_finite(a.gamma_thres) and 0 < a.gamma_thres < 1, "agent.gamma_thres",
           a.gamma_thres, "must lie in (0, 1)")
    _one_of("agent.level_gain", a.level_gain, LEVEL_GAINS)
    _check(a.sparse_budget >= 1, "agent.sparse_budget", a.sparse_budget,
           "must be an integer >= 1")
    if a.beta_tol is not None:
        _positive("agent.beta_tol", a.beta_tol)
    _one_of("agent.sparse_score", a.sparse_score, SPARSE_SCORES)
    _non_negative("agent.info_scale", a.info_scale)
    for name, kinds in KIND_ONLY_FIELDS.items():  # their ranges: below, or build.check's
        if a.kind not in kinds:  # (a constant's action is checked against N_ACTIONS there)
            _check(getattr(a, name) is None, f"agent.{name}", getattr(a, name),
                   f"only agent.kind={'|'.join(kinds)} takes agent.{name} (leave it unset)")
    if a.kind in SB3_KINDS:
        if a.sb3 is None:
            raise ConfigError(f"agent.sb3=None is out of range: agent.kind={a.kind} needs its "
                              "sb3 node")
        _validate_sb3(c.seed, a.sb3)

    g = c.gp
    _check(len(g.length_scales) == N_GP_INPUTS, "gp.length_scales", list(g.length_scales),
           f"must hold {N_GP_INPUTS} values ({', '.join(GP_INPUT_NAMES)})")
    _check(all(_finite(v) and v > 0 for v in g.length_scales), "gp.length_scales",
           list(g.length_scales), "every length scale must be a finite number > 0")
    _positive("gp.signal_var", g.signal_var)
    _positive("gp.noise_var", g.noise_var)
    # float64 limits, not physics: sigma_f^4 enters W (eq. 11), and a noise lost in rounding
    # leaves K_y singular at the first repeated input
    _check(g.signal_var <= SIGNAL_VAR_MAX, "gp.signal_var", g.signal_var,
           f"must be at most {SIGNAL_VAR_MAX:.0e} (its square enters eq. 11's W)")
    _check(g.signal_var + g.noise_var > g.signal_var, "gp.noise_var", g.noise_var,
           f"must not vanish beside gp.signal_var={g.signal_var!r} in float64 (at least about "
           f"{math.ulp(g.signal_var) / 2:.3g}): K_y would be singular")
    _check(g.check_every >= 0, "gp.check_every", g.check_every, "must be an integer >= 0")
    _one_of("gp.periodic", g.periodic, PERIODIC_FORMS)
    _check(_finite(g.prior_mean), "gp.prior_mean", g.prior_mean, "must be a finite number")
    _check((g.box_lo is None) == (g.box_hi is None), "gp.box_lo", g.box_lo,
           "gp.box_lo and gp.box_hi must be given together (or both null: the state box)")
    if g.box_lo is not None and g.box_hi is not None:
        for key, corner in (("gp.box_lo", g.box_lo), ("gp.box_hi", g.box_hi)):
            _check(len(corner) == N_GP_INPUTS and all(_finite(v) for v in corner), key,
                   list(corner), f"must hold {N_GP_INPUTS} finite numbers")
        _check(all(lo < hi for lo, hi in zip(g.box_lo, g.box_hi, strict=True)), "gp.box_hi",
               list(g.box_hi), "every upper bound must exceed gp.box_lo's")

    t = c.thermal
    _one_of("thermal.kind", t.kind, THERMAL_KINDS)
    _non_negative("thermal.w_core_mps", t.w_core_mps)
    _positive("thermal.radius_m", t.radius_m)
    _positive("thermal.k", t.k)
    for key in ("centre_x_m", "centre_y_m", "centre_alt_m"):
        _check(_finite(getattr(t, key)), f"thermal.{key}", getattr(t, key),
               "must be a finite number")

    f = c.airframe
    for key in ("cd0", "wing_area_m2", "aspect_ratio", "mass_kg", "n_max", "cl_max",
                "max_roll_rate_dps", "max_bank_deg", "max_climb_angle_deg", "stall_speed_mps",
                "max_airspeed_mps"):
        _positive(f"airframe.{key}", getattr(f, key))
    _unit("airframe.oswald", f.oswald, lo_open=True)
    _check(_finite(f.n_min) and 0 <= f.n_min < f.n_max, "airframe.n_min", f.n_min,
           "must lie in [0, airframe.n_max)")
    _check(f.stall_speed_mps < f.max_airspeed_mps, "airframe.stall_speed_mps",
           f.stall_speed_mps, "must be below airframe.max_airspeed_mps")

    e = c.env
    for key in ("box_m", "dt_s", "substep_s", "roll_rate_cmd_dps", "pitch_rate_cmd_dps",
                "rho_kgpm3", "g_mps2", "start_airspeed_mps"):
        _positive(f"env.{key}", getattr(e, key))
    _check(e.substep_s <= e.dt_s, "env.substep_s", e.substep_s, "must not exceed env.dt_s")
    # the task's commands and saturations within the platform's limits (the Appendix table)
    for key, limit in (("roll_rate_cmd_dps", "max_roll_rate_dps"),
                       ("bank_limit_deg", "max_bank_deg"),
                       ("gamma_limit_deg", "max_climb_angle_deg")):
        _check(getattr(e, key) <= getattr(f, limit), f"env.{key}", getattr(e, key),
               f"must not exceed the platform's airframe.{limit}={getattr(f, limit)}")
    n_sub = e.dt_s / e.substep_s
    _check(abs(n_sub - round(n_sub)) < 1e-9, "env.substep_s", e.substep_s,
           f"must divide env.dt_s={e.dt_s} into a whole number of RK4 substeps")
    for key in ("bank_limit_deg", "gamma_limit_deg"):
        v = getattr(e, key)
        _check(_finite(v) and 0 < v < 90, f"env.{key}", v, "must lie in (0, 90) degrees")
    for lo_key, hi_key in (("start_xy_min_m", "start_xy_max_m"),
                           ("start_alt_min_m", "start_alt_max_m")):
        lo, hi = getattr(e, lo_key), getattr(e, hi_key)
        _check(_finite(lo) and 0 <= lo <= e.box_m, f"env.{lo_key}", lo,
               "must lie in [0, env.box_m]")
        _check(_finite(hi) and lo <= hi <= e.box_m, f"env.{hi_key}", hi,
               f"must lie in [env.{lo_key}, env.box_m]")
    # no wing holds level flight below its 1-g stall at CL_max: a stall speed under it (a heavier
    # airframe that kept the SBXC's 9.54 m/s) would let the stall penalty and guard miss stalls
    v_stall_min = math.sqrt(2 * f.mass_kg * e.g_mps2 / (e.rho_kgpm3 * f.wing_area_m2 * f.cl_max))
    _check(f.stall_speed_mps >= v_stall_min, "airframe.stall_speed_mps", f.stall_speed_mps,
           f"must be at least the 1-g stall at airframe.cl_max, sqrt(2 m g / (rho S CL_max)) = "
           f"{v_stall_min:.2f} m/s for this mass, wing area, air density and gravity")
    _check(f.stall_speed_mps <= e.start_airspeed_mps <= f.max_airspeed_mps,
           "env.start_airspeed_mps", e.start_airspeed_mps,
           "must lie in [airframe.stall_speed_mps, airframe.max_airspeed_mps]")
    _non_negative("env.stall_penalty_frac", e.stall_penalty_frac)
    _non_negative("env.crash_penalty_mult", e.crash_penalty_mult)
    return c
