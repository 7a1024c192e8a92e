"""Closed-form box integrals of the squared-exponential kernel: variance volume, information gain.

### Description
The paper measures exploration by the GP variance integrated over the state-action box (eq. 9),
``V(X) = sigma_f^2 |box| - tr(K_y^-1 W)``, where ``W_ij = int k(x, X_i) k(x, X_j) dx`` (eq. 11; the
printed equation lost the ``erf`` of each factor). The information gain of observing a set S is
``I(S) = V(X) - V(X u S)`` (eq. 10), which equals ``tr((C_SS + sigma_n^2 I)^-1 M_SS)`` with
``C`` the posterior covariance and ``M_SS = int cov(x, S)^T cov(x, S) dx``. This module holds the
per-dimension integrals; the GP (exact.py) holds the matrices.

### One dimension
Ordinary dimension, box ``[a, b]``, length scale ``l``, ``c = (u + v) / 2``::

    int_a^b e^{-(x-u)^2 / 2l^2} e^{-(x-v)^2 / 2l^2} dx
        = e^{-(u-v)^2 / 4l^2} (sqrt(pi) l / 2) [erf((b - c) / l) - erf((a - c) / l)]

Periodic dimension of period P with the default periodic-images kernel (kernel.py), integrated
over one full period: unfolding the image sum turns it into an integral over the whole line,
``(sqrt(pi) l / Z^2) sum_j exp(-(delta + j P)^2 / 4 l^2)``, ``delta = wrap(u - v)`` (no erf).

With the paper-literal wrapped kernel, integrated over one full period (shift invariant, so it
depends
only on ``delta = |wrap(u - v)|``): the wrapped difference ``x - v`` jumps once inside the period,
so the integral splits into two Gaussian pieces, each closed form (exact for every length scale)::

    G(s, lo, hi) = e^{-s^2 / 4l^2} (sqrt(pi) l / 2) [erf((hi - s/2) / l) - erf((lo - s/2) / l)]
    w(delta)     = G(delta - P, -P/2, delta - P/2) + G(delta, delta - P/2, P/2)
                 = sqrt(pi) l [e^{-delta^2 / 4l^2} erf((P - delta) / 2l)
                               + e^{-(P - delta)^2 / 4l^2} erf(delta / 2l)]

(each piece's erf limits are symmetric about its centre, so two erf evaluations suffice).

The full integral is ``sigma_f^4`` times the product of the per-dimension factors. On a periodic
dimension the box bounds are ignored: the integral always spans one period.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotri
from scipy.special import erf

from .kernel import SquaredExponential, product_of_tables, wrap

_SQRT_PI_2 = 0.5 * np.sqrt(np.pi)
_CHOLESKY_MIN_SET = 32  # sets at least this large take the Cholesky inverse in trace_of_solve


def checked_set_ids(set_ids, n_sets: int) -> np.ndarray:
    """``set_ids`` as int64, each in [0, n_sets) (ValueError naming the range otherwise)."""
    set_ids = np.asarray(set_ids, dtype=np.int64)
    if set_ids.size and (set_ids.min() < 0 or set_ids.max() >= n_sets):
        raise ValueError(f"set_ids must lie in [0, {n_sets}), got [{set_ids.min()}, "
                         f"{set_ids.max()}]")
    return set_ids


def box_measure(kernel: SquaredExponential, box_lo, box_hi) -> float:
    """|box|: product of the side lengths, a full period on periodic dimensions."""
    lo = np.asarray(box_lo, dtype=np.float64)
    hi = np.asarray(box_hi, dtype=np.float64)
    sides = [p if p is not None else hi[m] - lo[m] for m, p in enumerate(kernel.periods)]
    return float(np.prod(sides))


def dim_factor(kernel: SquaredExponential, m: int, u, v, lo: float, hi: float) -> np.ndarray:
    """int k_m(x, u) k_m(x, v) dx over dimension m (unit signal variance), broadcasting u, v."""
    l = kernel.length_scales[m]
    p = kernel.periods[m]
    if p is None:
        c = 0.5 * (u + v)
        d = u - v
        return np.exp(-(d * d) / (4.0 * l * l)) * (_SQRT_PI_2 * l) * (
            erf((hi - c) / l) - erf((lo - c) / l))
    if kernel.is_images(m):
        # int over one period of two periodised Gaussians = sum_j (g * g)(delta + j P),
        # (g * g)(s) = sqrt(pi) l exp(-s^2 / 4 l^2); terms below 1e-17 dropped
        _, norm = kernel._images[m]
        J = max(1, int(np.ceil(12.5 * l / p - 0.5)))
        delta = wrap(u - v, p)
        out = 0.0
        for j in range(-J, J + 1):
            s = (delta + j * p) / (2.0 * l)
            out = out + np.exp(-s * s)
        return (2.0 * _SQRT_PI_2 * l / (norm * norm)) * out
    delta = np.abs(wrap(u - v, p))
    rest = p - delta
    inv = 1.0 / (2.0 * l)
    return (2.0 * _SQRT_PI_2 * l) * (np.exp(-(delta * inv) ** 2) * erf(rest * inv)
                                     + np.exp(-(rest * inv) ** 2) * erf(delta * inv))


def w_cross(kernel: SquaredExponential, A, B, box_lo, box_hi) -> np.ndarray:
    """(n, m) block W(A_i, B_j) = int_box k(x, A_i) k(x, B_j) dx.

    The factors are tabulated on the distinct rows of each group of A's dimensions and gathered
    (``kernel.row_groups``), so a look-ahead batch costs a few memory passes.
    """
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    B = np.atleast_2d(np.asarray(B, dtype=np.float64))

    def table(dims, rows):
        t = None
        for j, m in enumerate(dims):
            f = dim_factor(kernel, m, rows[:, j, None], B[None, :, m], box_lo[m], box_hi[m])
            t = f if t is None else t * f
        return t

    out = product_of_tables(A, table)
    out *= kernel.signal_var ** 2
    return out


def w_elementwise(kernel: SquaredExponential, A, B, box_lo, box_hi) -> np.ndarray:
    """W(A[..., :], B[..., :]) for broadcast-compatible arrays of points (..., d)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    out: np.ndarray | float = kernel.signal_var ** 2
    for m in range(kernel.dim):
        out = out * dim_factor(kernel, m, A[..., m], B[..., m], box_lo[m], box_hi[m])
    return np.asarray(out)


def k_elementwise(kernel: SquaredExponential, A, B) -> np.ndarray:
    """k(A[..., :], B[..., :]) for broadcast-compatible arrays of points (..., d)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    out: np.ndarray | float = kernel.signal_var
    for m in range(kernel.dim):
        out = out * kernel.factor(A[..., m], B[..., m], m)
    return np.asarray(out)


def trace_of_solve(C: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(k,) tr(C_j^-1 M_j) of a batch (k, s, s): C_j symmetric positive definite, M_j square
    (its symmetric part is what counts); eq. 10's joint gain with C = C_SS + sigma_n^2 I.

    Small sets: one batched LU solve. Sets of ``_CHOLESKY_MIN_SET`` or more: C^-1 from its
    Cholesky factor (LAPACK potrf, potri: s^3 flops against the solve's 8 s^3 / 3), then
    tr(C^-1 M) = sum_ab (C^-1)_ab M_ab over the lower triangle of C^-1 that potri writes, so M
    need not be symmetrised; a C that rounding left not positive definite takes the LU solve.
    """
    k, s, _ = C.shape
    if s < _CHOLESKY_MIN_SET:
        M = 0.5 * (M + M.transpose(0, 2, 1))
        return np.trace(np.linalg.solve(C, M), axis1=1, axis2=2)
    out = np.empty(k)
    for j in range(k):
        low, info = dpotrf(C[j], lower=1, clean=1)  # the upper triangle zeroed
        if info == 0:
            low, info = dpotri(low, lower=1)  # the lower triangle of C^-1, upper still zero
        if info != 0:
            Mj = 0.5 * (M[j] + M[j].T)
            out[j] = np.trace(np.linalg.solve(C[j], Mj))
            continue
        # sum over the full symmetric C^-1: twice the lower triangle's, less the diagonal's
        # (M's two triangles enter through M_ab + M_ba, the symmetrised M's trace form)
        lower_sum = np.vdot(low, M[j]) + np.vdot(low.T, M[j])
        out[j] = lower_sum - np.vdot(np.diagonal(low), np.diagonal(M[j]))
    return out


def joint_gains_from_blocks(KsT, AT, QT, WsT, Xs, set_ids, n_sets, kernel, noise_var,
                            box_lo, box_hi) -> np.ndarray:
    """Joint gain tr((C_SS + s_n^2 I)^-1 M_SS) of every set, from the (C, N) candidate blocks.

    KsT = k(Xs, X), AT = KsT K_y^-1, QT = KsT K_y^-1 W K_y^-1, WsT = W(Xs, X), all (C, N).
    Sets of equal size are stacked and solved as one batch.
    """
    set_ids = checked_set_ids(set_ids, n_sets)
    gains = np.zeros(n_sets)
    if set_ids.size == 0:
        return gains
    order = np.argsort(set_ids, kind="stable")
    sizes = np.bincount(set_ids, minlength=n_sets)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for s in np.unique(sizes[sizes > 0]):
        sets = np.flatnonzero(sizes == s)
        idx = order[starts[sets][:, None] + np.arange(s)[None, :]]  # (g, s) candidate rows
        flat = idx.reshape(-1)
        # sets stored one after another (the look-ahead's layout): views instead of gathers
        run = bool(np.all(np.diff(flat) == 1))

        def rows(M, flat=flat, idx=idx, run=run, s=s):
            if run:
                return M[flat[0]:flat[-1] + 1].reshape(idx.shape[0], s, M.shape[1])
            return M[idx]

        XS = rows(Xs)
        if s >= 16:  # large sets: per-set blocks from deduplicated tables (look-ahead levels)
            Kss = np.stack([kernel.k(XS[j], XS[j]) for j in range(XS.shape[0])])
            Wss = np.stack([w_cross(kernel, XS[j], XS[j], box_lo, box_hi)
                            for j in range(XS.shape[0])])
        else:
            Kss = k_elementwise(kernel, XS[:, :, None, :], XS[:, None, :, :])
            Wss = w_elementwise(kernel, XS[:, :, None, :], XS[:, None, :, :], box_lo, box_hi)
        if KsT is not None and KsT.shape[1] > 0:
            KS, AS, QS, WS = rows(KsT), rows(AT), rows(QT), rows(WsT)
            ASt = AS.transpose(0, 2, 1)
            C = Kss - KS @ ASt
            WA = WS @ ASt
            M = Wss - WA - WA.transpose(0, 2, 1) + KS @ QS.transpose(0, 2, 1)
        else:
            C, M = Kss, Wss
        C = 0.5 * (C + C.transpose(0, 2, 1))
        M = 0.5 * (M + M.transpose(0, 2, 1))
        C[:, np.arange(s), np.arange(s)] += noise_var
        gains[sets] = np.trace(np.linalg.solve(C, M), axis1=1, axis2=2)
    return gains
