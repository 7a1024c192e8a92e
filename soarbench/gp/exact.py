"""Incremental exact Gaussian process with closed-form information gain.

### Description
GP regression (paper eqs. 6-7) whose inputs only ever grow and whose targets move: the learner of
Algorithm 1 appends one state-action per step and shifts every target by its eligibility trace.
Inputs never move, so the posterior variance and every information quantity change only on an
add; a target move changes only ``alpha = K_y^-1 y``.

### State (all preallocated with doubling capacity, so an add never copies N^2 data)
- ``Ki = K_y^-1``, ``K_y = K(X, X) + sigma_n^2 I``, explicit and symmetric: the decision's
  heavy part is then two plain GEMMs with the candidate block (4 N^2 C flops), or, for a
  product-structured batch such as the look-ahead's 91 states x 9 actions, the regrouped
  products of factored.py (4 N^2 u_S flops, u_S = 91 distinct states).
- ``W = int k(x, X)^T k(x, X) dx`` over the box (eq. 11) and ``B = K_y^-1 W K_y^-1``.
- ``alpha`` exact after every call, in O(N) per add and one GEMV per target move.

### Low-rank buffer
Appending x to a GP adds ``u u^T / s`` to the zero-padded ``K_y^-1`` (the bordered inverse), with
``a = K_y^-1 k(X, x)``, ``u = [a; -1]`` and ``s = k(x, x) + sigma_n^2 - k^T a`` (Schur complement =
predictive variance plus noise). Instead of touching the N x N arrays on each add, the columns u
and the s are kept in a buffer of ``flush_every`` (default 128) columns; products with
``K_y^-1`` use ``Ki_0 v + U diag(1/s) U^T v``. A flush applies the buffer as one rank-m GEMM
to ``Ki`` and, for B, ``B = pad(B_0) + T Z^T + Z T^T + Z E Z^T`` with ``Z = U diag(1/s)``,
``T = pad(Ki_0) W U`` and ``E = U^T W U`` (one rank-2m GEMM), and computes the new rows of W.
Any volume or gain query flushes first. An add costs one GEMV; the N x N arrays are touched
once per ``flush_every`` adds.

### Stability guard
The Schur complement ``s`` is at least sigma_n^2 in exact arithmetic (the predictive variance is
non-negative). Rounding near duplicated inputs can make it smaller; it is then floored at
sigma_n^2 (``n_guard`` counts it), which keeps every pivot of the bordered inverse positive. With
the paper-literal wrapped periodic kernel K_y itself can be indefinite (kernel.py: 400 bearings on
one orbit at the default hyperparameters); no guard makes that GP exact, which is why the
positive-definite periodic-images form is the default (there ``n_guard`` stays 0, tested).
``check()`` refactors from scratch with a Cholesky factorisation and compares
(and, with ``repair=True``, replaces the incremental arrays when they drift beyond ``check_rtol``);
it runs on demand and every ``check_every`` adds.

### Variance clamp
Predicted variances below zero (rounding near training points) are clamped to zero and counted in
``n_var_clamps``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .factored import factor_split, factored_products
from .infogain import (
    box_measure,
    joint_gains_from_blocks,
    w_cross,
    w_elementwise,
)
from .kernel import SquaredExponential

_PREDICT_CHUNK = 1 << 21  # entries of one (m, N) kernel block in predict, bounds memory


def _add_lowrank(M: np.ndarray, L: np.ndarray, R: np.ndarray, rows: int = 256) -> None:
    """M += L @ R.T in place, by blocks of rows: no N x N temporary (one pass over M)."""
    if L.shape[1] == 1:  # rank one (a fold after every decision): broadcasting beats a GEMM
        tmp = np.empty((min(rows, M.shape[0]), M.shape[1]))
        r = R[:, 0]
        for r0 in range(0, M.shape[0], rows):
            block = M[r0:r0 + rows]
            t = tmp[: block.shape[0]]
            np.multiply(L[r0:r0 + rows], r, out=t)
            block += t
        return
    for r0 in range(0, M.shape[0], rows):
        block = M[r0:r0 + rows]
        block += L[r0:r0 + rows] @ R.T


class ExactGP:
    """Exact GP with O(N^2) appends, O(N^2) target moves and batched information gain.

    Args:
        kernel: the covariance (eq. 8).
        noise_var: sigma_n^2, the observation noise variance.
        box_lo, box_hi: (d,) bounds of the integration box for the variance volume (eq. 9);
            ignored on periodic dimensions, which integrate over one full period.
        check_every: refactor from scratch and compare every this many adds (0: never).
        capacity: initial preallocated number of points (doubles when full).
        flush_every: columns of the low-rank buffer before the N x N arrays are updated.
        check_rtol: relative discrepancy above which ``check(repair=True)`` replaces the state.
    """

    def __init__(self, kernel: SquaredExponential, noise_var: float, box_lo, box_hi,
                 check_every: int = 0, capacity: int = 64, flush_every: int = 128,
                 check_rtol: float = 1e-8):
        self.kernel = kernel
        self.noise_var = float(noise_var)
        if self.noise_var <= 0.0:
            raise ValueError(f"noise_var must be positive, got {noise_var}")
        d = kernel.dim
        self.box_lo = np.asarray(box_lo, dtype=np.float64).reshape(-1).copy()
        self.box_hi = np.asarray(box_hi, dtype=np.float64).reshape(-1).copy()
        if self.box_lo.size != d or self.box_hi.size != d:
            raise ValueError(f"box bounds must have {d} entries")
        self.check_every = int(check_every)
        self.flush_every = max(1, int(flush_every))
        self.check_rtol = float(check_rtol)
        self._n = 0  # points held
        self._n0 = 0  # points folded into Ki, B, W (the rest are in the buffer)
        self._m = 0  # buffered columns = n - n0
        self._nW = 0  # points whose rows of W are computed (n0 <= nW <= n)
        self.n_adds = 0
        self.n_guard = 0
        self.n_var_clamps = 0
        self.n_checks = 0
        self.n_repairs = 0
        self.last_check = {}
        self.factorize = True  # regrouped candidate products for product-structured batches
        self._alloc(max(1, int(capacity)))

    @classmethod
    def fit(cls, kernel: SquaredExponential, noise_var: float, box_lo, box_hi, X, y,
            **kwargs) -> ExactGP:
        """Build a GP on (X (n, d), y (n,)) at once: O(N^3) BLAS-3 instead of n adds."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        n = X.shape[0]
        kwargs["capacity"] = max(int(kwargs.get("capacity", 64)), n)
        gp = cls(kernel, noise_var, box_lo, box_hi, **kwargs)
        gp._X[:n] = X
        gp._y[:n] = y
        gp._n = gp._n0 = gp._nW = n
        if n:
            Ki, alpha, W, B = gp._from_scratch()
            gp._Ki[:n, :n] = Ki
            gp._alpha[:n] = alpha
            gp._W[:n, :n] = W
            gp._B[:n, :n] = B
        return gp

    # ------------------------------------------------------------------ storage
    def _alloc(self, cap: int) -> None:
        d = self.kernel.dim
        old = getattr(self, "_cap", 0)
        n, n0, nW = self._n, self._n0, self._nW
        X = np.zeros((cap, d))
        y = np.zeros(cap)
        alpha = np.zeros(cap)
        Ki = np.zeros((cap, cap))
        B = np.zeros((cap, cap))
        W = np.zeros((cap, cap))
        U = np.zeros((cap, self.flush_every))
        if old:
            X[:n] = self._X[:n]
            y[:n] = self._y[:n]
            alpha[:n] = self._alpha[:n]
            Ki[:n0, :n0] = self._Ki[:n0, :n0]
            B[:n0, :n0] = self._B[:n0, :n0]
            W[:nW, :nW] = self._W[:nW, :nW]
            U[:n] = self._U[:n]
            s = self._s
        else:
            s = np.zeros(self.flush_every)
        self._X, self._y, self._alpha = X, y, alpha
        self._Ki, self._B, self._W, self._U, self._s = Ki, B, W, U, s
        self._cap = cap

    def _reserve(self, n: int) -> None:
        if n > self._cap:
            cap = self._cap
            while cap < n:
                cap *= 2
            self._alloc(cap)

    # ------------------------------------------------------------------ public views
    @property
    def n(self) -> int:
        """Number of training points."""
        return self._n

    @property
    def X(self) -> np.ndarray:
        """(n, d) training inputs (a view: do not modify)."""
        return self._X[: self._n]

    @property
    def y(self) -> np.ndarray:
        """(n,) training targets (a view: do not modify)."""
        return self._y[: self._n]

    @property
    def alpha(self) -> np.ndarray:
        """(n,) K_y^-1 y (a view: do not modify)."""
        return self._alpha[: self._n]

    @property
    def signal_var(self) -> float:
        return self.kernel.signal_var

    # ------------------------------------------------------------------ K_y^-1 products
    def _ki_apply(self, V: np.ndarray) -> np.ndarray:
        """K_y^-1 V for V of shape (n,) or (n, r), buffer included."""
        n, n0, m = self._n, self._n0, self._m
        out = np.zeros(V.shape)
        if n0:
            out[:n0] = self._Ki[:n0, :n0] @ V[:n0]
        if m:
            U = self._U[:n, :m]
            out += U @ ((U.T @ V) / (self._s[:m] if V.ndim == 1 else self._s[:m, None]))
        return out

    def _ki_apply_rows(self, VT: np.ndarray) -> np.ndarray:
        """V^T K_y^-1 for row-stacked V^T of shape (r, n) (K_y^-1 is symmetric)."""
        n, n0, m = self._n, self._n0, self._m
        out = np.zeros(VT.shape)
        if n0:
            out[:, :n0] = VT[:, :n0] @ self._Ki[:n0, :n0]
        if m:
            U = self._U[:n, :m]
            out += ((VT @ U) / self._s[:m]) @ U.T
        return out

    def ki_diag(self) -> np.ndarray:
        """(n,) diagonal of K_y^-1, buffer included, in O(N m)."""
        n, n0, m = self._n, self._n0, self._m
        out = np.zeros(n)
        out[:n0] = np.diagonal(self._Ki[:n0, :n0])
        if m:
            U = self._U[:n, :m]
            out += (U * U) @ (1.0 / self._s[:m])
        return out

    # ------------------------------------------------------------------ learning
    def add(self, x, y: float, _k=None, _a=None) -> None:
        """Append one training point x (d,) with target y, in O(N^2)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        n = self._n
        self._reserve(n + 1)
        sn2 = self.noise_var
        if n:
            k = self.kernel.k(x[None, :], self._X[:n])[0] if _k is None else _k
            a = self._ki_apply(k) if _a is None else _a
            s = self.kernel.signal_var + sn2 - float(k @ a)
            mean = float(k @ self._alpha[:n])
        else:
            a = np.zeros(0)
            s = self.kernel.signal_var + sn2
            mean = 0.0
        if not s >= sn2:  # guard: the exact Schur complement is >= sigma_n^2
            s = sn2
            self.n_guard += 1
        # alpha of the grown system: pad(alpha) + u (u^T y_new) / s, u^T y_new = mean - y
        coef = (mean - float(y)) / s
        self._alpha[:n] += coef * a
        self._alpha[n] = -coef
        j = self._m
        col = self._U[:, j]
        col[:n] = a
        col[n] = -1.0
        col[n + 1:] = 0.0
        self._s[j] = s
        self._last_s = s
        self._X[n] = x
        self._y[n] = float(y)
        self._n = n + 1
        self._m = j + 1
        self.n_adds += 1
        if self._m >= self.flush_every:
            self.flush()
        if self.check_every and self.n_adds % self.check_every == 0:
            self.check(repair=True)

    def learn(self, x, y: float, v) -> None:
        """One learning step in a single pass over K_y^-1: ``add(x, y)`` then ``y += v``.

        ``v`` (n + 1,) moves every target, the new point's included (Algorithm 1, line 32).
        Same result as ``add`` followed by ``update_targets``, one GEMV instead of two.
        """
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        n = self._n
        if v.size != n + 1:
            raise ValueError(f"v has {v.size} entries, expected {n + 1} (the new point included)")
        if n == 0:
            self.add(x, y)
            self.update_targets(v)
            return
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        k = self.kernel.k(x[None, :], self._X[:n])[0]
        ab = self._ki_apply_rows(np.stack([k, v[:n]]))  # [K_y^-1 k, K_y^-1 v_top] in one pass
        self.add(x, y, _k=k, _a=ab[0])
        # K_y,new^-1 v = pad(K_y^-1 v_top) + u (u^T v) / s, u = [a; -1]
        a = ab[0]
        coef = (float(a @ v[:n]) - float(v[n])) / self._last_s
        self._y[: n + 1] += v
        self._alpha[:n] += ab[1] + coef * a
        self._alpha[n] -= coef

    def update_targets(self, v) -> None:
        """Move every target, y += v (n,), and refresh alpha with one GEMV (no refactoring)."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.size != self._n:
            raise ValueError(f"v has {v.size} entries, the GP holds {self._n} points")
        if self._n == 0:
            return
        self._y[: self._n] += v
        self._alpha[: self._n] += self._ki_apply(v)

    def _fill_w(self) -> None:
        """Compute the rows of W of points added since the last call (O(N) integrals each)."""
        n, nW = self._n, self._nW
        if nW == n:
            return
        X = self._X[:n]
        # tables over the N old rows: their command columns deduplicate, the new rows do not
        Wn = w_cross(self.kernel, X, X[nW:n], self.box_lo, self.box_hi)  # (n, n - nW)
        self._W[:n, nW:n] = Wn
        self._W[nW:n, :n] = Wn.T
        self._nW = n

    def _pending_factors(self):
        """(U, Z, Y) of the buffer: K_y^-1 = pad(Ki_0) + Z U^T, B = pad(B_0) + Y Z^T + Z Y^T."""
        n, n0, m = self._n, self._n0, self._m
        self._fill_w()
        U = self._U[:n, :m]
        Z = U / self._s[:m]
        WU = (U.T @ self._W[:n, :n]).T  # row-major skinny products run faster on this side
        T = np.zeros((n, m))
        if n0:
            T[:n0] = (WU[:n0].T @ self._Ki[:n0, :n0]).T
        E = U.T @ WU
        return U, Z, T + 0.5 * (Z @ E)

    def flush(self) -> None:
        """Fold the low-rank buffer into Ki and B (when full, and before gain queries)."""
        m = self._m
        if m == 0:
            return
        n, n0 = self._n, self._n0
        U, Z, Y = self._pending_factors()
        Ki, B = self._Ki, self._B
        for M in (Ki, B):  # the new border of the padded matrices starts at zero
            M[n0:n, :n] = 0.0
            M[:n, n0:n] = 0.0
        _add_lowrank(B[:n, :n], np.hstack([Y, Z]), np.hstack([Z, Y]))
        _add_lowrank(Ki[:n, :n], Z, U)
        self._n0 = n
        self._m = 0

    # ------------------------------------------------------------------ removal
    def remove(self, i: int) -> None:
        """Delete training point i (indices above shift down by one): an O(N^2) downdate.

        ``K_y^-1`` of the rest is ``Ki_rr - c c^T / d`` (c = Ki[r, i], d = Ki[i, i]); B and alpha
        follow in closed form, with one GEMV for ``g = Ki_rr W_ri``.
        """
        n = self._n
        if not 0 <= i < n:
            raise IndexError(f"index {i} out of range for {n} points")
        self.flush()
        Ki, B, W = self._Ki[:n, :n], self._B[:n, :n], self._W[:n, :n]
        r = np.r_[0:i, i + 1:n]
        c = Ki[r, i].copy()
        d = float(Ki[i, i])
        w_col = W[:, i].copy()
        w_ii = float(w_col[i])
        w_col[i] = 0.0
        g = (Ki @ w_col)[r]  # Ki_rr W_ri without gathering Ki_rr
        w_ri = w_col[r]
        wc = float(w_ri @ c)
        q = B[r, i] - d * g - wc * c - (d * w_ii) * c  # Ki_rr W_rr c
        cwc = float(B[i, i]) - 2.0 * d * wc - d * d * w_ii  # c^T W_rr c
        h = g + q / d
        cc = cwc / (d * d) - w_ii
        alpha_i = float(self._alpha[i])
        # remove row/column i in place (numpy handles the overlapping slice copies)
        for M in (self._Ki, self._B, self._W):
            M[i:n - 1, :n] = M[i + 1:n, :n]
            M[:n - 1, i:n - 1] = M[:n - 1, i + 1:n]
        for v in (self._X, self._y, self._alpha):
            v[i:n - 1] = v[i + 1:n]
        n1 = n - 1
        self._Ki[:n1, :n1] -= np.outer(c / d, c)
        self._B[:n1, :n1] += np.outer(cc * c - h, c) - np.outer(c, h)
        self._alpha[:n1] -= (alpha_i / d) * c
        self._n = self._n0 = self._nW = n1

    # ------------------------------------------------------------------ prediction
    def predict(self, Xs) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and variance (eqs. 6-7) at Xs (m, d); variance clamped at zero."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        mcount = Xs.shape[0]
        n = self._n
        mean = np.zeros(mcount)
        var = np.full(mcount, self.kernel.signal_var)
        if n == 0:
            return mean, var
        step = max(1, _PREDICT_CHUNK // n)
        alpha = self._alpha[:n]
        for lo in range(0, mcount, step):
            KsT = self.kernel.k(Xs[lo:lo + step], self._X[:n])
            mean[lo:lo + step] = KsT @ alpha
            AT = self._ki_apply_rows(KsT)
            var[lo:lo + step] -= np.einsum("ij,ij->i", KsT, AT)
        neg = var < 0.0
        nneg = int(np.count_nonzero(neg))
        if nneg:
            self.n_var_clamps += nneg
            var[neg] = 0.0
        return mean, var

    # ------------------------------------------------------------------ information
    def variance_volume(self) -> float:
        """V(X) = int_box var(x) dx = sigma_f^2 |box| - tr(K_y^-1 W) (eqs. 9, 11)."""
        self.flush()
        n = self._n
        total = self.kernel.signal_var * box_measure(self.kernel, self.box_lo, self.box_hi)
        if n == 0:
            return total
        return total - float(np.einsum("ij,ij->", self._Ki[:n, :n], self._W[:n, :n]))

    def _candidate_blocks(self, Xs):
        """(C, N) blocks k(Xs, X), k(Xs, X) K_y^-1, k(Xs, X) B, W(Xs, X).

        Two GEMMs of the candidate block with K_y^-1 and B, or the regrouped products of
        factored.py when the batch has product structure (``factorize``, default on). The
        buffer is folded first (applying its low-rank terms to the (C, N) blocks instead was
        measured slower than the fold: it needs the same two passes over W and Ki_0).
        """
        self.flush()
        n = self._n
        if n == 0:
            return None, None, None, None
        X = self._X[:n]
        Ki, B = self._Ki[:n, :n], self._B[:n, :n]
        split = factor_split(Xs, X) if self.factorize else None
        if split is None:
            KsT = self.kernel.k(Xs, X)
            AT = KsT @ Ki
            QT = KsT @ B
        else:  # product-structured batch: 2 N^2 u_S flops per product instead of 2 N^2 C
            KsT, (AT, QT) = factored_products(self.kernel, Xs, X, (Ki, B), split)
        WsT = w_cross(self.kernel, Xs, X, self.box_lo, self.box_hi)
        return KsT, AT, QT, WsT

    def information_gain(self, Xs) -> np.ndarray:
        """(m,) gain V(X) - V(X u {x}) of each candidate alone (eq. 10), batched.

        ``I(x) = int cov(t, x)^2 dt / (var(x) + sigma_n^2)``.
        """
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        w_self = w_elementwise(self.kernel, Xs, Xs, self.box_lo, self.box_hi)
        KsT, AT, QT, WsT = self._candidate_blocks(Xs)
        var = np.full(Xs.shape[0], self.kernel.signal_var)
        icov2 = w_self
        if KsT is not None:
            var = var - np.einsum("ij,ij->i", KsT, AT)
            icov2 = (w_self - 2.0 * np.einsum("ij,ij->i", WsT, AT)
                     + np.einsum("ij,ij->i", KsT, QT))
            neg = var < 0.0
            if neg.any():
                self.n_var_clamps += int(np.count_nonzero(neg))
                var[neg] = 0.0
            icov2 = np.maximum(icov2, 0.0)
        return icov2 / (var + self.noise_var)

    def joint_information_gain(self, Xs, set_ids, n_sets: int) -> np.ndarray:
        """(n_sets,) joint gain V(X) - V(X u S) of each set S (eq. 10), all sets in one call.

        ``I(S) = tr((C_SS + sigma_n^2 I)^-1 M_SS)``; the N-dependent work is the two GEMMs of
        the whole candidate block, shared by all sets.
        """
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        KsT, AT, QT, WsT = self._candidate_blocks(Xs)
        return joint_gains_from_blocks(KsT, AT, QT, WsT, Xs, set_ids, n_sets, self.kernel,
                                       self.noise_var, self.box_lo, self.box_hi)

    # ------------------------------------------------------------------ self-check
    def check(self, repair: bool = False) -> dict:
        """Refactor from scratch (Cholesky) and compare; returns the relative discrepancies.

        With ``repair=True`` and a discrepancy above ``check_rtol`` the incremental arrays are
        replaced by the fresh ones (counted in ``n_repairs``). If K_y is not positive definite
        (possible only with the wrapped periodic form) the errors are inf and ``indefinite`` is 1.
        """
        self.flush()
        n = self._n
        self.n_checks += 1
        if n == 0:
            self.last_check = {"Ki": 0.0, "alpha": 0.0, "B": 0.0, "W": 0.0}
            return self.last_check
        try:
            Ki_ref, alpha_ref, W_ref, B_ref = self._from_scratch()
        except np.linalg.LinAlgError:  # K_y indefinite (wrapped kernel): nothing to compare to
            self.last_check = {"Ki": np.inf, "alpha": np.inf, "B": np.inf, "W": np.inf,
                               "indefinite": 1.0}
            return self.last_check

        def rel(a, b):
            return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))

        errs = {"Ki": rel(self._Ki[:n, :n], Ki_ref), "alpha": rel(self._alpha[:n], alpha_ref),
                "B": rel(self._B[:n, :n], B_ref), "W": rel(self._W[:n, :n], W_ref)}
        self.last_check = errs
        if repair and max(errs.values()) > self.check_rtol:
            self._Ki[:n, :n] = Ki_ref
            self._alpha[:n] = alpha_ref
            self._W[:n, :n] = W_ref
            self._B[:n, :n] = B_ref
            self.n_repairs += 1
        return errs

    def _from_scratch(self):
        n = self._n
        X = self._X[:n]
        K = self.kernel.k(X, X)
        K[np.diag_indices(n)] += self.noise_var
        cf = sla.cho_factor(K, lower=True, check_finite=False)
        Ki = sla.cho_solve(cf, np.eye(n), check_finite=False)
        Ki = 0.5 * (Ki + Ki.T)
        alpha = sla.cho_solve(cf, self._y[:n], check_finite=False)
        W = w_cross(self.kernel, X, X, self.box_lo, self.box_hi)
        B = Ki @ W @ Ki
        B = 0.5 * (B + B.T)
        return Ki, alpha, W, B

    # ------------------------------------------------------------------ persistence
    _SCALARS = ("_n", "_n0", "_m", "_nW", "n_adds", "n_guard", "n_var_clamps", "n_checks",
                "n_repairs", "_cap", "flush_every", "check_every")

    def state_dict(self) -> dict[str, np.ndarray]:
        """Every incremental array as it is (bit-exact), plus kernel and settings."""
        n, n0, m = self._n, self._n0, self._m
        d = {
            "kind": np.array("exact"),
            "length_scales": self.kernel.length_scales.copy(),
            "signal_var": np.array(self.kernel.signal_var),
            "periods": self.kernel.period_array.copy(),
            "periodic": np.array(self.kernel.periodic),
            "noise_var": np.array(self.noise_var),
            "box_lo": self.box_lo.copy(),
            "box_hi": self.box_hi.copy(),
            "check_rtol": np.array(self.check_rtol),
            "X": self._X[:n].copy(),
            "y": self._y[:n].copy(),
            "alpha": self._alpha[:n].copy(),
            "Ki": self._Ki[:n0, :n0].copy(),
            "B": self._B[:n0, :n0].copy(),
            "W": self._W[:self._nW, :self._nW].copy(),
            "U": self._U[:n, :m].copy(),
            "s": self._s[:m].copy(),
        }
        for key in self._SCALARS:
            d[key.lstrip("_")] = np.array(int(getattr(self, key)))
        return d

    @classmethod
    def from_state_dict(cls, d: dict) -> ExactGP:
        """Rebuild a GP from ``state_dict()``; it continues bit for bit."""
        periods = [None if np.isnan(p) else float(p) for p in np.asarray(d["periods"])]
        kernel = SquaredExponential(np.asarray(d["length_scales"]), float(d["signal_var"]),
                                    periods, str(d["periodic"]) if "periodic" in d else "images")
        gp = cls(kernel, float(d["noise_var"]), d["box_lo"], d["box_hi"],
                 check_every=int(d["check_every"]), capacity=int(d["cap"]),
                 flush_every=int(d["flush_every"]), check_rtol=float(d["check_rtol"]))
        gp._load_arrays(d)
        return gp

    def _load_arrays(self, d: dict) -> None:
        for key in self._SCALARS:
            if key not in ("_cap", "flush_every", "check_every"):
                setattr(self, key, int(d[key.lstrip("_")]))
        n, n0, m, nW = self._n, self._n0, self._m, self._nW
        self._X[:n] = d["X"]
        self._y[:n] = d["y"]
        self._alpha[:n] = d["alpha"]
        self._Ki[:n0, :n0] = d["Ki"]
        self._B[:n0, :n0] = d["B"]
        self._W[:nW, :nW] = d["W"]
        self._U[:n, :m] = d["U"]
        self._s[:m] = d["s"]
