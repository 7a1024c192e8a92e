"""Agents: the GP-SARSA(lambda) learners of the paper and two reference policies.

### Agent protocol
- ``begin_episode(obs, info) -> int``: the first action of an episode.
- ``observe(reward, obs, info, terminal, truncated) -> int | None``: one learning step for the
  transition just taken; the next action, or None once the episode has ended.
- ``last_decision``: dict with q_value, info_value, omega, decision_ms (and n_train, sim_ms,
  kernel_ms, gain_ms for the learners) of the decision that chose the action now being taken.
- ``n_obs`` (state-actions visited, all episodes), ``bv_size`` (points kept).
- ``state_dict() -> (arrays, meta)`` and ``load_state_dict(arrays, meta)``, bit for bit.

### Presets
``AGENT_PRESETS`` holds every ``AgentConfig`` field of each named agent (docs/design.md section 3);
``conf/agent/<name>.yaml`` is written from it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from soarbench.config import AgentConfig

# The agent's generator: SeedSequence(seed, spawn_key=(7,)). The spawn key keeps it apart from
# every start-state stream default_rng([seed, episode]) of the env (an entropy-only sequence).
AGENT_SEED_STREAM = 7


class Agent(Protocol):
    last_decision: dict
    n_obs: int

    @property
    def bv_size(self) -> int: ...

    def begin_episode(self, obs: np.ndarray, info: dict) -> int: ...

    def observe(
        self, reward: float, obs: np.ndarray, info: dict, terminal: bool, truncated: bool
    ) -> int | None: ...

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict]: ...

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict) -> None: ...


def _preset(name: str, **overrides: Any) -> dict[str, Any]:
    fields = {}
    for f in dataclasses.fields(AgentConfig):
        if f.default_factory is not dataclasses.MISSING:
            fields[f.name] = f.default_factory()
        else:
            fields[f.name] = f.default
    return fields | {"name": name} | overrides


def _expert_constants() -> dict[str, float]:
    """The keyword constants of ``expert_action`` with their defaults (kept in sync by reading)."""
    import inspect

    from soarbench.physics.expert import expert_action

    sig = inspect.signature(expert_action).parameters.values()
    return {p.name: p.default for p in sig if p.kind is inspect.Parameter.KEYWORD_ONLY}


AGENT_PRESETS: dict[str, dict[str, Any]] = {
    "egp_full": _preset("egp_full", selection="energy", rollout="full", gp_kind="exact"),
    "igp_full": _preset(
        "igp_full", selection="time", rollout="full", gp_kind="exact", tau_steps=100.0
    ),
    "egp_greedy": _preset("egp_greedy", selection="energy", rollout="greedy", gp_kind="exact"),
    "sparse_egp": _preset(
        "sparse_egp", selection="energy", rollout="full", gp_kind="sparse", sparse_budget=1000,
        beta_tol=None,
    ),
    "epsilon_greedy": _preset(
        "epsilon_greedy", selection="epsilon", rollout="none", gp_kind="exact", epsilon=0.01
    ),
    "random": _preset("random", kind="random", selection="epsilon", rollout="none"),
    "expert": _preset(
        "expert", kind="expert", selection="epsilon", rollout="none", params=_expert_constants()
    ),
}


def make_agent(cfg, lookahead) -> Agent:
    """Build the agent of ``cfg.agent`` for the env whose look-ahead model is ``lookahead``.

    Every generator derives from ``cfg.seed``: the agent's own is
    ``default_rng(SeedSequence(seed, spawn_key=(7,)))``, independent of the env's start streams.
    """
    a = cfg.agent
    seq = np.random.SeedSequence(int(cfg.seed), spawn_key=(AGENT_SEED_STREAM,))
    rng = np.random.default_rng(seq)
    if a.kind == "random":
        from soarbench.agents.reference import RandomAgent

        return RandomAgent(rng)
    if a.kind == "expert":
        from soarbench.agents.reference import ExpertAgent
        from soarbench.env import EnvParams

        env_params = EnvParams(
            **{f.name: getattr(cfg.env, f.name) for f in dataclasses.fields(EnvParams)}
        )
        centre = (cfg.thermal.centre_x_m, cfg.thermal.centre_y_m)
        return ExpertAgent(centre, env_params, dict(a.params), rng)
    if a.kind != "gp_sarsa":
        raise ValueError(f"agent.kind must be gp_sarsa, random or expert, got {a.kind!r}")

    from soarbench.agents.sarsa import GPSarsaAgent
    from soarbench.gp import ExactGP, SparseGP, SquaredExponential

    g = cfg.gp
    kernel = SquaredExponential(
        list(g.length_scales), g.signal_var, periods=[None, 2.0 * np.pi, None, None, None],
        periodic=g.periodic,
    )
    lo, hi = lookahead.state_box()
    if a.gp_kind == "exact":
        gp = ExactGP(kernel, g.noise_var, lo, hi, check_every=g.check_every)
        loader = ExactGP.from_state_dict
    elif a.gp_kind == "sparse":
        beta_tol = g.noise_var if a.beta_tol is None else a.beta_tol
        gp = SparseGP(
            kernel, g.noise_var, lo, hi, budget=a.sparse_budget, beta_tol=beta_tol,
            score=a.sparse_score, check_every=g.check_every,
        )
        loader = SparseGP.from_state_dict
    else:
        raise ValueError(f"agent.gp_kind must be exact or sparse, got {a.gp_kind!r}")
    return GPSarsaAgent(
        gp=gp,
        gp_loader=loader,
        lookahead=lookahead,
        alpha=a.alpha,
        gamma=a.gamma,
        lam=a.lam,
        selection=a.selection,
        rollout=a.rollout,
        epsilon=a.epsilon,
        tau_steps=a.tau_steps,
        time_clock=a.time_clock,
        gamma_r=a.gamma_r,
        gamma_thres=a.gamma_thres,
        level_gain=a.level_gain,
        rng=rng,
    )
