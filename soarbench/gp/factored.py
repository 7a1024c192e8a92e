"""Information gain of product-structured batches (the look-ahead's) from per-state products.

### Description
The look-ahead sends C = 819 candidates: 91 distinct states times the 9 actions. Split the input
dimensions into the state part S and the grouped part D (the commands, ``ExactGP.group_by``);
the squared-exponential kernel and its box integral (eq. 11) are products over dimensions, so

    k(x, X_i) = K_S[s, i] kappa[a, c_i],        W(x, X_i) = W_S[s, i] omega[a, c_i]

for a candidate x = (state s, action a) and a training point i of group c_i, with K_S, W_S
(u_S x N) over the distinct states and kappa, omega tiny tables over (action, group). Every
quantity of a set S of candidates (eq. 10) is a bilinear form ``k(x_j, X) M k(x_l, X)^T`` with
``M = K_y^-1`` or ``B``, or ``W(x_j, X) K_y^-1 k(x_l, X)^T``. With the training points stored
grouped (contiguous slices I_c, the GP's slot order)::

    P[s, M, c, :] = K_S[s, I_c] M[I_c, :]                                   (the products)
    G[c', s, t, s', M, c] = sum_{i in I_c'} T_t[s, i] P[s', M, c, i]        (T_0 = K_S, T_1 = W_S)
    k(x_j) M k(x_l)^T = sum_{c', c} kappa[a_j, c'] kappa[a_l, c] G[c', s_j, 0, s_l, M, c]

(omega[a_j, c'] in place of kappa for the W form). The products cost 2 N^2 u_S flops per M:
the floor of a decision. G is needed only for state pairs inside one set (9 states at the
deepest level, 1 above), so it costs O(N u_set^2) per set, and no (C, N) block is ever formed.
The prior blocks of a set, k(S, S) and W(S, S), come from the same factorisation over the
distinct states.

### Workspace
The products are written into buffers kept between calls (``Workspace``), not allocated per
decision.
"""

from __future__ import annotations

import numpy as np

from .infogain import w_cross
from .kernel import SquaredExponential, unique_rows

_MIN_TRAIN = 64  # an ungrouped GP below this many points takes the plain GEMMs
_MAX_TRAIN_GROUPS = 32  # distinct D-rows among the training points (ungrouped GP)

__all__ = ["Workspace", "factor_split", "has_structure", "joint_gains", "single_terms",
           "unique_rows"]


class Workspace:
    """Buffers reused across calls: the products P (u, 2, g, n) and the tables (u, 2, n)."""

    def __init__(self):
        self._flat = {}

    def array(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous array of ``shape`` carved from a buffer that only grows."""
        size = int(np.prod(shape))
        buf = self._flat.get(name)
        if buf is None or buf.size < size:
            buf = np.empty(max(size, int(1.25 * (0 if buf is None else buf.size))))
            self._flat[name] = buf
        return buf[:size].reshape(shape)


def distinct_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of A in order of first appearance, and the inverse index.

    (The look-ahead's tree states then keep their tree order, so each set's states are a
    contiguous run.)
    """
    uq, inv = unique_rows(A)
    first = np.full(uq.shape[0], A.shape[0], dtype=np.int64)
    np.minimum.at(first, inv, np.arange(A.shape[0]))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uq[order], rank[inv]


def has_structure(Xs: np.ndarray, state_dims, group_dims, max_frac: float = 0.5) -> bool:
    """True if the batch has few distinct states (at most max_frac of its rows) and the
    states times the actions are at most twice the rows (a product-structured batch)."""
    C = Xs.shape[0]
    us = unique_rows(Xs[:, list(state_dims)])[0].shape[0]
    if us > max_frac * C:
        return False
    q = unique_rows(Xs[:, list(group_dims)])[0].shape[0]
    return us * q <= 2 * C


def factor_split(Xs: np.ndarray, X: np.ndarray, max_frac: float = 0.5):
    """For a GP without grouping: best split (S = dims[:split], D = dims[split:]), or None."""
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


class _Batch:
    """The factorised batch: distinct states and actions, tables and products."""

    def __init__(self, kernel: SquaredExponential, box_lo, box_hi, Xs, view, ws: Workspace):
        state_dims, group_dims, Xt, bounds, keys, Ki, B = view
        sd, gd = list(state_dims), list(group_dims)
        self.bounds = bounds
        self.s_uq, self.s_inv = distinct_rows(Xs[:, sd])
        self.a_uq, self.a_inv = distinct_rows(Xs[:, gd])
        self.k_s = kernel.sub(sd, 1.0)
        self.k_d = kernel.sub(gd)
        self.lo_s, self.hi_s = box_lo[sd], box_hi[sd]
        self.lo_d, self.hi_d = box_lo[gd], box_hi[gd]
        u, n, g = self.s_uq.shape[0], Xt.shape[0], len(bounds) - 1
        self.u, self.n, self.g = u, n, g
        T = ws.array("tables", (u, 2, n))
        XtS = Xt[:, sd]
        T[:, 0] = self.k_s.k(self.s_uq, XtS)
        T[:, 1] = w_cross(self.k_s, self.s_uq, XtS, self.lo_s, self.hi_s)
        self.T = T
        keys = np.asarray(keys, dtype=np.float64).reshape(g, len(gd))
        self.kap = self.k_d.k(self.a_uq, keys)  # (q, g), carries sigma_f^2
        self.omg = w_cross(self.k_d, self.a_uq, keys, self.lo_d, self.hi_d)  # sigma_f^4
        P = ws.array("products", (u, 2, g, n))
        for c in range(g):  # the floor: 2 N^2 u flops per matrix, contiguous slices
            a, b = bounds[c], bounds[c + 1]
            for mi, M in enumerate((Ki, B)):
                if b > a:
                    np.matmul(T[:, 0, a:b], M[a:b], out=P[:, mi, c, :])
                else:
                    P[:, mi, c, :] = 0.0
        self.P = P

    def pair_terms(self, sigma: np.ndarray) -> np.ndarray:
        """G (g, n_sig, ut, 2, ut, 2, g) for stacked state lists sigma (n_sig, ut)."""
        n_sig, ut = sigma.shape
        g, n = self.g, self.n
        flat = sigma.reshape(-1)
        if np.array_equal(flat, np.arange(flat[0], flat[0] + flat.size)):
            Ts = self.T[flat[0]:flat[0] + flat.size]  # a contiguous run: views, no copies
            Ps = self.P[flat[0]:flat[0] + flat.size]
        else:
            Ts, Ps = self.T[flat], self.P[flat]
        Ts = Ts.reshape(n_sig, ut * 2, n)
        Ps = Ps.reshape(n_sig, ut * 2 * g, n)
        G = np.zeros((g, n_sig, 2 * ut, 2 * g * ut))
        for c in range(g):
            a, b = self.bounds[c], self.bounds[c + 1]
            if b > a:
                np.matmul(Ts[:, :, a:b], Ps[:, :, a:b].transpose(0, 2, 1), out=G[c])
        return G.reshape(g, n_sig, ut, 2, ut, 2, g)


def single_terms(kernel: SquaredExponential, box_lo, box_hi, Xs, view, ws: Workspace):
    """(k K_y^-1 k^T, W K_y^-1 k^T, k B k^T) of each candidate alone, (C,) each."""
    fb = _Batch(kernel, box_lo, box_hi, Xs, view, ws)
    G = fb.pair_terms(np.arange(fb.u)[:, None])[:, :, 0, :, 0]  # (g, u, 2, 2, g)
    H = np.einsum("pstmc,ac->pstma", G, fb.kap)
    Hj = H[:, fb.s_inv, :, :, fb.a_inv]  # (C, g, 2, 2)
    kap, omg = fb.kap[fb.a_inv], fb.omg[fb.a_inv]
    ka = np.einsum("jp,jp->j", kap, Hj[:, :, 0, 0])
    wa = np.einsum("jp,jp->j", omg, Hj[:, :, 1, 0])
    kq = np.einsum("jp,jp->j", kap, Hj[:, :, 0, 1])
    return ka, wa, kq


def joint_gains(kernel: SquaredExponential, noise_var: float, box_lo, box_hi, Xs, set_ids,
                n_sets: int, view, ws: Workspace) -> np.ndarray:
    """Joint gain tr((C_SS + s_n^2 I)^-1 M_SS) of every set (eq. 10), factorised."""
    set_ids = np.asarray(set_ids, dtype=np.int64)
    gains = np.zeros(n_sets)
    if set_ids.size == 0:
        return gains
    if set_ids.min() < 0 or set_ids.max() >= n_sets:
        raise ValueError(f"set_ids must lie in [0, {n_sets}), got [{set_ids.min()}, "
                         f"{set_ids.max()}]")
    fb = _Batch(kernel, box_lo, box_hi, Xs, view, ws)
    q = fb.a_uq.shape[0]
    order = np.argsort(set_ids, kind="stable")
    sizes = np.bincount(set_ids, minlength=n_sets)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    # each set's distinct states; sets with the same states share their pair terms
    sigmas: dict[tuple, int] = {}
    set_sigma = np.full(n_sets, -1)
    for sid in np.flatnonzero(sizes):
        rows = order[starts[sid]:starts[sid] + sizes[sid]]
        st = tuple(dict.fromkeys(fb.s_inv[rows].tolist()))
        set_sigma[sid] = sigmas.setdefault(st, len(sigmas))
    by_len: dict[int, list[tuple]] = {}
    for st in sigmas:
        by_len.setdefault(len(st), []).append(st)
    flats = {}  # sigma -> (KA, WA, KQ) over (state in sigma, action) x (state, action)
    for ut, sts in by_len.items():
        G = fb.pair_terms(np.array(sts, dtype=np.int64))
        H = np.einsum("pxstymc,bc->pxstymb", G, fb.kap)
        KA = np.einsum("ap,pxsyb->xsayb", fb.kap, H[:, :, :, 0, :, 0, :])
        WA = np.einsum("ap,pxsyb->xsayb", fb.omg, H[:, :, :, 1, :, 0, :])
        KQ = np.einsum("ap,pxsyb->xsayb", fb.kap, H[:, :, :, 0, :, 1, :])
        for x, st in enumerate(sts):
            flats[st] = tuple(A[x].reshape(ut * q, ut * q) for A in (KA, WA, KQ))
    sig_list = list(sigmas)
    # prior blocks from the distinct states and actions
    KSS = fb.k_s.k(fb.s_uq, fb.s_uq)
    WSS = w_cross(fb.k_s, fb.s_uq, fb.s_uq, fb.lo_s, fb.hi_s)
    KAA = fb.k_d.k(fb.a_uq, fb.a_uq)
    WAA = w_cross(fb.k_d, fb.a_uq, fb.a_uq, fb.lo_d, fb.hi_d)
    for s in np.unique(sizes[sizes > 0]):
        sets = np.flatnonzero(sizes == s)
        idx = order[starts[sets][:, None] + np.arange(s)[None, :]]  # (k, s) candidate rows
        si, ai = fb.s_inv[idx], fb.a_inv[idx]
        Kss = KSS[si[:, :, None], si[:, None, :]] * KAA[ai[:, :, None], ai[:, None, :]]
        Wss = WSS[si[:, :, None], si[:, None, :]] * WAA[ai[:, :, None], ai[:, None, :]]
        KA = np.empty((sets.size, s, s))
        WA = np.empty_like(KA)
        KQ = np.empty_like(KA)
        for x, sid in enumerate(sets):
            st = sig_list[set_sigma[sid]]
            local = {state: k for k, state in enumerate(st)}
            li = np.array([local[v] for v in si[x].tolist()]) * q + ai[x]
            full = flats[st]
            if li.size == full[0].shape[0] and np.array_equal(li, np.arange(li.size)):
                KA[x], WA[x], KQ[x] = full
            else:
                mesh = np.ix_(li, li)
                KA[x], WA[x], KQ[x] = (A[mesh] for A in full)
        C = Kss - KA
        M = Wss - WA - WA.transpose(0, 2, 1) + KQ
        C = 0.5 * (C + C.transpose(0, 2, 1))
        M = 0.5 * (M + M.transpose(0, 2, 1))
        C[:, np.arange(s), np.arange(s)] += noise_var
        gains[sets] = np.trace(np.linalg.solve(C, M), axis1=1, axis2=2)
    return gains
