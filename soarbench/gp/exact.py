"""Incremental exact Gaussian process with closed-form information gain.

### Description
GP regression (paper eqs. 6-7) whose inputs only ever grow and whose targets move: the learner of
Algorithm 1 appends one state-action per step and shifts every target by its eligibility trace.
Inputs never move, so the posterior variance and every information quantity change only on an
add; a target move changes only ``alpha = K_y^-1 y``.

### State (preallocated with doubling capacity, so an add never copies N^2 data)
- ``X``, ``y``, ``alpha`` in insertion order (the public views).
- ``Ki = K_y^-1``, ``K_y = K(X, X) + sigma_n^2 I``, explicit: the decision's heavy part is a few
  GEMMs with it (factored.py).
- ``B = K_y^-1 W K_y^-1`` with ``W = int k(x, X)^T k(x, X) dx`` over the box (eq. 11), kept only
  once an information query has been made (``tracks_information``): a learner that never asks
  for a gain (epsilon-greedy) does not pay for it. W itself is never stored: the update of B
  needs only kernel and W columns of the new points (below).

### Slot order (``group_dims``)
With ``group_dims`` set (the command columns of the look-ahead's inputs), Ki and B hold the points
grouped by their values in those dimensions, groups in order of first appearance, each group in
insertion order: ``slot[i]`` is the row of point i. The decision's products with the rows of one
group are then contiguous slices (no gathers); a new point is inserted at the end of its group
when the buffer is folded (relayout.py: the move and the update in one pass). Without
``group_dims`` the slot of a point is its insertion index.

### Low-rank buffer
Appending x to a GP adds ``u u^T / s`` to the zero-padded ``K_y^-1`` (the bordered inverse), with
``a = K_y^-1 k(X, x)``, ``u = [a; -1]`` and ``s = k(x, x) + sigma_n^2 - k^T a`` (Schur complement =
predictive variance plus noise). The columns u and the s are kept in a buffer of ``flush_every``
columns (buffered points sit after the folded slots, in arrival order); products with ``K_y^-1``
use ``Ki_0 v + U diag(1/s) U^T v``. A flush folds the buffer into Ki (rank m) and B:
``B = pad(B_0) + T Z^T + Z T^T + Z E Z^T`` with ``Z = U diag(1/s)``, ``T = pad(Ki_0) W U`` and
``E = U^T W U``. The W-products come from B_0 itself: with ``K0b`` the kernel columns of the
buffered points over the folded ones and ``F = (I - diag(1/s) R)^-1`` (``R`` the strictly upper
``u_i^T k_j``), ``U_0 = Ki_0 K0b F``, so ``Ki_0 W_00 U_0 = B_0 K0b F`` and
``U_0^T W_00 U_0 = F^T K0b^T B_0 K0b F``; the rest needs only the W columns of the new points
(O(N) box integrals each). ``B_0 k`` and ``Ki_0 w`` are taken when the point is added, the second
in the same pass over Ki as ``K_y^-1 k``. Any gain query flushes first; an agent that queries
after every add sets ``flush_every = 1``.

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

from . import factored
from .infogain import box_measure, joint_gains_from_blocks, w_cross, w_elementwise
from .kernel import SquaredExponential
from .relayout import one_pass, relayout, row_products
from .tables import k_and_w

_PREDICT_CHUNK = 1 << 21  # entries of one (m, N) kernel block in predict, bounds memory
_FUSED_RANK = 4  # low-rank terms up to this rank are added inside the relayout pass
_ONE_PASS_ROWS = 4  # K_y^-1 products of 2 to this many rows: one pass over Ki (row_products)


def _add_lowrank(M: np.ndarray, L: np.ndarray, R: np.ndarray, rows: int = 256) -> None:
    """M += L @ R.T in place, by blocks of rows: no N x N temporary (one pass over M)."""
    if L.shape[1] == 1:  # rank one: broadcasting beats a GEMM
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
        group_dims: dimensions with few distinct values (the commands) by which the points are
            grouped in Ki and B (see "Slot order"); None: insertion order.
    """

    # storage (allocated by _alloc): insertion order, then the slot-ordered matrices and the
    # buffer columns; _B is (0, 0) until information is tracked
    _X: np.ndarray
    _y: np.ndarray
    _alpha: np.ndarray
    _slot: np.ndarray
    _grp: np.ndarray
    _Ki: np.ndarray
    _B: np.ndarray
    _U: np.ndarray
    _Kc: np.ndarray
    _Wc: np.ndarray
    _Gb: np.ndarray
    _Hb: np.ndarray
    _s: np.ndarray
    _wd: np.ndarray

    def __init__(self, kernel: SquaredExponential, noise_var: float, box_lo, box_hi,
                 check_every: int = 0, capacity: int = 64, flush_every: int = 128,
                 check_rtol: float = 1e-8, group_dims=None):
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
        self.group_dims = None
        self._n = 0  # points held
        self._n0 = 0  # points folded into Ki (and B); the rest are in the buffer
        self._m = 0  # buffered columns = n - n0
        self._info = False  # B maintained (after the first information query)
        self.n_adds = 0
        self.n_guard = 0
        self.n_var_clamps = 0
        self.n_checks = 0
        self.n_repairs = 0
        self.last_check: dict[str, float] = {}
        self.factorize = True  # factored products for product-structured batches
        self._group_index: dict[tuple, int] = {}
        self._group_keys = np.zeros((0, 0))
        self._gsize = np.zeros(0, dtype=np.int64)  # folded points per group, in slot order
        self._workspace = factored.Workspace()
        self._cap = 0
        self._alloc(max(1, int(capacity)))
        if group_dims is not None:
            self.group_by(group_dims)

    @classmethod
    def fit(cls, kernel: SquaredExponential, noise_var: float, box_lo, box_hi, X, y,
            **kwargs) -> ExactGP:
        """Build a GP on (X (n, d), y (n,)) at once: O(N^3) BLAS-3 instead of n adds (B
        follows at the first information query, as for a GP built by adds)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        n = X.shape[0]
        kwargs["capacity"] = max(int(kwargs.get("capacity", 64)), n)
        gp = cls(kernel, noise_var, box_lo, box_hi, **kwargs)
        gp._X[:n] = X
        gp._y[:n] = y
        gp._n = gp._n0 = n
        for i in range(n):
            gp._grp[i] = gp._group_of(X[i])
        gp._slot[:n] = gp._fresh_slots(n)
        gp._gsize = np.bincount(gp._grp[:n], minlength=len(gp._group_index)).astype(np.int64)
        if n:  # B is built at the first information query (_ensure_information)
            Ki, alpha, _, _ = gp._from_scratch(with_b=False)
            gp._alpha[:n] = alpha
            gp._store_slot_order(gp._Ki, Ki)
        return gp

    # ------------------------------------------------------------------ configuration
    def group_by(self, dims) -> None:
        """Hold the points grouped by their values in ``dims`` (see "Slot order").

        Only on an empty GP (the layout is chosen once, before the first point).
        """
        if self._n:
            raise ValueError("group_by() must be called before the first point is added")
        dims = tuple(int(m) for m in dims)
        if not dims or len(set(dims)) != len(dims) or min(dims) < 0 or (
                max(dims) >= self.kernel.dim) or len(dims) >= self.kernel.dim:
            raise ValueError(f"group_dims must be distinct dimensions of the {self.kernel.dim} "
                             f"inputs, leaving at least one ungrouped, got {dims}")
        self.group_dims = dims
        self._group_index = {}
        self._group_keys = np.zeros((0, len(dims)))
        self._gsize = np.zeros(0, dtype=np.int64)

    def set_flush_every(self, k: int) -> None:
        """Fold the buffer every ``k`` adds (1: after every add, for a learner that queries
        gains after every add, so the fold is part of its learning step)."""
        self.flush()
        self.flush_every = max(1, int(k))
        self._alloc_buffer(self._cap)

    @property
    def tracks_information(self) -> bool:
        """True once B is maintained (after the first information query)."""
        return self._info

    @property
    def state_dims(self) -> tuple[int, ...]:
        """The dimensions not in ``group_dims`` (all of them without grouping)."""
        g = () if self.group_dims is None else self.group_dims
        return tuple(m for m in range(self.kernel.dim) if m not in g)

    # ------------------------------------------------------------------ storage
    def _alloc(self, cap: int) -> None:
        d = self.kernel.dim
        old = self._cap
        n, n0 = self._n, self._n0
        X = np.zeros((cap, d))
        y = np.zeros(cap)
        alpha = np.zeros(cap)
        slot = np.zeros(cap, dtype=np.int64)
        grp = np.zeros(cap, dtype=np.int64)
        Ki = np.zeros((cap, cap))
        B = np.zeros((cap, cap)) if self._info else np.zeros((0, 0))
        if old:
            X[:n] = self._X[:n]
            y[:n] = self._y[:n]
            alpha[:n] = self._alpha[:n]
            slot[:n] = self._slot[:n]
            grp[:n] = self._grp[:n]
            Ki[:n0, :n0] = self._Ki[:n0, :n0]
            if self._info:
                B[:n0, :n0] = self._B[:n0, :n0]
        self._X, self._y, self._alpha, self._slot, self._grp = X, y, alpha, slot, grp
        self._Ki, self._B = Ki, B
        self._alloc_buffer(cap)
        self._cap = cap

    def _alloc_buffer(self, cap: int) -> None:
        """The low-rank buffer (cap, flush_every) and, for B, its kernel and W columns."""
        f = self.flush_every
        n, m = self._n, self._m
        new = {name: np.zeros((cap, f)) for name in ("_U", "_Kc", "_Wc", "_Gb", "_Hb")}
        if m:
            for name, arr in new.items():
                arr[:n, :m] = getattr(self, name)[:n, :m]
        for name, arr in new.items():
            setattr(self, name, arr)
        s, wd = np.zeros(f), np.zeros(f)
        if m:
            s[:m], wd[:m] = self._s[:m], self._wd[:m]
        self._s, self._wd = s, wd

    def _reserve(self, n: int) -> None:
        if n > self._cap:
            cap = self._cap
            while cap < n:
                cap *= 2
            self._alloc(cap)

    def _group_of(self, x: np.ndarray) -> int:
        """Group id of input x (0 for every point without grouping); new keys get new ids."""
        if self.group_dims is None:
            if not self._group_index:
                self._group_index[()] = 0
                self._gsize = np.zeros(1, dtype=np.int64)
            return 0
        key = tuple(float(v) for v in x[list(self.group_dims)])
        c = self._group_index.get(key)
        if c is None:
            c = len(self._group_index)
            self._group_index[key] = c
            self._group_keys = np.vstack([self._group_keys, np.array(key)[None, :]])
            self._gsize = np.append(self._gsize, 0)
        return c

    def _fresh_slots(self, n: int) -> np.ndarray:
        """Slots of points 0..n-1 grouped by group id (stable): for a batch build."""
        order = np.argsort(self._grp[:n], kind="stable")
        slot = np.empty(n, dtype=np.int64)
        slot[order] = np.arange(n)
        return slot

    def _store_slot_order(self, M: np.ndarray, A: np.ndarray) -> None:
        """M[slot[i], slot[j]] = A[i, j] for the n points (insertion-order A)."""
        n = A.shape[0]
        point = np.empty(n, dtype=np.int64)
        point[self._slot[:n]] = np.arange(n)
        M[:n, :n] = A[np.ix_(point, point)]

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

    # ------------------------------------------------------------------ index spaces
    # "ext" order: the n0 folded points in slot order, then the buffered points in arrival
    # order (a buffered point's ext index is its insertion index).
    def _identity_layout(self) -> bool:
        return self.group_dims is None

    def _to_ext(self, V: np.ndarray) -> np.ndarray:
        """Insertion-order columns (..., n) -> ext order."""
        if self._identity_layout():
            return V
        out = np.empty_like(V)
        out[..., self._slot[: self._n]] = V
        return out

    def _from_ext(self, V: np.ndarray) -> np.ndarray:
        """Ext-order columns (..., n) -> insertion order."""
        if self._identity_layout():
            return V
        return V[..., self._slot[: self._n]]

    # ------------------------------------------------------------------ K_y^-1 products
    def _ki_rows_ext(self, VT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(VT Ki_0 over the folded columns, VT K_y^-1) for ext-order rows VT (r, n)."""
        n, n0, m = self._n, self._n0, self._m
        out = np.zeros(VT.shape)
        if not n0:
            folded = np.zeros((VT.shape[0], 0))
        elif 2 <= VT.shape[0] <= _ONE_PASS_ROWS:  # a learning step's k, v, W: one read of Ki_0
            folded = row_products(VT[:, :n0], self._Ki, n0)
        else:  # one row: a GEMV; more (predict's chunks of queries): a GEMM
            folded = VT[:, :n0] @ self._Ki[:n0, :n0]
        out[:, :n0] = folded
        if m:
            U = self._U[:n, :m]
            out += ((VT @ U) / self._s[:m]) @ U.T
        return folded, out

    def ki_diag(self) -> np.ndarray:
        """(n,) diagonal of K_y^-1 in insertion order, buffer included, in O(N m)."""
        n, n0, m = self._n, self._n0, self._m
        out = np.zeros(n)
        out[:n0] = np.diagonal(self._Ki[:n0, :n0])
        if m:
            U = self._U[:n, :m]
            out += (U * U) @ (1.0 / self._s[:m])
        return self._from_ext(out)

    # ------------------------------------------------------------------ learning
    def add(self, x, y: float, _k=None) -> None:
        """Append one training point x (d,) with target y, in O(N^2)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        n = self._n
        k = None
        if n:
            k = self.kernel.k(x[None, :], self._X[:n])[0] if _k is None else _k
        self._append(x, float(y), k, None)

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
        kv = self._append(x, float(y), k, v[:n])  # K_y^-1 v_top from the same pass
        a = self._last_a
        # K_y,new^-1 v = pad(K_y^-1 v_top) + u (u^T v) / s, u = [a; -1]
        coef = (float(a @ v[:n]) - float(v[n])) / self._last_s
        self._y[: n + 1] += v
        self._alpha[:n] += kv + coef * a
        self._alpha[n] -= coef

    def _append(self, x: np.ndarray, y: float, k, v_top):
        """Add x with target y; k = k(X, x) in insertion order (None when empty).

        Returns K_y^-1 v_top (insertion order) when ``v_top`` is given, from the same pass
        over Ki as ``a = K_y^-1 k`` (and, when B is kept, ``Ki_0 w``).
        """
        n = self._n
        self._reserve(n + 1)
        sn2 = self.noise_var
        j = self._m
        kv = None
        if n:
            rows = [self._to_ext(k)]
            if v_top is not None:
                rows.append(self._to_ext(v_top))
            if self._info:
                w = w_cross(self.kernel, x[None, :], self._X[:n], self.box_lo, self.box_hi)[0]
                w_ext = self._to_ext(w)
                rows.append(w_ext)
            folded, prod = self._ki_rows_ext(np.stack(rows))
            a_ext = prod[0]
            if v_top is not None:
                kv = self._from_ext(prod[1])
            s = self.kernel.signal_var + sn2 - float(k @ self._from_ext(a_ext))
            mean = float(k @ self._alpha[:n])
        else:
            a_ext = np.zeros(0)
            s = self.kernel.signal_var + sn2
            mean = 0.0
        if not s >= sn2:  # guard: the exact Schur complement is >= sigma_n^2
            s = sn2
            self.n_guard += 1
        a = self._from_ext(a_ext)
        # alpha of the grown system: pad(alpha) + u (u^T y_new) / s, u^T y_new = mean - y
        coef = (mean - y) / s
        self._alpha[:n] += coef * a
        self._alpha[n] = -coef
        col = self._U[:, j]
        col[:n] = a_ext
        col[n] = -1.0
        col[n + 1:] = 0.0
        self._s[j] = s
        if self._info:
            n0 = self._n0
            kc, wc = self._Kc[:, j], self._Wc[:, j]
            kc[:] = 0.0
            wc[:] = 0.0
            if n:
                kc[:n] = rows[0]
                wc[:n] = w_ext
                self._Hb[:n0, j] = folded[-1]
                self._Gb[:n0, j] = rows[0][:n0] @ self._B[:n0, :n0] if n0 else 0.0
            self._wd[j] = float(w_elementwise(self.kernel, x, x, self.box_lo, self.box_hi))
        self._last_s = s
        self._last_a = a
        self._X[n] = x
        self._y[n] = y
        self._grp[n] = self._group_of(x)
        self._slot[n] = n  # buffered: its ext index is its insertion index
        self._n = n + 1
        self._m = j + 1
        self.n_adds += 1
        if self._m >= self.flush_every:
            self.flush()
        if self.check_every and self.n_adds % self.check_every == 0:
            self.check(repair=True)
        return kv

    def update_targets(self, v) -> None:
        """Move every target, y += v (n,), and refresh alpha with one GEMV (no refactoring)."""
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.size != self._n:
            raise ValueError(f"v has {v.size} entries, the GP holds {self._n} points")
        if self._n == 0:
            return
        self._y[: self._n] += v
        _, prod = self._ki_rows_ext(self._to_ext(v)[None, :])
        self._alpha[: self._n] += self._from_ext(prod[0])

    # ------------------------------------------------------------------ the fold
    def _b_factors(self, U: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """Y = T + Z E / 2 (ext order, (n, m)) of the fold of B (module docstring)."""
        n, n0, m = self._n, self._n0, self._m
        Kc = self._Kc[:n, :m]
        U0, Ub = U[:n0], U[n0:]
        if m == 1:  # A = I: the products with its inverse are the factors themselves
            K0, V = Kc[:n0], self._Gb[:n0, :m]
        else:
            R = np.triu(U.T @ Kc, 1)
            A = np.eye(m) - R / self._s[:m, None]  # unit upper triangular
            Ainv = sla.solve_triangular(A, np.eye(m), lower=False, unit_diagonal=True)
            K0 = Kc[:n0] @ Ainv  # K0b F
            V = self._Gb[:n0, :m] @ Ainv  # B_0 K0b F = Ki_0 W_00 U_0
        W0b = self._Wc[:n0, :m]
        Wbb = np.triu(self._Wc[n0:n, :m], 1)
        Wbb = Wbb + Wbb.T + np.diag(self._wd[:m])
        T = np.zeros((n, m))
        T[:n0] = V + self._Hb[:n0, :m] @ Ub
        X1 = U0.T @ W0b
        E = K0.T @ V + X1 @ Ub + Ub.T @ X1.T + Ub.T @ Wbb @ Ub
        return T + 0.5 * (Z @ E)

    def _new_layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(src, perm, new_gsize) of the fold: src[new slot] = old ext index or -1 (a buffered
        point), perm[ext index] = new slot, and the folded group sizes after it."""
        n, n0 = self._n, self._n0
        g = len(self._group_index)
        gsize = np.zeros(g, dtype=np.int64)
        gsize[: self._gsize.size] = self._gsize
        grp_b = self._grp[n0:n]
        new_gsize = gsize + np.bincount(grp_b, minlength=g)
        start = np.concatenate([[0], np.cumsum(gsize)[:-1]])
        new_start = np.concatenate([[0], np.cumsum(new_gsize)[:-1]])
        perm = np.empty(n, dtype=np.int64)
        point = np.empty(n0, dtype=np.int64)  # folded point of each old slot
        point[self._slot[:n0]] = np.arange(n0)
        grp_f = self._grp[point]  # group of each old slot
        perm[:n0] = np.arange(n0) + (new_start - start)[grp_f]
        seen = np.zeros(g, dtype=np.int64)
        for j, c in enumerate(grp_b):
            perm[n0 + j] = new_start[c] + gsize[c] + seen[c]
            seen[c] += 1
        src = np.full(n, -1, dtype=np.int64)
        src[perm[:n0]] = np.arange(n0)
        return src, perm, new_gsize

    def flush(self) -> None:
        """Fold the low-rank buffer into Ki and B (when full, and before gain queries)."""
        pending = self._fold(defer=False)
        assert pending == {"Ki": None, "B": None}

    def _fold(self, defer: bool) -> dict:
        """Fold the buffer into Ki and B; returns ``{"Ki": pending, "B": pending}``.

        With ``defer`` a matrix keeps its old layout and its fold is returned as ``(src, L, R)``
        of one relayout (the new matrix is ``M_old[src][:, src] + L R^T`` in the relayout's
        order of terms), for a deletion to add its own terms in the same pass (``remove``).
        A fold is deferred only when that relayout is the fold's own arithmetic (rank within
        ``_FUSED_RANK``: one pass, whether rows move or not); else it is applied here and its
        entry is None."""
        pending: dict = {"Ki": None, "B": None}
        m = self._m
        if m == 0:
            return pending
        n, n0 = self._n, self._n0
        U = self._U[:n, :m]
        Z = U / self._s[:m]
        Y = self._b_factors(U, Z) if self._info else None
        src, perm, new_gsize = self._new_layout()
        at_end = bool(np.array_equal(perm, np.arange(n)))  # appended at the end: no rows move
        order = np.argsort(perm)  # ext index of each new slot
        named = [("Ki", self._Ki, Z[order], U[order])]
        if Y is not None:
            named.append(("B", self._B, np.hstack([Y, Z])[order], np.hstack([Z, Y])[order]))
        for name, M, L, R in named:
            if L.shape[1] <= _FUSED_RANK:  # one pass, whether rows move or not
                if defer:
                    pending[name] = (src, L, R)
                else:
                    relayout(M, n0, src, L, R)
            elif at_end:  # the new border of the padded matrix starts at zero
                M[n0:n, :n] = 0.0
                M[:n, n0:n] = 0.0
                _add_lowrank(M[:n, :n], L, R)
            else:
                relayout(M, n0, src)
                _add_lowrank(M[:n, :n], L, R)
        self._slot[:n] = perm[self._slot[:n]]
        self._gsize = new_gsize
        self._n0 = n
        self._m = 0
        return pending

    # ------------------------------------------------------------------ removal
    def remove(self, i: int, v=None) -> None:
        """Delete training point i (indices above shift down by one): an O(N^2) downdate.
        With ``v`` (n - 1,) then move the remaining targets, y += v, as ``update_targets``
        does, K_y^-1 v taken in the deletion's pass over Ki (no GEMV of its own).

        ``K_y^-1`` of the rest is ``Ki_rr - c c^T / d`` (c = Ki[r, i], d = Ki[i, i]); B and alpha
        follow in closed form, with ``g = Ki_rr W_ri`` taken in Ki's pass (the W column of
        point i is computed afresh: O(N) box integrals).

        A buffer is folded in the deletion's passes: the fold's terms of Ki and B are added
        first in the pass that deletes (relayout.py), so Ki is the two passes' bit for bit;
        column p comes from the pending fold (``_folded_column``), and ``g`` from the old Ki's
        rows plus the fold's low-rank part (``_relayout_ki``; B then differs from the two
        passes' B by rounding alone: ``g``'s sum is taken in another order).
        """
        n = self._n
        if not 0 <= i < n:
            raise IndexError(f"index {i} out of range for {n} points")
        n0_old = self._n0  # the matrices' size until their folds are applied
        pending = self._fold(defer=True)  # the folds join the deletion's passes below
        p = int(self._slot[i])
        r = np.r_[0:p, p + 1:n]
        src = r.astype(np.int64)  # a deletion: row and column p leave
        for name, M in (("Ki", self._Ki), ("B", self._B)):
            fold = pending[name]
            if fold is not None and not one_pass(fold[0][src]):
                # the fold's insertions and the deletion move rows both ways: no single pass;
                # the fold alone first, as _fold applies it, then the deletion (two passes)
                relayout(M, n0_old, *fold)
                pending[name] = None
        ki_col = self._folded_column(self._Ki, p, pending["Ki"])
        c = ki_col[r]
        d = float(ki_col[p])
        w_col = None
        if self._info:
            b_col = self._folded_column(self._B, p, pending["B"])
            # W(x_i, X) from the box factor's Taylor tables (tables.py, within 1e-14 of the
            # erf form of w_cross; a deletion is the sparse GP's alone, so B's rounding moves
            # only there)
            w = k_and_w(self.kernel, self._X[i:i + 1], self._X[:n], self.box_lo, self.box_hi,
                        np.empty((1, 2, n)))[0, 1]
            w_col = self._to_ext(w)
            w_ii = float(w_col[p])
            w_col[p] = 0.0
        # Ki's pass first: it takes w_col^T K_y^-1 (and v's) from the rows it reads
        rows = [] if w_col is None else [w_col]
        if v is not None:
            v = np.asarray(v, dtype=np.float64).reshape(-1)
            if v.size != n - 1:
                raise ValueError(f"v has {v.size} entries, {n - 1} points remain")
            # the moves in the folded layout, zero at the deleted point
            rows.append(self._to_ext(np.insert(v, i, 0.0)))
        prods = self._relayout_ki(n0_old, src, pending["Ki"], (-c / d)[:, None], c[:, None],
                                  np.stack(rows) if rows else None)
        if self._info:
            assert prods is not None and w_col is not None
            g = prods[0][r]  # Ki_rr W_ri (the p entry of w_col is zero)
            w_ri = w_col[r]
            wc = float(w_ri @ c)
            q = b_col[r] - d * g - wc * c - (d * w_ii) * c  # Ki_rr W_rr c
            cwc = float(b_col[p]) - 2.0 * d * wc - d * d * w_ii  # c^T W_rr c
            h = g + q / d
            cc = cwc / (d * d) - w_ii
            L, R = np.column_stack([cc * c - h, -c]), np.column_stack([c, h])
            fold = pending["B"]
            if fold is None:
                relayout(self._B, n, src, L, R)
            else:  # fold and deletion in one pass: the fold's terms first, as two passes
                src_f, Lf, Rf = fold
                relayout(self._B, n0_old, src_f[src], np.hstack([Lf[src], L]),
                         np.hstack([Rf[src], R]))
        alpha_i = float(self._alpha[i])
        self._gsize[self._grp[i]] -= 1
        for arr in (self._X, self._y, self._alpha, self._grp, self._slot):
            arr[i:n - 1] = arr[i + 1:n]
        slot = self._slot[:n - 1]
        slot[slot > p] -= 1
        self._alpha[:n - 1] -= (alpha_i / d) * c[slot]  # c is in the new slot order
        self._n = self._n0 = n - 1
        if v is not None:  # y += v: K_y^-1 v of the rest = (v_f^T Ki_f)_r - (c^T v) c / d
            assert prods is not None
            v_r = rows[-1][r]
            ki_v = prods[-1][r] - (float(c @ v_r) / d) * c
            self._y[:n - 1] += v
            self._alpha[:n - 1] += ki_v[slot]

    def _folded_column(self, M: np.ndarray, p: int, pending) -> np.ndarray:
        """(n,) column p of M (Ki or B) after the fold, from its pending fold ``(src, L, R)``
        (``_fold``) without applying it: the old entry (0 in a new row or column) plus the
        terms in the relayout's order, so every entry is the one the fold writes, bit for bit."""
        n = self._n
        if pending is None:
            return M[:n, p].copy()
        src, L, R = pending
        col = np.zeros(n)
        if src[p] >= 0:
            old = src >= 0
            col[old] = M[src[old], src[p]]
        for k in range(L.shape[1]):
            col += L[:, k] * R[p, k]
        return col

    def _relayout_ki(self, n0_old: int, src: np.ndarray, pending, L: np.ndarray, R: np.ndarray,
                     V: np.ndarray | None) -> np.ndarray | None:
        """Ki's deletion pass (``src`` over the folded layout, terms L R^T), its pending fold
        ``(src_f, Lf, Rf)`` first in the same pass; with ``V`` (r, n) in the folded layout it
        returns V K_y^-1 of the folded Ki (r, n), from the old rows as the pass reads them plus
        the fold's ``(V Lf) Rf^T``, without GEMVs of its own (V's column at the deleted point
        must be zero: its row is never read)."""
        n = self._n
        if pending is None:
            return relayout(self._Ki, n, src, L, R, v=V)
        src_f, Lf, Rf = pending
        old = src_f >= 0
        V_old = None
        if V is not None:
            V_old = np.zeros((V.shape[0], n0_old))
            V_old[:, src_f[old]] = V[:, old]
        VM = relayout(self._Ki, n0_old, src_f[src], np.hstack([Lf[src], L]),
                      np.hstack([Rf[src], R]), v=V_old)
        if V is None or VM is None:
            return None
        out = np.zeros(V.shape)
        out[:, old] = VM[:, src_f[old]]
        out += (V @ Lf) @ Rf.T
        return out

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
            KsT = self._to_ext(KsT)
            _, AT = self._ki_rows_ext(KsT)
            var[lo:lo + step] -= np.einsum("ij,ij->i", KsT, AT)
        neg = var < 0.0
        nneg = int(np.count_nonzero(neg))
        if nneg:
            self.n_var_clamps += nneg
            var[neg] = 0.0
        return mean, var

    # ------------------------------------------------------------------ information
    def _ensure_information(self) -> None:
        """Start keeping B (once, at the first information query): from scratch if points are
        held already (O(N^3)), then incrementally."""
        if self._info:
            return
        self.flush()
        n = self._n
        self._B = np.zeros((self._cap, self._cap))
        if n:
            Ki = self._Ki[:n, :n]
            W = self._w_slot_order()
            B = Ki @ W @ Ki
            self._B[:n, :n] = 0.5 * (B + B.T)
        self._info = True

    def _w_slot_order(self) -> np.ndarray:
        """W of the folded points in slot order, from scratch (O(N^2) box integrals)."""
        n = self._n0
        point = np.empty(n, dtype=np.int64)
        point[self._slot[:n]] = np.arange(n)
        Xs = self._X[point]
        return w_cross(self.kernel, Xs, Xs, self.box_lo, self.box_hi)

    def variance_volume(self) -> float:
        """V(X) = int_box var(x) dx = sigma_f^2 |box| - tr(K_y^-1 W) (eqs. 9, 11).

        W is computed afresh (it is not kept): O(N^2) box integrals, a diagnostic.
        """
        self.flush()
        n = self._n
        total = self.kernel.signal_var * box_measure(self.kernel, self.box_lo, self.box_hi)
        if n == 0:
            return total
        return total - float(np.einsum("ij,ij->", self._Ki[:n, :n], self._w_slot_order()))

    def _buffer_terms(self):
        """(U, Z, Y, groups) of the buffer, ext order (n, m): K_y^-1 = pad(Ki_0) + Z U^T and
        B = pad(B_0) + Y Z^T + Z Y^T, with the group of each buffered point; None if empty."""
        m = self._m
        if m == 0:
            return None
        n, n0 = self._n, self._n0
        U = self._U[:n, :m]
        Z = U / self._s[:m]
        return U, Z, self._b_factors(U, Z), self._grp[n0:n].copy()

    def _slot_view(self):
        """(X in ext order, group bounds over the folded slots, group keys, Ki_0, B_0, buffer):
        the training side of the factored products, the buffer not folded (``_buffer_terms``)."""
        n, n0 = self._n, self._n0
        point = np.empty(n0, dtype=np.int64)
        point[self._slot[:n0]] = np.arange(n0)
        Xt = np.vstack([self._X[point], self._X[n0:n]])
        bounds = np.concatenate([[0], np.cumsum(self._gsize)])
        return (Xt, bounds, self._group_keys, self._Ki[:n0, :n0], self._B[:n0, :n0],
                self._buffer_terms())

    def _factored_view(self, Xs):
        """The training side of factored.py's products for batch Xs, or None (plain path).

        Without ``group_dims`` the look-ahead's command columns are grouped on the fly (after a
        flush, one gather of Ki and B; a GP built for look-ahead queries groups them once,
        ``group_by``, and leaves its buffer unfolded).
        """
        if not self.factorize or self._n == 0:
            return None
        if self.group_dims is not None:
            state_dims = self.state_dims
            structure = factored.batch_structure(Xs, state_dims, self.group_dims,
                                                 ws=self._workspace)
            if structure is None:
                return None
            Xt, bounds, keys, Ki, B, buf = self._slot_view()
            return state_dims, self.group_dims, Xt, bounds, keys, Ki, B, structure, buf
        split = factored.factor_split(Xs, self._X[: self._n])
        if split is None:
            return None
        self.flush()
        d = self.kernel.dim
        group_dims = tuple(range(split, d))
        X = self._X[: self._n]
        keys, inv = factored.unique_rows(X[:, split:])
        order = np.argsort(inv, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(inv, minlength=keys.shape[0]))])
        n = self._n
        Ki, B = self._Ki[:n, :n], self._B[:n, :n]
        structure = factored.batch_structure(Xs, range(split), group_dims)
        return (tuple(range(split)), group_dims, X[order], bounds, keys,
                Ki[np.ix_(order, order)], B[np.ix_(order, order)], structure, None)

    def _plain_blocks(self, Xs):
        """(C, N) blocks k(Xs, X), k(Xs, X) K_y^-1, k(Xs, X) B, W(Xs, X) in ext order, the
        buffer's low-rank terms applied to the blocks (nothing folded)."""
        n, n0 = self._n, self._n0
        X = self._X[:n]
        KsT = self._to_ext(self.kernel.k(Xs, X))
        AT = np.zeros(KsT.shape)
        QT = np.zeros(KsT.shape)
        if n0:
            AT[:, :n0] = KsT[:, :n0] @ self._Ki[:n0, :n0]
            QT[:, :n0] = KsT[:, :n0] @ self._B[:n0, :n0]
        buf = self._buffer_terms()
        if buf is not None:
            U, Z, Y, _ = buf
            KZ = KsT @ Z
            AT += KZ @ U.T
            QT += (KsT @ Y) @ Z.T + KZ @ Y.T
        WsT = self._to_ext(w_cross(self.kernel, Xs, X, self.box_lo, self.box_hi))
        return KsT, AT, QT, WsT

    def information_gain(self, Xs) -> np.ndarray:
        """(m,) gain V(X) - V(X u {x}) of each candidate alone (eq. 10), batched.

        ``I(x) = int cov(t, x)^2 dt / (var(x) + sigma_n^2)``.
        """
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        self._ensure_information()
        w_self = w_elementwise(self.kernel, Xs, Xs, self.box_lo, self.box_hi)
        var = np.full(Xs.shape[0], self.kernel.signal_var)
        icov2 = w_self
        if self._n:
            view = self._factored_view(Xs)
            if view is not None:
                ka, wa, kq = factored.single_terms(self.kernel, self.box_lo, self.box_hi, Xs,
                                                   view, self._workspace)
            else:
                KsT, AT, QT, WsT = self._plain_blocks(Xs)
                ka = np.einsum("ij,ij->i", KsT, AT)
                wa = np.einsum("ij,ij->i", WsT, AT)
                kq = np.einsum("ij,ij->i", KsT, QT)
            var = var - ka
            icov2 = w_self - 2.0 * wa + kq
            neg = var < 0.0
            if neg.any():
                self.n_var_clamps += int(np.count_nonzero(neg))
                var[neg] = 0.0
            icov2 = np.maximum(icov2, 0.0)
        return icov2 / (var + self.noise_var)

    def joint_information_gain(self, Xs, set_ids, n_sets: int) -> np.ndarray:
        """(n_sets,) joint gain V(X) - V(X u S) of each set S (eq. 10), all sets in one call.

        ``I(S) = tr((C_SS + sigma_n^2 I)^-1 M_SS)``; the N-dependent work is shared by all sets
        (factored.py for look-ahead batches, else two GEMMs of the whole candidate block).
        """
        Xs = np.atleast_2d(np.asarray(Xs, dtype=np.float64))
        self._ensure_information()
        if self._n:
            view = self._factored_view(Xs)
            if view is not None:
                return factored.joint_gains(self.kernel, self.noise_var, self.box_lo,
                                            self.box_hi, Xs, set_ids, n_sets, view,
                                            self._workspace)
            KsT, AT, QT, WsT = self._plain_blocks(Xs)
        else:
            KsT = AT = QT = WsT = None
        return joint_gains_from_blocks(KsT, AT, QT, WsT, Xs, set_ids, n_sets, self.kernel,
                                       self.noise_var, self.box_lo, self.box_hi)

    # ------------------------------------------------------------------ self-check
    def check(self, repair: bool = False) -> dict:
        """Refactor from scratch (Cholesky) and compare; returns the relative discrepancies
        (max |incremental - fresh| over max |fresh|; the absolute one where fresh is all zero).

        With ``repair=True`` and a discrepancy above ``check_rtol`` the incremental arrays are
        replaced by the fresh ones (counted in ``n_repairs``). If K_y is not positive definite
        (possible only with the wrapped periodic form) the errors are inf and ``indefinite`` is 1.
        B is compared only once it is kept (``tracks_information``).
        """
        self.flush()
        n = self._n
        self.n_checks += 1
        keys = ("Ki", "alpha", "B") if self._info else ("Ki", "alpha")
        if n == 0:
            self.last_check = dict.fromkeys(keys, 0.0)
            return self.last_check
        try:
            Ki_ref, alpha_ref, _, B_ref = self._from_scratch(with_b=self._info)
        except np.linalg.LinAlgError:  # K_y indefinite (wrapped kernel): nothing to compare to
            self.last_check = dict.fromkeys(keys, np.inf) | {"indefinite": 1.0}
            return self.last_check

        def rel(a, b):  # against an all-zero reference (B when every W underflows) absolute
            scale = float(np.max(np.abs(b)))
            return float(np.max(np.abs(a - b))) / (scale if scale > 0.0 else 1.0)

        slot = self._slot[:n]
        errs = {"Ki": rel(self._Ki[:n, :n][np.ix_(slot, slot)], Ki_ref),
                "alpha": rel(self._alpha[:n], alpha_ref)}
        if self._info:
            errs["B"] = rel(self._B[:n, :n][np.ix_(slot, slot)], B_ref)
        self.last_check = errs
        if repair and max(errs.values()) > self.check_rtol:
            self._store_slot_order(self._Ki, Ki_ref)
            self._alpha[:n] = alpha_ref
            if self._info:
                self._store_slot_order(self._B, B_ref)
            self.n_repairs += 1
        return errs

    def _from_scratch(self, with_b: bool = True):
        """(Ki, alpha, W, B) of the n points in insertion order, by a Cholesky factorisation."""
        n = self._n
        X = self._X[:n]
        K = self.kernel.k(X, X)
        K[np.diag_indices(n)] += self.noise_var
        cf = sla.cho_factor(K, lower=True, check_finite=False)
        Ki = sla.cho_solve(cf, np.eye(n), check_finite=False)
        Ki = 0.5 * (Ki + Ki.T)
        alpha = sla.cho_solve(cf, self._y[:n], check_finite=False)
        W = B = None
        if with_b:
            W = w_cross(self.kernel, X, X, self.box_lo, self.box_hi)
            B = Ki @ W @ Ki
            B = 0.5 * (B + B.T)
        return Ki, alpha, W, B

    # ------------------------------------------------------------------ persistence
    _SCALARS = ("_n", "_n0", "_m", "n_adds", "n_guard", "n_var_clamps", "n_checks",
                "n_repairs", "_cap", "flush_every", "check_every", "_info")
    _BUFFERS = ("_U", "_Kc", "_Wc")  # (n, m) columns of the buffer; _Gb, _Hb are (n0, m)

    def state_dict(self) -> dict[str, np.ndarray]:
        """Every incremental array as it is (bit-exact), plus kernel and settings.

        The N x N blocks ``Ki`` and ``B`` are views of the live arrays, not copies (a checkpoint
        writes them at once; at N = 5000 a copy would be 400 MB more): copy them to keep them
        past the GP's next update.
        """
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
            "group_dims": np.array([] if self.group_dims is None else self.group_dims,
                                   dtype=np.int64),
            "group_keys": np.asarray(self._group_keys, dtype=np.float64).copy(),
            "gsize": self._gsize.copy(),
            "X": self._X[:n].copy(),
            "y": self._y[:n].copy(),
            "alpha": self._alpha[:n].copy(),
            "slot": self._slot[:n].copy(),
            "grp": self._grp[:n].copy(),
            "Ki": self._Ki[:n0, :n0],
            "s": self._s[:m].copy(),
            "U": self._U[:n, :m].copy(),
        }
        if self._info:
            d["B"] = self._B[:n0, :n0]
            d["Kc"] = self._Kc[:n, :m].copy()
            d["Wc"] = self._Wc[:n, :m].copy()
            d["wd"] = self._wd[:m].copy()
            d["Gb"] = self._Gb[:n0, :m].copy()
            d["Hb"] = self._Hb[:n0, :m].copy()
        for key in self._SCALARS:
            d[key.lstrip("_")] = np.array(int(getattr(self, key)))
        return d

    @classmethod
    def from_state_dict(cls, d: dict) -> ExactGP:
        """Rebuild a GP from ``state_dict()``; it continues bit for bit."""
        periods = [None if np.isnan(p) else float(p) for p in np.asarray(d["periods"])]
        kernel = SquaredExponential(np.asarray(d["length_scales"]), float(d["signal_var"]),
                                    periods, str(d["periodic"]) if "periodic" in d else "images")
        gdims = [int(v) for v in np.asarray(d["group_dims"]).reshape(-1)]
        gp = cls(kernel, float(d["noise_var"]), d["box_lo"], d["box_hi"],
                 check_every=int(d["check_every"]), capacity=int(d["cap"]),
                 flush_every=int(d["flush_every"]), check_rtol=float(d["check_rtol"]),
                 group_dims=gdims or None)
        gp._load_arrays(d)
        return gp

    def _load_arrays(self, d: dict) -> None:
        for key in self._SCALARS:
            if key not in ("_cap", "flush_every", "check_every"):
                setattr(self, key, int(d[key.lstrip("_")]))
        self._info = bool(self._info)
        n, n0, m = self._n, self._n0, self._m
        keys = np.asarray(d["group_keys"], dtype=np.float64)
        self._gsize = np.asarray(d["gsize"], dtype=np.int64).copy()
        if self.group_dims is None:
            self._group_index = {(): 0} if self._gsize.size else {}
            self._group_keys = keys
        else:
            self._group_keys = keys.reshape(-1, len(self.group_dims))
            self._group_index = {tuple(float(v) for v in row): c
                                 for c, row in enumerate(self._group_keys)}
        self._X[:n] = d["X"]
        self._y[:n] = d["y"]
        self._alpha[:n] = d["alpha"]
        self._slot[:n] = d["slot"]
        self._grp[:n] = d["grp"]
        self._Ki[:n0, :n0] = d["Ki"]
        self._s[:m] = d["s"]
        self._U[:n, :m] = d["U"]
        if self._info:
            self._B = np.zeros((self._cap, self._cap))
            self._B[:n0, :n0] = d["B"]
            self._Kc[:n, :m] = d["Kc"]
            self._Wc[:n, :m] = d["Wc"]
            self._wd[:m] = d["wd"]
            self._Gb[:n0, :m] = d["Gb"]
            self._Hb[:n0, :m] = d["Hb"]
