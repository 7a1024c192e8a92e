"""Action selection: normalised values, exploration weights and the arg-max (paper section 5).

### Description
Pure functions over the values of the 9 actions at one state (or a batch of states, one per row):
the objective J = Qhat + w * Ihat of eqs. 16-17 with Qhat, Ihat normalised by their largest
magnitude (eqs. 13-14), the energy weight w_e (eqs. 18-19), the time weight w_t (eq. 15), and the
epsilon-greedy rule of the baseline agent.

### Ties
Ties are broken uniformly at random by the caller's generator, never by index order (in the action
order of docs/physics.md section 4, index 0 is "roll left, pitch down": a dive). Values within
`TIE_ATOL` of the row maximum count as tied, so mirror-image actions whose values differ only by
rounding are treated alike. The generator is drawn from only when a row has a tie, so a run without
ties draws nothing here.

### Zero maxima
A row whose values are all zero (the empty GP at the start of a trial) normalises to zeros rather
than dividing by zero.
"""

from __future__ import annotations

import math

import numpy as np

TIE_ATOL = 1e-12  # tolerance on normalised objectives (which lie in [-2, 2]) for a tie


def normalise(values: np.ndarray) -> np.ndarray:
    """Eqs. 13-14: values / max |values| along the last axis; an all-zero row stays zero."""
    v = np.asarray(values, dtype=float)
    scale = np.max(np.abs(v), axis=-1, keepdims=True)
    # an all-zero row has nothing to rank; dividing by 1 leaves its zeros untouched
    return v / np.where(scale > 0.0, scale, 1.0)


def energy_weight(
    alt_m: float, alt_max_m: float, energy_jpkg: float, energy_max_jpkg: float
) -> float:
    """Eqs. 18-19: w_e = (2/pi) atan(h%) E / E_max with h% = 100 h / h_max.

    The altitude is clipped to [0, h_max] (eq. 19 defines z in [0, z_max]), so a state on or
    below the ground has weight 0 rather than a negative one.
    """
    h_pct = 100.0 * min(max(alt_m, 0.0), alt_max_m) / alt_max_m
    # the C library's atan (math.atan): numpy's arctan is CPU-dispatched (physics/libm.py)
    return float((2.0 / np.pi) * math.atan(h_pct) * (energy_jpkg / energy_max_jpkg))


def time_weight(step: int | float, tau_steps: float) -> float:
    """Eq. 15: w_t = 1 / (1 + i / tau)."""
    return float(1.0 / (1.0 + step / tau_steps))


def objective(q: np.ndarray, info: np.ndarray, weight: float) -> np.ndarray:
    """Eqs. 16-17 (and eq. 20 with single gains): J = Qhat + w * Ihat, row-wise."""
    return normalise(q) + weight * normalise(info)


def argmax_random_ties(values: np.ndarray, rng: np.random.Generator) -> np.ndarray | int:
    """Index of the largest value of each row, ties broken uniformly by ``rng``.

    A 1-D input gives an int; a 2-D input (rows of actions) gives an int array, one per row.
    """
    v = np.asarray(values, dtype=float)
    rows = np.atleast_2d(v)
    best = rows.argmax(axis=1)
    tied = rows >= rows.max(axis=1, keepdims=True) - TIE_ATOL
    multi = tied.sum(axis=1) > 1
    if multi.any():
        # a uniform key per tied entry; the largest key wins, so each tied index is equally likely
        keys = np.where(tied[multi], rng.random((int(multi.sum()), rows.shape[1])), -1.0)
        best[multi] = keys.argmax(axis=1)
    return int(best[0]) if v.ndim == 1 else best


def unique_argmax(values: np.ndarray) -> int:
    """Index of the single largest of ``values`` (n,) after normalising (eqs. 13-14), else -1.

    -1 when the maximum is tied within ``TIE_ATOL`` or a value is not finite: the arg-max is then
    undefined (the empty GP at the start of a trial; an agent without information values). A
    diagnostic only: it never draws from a generator, so logging it changes no decision.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return -1
    vn = normalise(v)
    tied = vn >= vn.max() - TIE_ATOL
    return int(vn.argmax()) if tied.sum() == 1 else -1


def epsilon_greedy(q: np.ndarray, epsilon: float, rng: np.random.Generator) -> tuple[int, bool]:
    """Baseline (paper section 8): with probability epsilon a uniform action, else greedy on Q.

    Returns (action, explored). One uniform draw decides; an exploring step draws the action
    uniformly from all actions, the greedy one included.
    """
    q = np.asarray(q, dtype=float)
    if rng.random() < epsilon:
        return int(rng.integers(q.shape[-1])), True
    # normalised so that the tie tolerance means the same as for J
    return int(argmax_random_ties(normalise(q), rng)), False
