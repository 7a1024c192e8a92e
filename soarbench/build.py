"""Config to objects: the one place a resolved config becomes an env, an agent or a restored agent.

Everything below this module takes plain constructor arguments and never reads a config node;
everything above it (runner, report, CLI) asks this module for objects. The agent-specific checks
that need the agents' own code (the look-ahead depth, the expert's constants, a constant
policy's action) live here too, so the
CLI can run them on every job before anything is launched (:func:`check`).

- :func:`make_env`: ``SoaringEnv`` from ``thermal``, ``airframe``, ``env`` and ``experiment``;
  :func:`make_thermal`: the wind field of ``thermal`` (one branch per ``thermal.kind``).
- :func:`make_agent`: the learner or reference policy of ``agent`` (with ``gp``), planning on the
  env's no-wind look-ahead model, by the builder of its kind in :data:`AGENT_BUILDERS`; its
  generator derives from ``seed`` alone.
- :func:`make_env_and_agent`: both, as a run uses them.
- :func:`restore_agent` / :func:`load_agent`: an agent as it stood after a run's last finished
  episode, from the run's checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from soarbench.config import (
    GP_INPUT_NAMES,
    GP_PERIODIC_INPUT,
    N_GP_INPUTS,
    SB3_KINDS,
    ConfigError,
    RunConfig,
    ThermalConfig,
    agent_fields_read,
    validate,
)
from soarbench.store import CheckpointError, group_hash

# The agent's generator: SeedSequence(seed, spawn_key=(7,)). The spawn key keeps it apart from
# every start-state stream default_rng([seed, episode]) of the env (an entropy-only sequence).
AGENT_SEED_STREAM = 7


# ---------------------------------------------------------------------------------------------
# Checks that need the agents' code
# ---------------------------------------------------------------------------------------------

# the GP inputs' periods (None: not periodic): the bearing psi_therm wraps at 2 pi
GP_PERIODS_RAD = tuple(2.0 * np.pi if m == GP_PERIODIC_INPUT else None for m in range(N_GP_INPUTS))


def check(cfg: Any) -> RunConfig:
    """:func:`soarbench.config.validate`, then the checks only the agent code can make.

    Raises :class:`soarbench.config.ConfigError` (one line: the key, its value, what is allowed).
    """
    c = validate(cfg)
    _check_thermal(c)
    _check_physics(c)
    a = c.agent
    agent_fields_read(a)  # refuses a kind it has no rule for, in one line
    if a.kind not in SB3_KINDS and a.kind not in AGENT_BUILDERS:  # else the run FAILS at start
        raise ConfigError(_no_builder(a.kind))
    if a.kind == "gp_sarsa" and a.rollout != "none":
        from soarbench.agents.rollout import MAX_DEPTH, MAX_FULL_DEPTH, rollout_depth

        # eq. 12's depth; the full look-ahead's is capped lower (rollout.py: its memory)
        deepest = MAX_FULL_DEPTH if a.rollout == "full" else MAX_DEPTH
        try:
            depth = rollout_depth(a.gamma_r, a.gamma_thres)
        except ValueError:
            depth = MAX_DEPTH + 1
        if depth > deepest:
            full = a.rollout == "full"
            memory = "; a full look-ahead of depth 4 needs more than 24 GB" if full else ""
            raise ConfigError(
                f"agent.gamma_thres={a.gamma_thres!r} is out of range: must not give a "
                f"{'full ' if full else ''}look-ahead deeper than {deepest} levels with "
                f"agent.gamma_r={a.gamma_r} (raise it, or lower agent.gamma_r{memory})")
    if a.kind == "gp_sarsa":
        _check_gp_box(c)
        _check_gp_images(c)
    if a.kind == "expert":
        _check_expert_constants(dict(a.params))
    if a.kind in SB3_KINDS:
        why = sb3_missing_reason()
        if why:
            raise ConfigError(f"agent.kind={a.kind!r} cannot run here: {why}")
        assert a.sb3 is not None  # validate has made sure
        _check_sb3_hyperparams(a.kind, dict(a.sb3.hyperparams))
        _check_sb3_values(c, a.kind, dict(a.sb3.hyperparams))
    if a.kind == "constant":
        from soarbench.physics.glider import N_ACTIONS

        action = a.action
        ok = isinstance(action, int) and not isinstance(action, bool)
        if not (ok and action is not None and 0 <= action < N_ACTIONS):
            raise ConfigError(
                f"agent.action={a.action!r} is out of range: agent.kind=constant needs an integer "
                f"in 0..{N_ACTIONS - 1} (3 * roll_index + pitch_index; 4 flies straight)")
    return c


SB3_EXTRA = "pip install -e '.[rl]' (or: make install-rl)"
# keyword arguments of the SB3 constructor that the deep-RL runner sets itself (sb3_runner.train)
SB3_RUNNER_KWARGS = ("policy", "env", "seed", "device", "verbose")
# keyword arguments a run may not set, and why (one line each)
SB3_REFUSED_KWARGS = {
    "tensorboard_log": "SB3's TensorBoard files would go outside the run folder, and their "
                       "folder into the run's identity (a new run id for the same values); a "
                       "run's logs are its own tables (steps, episodes, evals.parquet)",
}


def _check_thermal(c: RunConfig) -> None:
    """The thermal kind builds a field (a branch in :func:`make_thermal`) that the compiled
    glider model flies (a branch in ``physics.thermal.wind_at``): a kind registered in one place
    and forgotten in another is refused in one line, not flown as still air."""
    from soarbench.physics.thermal import check_wind_kind

    field = make_thermal(c.thermal)
    if hasattr(field, "jit_params"):
        try:
            check_wind_kind(*field.jit_params())
        except ValueError as exc:
            raise ConfigError(f"thermal.kind={c.thermal.kind!r} builds a "
                              f"{type(field).__name__} whose {exc}") from None


_PHYSICS_OK: set[str] = set()  # the (thermal, airframe, env) nodes _check_physics passed


def _check_physics(c: RunConfig) -> None:
    """One step of each action from a start state (seed 0, episode 1): thermal, airframe and env
    values each within its own range can still give no finite flight together (a drag
    coefficient of 100, a 1e5 m/s core); that is bad input, found here in one line, not a run
    recorded FAILED at its first step. Passed nodes are kept, so a sweep over seeds or agents
    checks its physics once."""
    from soarbench.physics.glider import N_ACTIONS

    key = repr((c.thermal, c.airframe, c.env, c.experiment.max_steps))
    if key in _PHYSICS_OK:
        return
    bad = None
    try:
        env = make_env(c)
        for action in range(N_ACTIONS):
            env.reset(seed=0)
            obs, *_ = env.step(action)
            if not np.all(np.isfinite(obs)):
                bad = (f"the glider's state is not finite after one step of action {action} from "
                       "a start state")
                break
    except (ArithmeticError, ValueError) as exc:  # NaN states, overflow of absurd magnitudes
        bad = ("the glider's state is not finite after its first step"
               if isinstance(exc, FloatingPointError) else
               f"{type(exc).__name__} in the glider's first step: {str(exc).splitlines()[0]}")
    if bad is not None:
        raise ConfigError(
            f"the thermal, airframe and env values give no finite flight ({bad}): one of them is "
            "out of any physical range; check the values set on the command line")
    _PHYSICS_OK.add(key)


def _check_gp_box(c: RunConfig) -> None:
    """Each non-periodic GP input's box against its length scale: the box-factor tables of eq. 11
    (gp/tables.py) hold (box width) / (length scale / 50) nodes, so a box of 1e308 m or a length
    scale of 1e-300 is bad input, refused here rather than failing (or filling the memory) at a
    run's first decision."""
    from soarbench.gp.tables import MAX_TABLE_NODES, box_factor_nodes, max_box_length_scales

    lo, hi = gp_box(c, make_env(c).unwrapped.lookahead_model())
    for m, (name, l) in enumerate(zip(GP_INPUT_NAMES, c.gp.length_scales, strict=True)):
        if m == GP_PERIODIC_INPUT:  # its images need no table
            continue
        nodes = box_factor_nodes(l, lo[m], hi[m])
        if not nodes <= MAX_TABLE_NODES:
            source = ("gp.box_lo/gp.box_hi" if c.gp.box_lo is not None
                      else "the state box of env and airframe, docs/design.md section 2")
            raise ConfigError(
                f"the GP box of {name}, [{lo[m]:.6g}, {hi[m]:.6g}] ({source}), is out of range "
                f"against gp.length_scales[{m}]={l!r}: it may be at most "
                f"{max_box_length_scales():.0f} length scales wide (eq. 11's box-factor "
                f"table would hold {nodes:.3g} nodes, at most {MAX_TABLE_NODES}); shrink the box "
                f"or raise the length scale")


def _check_gp_images(c: RunConfig) -> None:
    """The periodic input's length scale against the images form's cap (gp/kernel.py,
    ``MAX_IMAGES``): a length scale of 1e9 rad asked for 1.4e9 images per side and failed (or
    filled the memory) when the agent was built."""
    from soarbench.gp.kernel import MAX_IMAGES, image_count, max_images_length_scale

    if c.gp.periodic != "images":
        return
    m = GP_PERIODIC_INPUT
    period = GP_PERIODS_RAD[m]
    assert period is not None  # the periodic input has a period
    l = c.gp.length_scales[m]
    images = image_count(l, period)
    if not images <= MAX_IMAGES:
        raise ConfigError(
            f"gp.length_scales[{m}]={l!r} ({GP_INPUT_NAMES[m]}, period 2 pi) is out of range for "
            f"gp.periodic='images': it needs {images:.3g} images per side, at most {MAX_IMAGES}; "
            f"give at most {max_images_length_scale(period, 5):.5g} rad (from 4 pi on, the kernel "
            "is flat over the circle to float64's precision anyway) or gp.periodic=wrapped")


def sb3_algorithm(kind: str):
    """The stable-baselines3 class of ``agent.kind`` (``ppo`` or ``dqn``)."""
    from stable_baselines3 import DQN, PPO

    return {"ppo": PPO, "dqn": DQN}[kind]


def _check_sb3_hyperparams(kind: str, hyperparams: dict[str, Any]) -> None:
    """Every ``agent.sb3.hyperparams`` key must be a keyword of the algorithm's constructor that
    the runner does not set itself: a misspelt one fails here, before any run is written."""
    import inspect

    algo = sb3_algorithm(kind)
    allowed = sorted(k for k in inspect.signature(algo.__init__).parameters
                     if k not in ("self", *SB3_RUNNER_KWARGS, *SB3_REFUSED_KWARGS)
                     and not k.startswith("_"))
    for key in hyperparams:
        if key in SB3_REFUSED_KWARGS:
            raise ConfigError(f"agent.sb3.hyperparams.{key} is not taken: "
                              f"{SB3_REFUSED_KWARGS[key]}")
        if key not in allowed:
            raise ConfigError(
                f"agent.sb3.hyperparams.{key} is not a keyword argument of stable-baselines3's "
                f"{algo.__name__} that a run may set; allowed: {', '.join(allowed)} (the runner "
                f"sets {', '.join(SB3_RUNNER_KWARGS)})")


def sb3_vec_env(c: RunConfig, env: Any) -> tuple[Any, Any]:
    """The vectorised env a deep-RL run of ``c`` trains on: ``env`` in a ``DummyVecEnv`` and,
    under ``agent.sb3.normalize``, SB3's ``VecNormalize`` at its defaults with the algorithm's
    gamma. Returns (the env to train on, the VecNormalize or None)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    b = c.agent.sb3
    assert b is not None  # validate has made sure
    venv = DummyVecEnv([lambda: env])
    if not b.normalize:
        return venv, None
    normalizer = VecNormalize(venv, gamma=b.hyperparams.get("gamma", 0.99))
    return normalizer, normalizer


def sb3_quiet(model: Any) -> None:
    """Give an SB3 model a logger with no outputs and no folder. At ``verbose=0`` SB3 writes
    nothing but, configuring its own at each ``learn``, makes an empty ``SB3-<date>`` folder in
    the system's temporary directory: a file outside the run folder for every attempt. (The
    logger is not saved with the model: set it again after a load.)"""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))


def _check_sb3_values(c: RunConfig, kind: str, hyperparams: dict[str, Any]) -> None:
    """The values of ``agent.sb3.hyperparams`` as SB3 checks them: a throwaway model is built
    on the run's env, wrapped as the run wraps it (:func:`sb3_vec_env`), and runs SB3's own loop
    up to and including its first update, so a value SB3's constructor refuses (``batch_size``
    > 1, ``n_steps`` > 1, a policy_kwargs it can read, ...), one refused as learning starts
    (DQN's ``train_freq=0``, a ``gamma`` VecNormalize cannot multiply by) or one refused only by
    the update (PPO's ``ent_coef`` or ``n_epochs``, DQN's ``batch_size`` or ``max_grad_norm``
    of a type it cannot use) fails here in one line, before any run is written (not as a FAILED
    run with a traceback, a rollout into training). That is PPO's first rollout of ``n_steps``
    and its ``train()``; DQN's first rollout and its update, if the run's budget reaches one
    (:func:`_dqn_first_update`; a run that never updates is checked as far as it goes). It
    writes nothing. Empty hyperparams are SB3's defaults: nothing to check. Each configuration
    is checked once per process (:data:`_SB3_CHECKED`). The generators it draws from (torch's,
    for the policy's weights and its actions) are put back as they were."""
    if not hyperparams:
        return
    import random

    import torch

    key = group_hash(c)  # what the check reads: the run's config but its seed
    if key in _SB3_CHECKED:
        return
    algo = sb3_algorithm(kind)
    torch_state, np_state, py_state = torch.get_rng_state(), np.random.get_state(), \
        random.getstate()
    given = ", ".join(f"{k}={v!r}" for k, v in hyperparams.items())
    when = ""
    try:
        venv, _ = sb3_vec_env(c, make_env(c))
        model = algo("MlpPolicy", venv, device="cpu", verbose=0, **hyperparams)
        when = " in its first rollout or update"
        sb3_quiet(model)
        assert c.agent.sb3 is not None  # validate has made sure
        steps = 1  # PPO collects a whole rollout whatever the budget, then trains once
        if kind == "dqn":
            steps = _dqn_first_update(model, c.agent.sb3.total_steps)
        model.learn(total_timesteps=steps)
    except Exception as exc:  # SB3 asserts, or raises ValueError / TypeError, as it goes
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(f"agent.sb3.hyperparams ({given}) are refused by stable-baselines3's "
                          f"{algo.__name__}{when}: {why}") from None
    finally:
        torch.set_rng_state(torch_state)
        np.random.set_state(np_state)
        random.setstate(py_state)
    _SB3_CHECKED.add(key)


# the configurations _check_sb3_values has passed in this process (a sweep's seeds share one)
_SB3_CHECKED: set[str] = set()


def _dqn_first_update(model: Any, total_steps: int) -> int:
    """The budget that takes a throwaway DQN ``model`` through the run's first update, and no
    further. SB3's loop updates after the first rollout of ``train_freq`` steps that ends past
    ``learning_starts``, if the budget reaches that rollout; where it does, the model's
    ``learning_starts`` is set to 0, so the update follows its first rollout (not thousands of
    steps later: the update's values are what is checked, not the steps before it)."""
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    freq, starts = model.train_freq, model.learning_starts
    if freq.unit != TrainFrequencyUnit.STEP or not freq.frequency > 0:
        # rollouts of whole episodes, or none (SB3 refuses it as it collects): the whole way
        return min(total_steps, starts + 1)
    if (starts // freq.frequency) * freq.frequency < total_steps:  # the run updates
        model.learning_starts = 0
    return 1


def sb3_missing_reason() -> str | None:
    """Why the deep-RL baselines cannot run here (torch or stable-baselines3 missing), or None."""
    import importlib.util

    for module, package in (("torch", "torch"), ("stable_baselines3", "stable-baselines3")):
        if importlib.util.find_spec(module) is None:
            return f"{package} is not installed; the deep-RL baselines need the extra: {SB3_EXTRA}"
    return None


def _check_expert_constants(params: dict[str, Any]) -> None:
    from soarbench.agents.expert import EXPERT_CONSTANTS

    names = ", ".join(EXPERT_CONSTANTS)
    unknown = sorted(set(params) - set(EXPERT_CONSTANTS))
    missing = [k for k in EXPERT_CONSTANTS if k not in params]
    if unknown or missing:
        raise ConfigError(f"agent.params={sorted(params)!r} is out of range: must hold exactly "
                          f"the expert's constants: {names}")
    for key, sign in EXPERT_CONSTANTS.items():
        value = params[key]
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and (sign != "positive" or value > 0)
        if not ok:
            allowed = "a finite number > 0" if sign == "positive" else "a finite number"
            raise ConfigError(f"agent.params.{key}={value!r} is out of range: must be {allowed}")


# ---------------------------------------------------------------------------------------------
# Env and agent
# ---------------------------------------------------------------------------------------------

def make_thermal(t: ThermalConfig):
    """The wind field of the ``thermal`` node: one branch per ``config.THERMAL_KINDS`` entry.

    A kind with no branch here is refused in one line (:func:`check` runs this on every job
    before anything is launched), never built as still air."""
    from soarbench.physics.thermal import StillAir, ToroidalThermal

    centre_m = (t.centre_x_m, t.centre_y_m, t.centre_alt_m)
    if t.kind == "toroidal":
        return ToroidalThermal(t.w_core_mps, t.radius_m, t.k, centre_m=centre_m)
    if t.kind == "none":  # its centre anchors the relative state, as the expert's target
        return StillAir(centre_m=centre_m)
    raise ConfigError(f"thermal.kind={t.kind!r} has no branch in soarbench.build.make_thermal: "
                      "add the wind field it builds (README, Adding a thermal model or an "
                      "airframe)")


def make_env(cfg: RunConfig):
    """``SoaringEnv`` of the config's thermal, airframe, env and experiment nodes."""
    from soarbench.env import EnvParams, SoaringEnv
    from soarbench.physics.glider import Airframe

    return SoaringEnv(make_thermal(cfg.thermal), Airframe(**asdict(cfg.airframe)),
                      EnvParams(**asdict(cfg.env)), max_steps=cfg.experiment.max_steps)


def agent_rng(seed: int) -> np.random.Generator:
    """The agent's own generator: ``default_rng(SeedSequence(seed, spawn_key=(7,)))``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(AGENT_SEED_STREAM,)))


def _make_random(cfg: RunConfig, lookahead, rng: np.random.Generator):
    from soarbench.agents.reference import RandomAgent

    return RandomAgent(rng)


def _make_expert(cfg: RunConfig, lookahead, rng: np.random.Generator):
    from soarbench.agents.reference import ExpertAgent
    from soarbench.env import EnvParams

    centre_xy_m = (cfg.thermal.centre_x_m, cfg.thermal.centre_y_m)
    return ExpertAgent(centre_xy_m, EnvParams(**asdict(cfg.env)), dict(cfg.agent.params), rng)


def _make_constant(cfg: RunConfig, lookahead, rng: np.random.Generator):
    from soarbench.agents.reference import ConstantAgent

    assert cfg.agent.action is not None  # check() has made sure
    return ConstantAgent(cfg.agent.action, rng)


def _make_gp_sarsa(cfg: RunConfig, lookahead, rng: np.random.Generator):
    from soarbench.agents.sarsa import GPSarsaAgent
    from soarbench.gp import ExactGP, SparseGP, SquaredExponential

    a, g = cfg.agent, cfg.gp
    kernel = SquaredExponential(
        list(g.length_scales), g.signal_var,
        periods=list(GP_PERIODS_RAD),
        periodic=g.periodic,
    )
    lo, hi = gp_box(cfg, lookahead)
    gp: ExactGP | SparseGP
    loader: Any
    if a.gp_kind == "exact":
        gp = ExactGP(kernel, g.noise_var, lo, hi, check_every=g.check_every)
        loader = ExactGP.from_state_dict
    else:
        beta_tol = g.noise_var if a.beta_tol is None else a.beta_tol
        gp = SparseGP(
            kernel, g.noise_var, lo, hi, budget=a.sparse_budget, beta_tol=beta_tol,
            score=a.sparse_score, check_every=g.check_every,
        )
        loader = SparseGP.from_state_dict
    return GPSarsaAgent(
        gp=gp, gp_loader=loader, lookahead=lookahead, alpha=a.alpha, gamma=a.gamma, lam=a.lam,
        selection=a.selection, rollout=a.rollout, epsilon=a.epsilon, tau_steps=a.tau_steps,
        time_clock=a.time_clock, gamma_r=a.gamma_r, gamma_thres=a.gamma_thres,
        level_gain=a.level_gain, prior_mean=g.prior_mean, info_scale=a.info_scale, rng=rng,
    )


# The one table of step-by-step agents: agent.kind -> builder(cfg, lookahead, rng) -> agent. Every
# kind of config.AGENT_KINDS has an entry here but the deep-RL ones (SB3_KINDS: sb3_runner builds
# them); check() refuses, before anything is launched, a kind with neither (tests/test_config.py
# holds the two lists equal). A builder turns config values into plain constructor arguments.
AGENT_BUILDERS: dict[str, Callable[[RunConfig, Any, np.random.Generator], Any]] = {
    "gp_sarsa": _make_gp_sarsa,
    "random": _make_random,
    "expert": _make_expert,
    "constant": _make_constant,
}


def _no_builder(kind: str) -> str:
    return (f"agent.kind={kind!r} has no builder in soarbench.build.AGENT_BUILDERS (the table "
            "make_agent reads): add the function that makes its agent (README, Adding an agent)")


def make_agent(cfg: RunConfig, lookahead):
    """The configured agent, planning on ``lookahead`` (the env's ``lookahead_model()``): the
    builder of its ``agent.kind`` in :data:`AGENT_BUILDERS`, with the agent's own generator."""
    a = cfg.agent
    if a.kind in SB3_KINDS:
        raise ValueError(f"agent.kind={a.kind!r} is a deep-RL baseline: it trains in SB3's own "
                         "loop (soarbench.sb3_runner), not as a step-by-step agent")
    builder = AGENT_BUILDERS.get(a.kind)
    if builder is None:  # never build a learner for a kind this table does not know
        raise ValueError(_no_builder(a.kind))
    return builder(cfg, lookahead, agent_rng(cfg.seed))


def gp_box(cfg: RunConfig, lookahead) -> tuple[np.ndarray, np.ndarray]:
    """(lo (5,), hi (5,)): eq. 9's integration box, ``gp.box_lo``/``gp.box_hi`` when the config
    sets them, else the look-ahead model's state box."""
    if cfg.gp.box_lo is not None and cfg.gp.box_hi is not None:
        return np.asarray(cfg.gp.box_lo, dtype=float), np.asarray(cfg.gp.box_hi, dtype=float)
    return lookahead.state_box()


def make_env_and_agent(cfg: RunConfig):
    """``(env, agent)`` of one run: the agent plans on the env's own look-ahead model."""
    env = make_env(cfg)
    return env, make_agent(cfg, env.unwrapped.lookahead_model())


# ---------------------------------------------------------------------------------------------
# Restoring an agent from a run
# ---------------------------------------------------------------------------------------------

def restore_agent(agent, arrays: dict, meta: dict, run_path: str | Path) -> None:
    """``agent.load_state_dict(arrays, meta)``, with one clear line for an incompatible checkpoint
    (written by another soarbench version, or by another agent kind)."""
    try:
        agent.load_state_dict(arrays, meta)
    except (KeyError, ValueError) as exc:
        raise CheckpointError(
            f"{run_path}: its checkpoint cannot be restored by this soarbench ({exc!r}); it was "
            "written by another version or agent: rerun with --force to recompute") from exc


def load_agent(run_path: str | Path):
    """The agent of a run as it stood after its last finished episode (from the checkpoint)."""
    from soarbench.store import RunStore, load_config

    cfg = load_config(run_path)
    store = RunStore(run_path)
    ckpt = store.load_checkpoint()
    if ckpt is None:
        done = store.record.get("episodes_done") or 0
        why = (f"its checkpoint/ is missing, though {done} episode(s) are done" if done
               else "no checkpoint yet (no finished episode)")
        raise FileNotFoundError(f"{run_path}: {why}")
    agent = make_agent(cfg, make_env(cfg).unwrapped.lookahead_model())
    arrays, meta, _ = ckpt
    restore_agent(agent, arrays, meta, run_path)
    return agent
