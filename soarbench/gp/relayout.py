"""One pass over an N x N matrix: move its rows and columns to a new order and add a low-rank term.

### Description
The GP keeps K_y^-1 and B with the training points grouped by their command (exact.py), so a
point added to a group is inserted inside the matrix, and a deleted point (sparse GP) leaves a
gap. Each such change comes with a low-rank update (the bordered inverse of an add, the downdate
of a deletion). ``relayout`` does both in place in one read and one write of the matrix::

    M_new[i, j] = M_old[src[i], src[j]] + sum_k L[i, k] R[j, k]     (0 for src = -1: a new slot)

The source index must be monotone (an insertion: ``src[i] <= i``, rows done bottom-up; a
deletion: ``src[i] >= i``, rows top-down), so no row is overwritten before it is read. A row is
copied to a small buffer first and written back segment by segment (the runs of consecutive
sources), which the compiler vectorises; the low-rank terms are added in the order k = 0, 1, ...
The arithmetic per element is the plain IEEE sum ``old + L[i, 0] R[j, 0] + L[i, 1] R[j, 1] ...``.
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


@njit(**_JIT)
def _relayout(M, n_old, src, segs, L, RT, descending):
    n_new = src.size
    rank = L.shape[1]
    buf = np.zeros(max(n_old, 1))
    zero = np.zeros(max(n_new, 1))
    for step in range(n_new):
        i = n_new - 1 - step if descending else step
        si = src[i]
        if si >= 0:
            for j in range(n_old):
                buf[j] = M[si, j]
        l0 = L[i, 0] if rank > 0 else 0.0
        l1 = L[i, 1] if rank > 1 else 0.0
        for q in range(segs.shape[0]):
            a, b, first = segs[q, 0], segs[q, 1], segs[q, 2]
            # the old entries of this run: buf[j + off] (a new row or column reads zeros)
            if si >= 0 and first >= 0:
                old, off = buf, first - a
            else:
                old, off = zero, 0
            # ranks 1 and 2 (every fold and deletion of the GP) in the same sweep of the row
            if rank == 0:
                for j in range(a, b):
                    M[i, j] = old[j + off]
            elif rank == 1:
                for j in range(a, b):
                    M[i, j] = old[j + off] + l0 * RT[0, j]
            else:
                for j in range(a, b):
                    M[i, j] = (old[j + off] + l0 * RT[0, j]) + l1 * RT[1, j]
        for k in range(2, rank):
            lik = L[i, k]
            for j in range(n_new):
                M[i, j] += lik * RT[k, j]


def relayout(M: np.ndarray, n_old: int, src: np.ndarray, L: np.ndarray | None = None,
             R: np.ndarray | None = None) -> None:
    """In place: ``M[:n_new, :n_new] = M_old[src][:, src] + L @ R.T`` (see the module docstring).

    ``M`` is a C-contiguous square buffer at least n_new wide; ``src`` (n_new,) the old index of
    each new row and column (-1 for a new one); ``L``, ``R`` (n_new, r) or None (no update).
    """
    src = np.ascontiguousarray(src, dtype=np.int64)
    n_new = src.size
    valid = src[src >= 0]
    if np.any(np.diff(valid) <= 0):
        raise ValueError("src must be strictly increasing over its non-negative entries")
    j = np.flatnonzero(src >= 0)
    if np.all(valid <= j):
        descending = True  # an insertion: sources at or above their destinations
    elif np.all(valid >= j):
        descending = False  # a deletion
    else:
        raise ValueError("src must be an insertion or a deletion, not both")
    if L is None:
        L = np.zeros((n_new, 0))
        R = np.zeros((n_new, 0))
    L = np.ascontiguousarray(L, dtype=np.float64)
    RT = np.ascontiguousarray(np.asarray(R, dtype=np.float64).T)
    if M.shape[0] < n_new or M.shape[1] < n_new or not M.flags.c_contiguous:
        raise ValueError("M must be a C-contiguous square buffer of at least n_new rows")
    _relayout(M, int(n_old), src, segments(src), L, RT, descending)
