"""Agents: the GP-SARSA(lambda) learners of the paper and the reference policies.

### Agent protocol
- ``begin_episode(obs, info) -> int``: the first action of an episode.
- ``observe(reward, obs, info, terminal, truncated) -> int | None``: one learning step for the
  transition just taken; the next action, or None once the episode has ended.
- ``last_decision``: dict with q_value, info_value, omega, decision_ms (and n_train, sim_ms,
  kernel_ms, gain_ms for the learners) of the decision that chose the action now being taken.
- ``n_obs`` (state-actions visited, all episodes), ``bv_size`` (points kept).
- ``state_dict() -> (arrays, meta)`` and ``load_state_dict(arrays, meta)``, bit for bit.

Agents are built from a config by :mod:`soarbench.build` (``AGENT_BUILDERS``: one builder per
``agent.kind``); the presets are the YAMLs under ``soarbench/conf/agent/``, each holding only what
differs from ``soarbench.config.AgentConfig``. Adding one: the README's "Adding an agent".
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

NAN = float("nan")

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


def empty_decision(decision_ms: float = NAN) -> dict:
    """The decision record of an agent that has no value, information or weight to report."""
    return {"q_value": NAN, "info_value": NAN, "omega": NAN, "greedy_action": -1,
            "info_action": -1, "decision_ms": decision_ms, "n_train": 0}
