"""SparseGP: equals ExactGP without limits; novelty test and deletion score by brute force."""

import numpy as np
import pytest
import scipy.linalg as sla

from soarbench.gp import ExactGP, SparseGP, SquaredExponential
from tests import _gp_oracle as ref

LS = np.array([1.0, 0.8])
SF2, SN2 = 1.0, 0.01
LO = np.array([0.0, -np.pi])
HI = np.array([4.0, np.pi])
PERIODIC = {1}


def kernel():
    return SquaredExponential(LS, SF2, [None, 2 * np.pi])


def draw(rng, n):
    return LO + (HI - LO) * rng.random((n, 2))


def test_unlimited_budget_and_zero_tolerance_equal_exact_gp():
    rng = np.random.default_rng(0)
    sp = SparseGP(kernel(), SN2, LO, HI, budget=None, beta_tol=0.0, flush_every=8)
    ex = ExactGP(kernel(), SN2, LO, HI, flush_every=8)
    X = draw(rng, 120) * [4.0, 1.0]  # spread out: the noise-free Gram stays well conditioned
    for x in X:
        y = rng.standard_normal()
        assert sp.add(x, y) == (True, None)
        ex.add(x, y)
        v = 0.1 * rng.standard_normal(ex.n)
        sp.update_targets(v)
        ex.update_targets(v)
    Xs = draw(rng, 40)
    assert sp.n == ex.n == sp.n_seen == 120
    np.testing.assert_allclose(sp.alpha, ex.alpha, rtol=1e-12)
    for a, b in zip(sp.predict(Xs), ex.predict(Xs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sp.information_gain(Xs), ex.information_gain(Xs), rtol=1e-12)
    assert sp.variance_volume() == ex.variance_volume()


def brute_loo_scores(X, y):
    """|y_i - mean_{-i}(x_i)| by refitting without each point."""
    out = []
    for i in range(len(X)):
        keep = np.arange(len(X)) != i
        m, _, _ = ref.posterior(X[keep], y[keep], X[i:i + 1], LS, SF2, SN2, PERIODIC)
        out.append(abs(y[i] - m[0]))
    return np.array(out)


def test_budget_novelty_and_deletion_by_brute_force():
    rng = np.random.default_rng(1)
    budget = 15
    sp = SparseGP(kernel(), SN2, LO, HI, budget=budget, flush_every=4)
    assert sp.beta_tol == SN2
    admitted = rejected = removed_count = 0
    for step in range(90):
        x, y = draw(rng, 1)[0], 3.0 * rng.standard_normal()
        X, Y = sp.X.copy(), sp.y.copy()
        # novelty by a dense noise-free solve (eq. 21)
        if len(X):
            kx = ref.kernel(X, x[None], LS, SF2, PERIODIC)[:, 0]
            beta = SF2 - kx @ sla.solve(ref.kernel(X, X, LS, SF2, PERIODIC), kx)
        else:
            beta = SF2
        ok, removed = sp.add(x, y)
        if abs(beta - SN2) > 1e-6:
            assert ok == (beta > SN2), (step, beta)
        np.testing.assert_allclose(sp.novelty(x[None])[0] if not ok else 0.0,
                                   beta if not ok else 0.0, atol=1e-8)
        if ok:
            admitted += 1
            X1, Y1 = np.vstack([X, x]), np.r_[Y, y]
            if len(X1) > budget:
                scores = brute_loo_scores(X1, Y1)
                assert removed == int(np.argmin(scores))
                removed_count += 1
                X1, Y1 = np.delete(X1, removed, 0), np.delete(Y1, removed)
            else:
                assert removed is None
            np.testing.assert_array_equal(sp.X, X1)
            np.testing.assert_array_equal(sp.y, Y1)  # each kept point keeps its own target
        else:
            rejected += 1
            assert removed is None
            np.testing.assert_array_equal(sp.X, X)
        assert sp.n <= budget
        if step % 3 == 0:
            sp.update_targets(0.2 * rng.standard_normal(sp.n))
    assert sp.n_seen == 90 and admitted > budget and rejected > 0 and removed_count > 0
    _, _, a_ref = ref.posterior(sp.X, sp.y, sp.X[:1], LS, SF2, SN2, PERIODIC)
    np.testing.assert_allclose(sp.alpha, a_ref, rtol=1e-9)
    assert max(sp.check().values()) < 1e-9
    # the noise-free inverse kept for the novelty test is exact too
    Q = np.linalg.inv(ref.kernel(sp.X, sp.X, LS, SF2, PERIODIC))
    np.testing.assert_allclose(sp._Q[:sp.n, :sp.n], Q, rtol=1e-7, atol=1e-7 * np.abs(Q).max())


def test_state_dict_round_trip_continues_identically():
    rng = np.random.default_rng(2)
    sp = SparseGP(kernel(), SN2, LO, HI, budget=10, flush_every=3)
    for x in draw(rng, 30):
        sp.add(x, rng.standard_normal())
    twin = SparseGP.from_state_dict(sp.state_dict())
    for key, arr in twin.state_dict().items():
        assert np.array_equal(arr, sp.state_dict()[key], equal_nan=arr.dtype.kind == "f"), key
    for x in draw(rng, 20):
        y = rng.standard_normal()
        assert sp.add(x, y) == twin.add(x, y)
    assert np.array_equal(sp.alpha, twin.alpha) and sp.n_seen == twin.n_seen == 50


def test_eq22_score_deletes_by_the_papers_formula_from_dense_inverses():
    """score="eq22": |alpha_i| / (Q_ii - (K_y^-1)_ii), Q = K^-1, from dense inverses each step."""
    rng = np.random.default_rng(5)
    budget = 12
    sp = SparseGP(kernel(), SN2, LO, HI, budget=budget, score="eq22", flush_every=4)
    removed_count = 0
    for _ in range(70):
        x, y = draw(rng, 1)[0] * [4.0, 1.0], 3.0 * rng.standard_normal()
        X, Y = sp.X.copy(), sp.y.copy()
        ok, removed = sp.add(x, y)
        if not ok or len(X) + 1 <= budget:
            continue
        X1, Y1 = np.vstack([X, x]), np.r_[Y, y]
        K = ref.kernel(X1, X1, LS, SF2, PERIODIC)
        Ky_inv = np.linalg.inv(K + SN2 * np.eye(len(X1)))
        score = np.abs(Ky_inv @ Y1) / (np.diag(np.linalg.inv(K)) - np.diag(Ky_inv))
        assert removed == int(np.argmin(score))
        removed_count += 1
        np.testing.assert_array_equal(sp.X, np.delete(X1, removed, 0))
    assert removed_count > 10
    with pytest.raises(ValueError, match="'loo' or 'eq22'"):
        SparseGP(kernel(), SN2, LO, HI, score="kl")


@pytest.mark.parametrize("score, keep_b", [("loo", True), ("eq22", True), ("loo", False)])
def test_admission_with_deletion_in_shared_passes_equals_fold_border_then_delete(score, keep_b):
    """An admission that deletes folds K_y^-1, B and borders Q in the deletion's passes: bit for
    bit the state of the separate steps (border, fold, then remove), on a grouped GP that keeps
    B, for a deletion of the new point, of an older one, and a new point at the end of the
    slots (whose fold moves no rows); and on a GP that never keeps B. B alone may differ by
    rounding (its downdate's GEMV ``Ki_rr W_ri`` is taken with the unfolded K_y^-1 plus the
    fold's low-rank part)."""
    rng = np.random.default_rng(6)
    k3 = SquaredExponential([1.0, 0.8, 1.0], SF2, [None, 2 * np.pi, None])
    lo3, hi3 = np.r_[LO, -1.0], np.r_[HI, 1.0]

    def draw3(n):
        return np.column_stack([draw(rng, n) * [4.0, 1.0], rng.integers(-1, 2, n)])

    sp = SparseGP(k3, SN2, lo3, hi3, budget=25, beta_tol=1e-6, score=score, flush_every=32)
    sp.group_by((2,))
    if keep_b:
        sp.information_gain(draw3(2))  # B kept from here on
    for x in draw3(25):
        sp.add(x, rng.standard_normal())
    cases = set()
    for x in draw3(60):
        y = rng.standard_normal()
        twin = SparseGP.from_state_dict(sp.state_dict())
        twin.budget = None  # the separate steps: border and buffer, fold, then remove
        n = sp.n
        ok, removed = sp.add(x, y)
        if not ok:
            continue
        assert twin.add(x, y) == (True, None)
        at_end = twin.gp._grp[twin.n - 1] == max(twin.gp._group_index.values())
        twin.gp.flush()
        twin.remove(removed)
        twin.budget = sp.budget
        for key, arr in twin.state_dict().items():
            if key == "B":
                b_ref = np.abs(arr).max()
                np.testing.assert_allclose(sp.state_dict()[key], arr, rtol=0, atol=1e-12 * b_ref)
                continue
            assert np.array_equal(arr, sp.state_dict()[key], equal_nan=arr.dtype.kind == "f"), key
        cases.add(("new" if removed == n else "old", bool(at_end)))
    assert {c[0] for c in cases} == {"new", "old"} and {c[1] for c in cases} == {True, False}


@pytest.mark.parametrize("budget", [1, 2, 20])
def test_learn_equals_add_then_update_targets(budget):
    """``learn`` (add, then move the kept points' targets, K_y^-1 v taken in a deletion's pass)
    against ``add`` then ``update_targets`` of the same moves: the same admissions and
    deletions, K_y^-1 and Q bit for bit, y, alpha and B to rounding (and against a refit),
    through rejections, admissions without a deletion, and deletions of the new point and of
    older ones; budgets down to one point."""
    rng = np.random.default_rng(11)
    k3 = SquaredExponential([1.0, 0.8, 1.0], SF2, [None, 2 * np.pi, None])
    lo3, hi3 = np.r_[LO, -1.0], np.r_[HI, 1.0]

    def draw3(n):
        return np.column_stack([draw(rng, n) * [4.0, 1.0], rng.integers(-1, 2, n)])

    a = SparseGP(k3, SN2, lo3, hi3, budget=budget, beta_tol=0.02, flush_every=8)
    a.group_by((2,))
    a.information_gain(draw3(2))
    b = SparseGP.from_state_dict(a.state_dict())
    seen = set()
    X = draw3(120)
    for t, x in enumerate(X):
        if 60 <= t < 70:  # near repeats of a kept point: rejected by the novelty test
            x = a.X[t % a.n] + [1e-4, 0.0, 0.0]
        y, v = rng.standard_normal(), rng.standard_normal(a.n + 1)
        n = a.n
        got = a.learn(x, y, v)
        ok, removed = b.add(x, y)
        kept = v if ok else v[:n]
        if removed is not None:
            kept = np.delete(kept, removed)
        b.update_targets(kept)
        assert got == (ok, removed)
        seen.add("rejected" if not ok else "kept" if removed is None else
                 "new deleted" if removed == n else "old deleted")
        assert np.array_equal(a.gp._Ki[:a.n, :a.n], b.gp._Ki[:b.n, :b.n])
        assert np.array_equal(a._Q[:a.n, :a.n], b._Q[:b.n, :b.n])
        np.testing.assert_allclose(a.y, b.y, rtol=1e-13, atol=1e-13)
        scale = np.abs(b.alpha).max()
        np.testing.assert_allclose(a.alpha, b.alpha, rtol=0, atol=1e-11 * scale)
        b_a, b_b = a.state_dict()["B"], b.state_dict()["B"]
        np.testing.assert_allclose(b_a, b_b, rtol=0, atol=1e-12 * np.abs(b_b).max(initial=0.0))
    assert seen == {"rejected", "kept", "new deleted", "old deleted"}
    errs = a.check()  # against a refit from scratch
    assert errs["alpha"] < 1e-8 and errs["B"] < 1e-8
    with pytest.raises(ValueError, match="new point included"):
        a.learn(X[0], 0.0, np.zeros(a.n))
