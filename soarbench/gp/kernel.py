"""Squared-exponential covariance with wrapped (periodic) dimensions.

### Description
The value-function prior of the paper, eq. 8:
``k(x, x') = sigma_f^2 exp(-1/2 sum_m d_m(x, x')^2 / l_m^2)``, one length scale per input dimension.
On a periodic dimension (the bearing psi_therm, period 2 pi) ``d_m`` is the wrapped difference,
the representative of ``x_m - x'_m`` in ``[-P/2, P/2]`` (paper section 3.1: "angular dimensions ...
invoke wrap-around conditions"). A wrapped squared distance is not positive definite for every
length scale; for scales well below P/2 it is, and the GP's factor guard covers the rest.

### Batched evaluation
``k(A, B)`` builds the (n, m) block as a product of tables over groups of dimensions. When A has
few distinct rows in a group (the look-ahead sends 91 distinct states times 9 actions, the
commands take only -1, 0, +1) the table is computed on the distinct rows and gathered, so the cost
of a (C, N) block is two small tables, two gathers and a product (see ``row_groups``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def wrap(d: np.ndarray, period: float) -> np.ndarray:
    """Wrapped difference: ``d`` mapped to ``[-period/2, period/2)``."""
    return d - period * np.floor(d / period + 0.5)


def row_groups(A: np.ndarray, max_frac: float = 0.25):
    """Split A's columns into runs of consecutive dimensions with few distinct rows.

    Returns a list of (dims, distinct_rows or None, inverse or None); None means "use A's own
    rows" (no gain from deduplication). A look-ahead batch (91 states x 9 actions) splits into
    the state dimensions (91 distinct rows) and the commands (9), so a (C, N) block costs two
    small tables, two gathers and a product.
    """
    n, d = A.shape
    limit = max(1, int(max_frac * n))
    groups = []
    m = 0
    while m < d:
        dims = [m]
        uq, inv = np.unique(A[:, dims], axis=0, return_inverse=True)
        while m + 1 < d:
            cand = dims + [m + 1]
            uq2, inv2 = np.unique(A[:, cand], axis=0, return_inverse=True)
            if uq2.shape[0] > limit:
                break
            dims, uq, inv = cand, uq2, inv2
            m += 1
        if uq.shape[0] > limit:
            groups.append((dims, None, None))
        else:
            groups.append((dims, uq, inv.reshape(-1)))
        m += 1
    return groups


def product_of_tables(A: np.ndarray, table) -> np.ndarray:
    """prod over row_groups(A) of table(dims, rows) gathered back to A's rows: (n, m)."""
    out = None
    for dims, uq, inv in row_groups(A):
        t = table(dims, A[:, dims] if uq is None else uq)
        if inv is not None:
            t = t[inv]
        if out is None:
            out = t
        else:
            out *= t
    return out


class SquaredExponential:
    """Squared-exponential kernel, ARD length scales, optional periodic dimensions (eq. 8).

    Args:
        length_scales: (d,) positive length scale per input dimension (input units).
        signal_var: sigma_f^2, the prior variance k(x, x).
        periods: length-d sequence of None (ordinary dimension) or the period of a wrapped one.
    """

    def __init__(self, length_scales, signal_var: float, periods: Sequence | None = None):
        self.length_scales = np.asarray(length_scales, dtype=np.float64).reshape(-1).copy()
        if np.any(self.length_scales <= 0.0):
            raise ValueError(f"length_scales must be positive, got {self.length_scales}")
        self.signal_var = float(signal_var)
        if self.signal_var <= 0.0:
            raise ValueError(f"signal_var must be positive, got {signal_var}")
        d = self.length_scales.size
        periods = [None] * d if periods is None else list(periods)
        if len(periods) != d:
            raise ValueError(f"periods has {len(periods)} entries, length_scales has {d}")
        self.periods = [None if p is None else float(p) for p in periods]
        # NaN marks an ordinary dimension; kept as an array so state_dict can store it
        self.period_array = np.array([np.nan if p is None else p for p in self.periods])

    @property
    def dim(self) -> int:
        return self.length_scales.size

    def __repr__(self) -> str:
        return (f"SquaredExponential(length_scales={self.length_scales.tolist()}, "
                f"signal_var={self.signal_var}, periods={self.periods})")

    def diff(self, a: np.ndarray, b: np.ndarray, m: int) -> np.ndarray:
        """Difference in dimension m, wrapped if periodic (broadcasting a against b)."""
        d = a - b
        p = self.periods[m]
        return d if p is None else wrap(d, p)

    def scaled_sqdist(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(n, m) sum over dimensions of d_m^2 / l_m^2."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        B = np.atleast_2d(np.asarray(B, dtype=np.float64))
        out = np.zeros((A.shape[0], B.shape[0]))
        for m in range(self.dim):
            t = self.diff(A[:, m, None], B[None, :, m], m) / self.length_scales[m]
            out += t * t
        return out

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return self.k(A, B)

    def k(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(n, m) covariance block k(A_i, B_j), built from grouped tables (see row_groups)."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        B = np.atleast_2d(np.asarray(B, dtype=np.float64))

        def table(dims, rows):
            D = np.zeros((rows.shape[0], B.shape[0]))
            for j, m in enumerate(dims):
                t = self.diff(rows[:, j, None], B[None, :, m], m) / self.length_scales[m]
                D += t * t
            D *= -0.5
            return np.exp(D, out=D)

        out = product_of_tables(A, table)
        out *= self.signal_var
        return out

    def diag(self, A: np.ndarray) -> np.ndarray:
        """(n,) k(A_i, A_i) = sigma_f^2 (stationary kernel)."""
        return np.full(np.atleast_2d(A).shape[0], self.signal_var)

    def with_params(self, length_scales=None, signal_var=None) -> SquaredExponential:
        """A copy with some parameters replaced."""
        return SquaredExponential(
            self.length_scales if length_scales is None else length_scales,
            self.signal_var if signal_var is None else signal_var,
            self.periods,
        )
