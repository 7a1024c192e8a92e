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

(omega[a_j, c'] in place of kappa for the W form). The products cost 2 N^2 u_S flops for
K_y^-1 and about half that for B (below): the floor of a decision. G is needed only for state
pairs inside one set (9 states at the deepest level, 1 above), so it costs O(N u_set^2) per set,
and no (C, N) block is ever formed. The prior blocks of a set, k(S, S) and W(S, S), come from
the same factorisation over the distinct states.

### Symmetry
B is symmetric and its form has the same table on both sides, so
``G[c', s, 0, s', B, c] = G[c, s', 0, s, B, c']``: the B products are formed only for the
columns of the groups c' <= c (``B[I_c, I_0 + ... + I_c]``, a contiguous prefix in the slot
order), and the pair terms with c < c' are taken from their mirror entries. The K_y^-1
products stay whole: the W form ``W K_y^-1 k^T`` has different tables on its two sides. The
mirrored entries are the same sums in another order, so the values are not bit for bit those
of the form with every block computed: the information values of an egp_full decision at
N = 3000 differed by at most 3e-11 relative (information gains subtract near-equal terms).

### Buffer
The GP's last m adds may sit in its low-rank buffer: K_y^-1 = pad(Ki_0) + Z U^T and
B = pad(B_0) + Y Z^T + Z Y^T (exact.py). The products use the folded Ki_0 and B_0 only; the
rest adds to P rank-m terms such as ``(K_S[:, I_c] Z[I_c]) U^T``, whose contraction with the
tables is ``G += (sum_{i in I_c'} T_t[s, i] U[i]) . (sum_{i in I_c} K_S[s', i] Z[i])``: sums of
O(N m) per state, so a learner need not fold after every add.

### Workspace
The products, the pair terms and their contractions with the action tables are written into
buffers kept between calls (``Workspace``), not allocated per decision; the action tables
themselves (the same 9 commands and command groups every decision) are kept while their inputs
are unchanged.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numba import njit

from .infogain import checked_set_ids, trace_of_solve
from .kernel import SquaredExponential, unique_rows
from .tables import k_and_w

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
_MIN_TRAIN = 64  # an ungrouped GP below this many points takes the plain GEMMs
_MAX_TRAIN_GROUPS = 32  # distinct D-rows among the training points (ungrouped GP)

__all__ = ["Workspace", "batch_structure", "factor_split", "joint_gains", "single_terms",
           "unique_rows"]


class Workspace:
    """Buffers reused across calls: the products P (u, 2, g, n), the tables (u, 2, n) and the
    pair terms of ``_Batch.pair_terms``, and the last batch's ``_SetLayout``."""

    def __init__(self) -> None:
        self._flat: dict[str, np.ndarray] = {}
        self._memo: dict[str, tuple[tuple[bytes, ...], np.ndarray]] = {}
        self.set_layout: _SetLayout | None = None  # joint_gains' index work, last structure
        self.structure: tuple | None = None  # batch_structure's last max_frac and classes

    def array(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous array of ``shape`` carved from a buffer that only grows."""
        size = math.prod(shape)  # not np.prod: a decision asks for some 16 arrays
        buf = self._flat.get(name)
        if buf is None or buf.size < size:
            # zeros, not empty: the B products' columns a decision never writes (module
            # docstring, "Symmetry") are still read by the pair terms' GEMMs (the entries they
            # give are replaced by their mirrors), so they must hold finite numbers, never
            # uninitialised memory (garbage there gave an invalid-value warning in CI; a
            # denormal could also slow the GEMM)
            buf = np.zeros(max(size, int(1.25 * (0 if buf is None else buf.size))))
            self._flat[name] = buf
        return buf[:size].reshape(shape)

    def memo(self, name: str, inputs: tuple[np.ndarray, ...], compute) -> np.ndarray:
        """``compute()``, kept and returned again while ``inputs`` are bit for bit the last
        call's (the action tables: the same 9 commands and groups every decision)."""
        key = tuple(np.ascontiguousarray(a).tobytes() for a in inputs)
        last = self._memo.get(name)
        if last is None or last[0] != key:
            last = (key, compute())
            self._memo[name] = last
        return last[1]


def distinct_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of A in order of first appearance, and the inverse index.

    (The look-ahead's tree states then keep their tree order, so each set's states are a
    contiguous run.) Runs of equal consecutive rows (a state repeated for its 9 actions) are
    collapsed first, so only the run heads are sorted.
    """
    n = A.shape[0]
    if n > 1:
        head = np.empty(n, dtype=bool)
        head[0] = True
        np.any(A[1:] != A[:-1], axis=1, out=head[1:])
        if not head.all():
            uq, inv_heads = distinct_rows(A[head])
            return uq, inv_heads[np.cumsum(head) - 1]
    uq, inv = unique_rows(A)
    first = np.full(uq.shape[0], A.shape[0], dtype=np.int64)
    np.minimum.at(first, inv, np.arange(A.shape[0]))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uq[order], rank[inv]


def _same_classes(A: np.ndarray, first: np.ndarray, inv: np.ndarray) -> np.ndarray | None:
    """``distinct_rows(A)[0]`` when A's rows fall into the classes ``inv`` of an earlier
    batch (every row equal to its class's first row ``A[first]``, those rows distinct), else
    None: the check costs a gather and a compare, not a sort."""
    if A.shape[0] != inv.size:
        return None
    uq = A[first]
    if not np.array_equal(uq[inv], A) or not _distinct(uq):
        return None
    return uq


def _distinct(A: np.ndarray) -> bool:
    """Whether the rows of A are pairwise distinct (no NaN allowed): neighbours in
    lexicographic order differ somewhere (one sort, not ``unique_rows``' per-column ones)."""
    if A.shape[0] < 2:
        return True
    if np.isnan(A).any():
        return False
    S = A[np.lexsort(A.T[::-1])]
    return bool(np.any(S[1:] != S[:-1], axis=1).all())


def batch_structure(Xs: np.ndarray, state_dims, group_dims, max_frac: float = 0.5,
                    ws: Workspace | None = None):
    """(distinct states, their inverse, distinct actions, their inverse) of a batch with few
    distinct states (at most max_frac of its rows) whose states times actions are at most
    twice its rows (a product-structured batch), else None. First-appearance order.

    With ``ws`` the last batch's classes are kept and a batch that repeats them (the
    look-ahead's tree, every decision) takes them after a check (``_same_classes``).
    """
    C = Xs.shape[0]
    S, D = Xs[:, list(state_dims)], Xs[:, list(group_dims)]
    last = None if ws is None else ws.structure
    if last is not None and last[0] == max_frac:
        _, (s_first, s_inv), (a_first, a_inv) = last
        s_uq = _same_classes(S, s_first, s_inv)
        a_uq = None if s_uq is None else _same_classes(D, a_first, a_inv)
        if a_uq is not None:
            return s_uq, s_inv, a_uq, a_inv
    if ws is not None:
        ws.structure = None
    s_uq, s_inv = distinct_rows(S)
    if s_uq.shape[0] > max_frac * C:
        return None
    a_uq, a_inv = distinct_rows(D)
    if s_uq.shape[0] * a_uq.shape[0] > 2 * C:
        return None
    if ws is not None:  # first appearances: inverse values are numbered in that order
        for inv in (s_inv, a_inv):
            inv.setflags(write=False)  # kept and handed out again: no caller may change it
        ws.structure = (max_frac, (np.unique(s_inv, return_index=True)[1], s_inv),
                        (np.unique(a_inv, return_index=True)[1], a_inv))
    return s_uq, s_inv, a_uq, a_inv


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
        state_dims, group_dims, Xt, bounds, keys, Ki, B, structure, buf = view
        sd, gd = list(state_dims), list(group_dims)
        self.bounds = bounds
        self.s_uq, self.s_inv, self.a_uq, self.a_inv = structure
        self.k_s = kernel.sub(sd, 1.0)
        self.k_d = kernel.sub(gd)
        self.lo_s, self.hi_s = box_lo[sd], box_hi[sd]
        self.lo_d, self.hi_d = box_lo[gd], box_hi[gd]
        u, n, g = self.s_uq.shape[0], Xt.shape[0], len(bounds) - 1
        self.u, self.n, self.g = u, n, g
        self.ws = ws
        self.T = k_and_w(self.k_s, self.s_uq, Xt[:, sd], self.lo_s, self.hi_s,
                         ws.array("tables", (u, 2, n)))
        keys = np.asarray(keys, dtype=np.float64).reshape(g, len(gd))
        kw = ws.memo("action_tables", (self.a_uq, keys, self.k_d.length_scales),
                     lambda: k_and_w(self.k_d, self.a_uq, keys, self.lo_d, self.hi_d,
                                     np.empty((self.a_uq.shape[0], 2, g))))
        self.kap, self.omg = kw[:, 0], kw[:, 1]  # (q, g): sigma_f^2 and sigma_f^4 included
        n0 = int(bounds[-1])  # folded points; ext columns n0.. are the buffered ones
        P = ws.array("products", (2, u, g, n))
        for c in range(g):  # the floor: 2 N^2 u flops for K_y^-1, about half that for B
            a, b = bounds[c], bounds[c + 1]
            if b > a:
                np.matmul(self.T[:, 0, a:b], Ki[a:b], out=P[0, :, c, :n0])
                # B's columns of the groups c' <= c only: its pair terms are symmetric
                # (module docstring, "Symmetry"); P[1, :, c, b:n0] is never read
                np.matmul(self.T[:, 0, a:b], B[a:b, :b], out=P[1, :, c, :b])
            else:
                P[:, :, c, :n0] = 0.0
        P[..., n0:] = 0.0
        self.P = P
        self.corr = None if buf is None else self._buffer_corrections(buf, n0)

    def _buffer_corrections(self, buf, n0: int):
        """Sums over each group's points of the tables times the buffer factors (u, ..., g, m):
        A = sum k_S Z, Bv = sum k_S Y, V[t] = sum T_t U (module docstring, "Buffer")."""
        U, Z, Y, grp_b = buf
        u, g, m = self.u, self.g, U.shape[1]
        UZY = np.hstack([U, Z, Y])  # (n, 3m)
        S = np.zeros((u, 2, g, 3 * m))
        for c in range(g):
            a, b = self.bounds[c], self.bounds[c + 1]
            if b > a:
                S[:, :, c] = (self.T[:, :, a:b].reshape(2 * u, b - a) @ UZY[a:b]).reshape(u, 2, -1)
        onehot = np.zeros((grp_b.size, g))
        onehot[np.arange(grp_b.size), grp_b] = 1.0
        S += np.einsum("stj,jk,jc->stck", self.T[:, :, n0:], UZY[n0:], onehot)
        return S[:, 0, :, m:2 * m], S[:, 0, :, 2 * m:], S[:, :, :, :m]  # A, Bv, V

    def pair_terms(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For stacked state lists sigma (n_sig, ut): the contractions of the tables with the
        K_y^-1 products, Ga (n_sig, ut, 2, g, ut, g) [x, s, t, c', s', c] over t = k, W, and
        with the B products for t = k only, Gb (n_sig, ut, g, ut, g) [x, s, c', s', c].

        The group c' of the sum sits between the two state axes, so the contraction of either
        group axis with a (q, g) table is one matrix product without a copy (``joint_gains``).
        """
        n_sig, ut = sigma.shape
        g, n = self.g, self.n
        flat = sigma.reshape(-1)
        if np.array_equal(flat, np.arange(flat[0], flat[0] + flat.size)):
            sl = slice(flat[0], flat[0] + flat.size)  # a contiguous run: views, no copies
            Ts, Pa, Pb = self.T[sl], self.P[0, sl], self.P[1, sl]
        else:
            Ts, Pa, Pb = self.T[flat], self.P[0, flat], self.P[1, flat]
        Kt = Ts[:, 0].reshape(n_sig, ut, n)
        Ts = Ts.reshape(n_sig, ut * 2, n)
        Pa = Pa.reshape(n_sig, ut * g, n)
        Pb = Pb.reshape(n_sig, ut * g, n)
        # workspace buffers, each written whole below (an empty group's block set to zero)
        Ga = self.ws.array(f"pairs_a{ut}", (n_sig, 2 * ut, g, g * ut))
        Gb = self.ws.array(f"pairs_b{ut}", (n_sig, ut, g, g * ut))
        for c in range(g):
            a, b = self.bounds[c], self.bounds[c + 1]
            if b > a:
                np.matmul(Ts[:, :, a:b], Pa[:, :, a:b].transpose(0, 2, 1), out=Ga[:, :, c])
                np.matmul(Kt[:, :, a:b], Pb[:, :, a:b].transpose(0, 2, 1), out=Gb[:, :, c])
            else:
                Ga[:, :, c] = 0.0
                Gb[:, :, c] = 0.0
        # columns are (s', c): the products' row order is state-major
        Ga = Ga.reshape(n_sig, ut, 2, g, ut, g)
        Gb = Gb.reshape(n_sig, ut, g, ut, g)
        # Gb[x, s, c', s', c] for c < c' read B products never formed: the mirror entries
        # Gb[x, s', c, s, c'] (c' <= c, computed) in their place
        np.copyto(Gb, Gb.transpose(0, 3, 4, 1, 2), where=_below_diagonal(g)[:, None, :])
        if self.corr is not None:  # the buffer's low-rank terms, contracted in O(m) each
            A, Bv, V = (X[flat] for X in self.corr)
            m = A.shape[-1]
            Vs = V.reshape(n_sig, ut * 2 * g, m)  # rows (s, t, c')
            As = A.reshape(n_sig, ut * g, m)  # rows (s, c)
            Bs = Bv.reshape(n_sig, ut * g, m)
            Ga += (Vs @ As.transpose(0, 2, 1)).reshape(n_sig, ut, 2, g, ut, g)
            gb = As @ Bs.transpose(0, 2, 1) + Bs @ As.transpose(0, 2, 1)
            Gb += gb.reshape(n_sig, ut, g, ut, g)
        return Ga, Gb


@functools.lru_cache(maxsize=8)
def _below_diagonal(g: int) -> np.ndarray:
    """(g, g) mask of the group pairs (c', c) with c < c' (``pair_terms``' mirror)."""
    mask = np.tril(np.ones((g, g), dtype=bool), -1)
    mask.setflags(write=False)
    return mask


def single_terms(kernel: SquaredExponential, box_lo, box_hi, Xs, view, ws: Workspace):
    """(k K_y^-1 k^T, W K_y^-1 k^T, k B k^T) of each candidate alone, (C,) each."""
    fb = _Batch(kernel, box_lo, box_hi, Xs, view, ws)
    Ga, Gb = fb.pair_terms(np.arange(fb.u)[:, None])
    # group-major copies [c', s, t, c] (small): c contracted with kappa[a', c] in one product
    Ga = np.ascontiguousarray(Ga[:, 0, :, :, 0].transpose(2, 0, 1, 3))  # (g, u, 2, g)
    Gb = np.ascontiguousarray(Gb[:, 0, :, 0].transpose(1, 0, 2))  # (g, u, g)
    Ha = Ga @ fb.kap.T  # (g, u, 2, q)
    Hb = Gb @ fb.kap.T  # (g, u, q)
    Ha = Ha[:, fb.s_inv, :, fb.a_inv]  # (C, g, 2)
    Hb = Hb[:, fb.s_inv, fb.a_inv].T  # (C, g)
    kap, omg = fb.kap[fb.a_inv], fb.omg[fb.a_inv]
    ka = np.einsum("jp,jp->j", kap, Ha[:, :, 0])
    wa = np.einsum("jp,jp->j", omg, Ha[:, :, 1])
    kq = np.einsum("jp,jp->j", kap, Hb)
    return ka, wa, kq


class _SetLayout:
    """The index work of ``joint_gains`` that depends only on the batch's structure (which
    candidate is in which set, its distinct state and action): built once per structure and
    reused (``Workspace.set_layout``), since a look-ahead sends the same structure every
    decision. Every gather of the numeric part is a ``np.take`` of flat indices kept here.

    - ``sigmas``: (ut, sigma (n_sig, ut)) per number of distinct states ut, each set's sorted
      distinct states; sets with the same states share their pair terms.
    - ``by_size``: (sets, flat indices into the (u, u) state tables, into the (q, q) action
      tables, parts) per set size s; a part is (ut, positions among the sets, place of each
      set's sigma in its ut batch, flat indices into the (n_sig, ut q, ut q) blocks or None
      when each set is the whole of sigma x actions in order).
    """

    def __init__(self, set_ids: np.ndarray, n_sets: int, s_inv: np.ndarray, a_inv: np.ndarray,
                 u: int, q: int):
        self.key = (n_sets, u, q, set_ids.copy(), s_inv.copy(), a_inv.copy())
        order = np.argsort(set_ids, kind="stable")
        sizes = np.bincount(set_ids, minlength=n_sets)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        sigmas: dict[tuple, int] = {}
        set_sigma = np.full(n_sets, -1)
        set_local: dict[int, np.ndarray] = {}
        for sid in np.flatnonzero(sizes).tolist():
            rows = order[starts[sid]:starts[sid] + sizes[sid]]
            uq, local = np.unique(s_inv[rows], return_inverse=True)
            set_sigma[sid] = sigmas.setdefault(tuple(uq.tolist()), len(sigmas))
            set_local[sid] = local.reshape(-1) * q + a_inv[rows]
        sig_list = list(sigmas)
        ut_of = np.array([len(st) for st in sig_list])
        place = np.zeros(len(sig_list), dtype=np.int64)  # index of each sigma in its ut batch
        self.sigmas = []
        for ut in np.unique(ut_of).tolist():
            ids = np.flatnonzero(ut_of == ut)
            place[ids] = np.arange(ids.size)
            self.sigmas.append((ut, np.array([sig_list[i] for i in ids], dtype=np.int64)))
        self.by_size = []
        for s in np.unique(sizes[sizes > 0]).tolist():
            sets = np.flatnonzero(sizes == s)
            idx = order[starts[sets][:, None] + np.arange(s)[None, :]]  # (k, s) candidate rows
            si, ai = s_inv[idx], a_inv[idx]
            ss = si[:, :, None] * u + si[:, None, :]
            aa = ai[:, :, None] * q + ai[:, None, :]
            parts = []
            for ut in np.unique(ut_of[set_sigma[sets]]).tolist():
                mine = np.flatnonzero(ut_of[set_sigma[sets]] == ut)
                x = place[set_sigma[sets[mine]]]
                li = np.stack([set_local[sid] for sid in sets[mine].tolist()])
                if ut * q == s and np.array_equal(li, np.broadcast_to(np.arange(s), li.shape)):
                    flat = None  # the set is all of sigma x actions, in order
                else:
                    w = ut * q
                    flat = (x[:, None, None] * w + li[:, :, None]) * w + li[:, None, :]
                parts.append((ut, mine, x, flat))
            self.by_size.append((sets, ss, aa, parts, self._whole(sets.size, parts)))

    def _whole(self, k: int, parts):
        """(ut, slice of the ut batch, the sets' sigmas (k, ut)) when each of the k sets of a
        size is all of its sigma x actions in order and the sigmas are a run of their ut batch
        (the look-ahead's levels 1 and 2): its blocks are then a slice of the batch's blocks
        and its prior blocks Kronecker products, no gathers. Else None."""
        if len(parts) != 1:
            return None
        ut, _, x, flat = parts[0]
        if flat is not None or not np.array_equal(x, np.arange(x[0], x[0] + k)):
            return None
        run = slice(int(x[0]), int(x[0]) + k)
        return ut, run, dict(self.sigmas)[ut][run]

    def matches(self, set_ids, n_sets, s_inv, a_inv, u, q) -> bool:
        k = self.key
        return (k[:3] == (n_sets, u, q) and np.array_equal(k[3], set_ids)
                and np.array_equal(k[4], s_inv) and np.array_equal(k[5], a_inv))


@njit(**_JIT)
def _whole_set_systems(st, KSS, WSS, KAA, WAA, KA, WA, KQ, noise_var, C, M):
    """C and M of eq. 10 for k whole sets (``_SetLayout._whole``) in one pass, each set all of
    its states st[x] (ut,) times the q actions, rows (s, a) state-major:

        C = sym(Kss - KA) + sigma_n^2 I,   M = ((Wss - WA) - WA^T) + KQ,   sym(X) = (X + X^T) / 2

    with the prior blocks Kss[(s, a), (s', a')] = KSS[st_s, st_s'] KAA[a, a'] (and W alike)
    formed on the fly; every entry is the sum the numpy steps form, in their order."""
    k, ut = st.shape
    q = KAA.shape[0]
    for x in range(k):
        for s in range(ut):
            for s2 in range(ut):
                kss, kss_t = KSS[st[x, s], st[x, s2]], KSS[st[x, s2], st[x, s]]
                wss = WSS[st[x, s], st[x, s2]]
                for a in range(q):
                    i = s * q + a
                    for a2 in range(q):
                        j = s2 * q + a2
                        c_ij = kss * KAA[a, a2] - KA[x, i, j]
                        c_ji = kss_t * KAA[a2, a] - KA[x, j, i]
                        C[x, i, j] = 0.5 * (c_ij + c_ji)
                        M[x, i, j] = ((wss * WAA[a, a2] - WA[x, i, j]) - WA[x, j, i]) + KQ[x, i, j]
        for i in range(ut * q):
            C[x, i, i] += noise_var


def _set_layout(ws: Workspace, set_ids, n_sets: int, fb: _Batch) -> _SetLayout:
    """The batch's ``_SetLayout``, from the workspace when the structure is the last one."""
    q = fb.a_uq.shape[0]
    layout = ws.set_layout
    if layout is None or not layout.matches(set_ids, n_sets, fb.s_inv, fb.a_inv, fb.u, q):
        layout = _SetLayout(set_ids, n_sets, fb.s_inv, fb.a_inv, fb.u, q)
        ws.set_layout = layout
    return layout


def joint_gains(kernel: SquaredExponential, noise_var: float, box_lo, box_hi, Xs, set_ids,
                n_sets: int, view, ws: Workspace) -> np.ndarray:
    """Joint gain tr((C_SS + s_n^2 I)^-1 M_SS) of every set (eq. 10), factorised."""
    set_ids = checked_set_ids(set_ids, n_sets)
    gains = np.zeros(n_sets)
    if set_ids.size == 0:
        return gains
    fb = _Batch(kernel, box_lo, box_hi, Xs, view, ws)
    q, g = fb.a_uq.shape[0], fb.g
    layout = _set_layout(ws, set_ids, n_sets, fb)
    blocks = {}  # ut -> (KA, WA, KQ) of shape (n_sig, ut q, ut q) over (state, action) pairs
    for ut, sigma in layout.sigmas:
        Ga, Gb = fb.pair_terms(sigma)  # [x, s, t, c', s', c] and [x, s, c', s', c]
        n_sig, w = sigma.shape[0], ut * q
        # c contracted with kappa[a', c]: one product over all rows of each
        Ra = np.matmul(Ga.reshape(-1, g), fb.kap.T, out=ws.array(f"right_a{ut}", (Ga.size // g, q)))
        Rb = np.matmul(Gb.reshape(-1, g), fb.kap.T, out=ws.array(f"right_b{ut}", (Gb.size // g, q)))
        Ra = Ra.reshape(n_sig, ut, 2, g, w)
        Rb = Rb.reshape(n_sig, ut, g, w)
        # then c' with the left table (kappa for k, omega for W), one product per (x, s):
        # [x, s, a, (s', a')] = [x, (s, a), (s', a')]
        blocks[ut] = tuple(
            np.matmul(table, R, out=ws.array(f"{name}{ut}", (n_sig, ut, q, w))).reshape(
                n_sig, w, w)
            for name, table, R in (("ka", fb.kap, Ra[:, :, 0]), ("wa", fb.omg, Ra[:, :, 1]),
                                   ("kq", fb.kap, Rb)))
    # prior blocks from the distinct states and actions
    ss = k_and_w(fb.k_s, fb.s_uq, fb.s_uq, fb.lo_s, fb.hi_s, np.empty((fb.u, 2, fb.u)))
    aa = ws.memo("action_prior", (fb.a_uq, fb.k_d.length_scales),
                 lambda: k_and_w(fb.k_d, fb.a_uq, fb.a_uq, fb.lo_d, fb.hi_d, np.empty((q, 2, q))))
    KSS, WSS, KAA, WAA = ss[:, 0], ss[:, 1], aa[:, 0], aa[:, 1]
    for sets, si, ai, parts, whole in layout.by_size:
        s = si.shape[1]
        if whole is not None:  # prior blocks KSS[s, s'] KAA[a, a'] without gathers (_whole)
            ut, run, st = whole
            C = np.empty((st.shape[0], s, s))
            M = np.empty_like(C)
            _whole_set_systems(st, KSS, WSS, KAA, WAA, *(full[run] for full in blocks[ut]),
                               noise_var, C, M)
            gains[sets] = trace_of_solve(C, M)
            continue
        Kss = np.take(KSS, si) * np.take(KAA, ai)
        Wss = np.take(WSS, si) * np.take(WAA, ai)
        KA = np.empty((sets.size, s, s))
        WA = np.empty_like(KA)
        KQ = np.empty_like(KA)
        for ut, mine, x, flat in parts:
            for out, full in zip((KA, WA, KQ), blocks[ut], strict=True):
                out[mine] = full[x] if flat is None else np.take(full, flat)
        C = Kss - KA
        M = Wss - WA  # (Wss - WA) - WA^T + KQ, in that order, without temporaries
        M -= WA.transpose(0, 2, 1)
        M += KQ
        C = 0.5 * (C + C.transpose(0, 2, 1))
        C[:, np.arange(s), np.arange(s)] += noise_var
        gains[sets] = trace_of_solve(C, M)
    return gains
