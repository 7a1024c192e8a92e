"""Information look-ahead: the value of information of each action (paper section 4.2, 6.1).

### Description
For each of the 9 actions a'' at the state s', the information value is

    I_total(a'') = sum_{k=0..p} gamma_r^k I(level k of the subtree of a'')          (eq. 12)

where level 0 is the single state-action (s', a'') and level k holds the state-actions reachable
from it in k more steps, simulated from the full glider state with the no-wind look-ahead model,
and p is the largest integer with gamma_r^p > gamma_thres.

- Full look-ahead (Fig. 1): level k of subtree a'' holds all 9^k state-actions. Each level of all 9
  subtrees is simulated in one batched model call, and every level gain of every subtree is one
  batched GP call: the joint gain of each (level, subtree) set by default (``level_gain="joint"``),
  or the sum of the single-point gains (``"sum"``).
- Greedy look-ahead (eq. 20, Fig. 2): one path per action; at each level the path takes the action
  that J~ = Qhat + w Ihat_0 (single gains, normalised over the 9 actions) picks, so level k is one
  state-action and its gain the single-point gain. Levels 0 and 1 share one batched gain call,
  each deeper level has its own (its states depend on the choice above).

### Inputs
GP inputs are x = [r_therm_m, psi_therm_rad, airspeed_mps, roll_cmd, pitch_cmd]; the candidate rows
of one state are its 9 actions in action order, so the rows of a batch of m states are state-major.

### Timing
Each function returns, beside the values, the wall time in ms spent simulating (model step and
relative state) and in the GP's gain calls, for the step log and the benchmark.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from soarbench.agents.selection import argmax_random_ties, objective
from soarbench.physics.glider import N_ACTIONS

MAX_DEPTH = 4  # 9^5 = 59049 candidates at the last level: beyond this the tree is not affordable
# The full look-ahead one level less: at depth 4 a set of the last level holds 9^4 = 6561
# candidates, and eq. 10's 6561 x 6561 systems of its nine sets took more than 24 GB (a job on a
# 24 GB machine was killed for memory at its second decision, the first had taken 95 s); depth 3
# (729 candidates a set) took 0.9 GB and 0.4 s a decision near the start of a run. The greedy
# look-ahead (9 candidates a level) keeps MAX_DEPTH.
MAX_FULL_DEPTH = 3


def check_full_depth(depth: int) -> None:
    """ValueError if a full look-ahead of ``depth`` levels is deeper than ``MAX_FULL_DEPTH``."""
    if depth > MAX_FULL_DEPTH:
        raise ValueError(f"a full look-ahead of depth {depth} is above {MAX_FULL_DEPTH}: its "
                         f"last level's sets of 9^{depth} candidates need more than 24 GB")


def rollout_depth(gamma_r: float, gamma_thres: float) -> int:
    """Eq. 12's p: the largest integer p >= 0 with gamma_r^p > gamma_thres."""
    if not (0.0 < gamma_r < 1.0 and 0.0 <= gamma_thres < 1.0):
        raise ValueError(
            f"need 0 < gamma_r < 1 and 0 <= gamma_thres < 1, got {gamma_r}, {gamma_thres}"
        )
    p = 0
    while gamma_r ** (p + 1) > gamma_thres:
        p += 1
        if p > MAX_DEPTH:
            raise ValueError(
                f"look-ahead depth above {MAX_DEPTH} for gamma_r={gamma_r}, "
                f"gamma_thres={gamma_thres}: raise gamma_thres"
            )
    return p


def n_candidates(depth: int) -> int:
    """State-actions of a full look-ahead: sum_{k=0..p} 9^(k+1) (819 for p = 2)."""
    return sum(N_ACTIONS ** (k + 1) for k in range(depth + 1))


def gp_inputs(rel_states: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """(m, 3) relative states x (9, 2) commands -> (9 m, 5) GP inputs, state-major rows."""
    rel = np.asarray(rel_states, dtype=float).reshape(-1, 3)
    n_a = commands.shape[0]
    return np.hstack([np.repeat(rel, n_a, axis=0), np.tile(commands, (rel.shape[0], 1))])


def full_tree(model, state: np.ndarray, depth: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The candidates of the full look-ahead from one glider state.

    Returns (X (n_candidates, 5), set_ids (n_candidates,), sim_ms). Set k * 9 + j is level k of
    the subtree of first action j. Level k >= 1 states are the model step of all level k - 1
    states under all 9 actions, one batched call per level.
    """
    t0 = time.perf_counter()
    actions = np.arange(N_ACTIONS)
    levels = [np.asarray(state, dtype=float).reshape(1, 7)]
    for _ in range(depth):
        prev = levels[-1]
        levels.append(model.step(np.repeat(prev, N_ACTIONS, axis=0), np.tile(actions, len(prev))))
    rel = model.relative_state(np.concatenate(levels))
    sim_ms = 1e3 * (time.perf_counter() - t0)
    X = gp_inputs(rel, model.action_commands)
    # level k has 9^(k+1) rows; row q of the level belongs to the subtree q // 9^k
    set_ids = np.concatenate(
        [k * N_ACTIONS + np.arange(N_ACTIONS ** (k + 1)) // N_ACTIONS**k for k in range(depth + 1)]
    )
    return X, set_ids, sim_ms


def full_information_values(
    gp, model, state: np.ndarray, depth: int, gamma_r: float, level_gain: str = "joint"
) -> tuple[np.ndarray, dict[str, float]]:
    """Eq. 12 over the full tree (Fig. 1): I_total of each of the 9 actions at ``state``."""
    X, set_ids, sim_ms = full_tree(model, state, depth)
    n_sets = N_ACTIONS * (depth + 1)
    t0 = time.perf_counter()
    if level_gain == "joint":
        gains = gp.joint_information_gain(X, set_ids, n_sets)
    elif level_gain == "sum":
        gains = np.bincount(set_ids, weights=gp.information_gain(X), minlength=n_sets)
    else:
        raise ValueError(f"level_gain must be 'joint' or 'sum', got {level_gain!r}")
    gain_ms = 1e3 * (time.perf_counter() - t0)
    discounts = gamma_r ** np.arange(depth + 1)
    total = discounts @ np.asarray(gains, dtype=float).reshape(depth + 1, N_ACTIONS)
    return total, {"sim_ms": sim_ms, "gain_ms": gain_ms}


def greedy_information_values(
    gp,
    model,
    state: np.ndarray,
    depth: int,
    gamma_r: float,
    weight: float,
    q_values: Callable[[np.ndarray], np.ndarray],
    rng: np.random.Generator,
) -> tuple[np.ndarray, dict[str, float]]:
    """Eq. 12 along the greedy path of each action (eq. 20, Fig. 2).

    ``q_values(rel_states (m, 3)) -> (m, 9)`` gives Qbar; ``weight`` is the exploration weight of
    the decision being made, used for J~ at every level. Ties in J~ go to ``rng``.

    Level 1's states (one model step of each first action) do not depend on any gain, so levels
    0 and 1 are one batched gain call of 10 states x 9 actions; each deeper level depends on the
    choice above it and is one call of its 9 states. (One call for every state a path could
    reach, 1 + 9 + 81, would cost the products of 91 states, against those of 10 and 9 states
    that read K_y^-1 and B once each: measured 2-3x slower at N = 3000.)
    """
    commands = model.action_commands
    actions = np.arange(N_ACTIONS)
    t0 = time.perf_counter()
    state = np.asarray(state, dtype=float).reshape(1, 7)
    rel0 = model.relative_state(state)
    paths = state
    rel = rel0
    if depth >= 1:
        paths = model.step(np.repeat(state, N_ACTIONS, axis=0), actions)
        rel = model.relative_state(paths)
    sim_ms = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    first = np.vstack([rel0, rel]) if depth >= 1 else rel0
    gains01 = np.asarray(gp.information_gain(gp_inputs(first, commands)), dtype=float)
    gain_ms = 1e3 * (time.perf_counter() - t0)
    total = gains01[:N_ACTIONS]
    chosen: np.ndarray | int = actions  # the action each path takes into the next level
    for k in range(1, depth + 1):
        if k == 1:
            gains = gains01[N_ACTIONS:].reshape(N_ACTIONS, N_ACTIONS)
        else:
            t0 = time.perf_counter()
            paths = model.step(paths, chosen)
            rel = model.relative_state(paths)
            sim_ms += 1e3 * (time.perf_counter() - t0)
            t0 = time.perf_counter()
            gains = np.asarray(gp.information_gain(gp_inputs(rel, commands)), dtype=float)
            gains = gains.reshape(N_ACTIONS, N_ACTIONS)
            gain_ms += 1e3 * (time.perf_counter() - t0)
        chosen = argmax_random_ties(objective(q_values(rel), gains, weight), rng)
        total = total + gamma_r**k * gains[actions, chosen]
    return total, {"sim_ms": sim_ms, "gain_ms": gain_ms}
