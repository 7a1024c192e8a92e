"""Reference policies that do not learn: a uniform random pilot, a scripted expert, constants.

### Description
Both follow the Agent protocol of the learners so the runner, store and report treat them alike.

- ``RandomAgent``: every action uniform over the 9 from the agent's own seeded generator; a
  floor that any learner should beat.
- ``ExpertAgent``: wraps ``soarbench.agents.expert.expert_action`` (a scripted thermalling
  pilot that knows the thermal centre, docs/physics.md section 6); a ceiling of sorts.
- ``ConstantAgent``: one fixed action, whatever it sees (``agent=constant_straight`` and the other
  ``constant_*`` presets). The trivial policies a learner must beat on any honest measure: flying
  straight through the core scores well on the paper's energy gain per step.

### Reported per decision
q_value, info_value and omega are NaN (not defined); decision_ms is timed; ``n_obs`` counts the
steps taken (the state-actions a learner would have offered its GP); ``bv_size`` is 0.
"""

from __future__ import annotations

import time

import numpy as np

from soarbench import config
from soarbench.agents import NAN, empty_decision
from soarbench.physics.glider import N_ACTIONS


class _ReferenceAgent:
    """Protocol plumbing shared by the reference policies; subclasses implement ``_act`` and set
    ``kind`` to their config's ``agent.kind`` (the checkpoint records it, and the checked loader
    calls a run whose checkpoint names another kind BROKEN)."""

    kind: str  # each subclass's own: its config's agent.kind
    bv_size = 0

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        kind = cls.__dict__.get("kind")
        if not isinstance(kind, str):  # else its runs end BROKEN
            raise TypeError(f"{cls.__name__} must set its class attribute kind to its config's "
                            "agent.kind (the kind its checkpoint records)")
        if kind not in config.REFERENCE_KINDS:  # else the report calls it a learner
            raise TypeError(f"{cls.__name__}.kind {kind!r} is not in "
                            "soarbench.config.REFERENCE_KINDS: add it there (the report shows "
                            "reference policies apart from the learners, not learning)")

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.n_obs = 0
        self.in_episode = False
        self.last_decision = self._record(NAN)

    @staticmethod
    def _record(decision_ms: float) -> dict:
        return empty_decision(decision_ms)

    def _act(self, obs: np.ndarray, info: dict) -> int:
        raise NotImplementedError

    def _decide(self, obs: np.ndarray, info: dict) -> int:
        t0 = time.perf_counter()
        action = int(self._act(obs, info))
        self.last_decision = self._record(1e3 * (time.perf_counter() - t0))
        return action

    def begin_episode(self, obs: np.ndarray, info: dict) -> int:
        self.in_episode = True
        return self._decide(obs, info)

    def observe(
        self, reward: float, obs: np.ndarray, info: dict, terminal: bool, truncated: bool
    ) -> int | None:
        if not self.in_episode:
            raise RuntimeError("observe() called outside an episode: call begin_episode() first")
        self.n_obs += 1
        if terminal or truncated:
            self.in_episode = False
            return None
        return self._decide(obs, info)

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict]:
        meta = {"kind": self.kind, "rng": self.rng.bit_generator.state, "n_obs": self.n_obs,
                "in_episode": self.in_episode}
        return {}, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        if meta.get("kind") != self.kind:
            raise ValueError(f"checkpoint of kind {meta.get('kind')!r}, agent is {self.kind!r}")
        self.rng.bit_generator.state = meta["rng"]
        self.n_obs = int(meta["n_obs"])
        self.in_episode = bool(meta["in_episode"])


class RandomAgent(_ReferenceAgent):
    """Uniform over the 9 actions."""

    kind = "random"

    def _act(self, obs: np.ndarray, info: dict) -> int:
        return int(self.rng.integers(N_ACTIONS))


class ExpertAgent(_ReferenceAgent):
    """The scripted thermalling pilot of ``soarbench.agents.expert``.

    Parameters
    ----------
    centre_xy_m : the thermal centre (x east, y north) the expert steers by.
    env_params : the task's ``EnvParams`` (rate commands, limits, step length).
    constants : keyword constants of ``expert_action`` (from ``cfg.agent.params``).
    rng : unused by the policy; kept so that every agent carries a seeded generator.
    """

    kind = "expert"

    def __init__(self, centre_xy_m, env_params, constants: dict, rng: np.random.Generator):
        super().__init__(rng)
        from soarbench.agents.expert import expert_action

        self._expert_action = expert_action
        self.centre_xy_m = np.asarray(centre_xy_m, dtype=float)
        self.env_params = env_params
        self.constants = dict(constants)

    def _act(self, obs: np.ndarray, info: dict) -> int:
        return int(
            self._expert_action(info["state"], self.centre_xy_m, self.env_params, **self.constants)
        )


class ConstantAgent(_ReferenceAgent):
    """The same action at every step.

    Parameters
    ----------
    action : 0..8 = 3 * roll_index + pitch_index (4: straight; 5: straight, pitch up; 8: roll
        right and pitch up, a hard right turn once the bank saturates).
    rng : unused by the policy; kept so that every agent carries a seeded generator.
    """

    kind = "constant"

    def __init__(self, action: int, rng: np.random.Generator):
        if not 0 <= int(action) < N_ACTIONS:
            raise ValueError(f"action must be in 0..{N_ACTIONS - 1}, got {action!r}")
        super().__init__(rng)
        self.action = int(action)

    def _act(self, obs: np.ndarray, info: dict) -> int:
        return self.action
