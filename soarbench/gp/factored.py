"""Candidate products ``k(Xs, X) M`` for product-structured batches (the look-ahead's).

### Description
The heavy part of a decision is ``k(Xs, X) M`` for ``M = K_y^-1`` and ``M = B`` (N x N): two
GEMMs of 2 N^2 C flops. The squared-exponential kernel is a product over dimensions. When the
dimensions split into a leading group S in which the candidates have few distinct rows (u_S: the
look-ahead's 91 distinct states) and a trailing group D in which candidates and training points
both take few distinct rows (the commands: 9 combinations), then
``k(x, X_i) = k_S(x_S, X_iS) kappa(x_D, X_iD)`` and, exactly (the same sums, regrouped)::

    (k(Xs, X) M)[j] = sum_c kappa[a_j, c] P_c[s_j],     P_c = k_S(S_distinct, X_{I_c, S}) M[I_c, :]

where ``I_c`` are the training points whose D-row is the c-th distinct one, ``s_j`` and ``a_j`` the
distinct S- and D-rows of candidate j. The GEMM work drops from 2 N^2 C to 2 N^2 u_S flops
(9x for the look-ahead: 91 states instead of 819 candidates), plus one gather of M's rows.
Batches without that structure take the plain GEMMs.
"""

from __future__ import annotations

import numpy as np

from .kernel import SquaredExponential, unique_rows

_MIN_TRAIN = 64  # below this the plain GEMMs are cheap anyway
_MAX_TRAIN_GROUPS = 32  # distinct D-rows among the training points


def factor_split(Xs: np.ndarray, X: np.ndarray, max_frac: float = 0.5):
    """Best split (S = dims[:split], D = dims[split:]) for ``factored_products``, or None."""
    C, d = Xs.shape
    n = X.shape[0]
    if n < _MIN_TRAIN or d < 2:
        return None
    best = None
    for split in range(1, d):
        us = unique_rows(Xs[:, :split])[0].shape[0]
        if us > max_frac * C or (best is not None and us >= best[1]):
            continue
        dc = unique_rows(Xs[:, split:])[0].shape[0]
        if us * dc > 2 * C:
            continue
        dn = unique_rows(X[:, split:])[0].shape[0]
        if dn > _MAX_TRAIN_GROUPS:
            continue
        if best is None or us < best[1]:
            best = (split, us)
    return None if best is None else best[0]


def factored_products(kernel: SquaredExponential, Xs: np.ndarray, X: np.ndarray, mats,
                      split: int):
    """k(Xs, X) (C, N) and [k(Xs, X) M for M in mats], each (C, N), by the regrouped sums."""
    d = kernel.dim
    k_s = kernel.sub(range(split), 1.0)
    k_d = kernel.sub(range(split, d))
    s_uq, s_inv = unique_rows(Xs[:, :split])
    dc_uq, dc_inv = unique_rows(Xs[:, split:])
    dn_uq, dn_inv = unique_rows(X[:, split:])
    KS = k_s.k(s_uq, X[:, :split])  # (u_S, N)
    kap = k_d.k(dc_uq, dn_uq)  # (d_C, d_N)
    KsT = KS[s_inv]
    KsT *= kap[dc_inv][:, dn_inv]
    order = np.argsort(dn_inv, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(dn_inv, minlength=dn_uq.shape[0]))])
    us, n = KS.shape
    outs = []
    for M in mats:
        P = np.empty((dn_uq.shape[0], us, n))
        for c in range(dn_uq.shape[0]):
            rows = order[bounds[c]:bounds[c + 1]]
            P[c] = KS[:, rows] @ M[rows]
        AT3 = (kap @ P.reshape(P.shape[0], -1)).reshape(kap.shape[0], us, n)
        outs.append(AT3[dc_inv, s_inv])
    return KsT, outs
