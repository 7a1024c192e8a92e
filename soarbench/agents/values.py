"""Qbar of all 9 actions at a batch of states from the GP's weights (paper eq. 6).

### Description
The GP mean at a test input is k(x, X) alpha with alpha = K_y^-1 y. The squared-exponential
kernel is a product over input dimensions, so for the 9 actions at one relative state s

    k([s, a], X_i) = k_s(s, S_i) * k_a(a, A_i),

with k_s over [r_therm, psi_therm, V_a] (carrying sigma_f^2 and the 2 pi bearing period) and k_a
over the two commands. The commands take only 9 values, so k_a is a 9 x 9 table and

    Qbar(s, a) = sum_b T[a, b] * sum_{i: A_i = b} k_s(s, S_i) alpha_i,

one state-kernel row per state and one pass over the training set: O(m N) for m states, instead
of O(9 m N) kernel evaluations.
"""

from __future__ import annotations

import numpy as np

from soarbench.gp import SquaredExponential


class ActionValues:
    """Callable ``(gp, rel_states (m, 3)) -> Qbar (m, 9)`` sharing the state part of the kernel.

    Parameters
    ----------
    kernel : the GP's ``SquaredExponential`` over [r_therm_m, psi_rad, airspeed_mps, roll, pitch].
    commands : (9, 2) int array of (roll_cmd, pitch_cmd) in {-1, 0, +1}, in action order.
    """

    def __init__(self, kernel: SquaredExponential, commands: np.ndarray):
        self.commands = np.asarray(commands, dtype=float)
        # the same kernel (length scales, periods, periodic form) split into its two factors
        self.state_kernel = kernel.sub([0, 1, 2])
        self.action_table = kernel.sub([3, 4], signal_var=1.0)(self.commands, self.commands)
        # command pair -> action index, through the code 3 (roll + 1) + (pitch + 1)
        codes = self._codes(self.commands)
        self._action_of_code = np.full(9, -1, dtype=int)
        self._action_of_code[codes] = np.arange(len(codes))

    @staticmethod
    def _codes(commands: np.ndarray) -> np.ndarray:
        c = np.rint(commands).astype(int) + 1
        return 3 * c[:, 0] + c[:, 1]

    def action_index(self, X: np.ndarray) -> np.ndarray:
        """Action index of each GP input row (its last two columns are the commands)."""
        return self._action_of_code[self._codes(X[:, 3:5])]

    def __call__(self, gp, rel_states: np.ndarray) -> np.ndarray:
        rel = np.asarray(rel_states, dtype=float).reshape(-1, 3)
        n_a = self.commands.shape[0]
        if gp.n == 0:
            return np.zeros((rel.shape[0], n_a))
        X = gp.X
        onehot = np.zeros((X.shape[0], n_a))
        onehot[np.arange(X.shape[0]), self.action_index(X)] = 1.0
        weighted = self.state_kernel(rel, X[:, :3]) * gp.alpha  # (m, N)
        return (weighted @ onehot) @ self.action_table.T
