"""Read this first: Algorithm 1 of the paper (eGP-SARSA(lambda)) in one file, by dense solves.

### What this file is
The learner of Chung, Lawrance & Sukkarieh (IJRR 2015) written top to bottom as the paper states
it. Nothing is carried from one step to the next but the training set (X, y) and the trace:
every decision builds K_y = K(X, X) + sigma_n^2 I afresh and factorises it with
``scipy.linalg.cho_factor``, and every information gain is literally V(X) - V(X u S) of eqs.
9-10, with the union's K_y factorised again. It costs O(N^3) per candidate set, so it is for
reading and for checking, not for running the protocol: tests/test_dense.py drives the fast
agent through the env and asserts that this one makes the same choices with the same TD targets
and the same values. It speaks the same agent protocol (soarbench/agents/__init__.py).

### Map: paper -> here -> the fast path doing the same thing fast
- Algorithm 1 lines 4-5 (new episode): ``DenseGPSarsa.begin_episode``
  -> agents/sarsa.py ``GPSarsaAgent.begin_episode``.
- Lines 7-9, 19, 28-32, 36-37 (one SARSA(lambda) step): ``DenseGPSarsa.observe``
  -> ``GPSarsaAgent.observe`` and gp/exact.py ``ExactGP.learn`` (O(N^2) bordered inverse).
- Lines 10-18 (choose a'): ``DenseGPSarsa.decide`` -> ``GPSarsaAgent._decide``.
- Eq. 6 (Qbar, line 11): ``DenseGP.mean`` -> agents/values.py ``ActionValues`` (kernel split
  into state and action factors) over ``ExactGP.alpha`` (kept up to date incrementally).
- Eq. 8 (kernel): soarbench/gp/kernel.py ``SquaredExponential``, shared by both paths.
- Eqs. 9, 11 (variance volume): ``DenseGP.volume`` and ``box_integrals``, by quadrature of the
  variance over the box -> gp/infogain.py (the closed form of eq. 11) and
  ``ExactGP.variance_volume``. Quadrature is independent of the closed form: the test checks it.
- Eq. 10 (information gain): ``DenseGP.gain`` -> ``ExactGP.information_gain`` (single points)
  and ``ExactGP.joint_information_gain`` (sets), as tr((C_SS + sigma_n^2 I)^-1 M_SS).
- Eq. 12 with Fig. 1 (full look-ahead, line 12): ``full_information_values``
  -> agents/rollout.py ``full_information_values`` (batched levels, gp/factored.py products).
- Eq. 12 along eq. 20 / Fig. 2 (greedy look-ahead): ``greedy_information_values``
  -> rollout.py ``greedy_information_values``.
- Eq. 12's depth p: ``rollout_depth`` -> rollout.py ``rollout_depth``.
- Eqs. 13-14 (normalisation, lines 15-16): ``normalise`` -> agents/selection.py ``normalise``.
- Eq. 15 (time weight, iGP): ``time_weight`` -> selection.py ``time_weight``.
- Eqs. 18-19 (energy weight, line 14): ``energy_weight`` -> selection.py ``energy_weight``.
- Eqs. 16-17 and line 18 (J and its arg-max): ``DenseGPSarsa.decide`` with
  ``argmax_random_ties`` -> selection.py ``objective`` and ``argmax_random_ties``.
- Section 8 baseline (epsilon-greedy): ``epsilon_greedy`` -> selection.py ``epsilon_greedy``.

Not here: sparsification (lines 20-27, section 6.2; gp/sparse.py) and online hyperparameter
retraining (lines 33-35; the paper fits them offline, gp/hypers.py).

### Where the paper is silent (the same choices as the fast path; agents/sarsa.py lists them)
- The first action of an episode is chosen by lines 10-18 at the start state, and its Q_a is
  Qbar there (line 5 does not say how).
- A terminal step (crash, success, lateral exit) does not bootstrap. A truncated one (step cap)
  does: a' is chosen at s' and delta += gamma Qbar(s', a'), though a' is never taken.
- (s, a) joins the training set after a' is chosen: the decision at s' sees the GP without it.
- Ties in an arg-max are broken uniformly at random by the agent's generator, drawn from only
  when there is a tie (one uniform key per action; the tied action with the largest key wins) and
  by the epsilon rule (one uniform, then one integer when exploring). With the same seed this file
  therefore draws the same numbers, in the same order, as the fast path.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from soarbench.agents.selection import TIE_ATOL  # what counts as a tie: one definition for both
from soarbench.gp.kernel import SquaredExponential

SELECTIONS = ("energy", "time", "epsilon")
ROLLOUTS = ("full", "greedy", "none")
CLOCKS = ("episode", "trial")
LEVEL_GAINS = ("joint", "sum")
NAN = float("nan")

# Quadrature nodes per input dimension for the box integrals of eqs. 9 and 11. The integrand of
# one dimension is a product of two Gaussians spanning a few length scales of the box: 128
# Gauss-Legendre nodes integrate it to rounding. On the bearing (one full period) the trapezoid
# rule is exponentially accurate for the smooth periodic-images kernel; the paper-literal wrapped
# kernel has a kink at the antipode, where the rule is only second order, hence many more nodes
# (its information values then agree with the closed form to about 3e-10).
LEGENDRE_NODES = 128
PERIODIC_NODES_IMAGES = 128
PERIODIC_NODES_WRAPPED = 4096


# ---------------------------------------------------------------------------------------------
# The GP of one decision (eqs. 6-11), built from scratch
# ---------------------------------------------------------------------------------------------

def covariance(kernel: SquaredExponential, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Eq. 8: k(A_i, B_j) = sigma_f^2 prod_m k_m(A_im, B_jm), (len A, len B).

    The squared exponential is a product of one factor per dimension; ``kernel.factor`` is the
    factor of dimension m (on the bearing it respects the wrap-around, paper 3.1).
    """
    K = np.full((len(A), len(B)), kernel.signal_var)
    for m in range(kernel.dim):
        K *= kernel.factor(A[:, None, m], B[None, :, m], m)
    return K


def box_rules(kernel: SquaredExponential, box_lo, box_hi) -> list[tuple[np.ndarray, np.ndarray]]:
    """(nodes, weights) of a 1-D quadrature rule per input dimension over eq. 9's limits.

    The limits are the box of the state-action space (paper 4.1: the min and max of each
    dimension); a periodic dimension spans one full period.
    """
    rules = []
    for m, period in enumerate(kernel.periods):
        if period is None:
            t, w = np.polynomial.legendre.leggauss(LEGENDRE_NODES)  # on [-1, 1]
            half = 0.5 * (box_hi[m] - box_lo[m])
            rules.append((box_lo[m] + half * (t + 1.0), half * w))
        else:
            n = PERIODIC_NODES_IMAGES if kernel.is_images(m) else PERIODIC_NODES_WRAPPED
            rules.append((period * (np.arange(n) / n - 0.5), np.full(n, period / n)))
    return rules


def node_values(kernel: SquaredExponential, rules, A: np.ndarray) -> list[np.ndarray]:
    """k_m(t_g, A_im) at every node t_g of each dimension's rule: (nodes, len A) per dimension."""
    return [kernel.factor(nodes[:, None], A[None, :, m], m) for m, (nodes, _) in enumerate(rules)]


def box_integrals(kernel: SquaredExponential, rules, GA: list, GB: list) -> np.ndarray:
    """W_ij = int_box k(x, A_i) k(x, B_j) dx, (len A, len B): the integrals inside eq. 11.

    The kernel is a product over dimensions (eq. 8), so the 5-D integral is sigma_f^4 times the
    product of one 1-D integral per dimension, each a weighted sum over the rule's nodes
    (``GA``, ``GB``: ``node_values`` of A and B).
    """
    W: Any = kernel.signal_var**2
    for (_, weights), ga, gb in zip(rules, GA, GB, strict=True):
        W = W * ((weights[:, None] * ga).T @ gb)
    return W


class DenseGP:
    """The value-function GP at one decision: training set (X, y), nothing else kept.

    ``K_y``, ``W(X, X)`` and the training points' values at the quadrature nodes are computed
    once here and shared by every candidate set of the decision; each set S is then bordered onto
    them and the union factorised from scratch.
    """

    def __init__(self, kernel: SquaredExponential, noise_var: float, rules, X: np.ndarray,
                 y: np.ndarray):
        self.kernel, self.noise_var, self.rules = kernel, float(noise_var), rules
        self.X, self.y = X, y
        self.box_volume = float(np.prod([weights.sum() for _, weights in rules]))  # |box|
        self.K_y = covariance(kernel, X, X) + self.noise_var * np.eye(len(X))  # eq. 6
        self.G = node_values(kernel, rules, X)
        self.W = box_integrals(kernel, rules, self.G, self.G)
        if len(X):
            self.alpha = cho_solve(cho_factor(self.K_y), y)  # [K + sigma_n^2 I]^-1 y (eq. 6)
        else:
            self.alpha = np.zeros(0)
        self.volume = self._volume(self.K_y, self.W)  # V(X), eq. 9

    def mean(self, Xs: np.ndarray) -> np.ndarray:
        """Eq. 6: Qbar(x_*) = K(x_*, X) [K + sigma_n^2 I]^-1 y (0 for the empty GP)."""
        if len(self.X) == 0:
            return np.zeros(len(Xs))
        return covariance(self.kernel, Xs, self.X) @ self.alpha

    def _volume(self, K_y: np.ndarray, W: np.ndarray) -> float:
        """Eqs. 9, 11: V = int_box cov(x | X) dx = sigma_f^2 |box| - tr(K_y^-1 W).

        The posterior variance (eq. 7) is sigma_f^2 - k(x, X) K_y^-1 k(X, x); integrated over the
        box, its second term is sum_ij (K_y^-1)_ij W_ij.
        """
        prior = self.kernel.signal_var * self.box_volume
        if len(K_y) == 0:
            return prior
        return prior - float(np.trace(cho_solve(cho_factor(K_y), W)))

    def volume_with(self, S: np.ndarray) -> float:
        """V(X u S): K_y and W of the union, factorised afresh (no update formula)."""
        K_XS = covariance(self.kernel, self.X, S)
        K_SS = covariance(self.kernel, S, S) + self.noise_var * np.eye(len(S))
        G_S = node_values(self.kernel, self.rules, S)
        W_XS = box_integrals(self.kernel, self.rules, self.G, G_S)
        W_SS = box_integrals(self.kernel, self.rules, G_S, G_S)
        K_union = np.block([[self.K_y, K_XS], [K_XS.T, K_SS]])
        W_union = np.block([[self.W, W_XS], [W_XS.T, W_SS]])
        return self._volume(K_union, W_union)

    def gain(self, S: np.ndarray) -> float:
        """Eq. 10: I_gain = V(X) - V(X u S), the variance volume that observing S removes."""
        return self.volume - self.volume_with(np.atleast_2d(S))


# ---------------------------------------------------------------------------------------------
# Information value by look-ahead (eq. 12, Figs. 1 and 2)
# ---------------------------------------------------------------------------------------------

def rollout_depth(gamma_r: float, gamma_thres: float) -> int:
    """Eq. 12's p: the highest integer with gamma_r^p > gamma_thres."""
    if not (0.0 < gamma_r < 1.0 and 0.0 <= gamma_thres < 1.0):
        raise ValueError(f"need 0 < gamma_r < 1 and 0 <= gamma_thres < 1, got {gamma_r}, "
                         f"{gamma_thres}")
    p = 0
    while gamma_r ** (p + 1) > gamma_thres:
        p += 1
    return p


def with_every_action(rel_states: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """GP inputs (eq. 4) [s, a] of each relative state s (m, 3) with every action: (m * 9, 5)."""
    rel = np.atleast_2d(rel_states)
    return np.array([np.concatenate([s, c]) for s in rel for c in commands], dtype=float)


def full_information_values(gp: DenseGP, model, commands: np.ndarray, state: np.ndarray,
                            depth: int, gamma_r: float, level_gain: str = "joint") -> np.ndarray:
    """Eq. 12 over the full tree (Fig. 1): I_total of each action a'' at the glider state s'.

    Level 0 of action a'' is the single state-action (s', a''); level k >= 1 holds every
    state-action reachable from it in k more steps of the no-wind look-ahead model: the 9^(k-1)
    states after a'' and k - 1 further actions, each with all 9 actions. I_gain_k is the joint gain
    of the whole level (``"joint"``) or the sum of its points' single gains (``"sum"``).
    """
    n_actions = len(commands)
    all_actions = np.arange(n_actions)
    totals = np.zeros(n_actions)
    for first in range(n_actions):  # one subtree of Fig. 1 per action a''
        states = np.asarray(state, dtype=float).reshape(1, 7)  # where level k's actions start
        for k in range(depth + 1):
            rel = model.relative_state(states)
            if k == 0:
                level = np.hstack([rel, commands[first][None, :]])  # (s', a'') alone
                taken = (states, np.array([first]))
            else:
                level = with_every_action(rel, commands)
                taken = (np.repeat(states, n_actions, axis=0), np.tile(all_actions, len(states)))
            if level_gain == "joint":
                gain = gp.gain(level)
            else:
                gain = sum(gp.gain(x) for x in level)
            totals[first] += gamma_r**k * gain  # eq. 12: I_gain_0 + gamma_r I_gain_1 + ...
            if k < depth:
                states = model.step(*taken)  # level k + 1 starts where level k's actions lead
    return totals


def greedy_information_values(gp: DenseGP, model, commands: np.ndarray, state: np.ndarray,
                              depth: int, gamma_r: float, weight: float,
                              rng: np.random.Generator) -> np.ndarray:
    """Eq. 12 along one path per action (Fig. 2), each step chosen by eq. 20.

    Path a'' starts with (s', a''); at every later level the path takes the action maximising
    J~ = Qhat + w I_gain_0 / max |I_gain_0| over the 9 actions at its state (eq. 20, single-point
    gains, w the weight of the decision being made) and adds that state-action's gain.
    """
    n_actions = len(commands)
    rel0 = model.relative_state(np.asarray(state, dtype=float).reshape(1, 7))
    totals = np.array([gp.gain(x) for x in with_every_action(rel0, commands)])  # I_gain_0
    paths = np.repeat(np.asarray(state, dtype=float).reshape(1, 7), n_actions, axis=0)
    chosen = np.arange(n_actions)  # path j's first action is j
    for k in range(1, depth + 1):
        paths = model.step(paths, chosen)  # every path one step on
        # level by level, path by path: the generator is then drawn in the fast path's order
        for j in range(n_actions):
            X_cand = with_every_action(model.relative_state(paths[j][None, :]), commands)
            gains = np.array([gp.gain(x) for x in X_cand])
            J = normalise(gp.mean(X_cand)) + weight * normalise(gains)  # eq. 20
            chosen[j] = argmax_random_ties(J, rng)
            totals[j] += gamma_r**k * gains[chosen[j]]
    return totals


# ---------------------------------------------------------------------------------------------
# Action selection (eqs. 13-19, Algorithm 1 lines 14-18)
# ---------------------------------------------------------------------------------------------

def normalise(values: np.ndarray) -> np.ndarray:
    """Eqs. 13-14: values / max |values|; all zeros (the empty GP) stay zeros."""
    scale = np.max(np.abs(values))
    return values / scale if scale > 0.0 else np.zeros_like(values)


def energy_weight(alt_m: float, alt_max_m: float, energy_jpkg: float,
                  energy_max_jpkg: float) -> float:
    """Eqs. 18-19: w_e = (2/pi) arctan(h) E / E_max, h = 100 z / z_max with z in [0, z_max]."""
    h_pct = 100.0 * min(max(alt_m, 0.0), alt_max_m) / alt_max_m
    # the C library's atan (math.atan): numpy's arctan is CPU-dispatched (physics/libm.py)
    return float((2.0 / np.pi) * math.atan(h_pct) * (energy_jpkg / energy_max_jpkg))


def time_weight(step: int, tau_steps: float) -> float:
    """Eq. 15: w_t = 1 / (1 + i / tau)."""
    return float(1.0 / (1.0 + step / tau_steps))


def argmax_random_ties(values: np.ndarray, rng: np.random.Generator) -> int:
    """Line 18's arg-max, ties (within TIE_ATOL) broken uniformly: the largest uniform key wins."""
    tied = values >= values.max() - TIE_ATOL
    if tied.sum() == 1:
        return int(np.argmax(values))
    return int(np.argmax(np.where(tied, rng.random(values.size), -1.0)))


def unique_argmax(values: np.ndarray) -> int:
    """The single largest of the normalised values, or -1 if tied or not finite (a diagnostic)."""
    if not np.all(np.isfinite(values)):
        return -1
    v = normalise(values)
    tied = v >= v.max() - TIE_ATOL
    return int(np.argmax(v)) if tied.sum() == 1 else -1


def epsilon_greedy(q: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
    """Section 8 baseline: a uniform action with probability epsilon, else greedy on Qhat."""
    if rng.random() < epsilon:
        return int(rng.integers(len(q)))
    return argmax_random_ties(normalise(q), rng)


# ---------------------------------------------------------------------------------------------
# The agent (Algorithm 1)
# ---------------------------------------------------------------------------------------------

class DenseGPSarsa:
    """eGP-SARSA(lambda) (Algorithm 1) and its variants, exact GP, every solve dense and fresh.

    Parameters
    ----------
    kernel : the GP covariance (eq. 8) over x = [r_therm_m, psi_therm_rad, airspeed_mps,
        roll_cmd, pitch_cmd].
    noise_var : sigma_n^2.
    lookahead : the env's no-wind ``LookaheadModel`` (step, relative_state, action_commands,
        state_box).
    alpha, gamma, lam : SARSA step size, discount, trace decay.
    selection : "energy" (eGP, eqs. 17-19), "time" (iGP, eqs. 15-16) or "epsilon" (section 8).
    rollout : "full" (Fig. 1), "greedy" (eq. 20, Fig. 2) or "none" (no information value).
    epsilon : epsilon-greedy rate. tau_steps, time_clock : eq. 15's tau and clock i ("episode":
        steps in this episode, "trial": steps since the trial began).
    gamma_r, gamma_thres : eq. 12's discount and depth threshold. level_gain : "joint" or "sum".
    rng : the agent's generator (ties and epsilon draws only).
    """

    def __init__(self, *, kernel: SquaredExponential, noise_var: float, lookahead, alpha: float,
                 gamma: float, lam: float, selection: str = "energy", rollout: str = "full",
                 epsilon: float = 0.01, tau_steps: float = 100.0, time_clock: str = "episode",
                 gamma_r: float = 0.5, gamma_thres: float = 0.2, level_gain: str = "joint",
                 rng: np.random.Generator):
        for value, allowed, name in ((selection, SELECTIONS, "selection"),
                                     (rollout, ROLLOUTS, "rollout"),
                                     (time_clock, CLOCKS, "time_clock"),
                                     (level_gain, LEVEL_GAINS, "level_gain")):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        self.kernel, self.noise_var = kernel, float(noise_var)
        self.model = lookahead
        self.commands = np.asarray(lookahead.action_commands, dtype=float)  # (9, 2)
        self.rules = box_rules(kernel, *lookahead.state_box())
        self.alpha, self.gamma, self.lam = float(alpha), float(gamma), float(lam)
        self.selection, self.rollout, self.level_gain = selection, rollout, level_gain
        self.epsilon, self.tau_steps, self.time_clock = float(epsilon), float(tau_steps), time_clock
        self.gamma_r = float(gamma_r)
        self.depth = rollout_depth(gamma_r, gamma_thres) if rollout != "none" else 0
        self.rng = rng
        # Line 1: Qbar = 0 everywhere, i.e. no training points. Line 2: theta is the kernel.
        self.X = np.zeros((0, 5))  # training inputs, eq. 4
        self.y = np.zeros(0)  # training targets, eq. 5
        self.trace = np.zeros(0)  # e, one entry per training point
        self.n_obs = 0
        self.steps_total = 0
        self.step_in_episode = 0
        self.in_episode = False
        self.x = np.zeros(5)  # [s, a] being taken
        self.q_a = 0.0  # Q_a: Qbar(s, a) when a was chosen
        self.last_decision: dict = {}

    @property
    def bv_size(self) -> int:
        """Training points held (all of them: this GP is exact)."""
        return len(self.X)

    # ----------------------------------------------------------------- lines 10-18: choose a'
    def values(self, obs: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray, float]:
        """Qbar (9,) (line 11), I_total (9,) (line 12) and the weight (line 14) at s'."""
        gp = DenseGP(self.kernel, self.noise_var, self.rules, self.X, self.y)
        q = gp.mean(with_every_action(np.asarray(obs, dtype=float)[:3], self.commands))
        if self.selection == "epsilon":
            return q, np.full(len(q), NAN), NAN
        if self.selection == "energy":
            weight = energy_weight(info["alt_m"], info["box_m"], info["energy_jpkg"],
                                   info["energy_max_jpkg"])
        else:
            clock = self.step_in_episode if self.time_clock == "episode" else self.steps_total
            weight = time_weight(clock, self.tau_steps)
        state = np.asarray(info["state"], dtype=float)  # the full glider state, for look-ahead
        if self.rollout == "full":
            info_values = full_information_values(gp, self.model, self.commands, state,
                                                  self.depth, self.gamma_r, self.level_gain)
        elif self.rollout == "greedy":
            info_values = greedy_information_values(gp, self.model, self.commands, state,
                                                    self.depth, self.gamma_r, weight, self.rng)
        else:
            info_values = np.zeros(len(q))
        return q, info_values, weight

    def decide(self, obs: np.ndarray, info: dict) -> tuple[int, float, dict]:
        """Lines 10-18: the action a' at s', its Qbar, and the decision record."""
        t0 = time.perf_counter()
        q, info_values, weight = self.values(obs, info)
        if not np.all(np.isfinite(q)) or np.any(np.isinf(info_values)):
            raise FloatingPointError(f"GP values are not finite at N = {len(self.X)} points")
        if self.selection == "epsilon":
            action = epsilon_greedy(q, self.epsilon, self.rng)
        else:
            J = normalise(q) + weight * normalise(info_values)  # lines 15-17, eqs. 13-14, 16-17
            action = argmax_random_ties(J, self.rng)  # line 18
        record = {
            "q_value": float(q[action]),
            "info_value": float(info_values[action]),
            "omega": float(weight),
            "greedy_action": unique_argmax(q),
            "info_action": unique_argmax(info_values),
            "decision_ms": 1e3 * (time.perf_counter() - t0),
            "n_train": len(self.X),
        }
        return action, float(q[action]), record

    def _input(self, obs: np.ndarray, action: int) -> np.ndarray:
        """Eq. 4: x = [s, a], the relative state and the action's two commands."""
        return np.concatenate([np.asarray(obs, dtype=float)[:3], self.commands[action]])

    # ----------------------------------------------------------------- the agent protocol
    def begin_episode(self, obs: np.ndarray, info: dict) -> int:
        """Lines 4-5: e = 0, and s, a: the first action chosen by lines 10-18 at the start."""
        self.trace = np.zeros(len(self.X))  # line 4
        self.step_in_episode = 0
        action, self.q_a, self.last_decision = self.decide(obs, info)  # line 5
        self.x = self._input(obs, action)
        self.in_episode = True
        return action

    def observe(self, reward: float, obs: np.ndarray, info: dict, terminal: bool,
                truncated: bool) -> int | None:
        """One step of lines 7-37 for the transition (s, a) -> r, s' just taken (line 8)."""
        if not self.in_episode:
            raise RuntimeError("observe() called outside an episode: call begin_episode() first")
        self.step_in_episode += 1
        self.steps_total += 1
        delta = float(reward) - self.q_a  # line 9
        action = None
        if not terminal:  # a terminal s' has no a' to bootstrap on
            action, q_next, record = self.decide(obs, info)  # lines 10-18
            delta += self.gamma * q_next  # line 19
        # Lines 28-30: (s, a) is new (a continuous input is never revisited), so it is appended
        # with its current estimate Q_a as target; line 7 gives it trace 1 (replacing traces).
        self.X = np.vstack([self.X, self.x])
        self.y = np.append(self.y, self.q_a)
        self.trace = np.append(self.trace, 1.0)
        self.n_obs += 1
        self.y = self.y + self.alpha * delta * self.trace  # line 32: y <- y + alpha delta e
        self.trace = self.gamma * self.lam * self.trace  # line 36
        if terminal or truncated:
            self.in_episode = False
            return None
        assert action is not None  # not terminal: a' was chosen above
        self.last_decision = record
        self.x, self.q_a = self._input(obs, action), q_next  # line 37: s, a <- s', a'
        return action

    # ----------------------------------------------------------------- save and restore
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict]:
        """Arrays (X, y, trace, x, q_a) and JSON-able meta (generator, counters, decision)."""
        arrays = {"X": self.X.copy(), "y": self.y.copy(), "trace": self.trace.copy(),
                  "x": self.x.copy(), "q_a": np.array([self.q_a])}
        decision = {k: (None if isinstance(v, float) and np.isnan(v) else v)
                    for k, v in self.last_decision.items()}
        meta = {"kind": "gp_sarsa_dense", "rng": self.rng.bit_generator.state,
                "n_obs": self.n_obs, "steps_total": self.steps_total,
                "step_in_episode": self.step_in_episode, "in_episode": self.in_episode,
                "last_decision": decision}
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Restore what ``state_dict`` saved; the agent then continues bit for bit."""
        if meta.get("kind") != "gp_sarsa_dense":
            raise ValueError("checkpoint is not of a dense GP-SARSA agent")
        self.X = np.array(arrays["X"], dtype=float).reshape(-1, 5)
        self.y = np.array(arrays["y"], dtype=float)
        self.trace = np.array(arrays["trace"], dtype=float)
        self.x = np.array(arrays["x"], dtype=float)
        self.q_a = float(np.asarray(arrays["q_a"])[0])
        self.rng.bit_generator.state = meta["rng"]
        self.n_obs, self.steps_total = int(meta["n_obs"]), int(meta["steps_total"])
        self.step_in_episode, self.in_episode = int(meta["step_in_episode"]), bool(
            meta["in_episode"])
        self.last_decision = {k: (NAN if v is None else v)
                              for k, v in meta["last_decision"].items()}
