"""relayout (one-pass move + low-rank update) and the fused k/W tables, against numpy oracles."""

import numpy as np
import pytest
from scipy.special import erf

from soarbench.gp import SquaredExponential, w_cross
from soarbench.gp.relayout import relayout, row_products, segments
from soarbench.gp.tables import box_factor_table, k_and_w, mul_box_factor


def _reference(M_old: np.ndarray, src: np.ndarray, L, R) -> np.ndarray:
    """M_old[src][:, src] (zeros for src = -1) plus the rank terms added in order k = 0, 1, ..."""
    n_new = src.size
    ref = np.zeros((n_new, n_new))
    ok = src >= 0
    ref[np.ix_(ok, ok)] = M_old[np.ix_(src[ok], src[ok])]
    for k in range(0 if L is None else L.shape[1]):
        ref = ref + np.outer(L[:, k], R[:, k])
    return ref


CASES = {
    "insert inside": (7, np.r_[0:3, -1, 3:7]),
    "insert first": (5, np.r_[-1, 0:5]),
    "two inserts": (6, np.r_[0:2, -1, 2:5, -1, 5:6]),
    "append": (5, np.r_[0:5, -1, -1]),
    "delete inside": (7, np.r_[0:3, 4:7]),
    "delete first": (6, np.r_[1:6]),
    "delete last": (6, np.r_[0:5]),
    # a fold and a deletion in one pass (sparse GP): every source on one side of its row
    "insert, then delete below": (7, np.r_[0:2, -1, 2:4, 5:7]),
    "delete, then insert below": (7, np.r_[0:2, 3:5, -1, 5:7]),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("rank", [0, 1, 2, 3, 4, 6])  # four in the sweep, the rest after
def test_relayout_equals_gather_plus_outer_products_bit_for_bit(case, rank):
    n_old, src = CASES[case]
    rng = np.random.default_rng(rank)
    cap = 12
    M = rng.standard_normal((cap, cap))
    n_new = src.size
    L = rng.standard_normal((n_new, rank)) if rank else None
    R = rng.standard_normal((n_new, rank)) if rank else None
    ref = _reference(M[:n_old, :n_old].copy(), src, L, R)
    relayout(M, n_old, src, L, R)
    np.testing.assert_array_equal(M[:n_new, :n_new], ref)


@pytest.mark.parametrize("case", CASES)
def test_relayout_takes_the_old_matrix_times_vectors_from_the_rows_it_reads(case):
    """With v (r, n_old) the pass also returns v @ M_old (the old rows weighted as it reads
    them): against numpy's product, v zero at the old rows that are no source (never read)."""
    n_old, src = CASES[case]
    rng = np.random.default_rng(3)
    M = rng.standard_normal((12, 12))
    M_old = M[:n_old, :n_old].copy()
    L, R = rng.standard_normal((src.size, 2)), rng.standard_normal((src.size, 2))
    V = rng.standard_normal((3, n_old))
    V[:, np.setdiff1d(np.arange(n_old), src)] = 0.0
    VM = relayout(M, n_old, src, L, R, v=V)
    np.testing.assert_allclose(VM, V @ M_old, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(M[:src.size, :src.size], _reference(M_old, src, L, R))
    assert relayout(M, src.size, np.arange(src.size)) is None  # no v: nothing returned
    with pytest.raises(ValueError, match="n_old"):
        relayout(M, n_old, src, v=np.zeros(n_old))  # one vector must be a (1, n_old) row
    unread = np.setdiff1d(np.arange(n_old), src)
    if unread.size:  # a weight on a row the pass never reads: refused, M untouched
        V[0, unread[0]] = 1.0
        before = M.copy()
        with pytest.raises(ValueError, match="no source"):
            relayout(M, n_old, src, L, R, v=V)
        np.testing.assert_array_equal(M, before)


def test_relayout_rejects_a_move_that_is_not_an_insertion_or_deletion():
    M = np.zeros((8, 8))
    with pytest.raises(ValueError, match="increasing"):
        relayout(M, 4, np.array([1, 0, 2, 3]))
    with pytest.raises(ValueError, match="insertion or a deletion"):
        relayout(M, 7, np.array([-1, -1, 0, 5, 6]))  # row 0 moves down, rows 5, 6 up
    with pytest.raises(ValueError, match="C-contiguous"):
        relayout(np.zeros((8, 8), order="F"), 4, np.array([0, 1, 2, 3, -1]))


@pytest.mark.parametrize("r, n", [(2, 9), (3, 7), (4, 8), (3, 1)])
def test_row_products_are_the_sequential_sums_over_the_rows(r, n):
    """v @ M[:n, :n] inside a wider buffer, entry by entry the sum acc + v[q, i] M[i, j] over
    i = 0, 1, ... (a plain loop, bit for bit; n not a multiple of the pass's four rows), and
    within rounding of the exact sum (math.fsum of the products)."""
    import math
    rng = np.random.default_rng(5)
    buf = rng.standard_normal((n + 3, n + 3))  # spare capacity around the n x n block
    v = rng.standard_normal((r, n))
    out = row_products(v, buf, n)
    loop = np.zeros((r, n))
    for q in range(r):
        for j in range(n):
            acc = 0.0
            for i in range(n):
                acc = acc + v[q, i] * buf[i, j]
            loop[q, j] = acc
    np.testing.assert_array_equal(out, loop)
    exact = np.array([[math.fsum(v[q, i] * buf[i, j] for i in range(n)) for j in range(n)]
                      for q in range(r)])
    scale = np.abs(v) @ np.abs(buf[:n, :n])
    assert np.all(np.abs(out - exact) <= 4 * n * np.finfo(float).eps * scale)
    with pytest.raises(ValueError, match="C-contiguous"):
        row_products(v, np.asfortranarray(buf), n)
    with pytest.raises(ValueError, match=r"\(r, n"):
        row_products(v[:, :-1], buf, n)


def test_segments_are_the_runs_of_consecutive_sources():
    segs = segments(np.array([0, 1, -1, 2, 3, 5, -1, -1]))
    assert segs.tolist() == [[0, 2, 0], [2, 3, -1], [3, 5, 2], [5, 6, 5], [6, 7, -1], [7, 8, -1]]


def test_box_factor_table_matches_the_erf_form():
    rng = np.random.default_rng(0)
    for l, lo, hi in ((64.7, 0.0, 212.1), (5.25, 9.54, 36.6), (0.5, -1.0, 1.0)):
        u = lo + (hi - lo) * rng.random(40)
        v = lo - 0.2 * (hi - lo) + 1.4 * (hi - lo) * rng.random(300)  # some outside the box
        out = np.ones((u.size, v.size))
        mul_box_factor(out, u, v, l, lo, hi)
        c = 0.5 * (u[:, None] + v[None, :])
        ref = 0.5 * np.sqrt(np.pi) * l * (erf((hi - c) / l) - erf((lo - c) / l))
        np.testing.assert_allclose(out, ref, rtol=2e-14, atol=1e-15 * ref.max())
    # nodes on integer multiples of h: the same pair gives the same value for any range asked
    a = box_factor_table(5.25, 9.54, 36.6, 10.0, 20.0)
    b = box_factor_table(5.25, 9.54, 36.6, -50.0, 90.0)
    h = a[1]
    q_a, q_b = round((15.0 - a[0]) / h), round((15.0 - b[0]) / h)
    np.testing.assert_array_equal(a[2][q_a], b[2][q_b])


@pytest.mark.parametrize("periodic", ["images", "wrapped", None])
def test_k_and_w_equal_the_kernel_and_the_box_integrals(periodic):
    rng = np.random.default_rng(1)
    lo, hi = np.array([0.0, -np.pi, 9.54]), np.array([212.0, np.pi, 36.6])
    periods = [None, 2 * np.pi, None] if periodic else None
    kernel = SquaredExponential([64.7, 0.315, 5.25], 3.0, periods,
                                periodic=periodic or "images")
    U = lo + (hi - lo) * rng.random((13, 3))
    V = lo + (hi - lo) * rng.random((200, 3))
    out = k_and_w(kernel, U, V, lo, hi, np.empty((13, 2, 200)))
    K, W = kernel.k(U, V), w_cross(kernel, U, V, lo, hi)
    np.testing.assert_allclose(out[:, 0], K, rtol=1e-13, atol=1e-15 * K.max())
    np.testing.assert_allclose(out[:, 1], W, rtol=1e-13, atol=1e-15 * W.max())
