"""GP-SARSA(lambda) with information-directed exploration (paper Algorithm 1, sections 2-6).

### Description
SARSA(lambda) with replacing traces whose value function Q is a Gaussian process over
x = [r_therm_m, psi_therm_rad, airspeed_mps, roll_cmd, pitch_cmd]. The training inputs are the
visited state-actions; their targets y are the Q estimates, moved by the TD error along the trace.

### One step (Algorithm 1, in its order; ``observe``)
1. e(s, a) = 1 (the point (s, a) is not stored yet: it joins with trace 1 in step 4).
2. delta = r - Q_a, Q_a the GP mean at (s, a) when a was chosen (line 9).
3. Unless s' is terminal: choose a' at s' with the GP as it stands, not yet holding (s, a)
   (lines 10-18), and delta += gamma Qbar(s', a') (line 19).
4. Append (s, a) with Q_a as its first target (lines 20-31). Sparse GP: the point is offered and
   may be rejected by the novelty test; a rejected point has no trace, so its credit is dropped.
5. y += alpha delta e over all stored points, the new one included (line 32), so the new point's
   own target becomes Q_a + alpha delta, as in tabular SARSA.
6. e *= gamma lambda (line 36).

### Action selection
- ``"energy"`` (eGP): J = Qhat + w_e Ihat (eqs. 13-14, 17-19).
- ``"time"`` (iGP): J = Qhat + w_t Ihat (eqs. 15-16), the clock counting steps within the episode
  (``time_clock="episode"``) or since the trial began (``"trial"``).
- ``"epsilon"``: epsilon-greedy on Qbar; no information value.
Ihat comes from the full (eq. 12, Fig. 1) or greedy (eq. 20) look-ahead, or is zero (``"none"``).

### Episode boundaries (decisions where the paper is silent)
- The first action of an episode is chosen by the same rule at the start state (clock i = 0), and
  its Q_a is the GP mean there (Algorithm 1 line 5 does not say how).
- Terminal step (crash, success, lateral exit): no bootstrap. Truncation (step cap): the episode
  is cut, not ended, so a' is chosen by the policy at s' and delta bootstraps on Qbar(s', a');
  that action is never taken and ``last_decision`` keeps the decision of the action taken.
- Traces restart at zero each episode (line 4).

### Reported per decision (``last_decision``)
q_value (Qbar of the chosen action), info_value (raw I_total of it), omega (w_e or w_t, before
info_scale), greedy_action (the arg-max of Qbar alone) and info_action (the arg-max of I_total
alone), each -1 when tied or undefined, so a log shows where the information term changed the
choice; n_train (points in the GP at the decision), decision_ms, and its split sim_ms / kernel_ms /
gain_ms.
"""

from __future__ import annotations

import time

import numpy as np

from soarbench.agents.rollout import (
    check_full_depth,
    full_information_values,
    gp_inputs,
    greedy_information_values,
    rollout_depth,
)
from soarbench.agents.selection import (
    argmax_random_ties,
    energy_weight,
    epsilon_greedy,
    objective,
    time_weight,
    unique_argmax,
)
from soarbench.agents.values import ActionValues
from soarbench.gp import SparseGP

SELECTIONS = ("energy", "time", "epsilon")
ROLLOUTS = ("full", "greedy", "none")
CLOCKS = ("episode", "trial")
LEVEL_GAINS = ("joint", "sum")  # these four are config.py's (tests/test_config.py)
NAN = float("nan")
LOOKAHEAD_FOLD_EVERY = 32  # adds between folds of a look-ahead learner's GP buffer (exact.py)


def _nan_to_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in d.items()}


def _none_to_nan(d: dict) -> dict:
    return {k: (NAN if v is None else v) for k, v in d.items()}


class GPSarsaAgent:
    """Algorithm 1 over a GP (exact or sparse) built by the caller.

    Parameters
    ----------
    gp : an empty ``ExactGP`` or ``SparseGP`` over the 5-D inputs.
    gp_loader : ``ExactGP.from_state_dict`` or ``SparseGP.from_state_dict``, to restore it.
    lookahead : the no-wind ``LookaheadModel`` (batched step, relative_state, action_commands).
    alpha, gamma, lam : SARSA step size, discount, trace decay.
    selection, rollout : see the module docstring.
    epsilon, tau_steps, time_clock : epsilon-greedy rate; time weight constant and clock.
    gamma_r, gamma_thres, level_gain : look-ahead discount, depth threshold, level gain kind.
    rng : the agent's own generator (ties, epsilon draws).
    """

    def __init__(
        self,
        *,
        gp,
        gp_loader,
        lookahead,
        alpha: float,
        gamma: float,
        lam: float,
        selection: str = "energy",
        rollout: str = "full",
        epsilon: float = 0.01,
        tau_steps: float = 100.0,
        time_clock: str = "episode",
        gamma_r: float = 0.5,
        gamma_thres: float = 0.2,
        level_gain: str = "joint",
        prior_mean: float = 0.0,
        info_scale: float = 1.0,
        rng: np.random.Generator,
    ):
        for value, allowed, name in (
            (selection, SELECTIONS, "selection"),
            (rollout, ROLLOUTS, "rollout"),
            (time_clock, CLOCKS, "time_clock"),
        ):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        if level_gain not in LEVEL_GAINS:
            raise ValueError(f"level_gain must be one of {LEVEL_GAINS}, got {level_gain!r}")
        self.gp = gp
        self._gp_loader = gp_loader
        self.model = lookahead
        self.commands = np.asarray(lookahead.action_commands, dtype=float)
        self.q_model = ActionValues(gp.kernel, self.commands)
        self.alpha, self.gamma, self.lam = float(alpha), float(gamma), float(lam)
        self.selection, self.rollout = selection, rollout
        self.epsilon, self.tau_steps, self.time_clock = float(epsilon), float(tau_steps), time_clock
        self.gamma_r, self.level_gain = float(gamma_r), level_gain
        self.depth = rollout_depth(gamma_r, gamma_thres) if rollout != "none" else 0
        if rollout == "full":
            check_full_depth(self.depth)
        # The GP models y - m0 (zero mean), Qbar adds m0 back; m0 = 0 (the paper) skips both.
        self.prior_mean = float(prior_mean)
        self.info_scale = float(info_scale)  # 0: the zero-information twin (J = Qhat)
        self.rng = rng
        self.sparse = isinstance(gp, SparseGP)
        if self.selection != "epsilon" and self.rollout != "none":
            # every decision asks for look-ahead gains: K_y^-1 and B grouped by command (the
            # last two inputs) so the products need no gathers; the gains take the GP's
            # low-rank buffer as it is, so an add folds into the N x N arrays only every
            # LOOKAHEAD_FOLD_EVERY adds (the learning step's fold, amortised)
            gp.group_by((3, 4))
            gp.set_flush_every(LOOKAHEAD_FOLD_EVERY)
        # learning state
        self.trace = np.zeros(0)
        self.n_obs = 0
        self.steps_total = 0
        self.step_in_episode = 0
        self.in_episode = False
        self._x = np.zeros(5)  # GP input of the state-action being taken
        self._qa = 0.0  # its Q estimate when chosen
        self.last_decision = self._empty_decision()

    # ----------------------------------------------------------------------------------------
    @property
    def bv_size(self) -> int:
        """Points kept in the GP."""
        return int(self.gp.n)

    @staticmethod
    def _empty_decision() -> dict:
        keys = ("q_value", "info_value", "omega", "decision_ms", "sim_ms", "kernel_ms", "gain_ms")
        return {k: NAN for k in keys} | {"n_train": 0, "greedy_action": -1, "info_action": -1}

    def q_values(self, rel_states: np.ndarray) -> np.ndarray:
        """Qbar (m, 9) of the 9 actions at each relative state."""
        q = self.q_model(self.gp, rel_states)
        return q + self.prior_mean if self.prior_mean else q

    def _weight(self, info: dict) -> float:
        if self.selection == "energy":
            return energy_weight(
                info["alt_m"], info["box_m"], info["energy_jpkg"], info["energy_max_jpkg"]
            )
        clock = self.step_in_episode if self.time_clock == "episode" else self.steps_total
        return time_weight(clock, self.tau_steps)

    def evaluate(self, obs: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray, float, dict]:
        """Qbar (9,), I_total (9,), the weight and timings at a state, without choosing."""
        timing = {"sim_ms": 0.0, "kernel_ms": 0.0, "gain_ms": 0.0}
        t0 = time.perf_counter()
        q = self.q_values(np.asarray(obs, dtype=float)[None, :3])[0]
        timing["kernel_ms"] = 1e3 * (time.perf_counter() - t0)
        if self.selection == "epsilon":
            return q, np.full(q.shape, NAN), NAN, timing
        weight = self._weight(info)
        state = np.asarray(info["state"], dtype=float)
        if self.rollout == "full":
            info_values, t = full_information_values(
                self.gp, self.model, state, self.depth, self.gamma_r, self.level_gain
            )
        elif self.rollout == "greedy":
            t0 = time.perf_counter()
            info_values, t = greedy_information_values(
                self.gp, self.model, state, self.depth, self.gamma_r, weight, self.q_values,
                self.rng,
            )
            t["kernel_ms"] = 1e3 * (time.perf_counter() - t0) - t["sim_ms"] - t["gain_ms"]
        else:
            info_values, t = np.zeros(q.shape), {}
        for k, v in t.items():
            timing[k] += v
        return q, info_values, weight, timing

    def _decide(self, obs: np.ndarray, info: dict) -> tuple[int, float, dict]:
        """Lines 10-18: the action at (obs, info), its Qbar, and the decision record."""
        t0 = time.perf_counter()
        q, info_values, weight, timing = self.evaluate(obs, info)
        if not np.all(np.isfinite(q)) or np.any(np.isinf(info_values)):
            # a diverged GP would otherwise pick index 0 (a dive) forever and look like a result
            raise FloatingPointError(
                f"GP values are not finite at N = {self.gp.n} points (Qbar {q.tolist()}); "
                "the targets diverged: raise gp.noise_var or lower agent.alpha")
        if self.selection == "epsilon":
            action, _ = epsilon_greedy(q, self.epsilon, self.rng)
        else:
            scaled = weight * self.info_scale if self.info_scale != 1.0 else weight
            action = int(argmax_random_ties(objective(q, info_values, scaled), self.rng))
        record = {
            "q_value": float(q[action]),
            "info_value": float(info_values[action]),
            "omega": float(weight),
            "greedy_action": unique_argmax(q),
            "info_action": unique_argmax(info_values),
            "decision_ms": 1e3 * (time.perf_counter() - t0),
            **timing,
            "n_train": int(self.gp.n),
        }
        return int(action), float(q[action]), record

    def _input(self, obs: np.ndarray, action: int) -> np.ndarray:
        return gp_inputs(np.asarray(obs, dtype=float)[:3], self.commands[action : action + 1])[0]

    # ---------------------------------------------------------------------- Agent protocol
    def begin_episode(self, obs: np.ndarray, info: dict) -> int:
        """Line 4-5: traces to zero, the first action by the policy at the start state."""
        self.trace = np.zeros(self.gp.n)
        self.step_in_episode = 0
        action, self._qa, self.last_decision = self._decide(obs, info)
        self._x = self._input(obs, action)
        self.in_episode = True
        return action

    def observe(
        self, reward: float, obs: np.ndarray, info: dict, terminal: bool, truncated: bool
    ) -> int | None:
        """One Algorithm-1 step for the transition just taken; the next action or None."""
        if not self.in_episode:
            raise RuntimeError("observe() called outside an episode: call begin_episode() first")
        self.step_in_episode += 1
        self.steps_total += 1
        delta = float(reward) - self._qa  # line 9
        action = None
        if not terminal:  # lines 10-19, with the GP not yet holding (s, a)
            action, q_next, record = self._decide(obs, info)
            delta += self.gamma * q_next
        self._store_and_update(self._x, self._qa, delta)  # lines 20-32
        self.trace *= self.gamma * self.lam  # line 36
        if terminal or truncated:
            self.in_episode = False
            return None
        assert action is not None  # not terminal: chosen above
        self.last_decision = record
        self._x, self._qa = self._input(obs, action), q_next
        return action

    def _store_and_update(self, x: np.ndarray, qa: float, delta: float) -> None:
        """Append (s, a) with target Q_a and trace 1 (lines 20-31), then y += alpha delta e."""
        self.n_obs += 1
        if self.prior_mean:
            qa = qa - self.prior_mean  # the GP holds targets relative to the prior mean
        if not self.sparse:
            self.trace = np.append(self.trace, 1.0)
            # add and move every target in one pass over K_y^-1 (ExactGP.learn)
            self.gp.learn(x, qa, self.alpha * delta * self.trace)
            return
        # add, maybe delete, and move the targets of the points kept (SparseGP.learn)
        admitted, removed = self.gp.learn(x, qa, self.alpha * delta * np.append(self.trace, 1.0))
        if admitted:
            self.trace = np.append(self.trace, 1.0)
        if removed is not None:
            self.trace = np.delete(self.trace, removed)

    # ---------------------------------------------------------------------- persistence
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict]:
        """Arrays (GP state prefixed ``gp/``, trace, current input) and JSON-able meta."""
        arrays = {f"gp/{k}": np.asarray(v) for k, v in self.gp.state_dict().items()}
        arrays["trace"] = self.trace.copy()
        arrays["x"] = self._x.copy()
        arrays["qa"] = np.array([self._qa])
        meta = {
            "kind": "gp_sarsa",
            "sparse": self.sparse,
            "rng": self.rng.bit_generator.state,
            "n_obs": self.n_obs,
            "steps_total": self.steps_total,
            "step_in_episode": self.step_in_episode,
            "in_episode": self.in_episode,
            "last_decision": _nan_to_none(self.last_decision),
        }
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Restore bit for bit what ``state_dict`` saved (the configuration is make_agent's)."""
        if meta.get("kind") != "gp_sarsa" or bool(meta["sparse"]) != self.sparse:
            raise ValueError("checkpoint is not of this agent's kind")
        self.gp = self._gp_loader(
            {k[3:]: np.asarray(v) for k, v in arrays.items() if k.startswith("gp/")}
        )
        self.trace = np.array(arrays["trace"], dtype=float)
        self._x = np.array(arrays["x"], dtype=float)
        self._qa = float(np.asarray(arrays["qa"])[0])
        self.rng.bit_generator.state = meta["rng"]
        self.n_obs = int(meta["n_obs"])
        self.steps_total = int(meta["steps_total"])
        self.step_in_episode = int(meta["step_in_episode"])
        self.in_episode = bool(meta["in_episode"])
        self.last_decision = _none_to_nan(meta["last_decision"])
