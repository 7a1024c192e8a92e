"""Variance volume and information gain against Monte Carlo, quadrature and volume differences."""

import numpy as np
import pytest
from scipy.integrate import quad

from soarbench.gp import ExactGP, SquaredExponential
from soarbench.gp.infogain import dim_factor
from tests import _gp_oracle as ref

LS = np.array([1.5, 0.9, 1.0])
SF2, SN2 = 2.0, 0.04
LO = np.array([0.0, -np.pi, -1.0])
HI = np.array([6.0, np.pi, 2.0])
PERIODIC = {1}
BOX = 6.0 * 2 * np.pi * 3.0


def make_gp(X=(), y=None):
    gp = ExactGP(SquaredExponential(LS, SF2, [None, 2 * np.pi, None]), SN2, LO, HI,
                 flush_every=5)
    y = np.zeros(len(X)) if y is None else y
    for x, t in zip(X, y, strict=True):
        gp.add(x, t)
    return gp


def draw(rng, n, lo=LO, hi=HI):
    return lo + (hi - lo) * rng.random((n, 3))


@pytest.mark.slow
def test_volume_matches_monte_carlo():
    rng = np.random.default_rng(0)
    X = draw(rng, 25, LO - 0.5, HI + 0.5)  # some points outside the box: still learned from
    gp = make_gp(X)
    P = draw(rng, 1_000_000)
    _, var, _ = ref.posterior(X, np.zeros(25), P, LS, SF2, SN2, PERIODIC)
    mc = BOX * var.mean()
    se = BOX * var.std() / np.sqrt(P.shape[0])
    v = gp.variance_volume()
    print(f"closed form {v:.6f}  MC {mc:.6f} +- {se:.6f}  z = {(v - mc) / se:.2f}")
    assert abs(v - mc) < 4 * se
    assert abs(make_gp().variance_volume() - SF2 * BOX) < 1e-12 * SF2 * BOX


@pytest.mark.parametrize("n_train", [0, 1, 30])
def test_single_gain_equals_volume_difference(n_train):
    rng = np.random.default_rng(1 + n_train)
    X = draw(rng, n_train)
    gp = make_gp(X, rng.standard_normal(n_train))
    Xs = draw(rng, 12)
    Xs[0] = X[0] if n_train else Xs[0]  # a repeated input too
    gains = gp.information_gain(Xs)
    v0 = gp.variance_volume()
    diffs = []
    for x in Xs:
        g = make_gp(np.vstack([X, x[None]]))
        diffs.append(v0 - g.variance_volume())
    diffs = np.array(diffs)
    print("max rel", np.max(np.abs(gains - diffs) / diffs))
    assert np.all(gains > 0)
    np.testing.assert_allclose(gains, diffs, rtol=1e-9)


@pytest.mark.parametrize("n_train", [0, 20])
def test_joint_gain_equals_volume_difference(n_train):
    rng = np.random.default_rng(7 + n_train)
    X = draw(rng, n_train)
    gp = make_gp(X)
    sizes = [1, 3, 3, 9, 9, 2]  # sets of equal size are batched together
    Xs = draw(rng, sum(sizes))
    ids = np.repeat(np.arange(len(sizes)), sizes)
    perm = rng.permutation(ids.size)  # candidates need not be grouped by set
    gains = gp.joint_information_gain(Xs[perm], ids[perm], len(sizes) + 1)
    v0 = gp.variance_volume()
    for s in range(len(sizes)):
        g = make_gp(np.vstack([X, Xs[ids == s]]))
        assert gains[s] == pytest.approx(v0 - g.variance_volume(), rel=1e-9)
    assert gains[-1] == 0.0  # an empty set gains nothing
    singles = gp.information_gain(Xs[ids == 0])
    assert gains[0] == pytest.approx(singles[0], rel=1e-12)


@pytest.mark.parametrize("form", ["images", "wrapped"])
@pytest.mark.parametrize("l", [0.1, 0.5, 1.0, 2.0, np.pi, 2 * np.pi])
def test_periodic_factor_is_exact_against_quadrature(l, form):
    kernel = SquaredExponential([l], 1.0, [2 * np.pi], periodic=form)
    for u, v in [(0.3, 0.3), (0.1, 3.0), (-3.0, 3.1), (2.0, -2.5), (0.0, np.pi)]:
        def f(x, u=u, v=v):
            if form == "images":
                return ref.periodised(x - u, l) * ref.periodised(x - v, l)
            du, dv = ref.wrapped(x - u), ref.wrapped(x - v)
            return np.exp(-(du * du + dv * dv) / (2 * l * l))
        kinks = sorted({(u + np.pi) % (2 * np.pi) - np.pi, (v + np.pi) % (2 * np.pi) - np.pi})
        q = quad(f, -np.pi, np.pi, points=kinks, epsabs=1e-14, epsrel=1e-13, limit=200)[0]
        assert abs(dim_factor(kernel, 0, u, v, -np.pi, np.pi) - q) < 1e-10 * np.sqrt(np.pi) * l


def test_ordinary_factor_against_quadrature():
    kernel = SquaredExponential([0.7], 1.0)
    for u, v in [(0.0, 0.0), (-0.5, 1.7), (2.5, 3.5)]:
        q = quad(lambda x, u=u, v=v: np.exp(-((x - u) ** 2 + (x - v) ** 2) / (2 * 0.49)), -1.0, 2.0,
                 epsabs=1e-14)[0]
        assert abs(dim_factor(kernel, 0, u, v, -1.0, 2.0) - q) < 1e-12


def test_bearing_shift_by_a_full_turn_changes_nothing():
    rng = np.random.default_rng(3)
    X = draw(rng, 15)
    y = rng.standard_normal(15)
    Xs = draw(rng, 8)
    ids = np.array([0, 0, 1, 1, 1, 2, 2, 2])
    a = make_gp(X, y)
    Xsh = X.copy()
    Xsh[:, 1] += 2 * np.pi * rng.choice([-1, 1, 2], 15)
    Xssh = Xs.copy()
    Xssh[:, 1] -= 2 * np.pi
    b = make_gp(Xsh, y)
    ma, va = a.predict(Xs)
    mb, vb = b.predict(Xssh)
    np.testing.assert_allclose(mb, ma, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(vb, va, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(b.alpha, a.alpha, rtol=1e-11)
    assert b.variance_volume() == pytest.approx(a.variance_volume(), rel=1e-12)
    np.testing.assert_allclose(b.information_gain(Xssh), a.information_gain(Xs), rtol=1e-10)
    np.testing.assert_allclose(b.joint_information_gain(Xssh, ids, 3),
                               a.joint_information_gain(Xs, ids, 3), rtol=1e-10)


def test_lookahead_shaped_batch_matches_unbatched():
    """Deduplicated per-dimension tables (91 states x 9 actions) give the plain result."""
    rng = np.random.default_rng(4)
    gp = make_gp(draw(rng, 40))
    states = draw(rng, 7)
    Xs = np.repeat(states, 9, axis=0)
    Xs[:, 2] = np.tile([-1.0, 0.0, 1.0], 21)  # a command-like dimension with three values
    ids = np.repeat(np.arange(7), 9)
    joint = gp.joint_information_gain(Xs, ids, 7)
    single = gp.information_gain(Xs)
    for s in range(7):
        one = gp.joint_information_gain(Xs[ids == s], np.zeros(9, int), 1)[0]
        assert joint[s] == pytest.approx(one, rel=1e-11)
    for j in (0, 17, 62):
        assert single[j] == pytest.approx(gp.information_gain(Xs[j:j + 1])[0], rel=1e-11)


def test_factored_products_equal_plain_gemms():
    """The regrouped look-ahead products (factored.py) give the plain GEMM result."""
    rng = np.random.default_rng(5)
    X = draw(rng, 150)
    X[:, 2] = rng.integers(-1, 2, 150)  # a discrete trailing dimension, as the commands
    gp = make_gp(X, rng.standard_normal(150))
    states = draw(rng, 12)[:, :2]
    Xs = np.column_stack([np.repeat(states, 3, axis=0), np.tile([-1.0, 0.0, 1.0], 12)])
    ids = np.repeat(np.arange(4), 9)
    from soarbench.gp.factored import factor_split

    assert factor_split(Xs, gp.X) == 2
    joint, single = gp.joint_information_gain(Xs, ids, 4), gp.information_gain(Xs)
    gp.factorize = False
    np.testing.assert_allclose(joint, gp.joint_information_gain(Xs, ids, 4), rtol=1e-10)
    # single gains of well-covered candidates are small differences: compare on the max's scale
    np.testing.assert_allclose(single, gp.information_gain(Xs), rtol=1e-10,
                               atol=1e-10 * single.max())
    # and against the volume difference of a fresh GP
    v0 = gp.variance_volume()
    g = make_gp(np.vstack([gp.X, Xs[ids == 1]]))
    assert joint[1] == pytest.approx(v0 - g.variance_volume(), rel=1e-9)


def test_gains_with_a_pending_buffer_equal_folded_state():
    """Queries on a GP whose recent adds are still in the low-rank buffer."""
    rng = np.random.default_rng(8)
    X = draw(rng, 90)
    lazy = ExactGP(SquaredExponential(LS, SF2, [None, 2 * np.pi, None]), SN2, LO, HI,
                   flush_every=1000)
    for x in X[:70]:
        lazy.add(x, 0.0)
    lazy.flush()
    for x in X[70:]:  # 20 buffered columns on top of 70 folded points
        lazy.add(x, 0.0)
    assert lazy._m == 20
    folded = make_gp(X)
    states = draw(rng, 10)
    Xs = np.repeat(states, 3, axis=0)
    Xs[:, 2] = np.tile([-1.0, 0.0, 1.0], 10)
    ids = np.repeat(np.arange(6), 5)
    np.testing.assert_allclose(lazy.information_gain(Xs), folded.information_gain(Xs),
                               rtol=1e-9)
    np.testing.assert_allclose(lazy.joint_information_gain(Xs, ids, 6),
                               folded.joint_information_gain(Xs, ids, 6), rtol=1e-9)
    assert lazy.variance_volume() == pytest.approx(folded.variance_volume(), rel=1e-12)


def test_unique_rows_matches_numpy():
    from soarbench.gp.kernel import unique_rows

    rng = np.random.default_rng(9)
    for A in (rng.integers(-1, 2, (400, 3)).astype(float), rng.random((50, 2)),
              np.repeat(rng.random((7, 4)), 5, axis=0)[rng.permutation(35)], np.zeros((0, 2))):
        uq, inv = unique_rows(A)
        uq_ref, inv_ref = np.unique(A, axis=0, return_inverse=True)
        np.testing.assert_array_equal(uq, uq_ref)
        np.testing.assert_array_equal(inv, inv_ref.reshape(-1))


def test_trace_of_solve_matches_lu_solves():
    """tr(C^-1 M) by Cholesky inverse (large sets) and LU (small), against solve + trace;
    an indefinite C (rounding's worst case) takes the LU solve."""
    from soarbench.gp.infogain import trace_of_solve

    rng = np.random.default_rng(10)
    for s in (1, 9, 40, 81):
        A = rng.standard_normal((4, s, s + 5))
        C = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(s)
        M = rng.standard_normal((4, s, s))  # not symmetric: its symmetric part counts
        want = np.trace(np.linalg.solve(C, 0.5 * (M + M.transpose(0, 2, 1))), axis1=1, axis2=2)
        np.testing.assert_allclose(trace_of_solve(C, M), want, rtol=1e-10,
                                   atol=1e-12 * np.abs(want).max())
    C = np.diag(np.r_[np.ones(39), -1.0])[None]  # symmetric, not positive definite
    M = rng.standard_normal((1, 40, 40))
    want = np.trace(np.linalg.solve(C[0], 0.5 * (M[0] + M[0].T)))
    assert trace_of_solve(C, M)[0] == pytest.approx(want, rel=1e-12)


def test_distinct_rows_keep_first_appearance_order():
    from soarbench.gp.factored import distinct_rows

    rng = np.random.default_rng(11)
    for A in (np.repeat(rng.integers(0, 3, (30, 2)).astype(float), 9, axis=0),
              rng.integers(0, 2, (40, 3)).astype(float), rng.random((1, 3)), rng.random((6, 2))):
        uq, inv = distinct_rows(A)
        seen = []  # the oracle: a scan keeping each new row
        for row in A.tolist():
            if row not in seen:
                seen.append(row)
        np.testing.assert_array_equal(uq, np.array(seen))
        np.testing.assert_array_equal(uq[inv], A)


def test_distinct_checks_every_pair_of_rows():
    """_distinct (the kept classes' check) against all pairs compared; 0.0 and -0.0 are one
    value (as the sorts of distinct_rows take them), a NaN refuses the kept classes."""
    from soarbench.gp.factored import _distinct

    rng = np.random.default_rng(13)
    for _ in range(200):
        A = rng.integers(0, 3, (int(rng.integers(1, 8)), int(rng.integers(1, 4)))).astype(float)
        pairs = all(not np.array_equal(A[i], A[j])
                    for i in range(len(A)) for j in range(i + 1, len(A)))
        assert _distinct(A) == pairs
    assert not _distinct(np.array([[1.0, 0.0], [2.0, 5.0], [1.0, -0.0]]))
    assert _distinct(np.array([[1.0, 0.0], [1.0, 5e-324]]))
    assert not _distinct(np.array([[1.0, np.nan], [2.0, 3.0]]))


def test_batch_structure_reuses_the_last_classes_only_when_they_still_hold():
    """A kept structure (the look-ahead's tree, every decision) gives what the sorts give: for a
    new tree with the same classes, and after two states merge (a command saturated at its
    limit) or split again, or the batch changes size."""
    from soarbench.gp.factored import Workspace, batch_structure

    rng = np.random.default_rng(12)
    cmds = rng.integers(-1, 2, (9, 2)).astype(float)

    def tree(states):  # each state with the 9 commands, state-major
        return np.hstack([np.repeat(states, 9, axis=0), np.tile(cmds, (states.shape[0], 1))])

    a, b = rng.random((10, 3)), rng.random((10, 3))
    merged = b.copy()
    merged[7] = merged[3]  # two tree states coincide
    ws = Workspace()
    for Xs in (tree(a), tree(b), tree(merged), tree(a), tree(a[:6]), tree(b)):
        got = batch_structure(Xs, (0, 1, 2), (3, 4), ws=ws)
        want = batch_structure(Xs, (0, 1, 2), (3, 4))
        assert len(got) == len(want) == 4
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    kept = batch_structure(tree(merged), (0, 1, 2), (3, 4), ws=ws)
    assert kept[0].shape[0] == 9
    assert not kept[1].flags.writeable  # the kept inverse is handed out read-only
    # another max_frac is another question: 9 states in 90 rows are more than 1 %
    assert batch_structure(tree(merged), (0, 1, 2), (3, 4), max_frac=0.01, ws=ws) is None
