"""Budgeted sparse GP: Csato-Opper novelty test and O(N^2) deletion (paper section 6.2).

### Description
A basis-vector (BV) set of at most ``budget`` points. A new point x is admitted when its novelty
(eq. 21), the noise-free posterior variance ``beta(x) = k(x, x) - k(x, X) K^-1 k(X, x)``, exceeds
``beta_tol`` (default sigma_n^2, paper section 8). When the set then exceeds the budget, the point
whose removal changes the model least is deleted.

### Deletion score (DECISION)
Eq. 22 as printed divides by a difference involving the noise-free inverse Gram matrix, which is
numerically ill-conditioned; it is the option ``score="eq22"``. The default score is the
leave-one-out residual ``|alpha_i| / (K_y^-1)_ii = |y_i - mean_{-i}(x_i)|``: how far the model's
prediction at x_i moves when x_i is removed (Rasmussen & Williams eq. 5.12). The lowest score is
deleted. The new point competes too: if it has the lowest score it is deleted at once
(``removed_index`` is then its own index, n before removal) and the model is as before.

### State
An ``ExactGP`` over the BV set (so each kept point keeps its own target and every query of the
exact GP works unchanged) plus the noise-free inverse ``Q = K^-1`` for the novelty test, bordered on
admission and downdated on deletion, both O(N^2). ``Q``'s Schur complement is floored at
``1e-10 sigma_f^2`` (only reachable with ``beta_tol`` near zero; counted in ``n_q_guard``).

### An admission that deletes (a full set)
The deletion is chosen before Q is bordered, so Q's border and downdate are one pass over Q, and
the exact GP folds its buffer into B in the deletion's pass over B (``ExactGP.remove``): four
passes over the N x N arrays instead of six, each entry computed as the separate steps compute it
(relayout.py), so the state is theirs bit for bit (tests/test_gp_sparse.py). ``learn`` (the
agent's step: add, then move the targets) takes the two products the deletion and the target
move need with K_y^-1, ``K_y^-1 W_ri`` and ``K_y^-1 v``, from the rows the deletion's pass over
K_y^-1 reads, instead of two GEMVs (B and alpha then differ from add-then-update_targets by
rounding: the sums run in another order).
"""

from __future__ import annotations

import numpy as np

from .exact import ExactGP
from .kernel import SquaredExponential
from .relayout import relayout

_Q_FLOOR = 1e-10  # relative floor of Q's Schur complement
SCORES = ("loo", "eq22")  # deletion scores (config.SPARSE_SCORES: tests/test_config.py)


class SparseGP:
    """Sparse GP with the ExactGP API; ``add`` returns ``(admitted, removed_index)``.

    Args:
        kernel, noise_var, box_lo, box_hi: as ExactGP.
        budget: maximum number of kept points (None: unlimited).
        beta_tol: novelty threshold of eq. 21 (None: sigma_n^2).
        score: deletion score; "loo" = |alpha_i| / (K_y^-1)_ii, or "eq22" = the paper's eq. 22,
            |alpha_i| / (Q_ii - (K_y^-1)_ii) with Q the noise-free inverse Gram matrix.
        check_every, capacity, flush_every: passed to the ExactGP.
    """

    def __init__(self, kernel: SquaredExponential, noise_var: float, box_lo, box_hi,
                 budget: int | None = 1000, beta_tol: float | None = None, score: str = "loo",
                 check_every: int = 0, capacity: int = 64, flush_every: int = 128):
        if score not in SCORES:
            raise ValueError(f"score must be 'loo' or 'eq22', got {score!r}")
        if budget is not None and int(budget) < 1:
            raise ValueError(f"budget must be >= 1 or None, got {budget}")
        self.gp = ExactGP(kernel, noise_var, box_lo, box_hi, check_every=check_every,
                          capacity=capacity, flush_every=flush_every)
        self.budget = None if budget is None else int(budget)
        self.beta_tol = float(noise_var) if beta_tol is None else float(beta_tol)
        self.score = score
        self.n_seen = 0
        self.n_rejected = 0
        self.n_removed = 0
        self.n_q_guard = 0
        self._Q = np.zeros((self.gp._cap, self.gp._cap))

    # ------------------------------------------------------------------ delegated API
    kernel = property(lambda self: self.gp.kernel)
    noise_var = property(lambda self: self.gp.noise_var)
    n = property(lambda self: self.gp.n, doc="Number of kept points (BV size).")
    X = property(lambda self: self.gp.X)
    y = property(lambda self: self.gp.y)
    alpha = property(lambda self: self.gp.alpha)
    n_var_clamps = property(lambda self: self.gp.n_var_clamps)

    def group_by(self, dims) -> None:
        """Group the kept points by their values in ``dims`` (``ExactGP.group_by``)."""
        self.gp.group_by(dims)

    def set_flush_every(self, k: int) -> None:
        self.gp.set_flush_every(k)

    def update_targets(self, v) -> None:
        """y += v (n,) over the kept points; alpha refreshed with one GEMV."""
        self.gp.update_targets(v)

    def predict(self, Xs):
        return self.gp.predict(Xs)

    def variance_volume(self) -> float:
        return self.gp.variance_volume()

    def information_gain(self, Xs):
        return self.gp.information_gain(Xs)

    def joint_information_gain(self, Xs, set_ids, n_sets: int):
        return self.gp.joint_information_gain(Xs, set_ids, n_sets)

    def check(self, repair: bool = False) -> dict:
        return self.gp.check(repair=repair)

    # ------------------------------------------------------------------ novelty
    def novelty(self, Xs) -> np.ndarray:
        """beta(x) of eq. 21 (noise-free posterior variance) for each row of Xs (m, d)."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        n = self.gp.n
        beta = np.full(Xs.shape[0], self.kernel.signal_var)
        if n:
            KsT = self.kernel.k(Xs, self.gp.X)
            beta -= np.einsum("ij,ij->i", KsT, KsT @ self._Q[:n, :n])
        return beta

    def scores(self, bordered=None) -> np.ndarray:
        """(n,) deletion scores; the lowest is deleted.

        "loo": |alpha_i| / (K_y^-1)_ii. "eq22": the paper's eq. 22 read as Csato & Opper's score
        |alpha_i| / (Q_ii + C_ii) with C = -K_y^-1 for Gaussian noise: |alpha_i| / (Q_ii -
        (K_y^-1)_ii). Its denominator is a difference of two large, close numbers when sigma_n^2
        is small next to the kernel's eigenvalues, hence not the default.
        """
        if self.score == "eq22":
            n = self.gp.n
            q_diag = np.diag(self._Q[:n, :n])
            if bordered is not None:  # Q's border not yet applied (add): its diagonal
                u, bq = bordered
                q_diag = np.append(q_diag[:n - 1], 0.0) + (u / bq) * u
            return np.abs(self.gp.alpha) / (q_diag - self.gp.ki_diag())
        return np.abs(self.gp.alpha) / self.gp.ki_diag()

    # ------------------------------------------------------------------ learning
    def add(self, x, y: float) -> tuple[bool, int | None]:
        """Offer one point; returns (admitted, removed_index or None)."""
        return self._offer(x, y, None)

    def learn(self, x, y: float, v) -> tuple[bool, int | None]:
        """``add(x, y)`` then ``update_targets`` of the points kept (Algorithm 1, line 32).

        ``v`` (n + 1,) moves the n points held and the new one; the new point's entry is dropped
        when it is rejected, a deleted point's when it is deleted. After a deletion K_y^-1 v is
        taken in the deletion's pass over K_y^-1 (``ExactGP.remove``), no GEMV of its own.
        """
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.size != self.gp.n + 1:
            raise ValueError(f"v has {v.size} entries, expected {self.gp.n + 1} "
                             "(the new point included)")
        return self._offer(x, y, v)

    def _offer(self, x, y: float, v: np.ndarray | None) -> tuple[bool, int | None]:
        self.n_seen += 1
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        n = self.gp.n
        sf2 = self.kernel.signal_var
        if n:
            k = self.kernel.k(x[None, :], self.gp.X)[0]
            # Q k as k^T Q (Q is symmetric to rounding, not bit for bit): the GEMV that streams
            # Q's rows; beta differs from Q @ k's by rounding alone
            q = k @ self._Q[:n, :n]
            beta = sf2 - float(k @ q)
        else:
            k, q, beta = None, np.zeros(0), sf2
        if not beta > self.beta_tol:
            self.n_rejected += 1
            if v is not None and n:
                self.gp.update_targets(v[:n])
            return False, None
        self.gp.add(x, y, _k=k)
        self._grow_q()
        bq = beta
        if not bq >= _Q_FLOOR * sf2:
            bq = _Q_FLOOR * sf2
            self.n_q_guard += 1
        # Q's bordered inverse pad(Q) + u u^T / bq, u = [q; -1]; with a deletion it is applied
        # in the deletion's pass over Q (_border_and_remove_q), without one on its own
        u = np.append(q, -1.0)
        removed = None
        if self.budget is not None and self.gp.n > self.budget:
            removed = int(np.argmin(self.scores(bordered=(u, bq))))
        if removed is None:
            self._border_q(n, u, bq)
            if v is not None:
                self.gp.update_targets(v)
        else:
            self.gp.remove(removed, v=None if v is None else np.delete(v, removed))
            self._border_and_remove_q(n, u, bq, removed)
            self.n_removed += 1
        return True, removed

    def _border_q(self, n: int, u: np.ndarray, bq: float) -> None:
        """Q <- pad(Q) + u u^T / bq in one pass (relayout.py), Q of n points before."""
        relayout(self._Q, n, np.append(np.arange(n), -1), (u / bq)[:, None], u[:, None])
        # the new row as its column, bit for bit (elsewhere (u_a / bq) u_b and (u_b / bq) u_a
        # may differ in the last bit: Q is symmetric to rounding)
        self._Q[n, :n] = -u[:n] / bq

    def _bordered_column(self, n: int, u: np.ndarray, bq: float, i: int) -> np.ndarray:
        """(n + 1,) column i of the bordered Q of ``_border_q``, entry by entry as it writes
        them (the new point's row is its column, so its entry of column i is -q_i / bq)."""
        col = np.zeros(n + 1)
        if i < n:
            col[:n] = self._Q[:n, i]
        col += (u / bq) * u[i]
        if i < n:
            col[n] = -u[i] / bq
        return col

    def _border_and_remove_q(self, n: int, u: np.ndarray, bq: float, i: int) -> None:
        """``_border_q`` then ``remove``'s downdate of point i (of the n + 1), in one pass over
        Q: the bordered entries are old + (u_a / bq) u_b, then the downdate's term is added,
        the order of the two passes, so the result is theirs bit for bit."""
        col = self._bordered_column(n, u, bq, i)
        r = np.r_[0:i, i + 1:n + 1]
        c = col[r]
        d = float(col[i])
        src = np.where(r < n, r, -1)  # the new point (index n) reads nothing
        L = np.column_stack([(u / bq)[r], -c / d])
        R = np.column_stack([u[r], c])
        relayout(self._Q, n, src, L, R)
        if i < n:  # the new point's row (now n - 1) as _border_q writes it, then the downdate
            self._Q[n - 1, :n - 1] = -u[r[:-1]] / bq + (-c[-1] / d) * c[:-1]

    def remove(self, i: int) -> None:
        """Delete kept point i (indices above shift down by one), O(N^2)."""
        n = self.gp.n
        self.gp.remove(i)
        Q = self._Q
        r = np.r_[0:i, i + 1:n]
        c = Q[r, i].copy()
        d = float(Q[i, i])
        relayout(Q, n, r, (-c / d)[:, None], c[:, None])  # Q_rr - c c^T / d, row i gone
        self.n_removed += 1

    def _grow_q(self) -> None:
        cap = self.gp._cap
        if self._Q.shape[0] < cap:
            Q = np.zeros((cap, cap))
            n = self._Q.shape[0]
            Q[:n, :n] = self._Q
            self._Q = Q

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, np.ndarray]:
        """The exact GP's arrays, Q and the counters, bit-exact."""
        d = self.gp.state_dict()
        n = self.gp.n
        d["kind"] = np.array("sparse")
        d["Q"] = self._Q[:n, :n]  # a view, as the exact GP's blocks (ExactGP.state_dict)
        d["q_cap"] = np.array(self._Q.shape[0])
        d["budget"] = np.array(-1 if self.budget is None else self.budget)
        d["beta_tol"] = np.array(self.beta_tol)
        d["score"] = np.array(self.score)
        for key in ("n_seen", "n_rejected", "n_removed", "n_q_guard"):
            d[key] = np.array(getattr(self, key))
        return d

    @classmethod
    def from_state_dict(cls, d: dict) -> SparseGP:
        gp = ExactGP.from_state_dict(d)
        budget = int(d["budget"])
        self = cls(gp.kernel, gp.noise_var, gp.box_lo, gp.box_hi,
                   budget=None if budget < 0 else budget, beta_tol=float(d["beta_tol"]),
                   score=str(d["score"]), capacity=1)
        self.gp = gp
        self._Q = np.zeros((int(d["q_cap"]),) * 2)
        n = gp.n
        self._Q[:n, :n] = d["Q"]
        for key in ("n_seen", "n_rejected", "n_removed", "n_q_guard"):
            setattr(self, key, int(d[key]))
        return self
