"""One pass over an N x N matrix: move its rows and columns to a new order and add a low-rank term.

### Description
The GP keeps K_y^-1 and B with the training points grouped by their command (exact.py), so a
point added to a group is inserted inside the matrix, and a deleted point (sparse GP) leaves a
gap. Each such change comes with a low-rank update (the bordered inverse of an add, the downdate
of a deletion). ``relayout`` does both in place in one read and one write of the matrix::

    M_new[i, j] = M_old[src[i], src[j]] + sum_k L[i, k] R[j, k]     (0 for src = -1: a new slot)

The source index must be monotone (an insertion: ``src[i] <= i``, rows done bottom-up; a
deletion: ``src[i] >= i``, rows top-down), so no row is overwritten before it is read. A row is
written segment by segment (the runs of consecutive sources), read from its source row, or from
a copy of itself when it keeps its place (its entries then move within it); the compiler
vectorises each run. The low-rank terms are added in the order k = 0, 1, ..., the first four in
the same sweep. The arithmetic per element is the plain IEEE sum
``((old + L[i, 0] R[j, 0]) + L[i, 1] R[j, 1]) + ...``, the same for any split of the terms into
passes (a fold and a deletion in one pass give the two passes' result bit for bit). Products of
the old matrix with a few vectors, ``v @ M_old``, can be taken in the same pass from the rows as
it reads them (the two GEMVs of a sparse GP's deletion, ``ExactGP.remove``); ``row_products``
takes such products alone, in one read of the matrix.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}


def segments(src: np.ndarray) -> np.ndarray:
    """(s, 3) runs of ``src``: start, stop and the source of ``start`` (src[j] = first + j - start
    inside a run); new slots (src = -1) form runs with first = -1 (they read nothing)."""
    src = np.asarray(src, dtype=np.int64)
    n = src.size
    if n == 0:
        return np.zeros((0, 3), dtype=np.int64)
    new = src < 0
    step = np.diff(src) != 1
    # a run breaks where the source does not advance by one, or a new slot starts or ends
    brk = np.flatnonzero(step | new[1:] | new[:-1]) + 1
    starts = np.concatenate([[0], brk])
    stops = np.concatenate([brk, [n]])
    first = np.where(new[starts], -1, src[starts])
    return np.stack([starts, stops, first], axis=1)


_SWEPT_RANK = 4  # low-rank terms added in the sweep that moves the row; the rest after it


@njit(**_JIT)
def _run(out, old, RT, a, b, l0, l1, l2, l3, rank):
    """out[t] = old[t] + sum_k l_k RT[k, a + t] for t < b - a, k = 0, 1, ... in order.

    On slices indexed from zero: with the offsets of the run folded into the slices the loop
    has no negative-index checks and vectorises (twice as fast as indexing ``M[i, j + off]``).
    """
    w = b - a
    if rank == 0:
        for t in range(w):
            out[t] = old[t]
    elif rank == 1:
        r0 = RT[0, a:b]
        for t in range(w):
            out[t] = old[t] + l0 * r0[t]
    elif rank == 2:
        r0, r1 = RT[0, a:b], RT[1, a:b]
        for t in range(w):
            out[t] = (old[t] + l0 * r0[t]) + l1 * r1[t]
    elif rank == 3:
        r0, r1, r2 = RT[0, a:b], RT[1, a:b], RT[2, a:b]
        for t in range(w):
            out[t] = ((old[t] + l0 * r0[t]) + l1 * r1[t]) + l2 * r2[t]
    else:
        r0, r1, r2, r3 = RT[0, a:b], RT[1, a:b], RT[2, a:b], RT[3, a:b]
        for t in range(w):
            out[t] = (((old[t] + l0 * r0[t]) + l1 * r1[t]) + l2 * r2[t]) + l3 * r3[t]


@njit(**_JIT)
def _relayout(M, n_old, src, segs, L, RT, descending, v, vM):
    n_new = src.size
    n_prod = v.shape[0]
    rank = L.shape[1]
    swept = min(rank, _SWEPT_RANK)
    buf = np.zeros(max(n_old, 1))
    zero = np.zeros(max(n_new, 1))
    lk = np.zeros(_SWEPT_RANK)
    for step in range(n_new):
        i = n_new - 1 - step if descending else step
        si = src[i]
        if si == i:  # the row stays: its entries move within it, so read them from a copy
            for j in range(n_old):
                buf[j] = M[si, j]
            old_row = buf
        else:  # another row, not yet written (the order of the rows sees to it)
            old_row = M[max(si, 0), :]
        if si >= 0:  # vM[q] += v[q, si] M_old[si, :], from the row just read
            q = 0
            while q + 1 < n_prod:  # two at a time: the row read once for both
                v0, v1 = v[q, si], v[q + 1, si]
                acc0, acc1 = vM[q], vM[q + 1]
                for j in range(n_old):
                    x = old_row[j]
                    acc0[j] += v0 * x
                    acc1[j] += v1 * x
                q += 2
            if q < n_prod:
                v0 = v[q, si]
                acc0 = vM[q]
                for j in range(n_old):
                    acc0[j] += v0 * old_row[j]
        for k in range(swept):
            lk[k] = L[i, k]
        for q in range(segs.shape[0]):
            a, b, first = segs[q, 0], segs[q, 1], segs[q, 2]
            # the old entries of this run (a new row or column reads zeros)
            if si >= 0 and first >= 0:
                old = old_row[first:first + (b - a)]
            else:
                old = zero[: b - a]
            _run(M[i, a:b], old, RT, a, b, lk[0], lk[1], lk[2], lk[3], swept)
        for k in range(_SWEPT_RANK, rank):
            lik = L[i, k]
            row, rk = M[i, :n_new], RT[k, :n_new]
            for j in range(n_new):
                row[j] += lik * rk[j]


@njit(**_JIT)
def _add_rows(acc, M, v, q, i, k, n):
    """acc[:n] += v[q, i] M[i, :n], then rows i + 1, ..., i + k - 1 (k <= 4) in that order: the
    sequential sum over the rows, with one load and store of acc per k rows."""
    if k == 4:
        a0, a1, a2, a3 = v[q, i], v[q, i + 1], v[q, i + 2], v[q, i + 3]
        r0, r1, r2, r3 = M[i, :n], M[i + 1, :n], M[i + 2, :n], M[i + 3, :n]
        for j in range(n):
            acc[j] = (((acc[j] + a0 * r0[j]) + a1 * r1[j]) + a2 * r2[j]) + a3 * r3[j]
    else:
        for t in range(i, i + k):
            a, row = v[q, t], M[t, :n]
            for j in range(n):
                acc[j] = acc[j] + a * row[j]


@njit(**_JIT)
def _row_products(v, M, n, out):
    for i in range(0, n, 4):  # four rows at a time, each read once for all the vectors
        k = min(4, n - i)
        for q in range(v.shape[0]):
            _add_rows(out[q], M, v, q, i, k, n)


def row_products(v: np.ndarray, M: np.ndarray, n: int) -> np.ndarray:
    """``v @ M[:n, :n]`` for a few vectors v (r, n), in one pass over the rows of M.

    A GEMM of so few rows packs M first: at r = 3 it took 2.7x the time of this pass at
    N = 1000 and 2.3x at N = 3000 (the rows of a learning step's K_y^-1 product, exact.py);
    r GEMVs read M r times (2.0x at N = 3000, the same as this pass at 1000, where M sits in
    the cache). ``M`` is a C-contiguous buffer at least n wide (the GP's, with spare
    capacity); each entry of the result is the sum over the rows in order, i = 0, 1, ...
    """
    v = np.ascontiguousarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != n:
        raise ValueError(f"v must be (r, n = {n}), got shape {v.shape}")
    if M.shape[0] < n or M.shape[1] < n or not M.flags.c_contiguous:
        raise ValueError("M must be a C-contiguous buffer of at least n rows and n columns")
    out = np.zeros(v.shape)
    _row_products(v, M, int(n), out)
    return out


def _move(src: np.ndarray) -> tuple[bool | None, str]:
    """(descending, "") for a ``src`` relayout takes: True for an insertion (sources at or
    above their destinations, rows done bottom-up), False for a deletion; else (None, why)."""
    j = np.flatnonzero(src >= 0)
    valid = src[j]
    if np.any(np.diff(valid) <= 0):
        return None, "src must be strictly increasing over its non-negative entries"
    if np.all(valid <= j):
        return True, ""
    if np.all(valid >= j):
        return False, ""
    return None, "src must be an insertion or a deletion, not both"


def one_pass(src: np.ndarray) -> bool:
    """Whether ``relayout`` takes ``src`` (not rows moving both ways, as a fold's insertions
    composed with a deletion can)."""
    return _move(np.asarray(src))[0] is not None


def relayout(M: np.ndarray, n_old: int, src: np.ndarray, L: np.ndarray | None = None,
             R: np.ndarray | None = None, v: np.ndarray | None = None) -> np.ndarray | None:
    """In place: ``M[:n_new, :n_new] = M_old[src][:, src] + L @ R.T`` (see the module docstring).

    ``M`` is a C-contiguous square buffer at least n_new wide; ``src`` (n_new,) the old index of
    each new row and column (-1 for a new one); ``L``, ``R`` (n_new, rank) or None (no update).
    With ``v`` (n_vec, n_old) it returns ``v @ M_old[:n_old, :n_old]`` (n_vec, n_old) taken in
    the same pass, row by row as the pass reads them (n_vec GEMVs saved, the rows summed in the
    pass's order); an old row that is no source (a deleted point) is never read, so its column
    of v must be zero (a ValueError otherwise).
    """
    src = np.ascontiguousarray(src, dtype=np.int64)
    n_new = src.size
    descending, why = _move(src)
    if descending is None:
        raise ValueError(why)
    if L is None:
        L = np.zeros((n_new, 0))
        R = np.zeros((n_new, 0))
    L = np.ascontiguousarray(L, dtype=np.float64)
    RT = np.ascontiguousarray(np.asarray(R, dtype=np.float64).T)
    if M.shape[0] < n_new or M.shape[1] < n_new or not M.flags.c_contiguous:
        raise ValueError("M must be a C-contiguous square buffer of at least n_new rows")
    want_product = v is not None
    if v is None:
        v = np.zeros((0, n_old))
    v = np.ascontiguousarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != n_old:
        raise ValueError(f"v must be (n_vec, n_old = {n_old}), got shape {v.shape}")
    if want_product:
        unread = np.ones(n_old, dtype=bool)
        unread[src[src >= 0]] = False
        if np.any(v[:, unread]):
            raise ValueError("v must be zero at the old rows that are no source (never read)")
    vM = np.zeros(v.shape)
    _relayout(M, int(n_old), src, segments(src), L, RT, descending, v, vM)
    return vM if want_product else None
