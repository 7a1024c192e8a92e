"""ExactGP: incremental state against dense from-scratch solves; persistence; removal."""

import numpy as np
import pytest

from soarbench.gp import ExactGP, SquaredExponential
from soarbench.gp.kernel import image_count, max_images_length_scale
from tests import _gp_oracle as ref

LS = np.array([2.0, 0.7, 1.5])
SF2, SN2 = 4.0, 0.05
LO = np.array([0.0, -np.pi, 0.0])
HI = np.array([10.0, np.pi, 5.0])
PERIODIC = {1}


def make_gp(form="images", **kw):
    kernel = SquaredExponential(LS, SF2, [None, 2 * np.pi, None], periodic=form)
    return ExactGP(kernel, SN2, LO, HI, **kw)


def draw(rng, n):
    return LO + (HI - LO) * rng.random((n, 3))


def rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("form", ["images", "wrapped"])
def test_random_adds_and_target_moves_match_dense_solve(form):
    rng = np.random.default_rng(0)
    gp = make_gp(form, capacity=8, flush_every=16)  # exercises growth and many flushes
    X = draw(rng, 300)
    for i in range(300):
        gp.add(X[i], rng.standard_normal())
        if rng.random() < 0.5:
            gp.update_targets(0.3 * rng.standard_normal(gp.n))
        if i % 97 == 0:  # the fused path too
            gp.learn(X[i] + 0.01, 0.2, rng.standard_normal(gp.n + 1))
    Xs = draw(rng, 200)
    mean, var = gp.predict(Xs)
    m_ref, v_ref, a_ref = ref.posterior(gp.X, gp.y, Xs, LS, SF2, SN2, PERIODIC, form)
    print(f"{form}: rel errors mean {rel(mean, m_ref):.2e} var {rel(var, v_ref):.2e} "
          f"alpha {rel(gp.alpha, a_ref):.2e}")
    assert gp.n == 300 + 4
    assert rel(mean, m_ref) < 1e-9
    assert rel(var, v_ref) < 1e-9
    assert rel(gp.alpha, a_ref) < 1e-9
    errs = gp.check()
    assert max(errs.values()) < 1e-9


def test_learn_equals_add_then_update_targets():
    rng = np.random.default_rng(1)
    a, b = make_gp(flush_every=5), make_gp(flush_every=5)
    for _ in range(40):
        x, y = draw(rng, 1)[0], rng.standard_normal()
        v = rng.standard_normal(a.n + 1)
        a.add(x, y)
        a.update_targets(v)
        b.learn(x, y, v)
    assert np.array_equal(a.y, b.y)
    assert rel(b.alpha, a.alpha) < 1e-11


def test_remove_matches_refit_without_the_point():
    rng = np.random.default_rng(2)
    gp = make_gp(flush_every=7)
    for x in draw(rng, 60):
        gp.add(x, rng.standard_normal())
    for i in (0, 31, -1):
        gp.remove(i % gp.n)
    fresh = make_gp()
    for x, y in zip(gp.X, gp.y, strict=True):
        fresh.add(x, y)
    vol_expected = fresh.variance_volume()
    Xs = draw(rng, 50)
    m_ref, v_ref, a_ref = ref.posterior(gp.X, gp.y, Xs, LS, SF2, SN2, PERIODIC)
    mean, var = gp.predict(Xs)
    assert gp.n == 57
    assert rel(mean, m_ref) < 1e-9 and rel(var, v_ref) < 1e-9 and rel(gp.alpha, a_ref) < 1e-9
    assert abs(gp.variance_volume() - vol_expected) < 1e-9 * vol_expected
    assert max(gp.check().values()) < 1e-9


@pytest.mark.parametrize("buffered", [0, 1, 3])
def test_remove_with_moves_equals_remove_then_update_targets(buffered):
    """``remove(i, v)`` (K_y^-1 v taken in the deletion's pass over K_y^-1) against
    ``remove(i)`` then ``update_targets(v)``: K_y^-1 bit for bit, y and alpha to rounding, with
    0-3 adds in the buffer (their fold in the same pass), B kept; alpha and B also against a
    refit. The deleted point is the first, one inside, and the last (a buffered one when there
    are any)."""
    rng = np.random.default_rng(8)
    kernel = SquaredExponential([1.0, 1.0, 1.0], 1.0, [None, None, None])
    lo, hi = np.array([-2.0, -2.0, -1.0]), np.array([2.0, 2.0, 1.0])
    for i in (0, 7, 19 + buffered):
        gp = ExactGP(kernel, 0.01, lo, hi, group_dims=(2,), flush_every=16)
        gp.information_gain(np.array([[0.0, 0.0, 0.0]]))
        for _ in range(20):
            gp.add(np.r_[rng.uniform(-2, 2, 2), rng.integers(-1, 2)], rng.standard_normal())
        gp.flush()
        for _ in range(buffered):
            gp.add(np.r_[rng.uniform(-2, 2, 2), rng.integers(-1, 2)], rng.standard_normal())
        v = rng.standard_normal(gp.n - 1)
        twin = ExactGP.from_state_dict(gp.state_dict())
        twin.remove(i)
        twin.update_targets(v)
        gp.remove(i, v)
        assert np.array_equal(gp.state_dict()["Ki"], twin.state_dict()["Ki"])
        np.testing.assert_allclose(gp.y, twin.y, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(gp.alpha, twin.alpha, rtol=0,
                                   atol=1e-12 * np.abs(twin.alpha).max())
        np.testing.assert_allclose(gp.state_dict()["B"], twin.state_dict()["B"], rtol=0,
                                   atol=1e-12 * np.abs(twin.state_dict()["B"]).max())
        _, _, a_ref = ref.posterior(gp.X, gp.y, gp.X[:1], [1.0, 1.0, 1.0], 1.0, 0.01, set())
        assert rel(gp.alpha, a_ref) < 1e-9
        assert gp.check()["B"] < 1e-9  # B against Ki W Ki of a Cholesky refit


@pytest.mark.parametrize("n_points", [1, 2])
def test_remove_with_moves_from_a_tiny_gp(n_points):
    """``remove(i, v)`` from a GP of one or two points (folded or still buffered, B kept),
    each point in turn: y and alpha as ``remove(i)`` then ``update_targets(v)``, and the one
    point left against the closed form alpha = (y + v) / (k(x, x) + sigma_n^2)."""
    rng = np.random.default_rng(9)
    kernel = SquaredExponential([1.0, 1.0, 1.0], 1.0, [None, None, None])
    lo, hi = np.array([-2.0, -2.0, -1.0]), np.array([2.0, 2.0, 1.0])
    for flushed in (True, False):
        for i in range(n_points):
            gp = ExactGP(kernel, 0.01, lo, hi, group_dims=(2,), flush_every=16)
            gp.information_gain(np.array([[0.0, 0.0, 0.0]]))
            for _ in range(n_points):
                gp.add(np.r_[rng.uniform(-2, 2, 2), rng.integers(-1, 2)], rng.standard_normal())
            if flushed:
                gp.flush()
            v = rng.standard_normal(n_points - 1)
            y_left = np.delete(gp.y, i) + v
            twin = ExactGP.from_state_dict(gp.state_dict())
            twin.remove(i)
            twin.update_targets(v)
            gp.remove(i, v)
            assert gp.n == n_points - 1
            np.testing.assert_allclose(gp.y, twin.y, rtol=1e-14, atol=1e-14)
            np.testing.assert_allclose(gp.alpha, twin.alpha, rtol=1e-12, atol=1e-14)
            if gp.n:
                np.testing.assert_allclose(gp.y, y_left, rtol=1e-14)
                np.testing.assert_allclose(gp.alpha, y_left / (1.0 + 0.01), rtol=1e-12)
                assert max(gp.check().values()) < 1e-9


@pytest.mark.parametrize("keep_b", [False, True])
def test_remove_with_adds_buffered_equals_flush_then_remove(keep_b):
    """A deletion with 1-6 adds still in the buffer, on a GP grouped by its last input: its
    folds join the deletion's pass where the moves allow one (else the fold goes first); every
    array bit for bit that of flush() then remove(), B within rounding. Among the cases: two
    new slots after the deleted row with an old one between (a fold's insertions and the
    deletion then move rows both ways, no single pass)."""
    rng = np.random.default_rng(3)
    kernel = SquaredExponential([1.0, 1.0, 1.0], 1.0, [None, None, None])
    lo, hi = np.array([-2.0, -2.0, -1.0]), np.array([2.0, 2.0, 1.0])

    def point(group):
        return np.r_[rng.uniform(-2, 2, 2), group]

    for trial in range(24):
        gp = ExactGP(kernel, 0.01, lo, hi, group_dims=(2,), flush_every=16)
        if keep_b:
            gp.information_gain(np.array([point(0.0)]))  # B kept from here on
        for g in (-1, -1, 0, 0, 1, 1, -1, 0, 1):
            gp.add(point(g), rng.standard_normal())
        gp.flush()
        m = 1 + trial % 6
        for _ in range(m):
            gp.add(point(float(rng.integers(-1, 2))), rng.standard_normal())
        i = int(rng.integers(0, gp.n)) if trial % 3 else 0
        twin = ExactGP.from_state_dict(gp.state_dict())
        twin.flush()
        twin.remove(i)
        gp.remove(i)
        for key, arr in twin.state_dict().items():
            if key == "B":
                np.testing.assert_allclose(gp.state_dict()[key], arr, rtol=0,
                                           atol=1e-12 * np.abs(arr).max())
                continue
            assert np.array_equal(arr, gp.state_dict()[key], equal_nan=arr.dtype.kind == "f"), key
        assert max(gp.check().values()) < 1e-9


def test_state_dict_round_trip_is_bit_exact_and_continues_identically():
    rng = np.random.default_rng(3)
    gp = make_gp(flush_every=6)
    for x in draw(rng, 23):  # 23 = 3 flushes + 5 buffered columns
        gp.add(x, rng.standard_normal())
    state = gp.state_dict()
    twin = ExactGP.from_state_dict(state)
    for key, arr in twin.state_dict().items():
        assert np.array_equal(arr, state[key], equal_nan=arr.dtype.kind == "f"), key
    steps = [(draw(rng, 1)[0], rng.standard_normal(), rng.standard_normal(24 + i))
             for i in range(15)]
    Xs = draw(rng, 30)
    for g in (gp, twin):
        for x, y, v in steps:
            g.add(x, y)
            g.update_targets(v)  # v has one entry per point after the add
    ga, gb = gp.information_gain(Xs), twin.information_gain(Xs)
    assert np.array_equal(ga, gb)
    assert np.array_equal(gp.alpha, twin.alpha)
    assert np.array_equal(gp.predict(Xs)[1], twin.predict(Xs)[1])


def test_check_detects_and_repairs_corruption():
    rng = np.random.default_rng(4)
    gp = make_gp(flush_every=4)
    for x in draw(rng, 20):
        gp.add(x, rng.standard_normal())
    gp.flush()
    gp._alpha[3] += 1e-3  # corrupt the incremental state
    errs = gp.check(repair=True)
    assert errs["alpha"] > 1e-6 and gp.n_repairs == 1
    assert max(gp.check().values()) < 1e-12


def test_variance_clamp_is_counted():
    kernel = SquaredExponential([1.0], 1.0)
    gp = ExactGP(kernel, 1e-12, [0.0], [1.0])
    for x in np.linspace(0, 1, 12):
        gp.add([x], 0.0)
    _, var = gp.predict(np.linspace(0, 1, 400)[:, None])
    assert np.all(var >= 0.0)
    # with noise 1e-12 the exact variance at the inputs is ~1e-12, below rounding: some clamp
    assert gp.n_var_clamps == int(np.count_nonzero(var == 0.0))


def test_bad_input_raises():
    gp = make_gp()
    gp.add(LO, 1.0)
    with pytest.raises(ValueError):
        gp.update_targets(np.zeros(3))
    with pytest.raises(IndexError):
        gp.remove(5)


def test_periodic_check_every_and_capacity_doubling():
    rng = np.random.default_rng(5)
    gp = make_gp(check_every=10, capacity=4, flush_every=3)
    caps = set()
    for x in draw(rng, 45):
        gp.add(x, rng.standard_normal())
        caps.add(gp._cap)
    assert caps == {4, 8, 16, 32, 64}  # grows by doubling, not per add
    assert gp.n_checks == 4 and gp.n_repairs == 0
    assert max(gp.last_check.values()) < 1e-10


def test_fit_equals_incremental_build():
    rng = np.random.default_rng(6)
    X, y = draw(rng, 80), rng.standard_normal(80)
    inc = make_gp()
    for x, t in zip(X, y, strict=True):
        inc.add(x, t)
    batch = ExactGP.fit(inc.kernel, SN2, LO, HI, X, y)
    Xs = draw(rng, 20)
    np.testing.assert_allclose(batch.alpha, inc.alpha, rtol=1e-10)
    np.testing.assert_allclose(batch.information_gain(Xs), inc.information_gain(Xs), rtol=1e-10)
    assert batch.variance_volume() == pytest.approx(inc.variance_volume(), rel=1e-12)


def test_images_kernel_stays_positive_definite_on_a_thermal_circle():
    """400 bearings around one circle (a soaring orbit) at the default hyperparameters: the
    paper-literal wrapped kernel makes K_y indefinite; the default periodic-images one does not."""
    rng = np.random.default_rng(7)
    lo, hi = np.array([0.0, -np.pi, 9.54, -1.0, -1.0]), np.array([212.0, np.pi, 36.6, 1.0, 1.0])
    n = 400
    X = np.column_stack([100.0 + rng.normal(0, 1, n), np.linspace(-np.pi, np.pi, n, False),
                         15.0 + rng.normal(0, 0.1, n), np.ones(n), np.zeros(n)])
    ls, sf2, sn2 = [25.0, 0.8, 3.0, 0.8, 0.8], 1e6, 900.0
    wrapped = ref.kernel(X, X, ls, sf2, {1}, "wrapped") + sn2 * np.eye(n)
    assert np.linalg.eigvalsh(wrapped).min() < 0.0  # why "images" is the default
    gp = ExactGP(SquaredExponential(ls, sf2, [None, 2 * np.pi, None, None, None]), sn2, lo, hi)
    for x in X:
        gp.add(x, rng.normal(0, 100))
    images = ref.kernel(X, X, ls, sf2, {1}, "images") + sn2 * np.eye(n)
    assert np.linalg.eigvalsh(images).min() > 0.99 * sn2
    assert gp.n_guard == 0
    assert max(gp.check().values()) < 1e-7


def test_the_images_kernel_takes_at_most_512_images_per_side():
    """J = ceil(8.84 l / P - 0.5) images per side (every dropped one below 1e-17 of the
    nearest): l = 364.26 rad gives 8.84 * 364.26 / 2 pi - 0.5 = 511.99..., so J = 512, the
    most; l = 364.30 gives 512.02..., J = 513, refused (a length scale of 1e9 asked for
    1.4e9 images and filled the memory). The wrapped form has no images to cap."""
    periods = [None, 2 * np.pi, None, None, None]
    k = SquaredExponential([25.0, 364.26, 3.0, 0.8, 0.8], 1.0, periods)
    shifts, _ = k._images[1]
    assert shifts.size == 2 * 512 + 1
    with pytest.raises(ValueError, match="needs 513 images on each side, at most 512"):
        SquaredExponential([25.0, 364.30, 3.0, 0.8, 0.8], 1.0, periods)
    SquaredExponential([25.0, 1e9, 3.0, 0.8, 0.8], 1.0, periods, "wrapped")
    # the longest length scale the messages name is one that is taken: rounded down (rounded
    # to nearest, build.check showed 364.2684 as 364.3, which needs 8.84 * 364.3 / 2 pi - 0.5
    # = 512.04 -> 513 images)
    with pytest.raises(ValueError, match=r"at most 364\.268\)"):
        SquaredExponential([25.0, 1e9, 3.0, 0.8, 0.8], 1.0, periods)
    for digits, shown in ((5, 364.26), (6, 364.268)):
        assert max_images_length_scale(2 * np.pi, digits) == shown
        assert image_count(shown, 2 * np.pi) == 512.0
