"""Hyperparameter fit: analytic gradient and recovery from samples of a known GP."""

import numpy as np
import pytest
import scipy.linalg as sla

from soarbench.gp import fit_hyperparameters
from soarbench.gp.hypers import nlml_and_grad
from tests import _gp_oracle as ref


@pytest.mark.parametrize("form", ["images", "wrapped"])
def test_gradient_matches_finite_differences(form):
    rng = np.random.default_rng(0)
    X = rng.random((40, 2)) * [5.0, 2 * np.pi]
    y = rng.standard_normal(40)
    periods = [None, 2 * np.pi]
    th = np.log([1.2, 1.4, 1.5, 0.1])  # a bearing scale where the images matter

    def fun(t):
        return nlml_and_grad(t, X, y, periods, form)

    f, g = fun(th)
    # NLML by an independent dense formula
    K = ref.kernel(X, X, np.exp(th[:2]), np.exp(th[2]), {1}, form) + np.exp(th[3]) * np.eye(40)
    sign, logdet = np.linalg.slogdet(K)
    f_ref = 0.5 * y @ sla.solve(K, y) + 0.5 * logdet + 20 * np.log(2 * np.pi)
    assert abs(f - f_ref) < 1e-9 * abs(f_ref)
    h = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fd = (fun(th + e)[0] - fun(th - e)[0]) / (2 * h)
        assert abs(g[j] - fd) < 1e-5 * max(1.0, abs(fd))


@pytest.mark.slow
def test_recovers_length_scales_of_a_known_gp():
    rng = np.random.default_rng(1)
    ls = np.array([1.5, 0.6, 3.0])
    sf2, sn2 = 2.0, 0.01
    lo, span = np.array([0.0, -np.pi, 0.0]), np.array([10.0, 2 * np.pi, 20.0])
    X = lo + span * rng.random((500, 3))
    K = ref.kernel(X, X, ls, sf2, {1}) + 1e-9 * np.eye(500)
    f = np.linalg.cholesky(K) @ rng.standard_normal(500)
    y = f + np.sqrt(sn2) * rng.standard_normal(500)
    hp, nlml = fit_hyperparameters(X, y, periods=[None, 2 * np.pi, None], n_starts=2, seed=0)
    print("fitted", hp.length_scales, hp.signal_var, hp.noise_var, nlml)
    np.testing.assert_allclose(hp.length_scales, ls, rtol=0.2)
    assert 0.5 * sn2 < hp.noise_var < 2.0 * sn2
    assert np.isfinite(nlml) and hp.kernel().periods == [None, 2 * np.pi, None]


@pytest.mark.slow
def test_pooled_fit_of_independent_samples_recovers_the_shared_gp():
    """Two independent draws of one GP (the training sets of two runs): the pooled NLML is the sum
    of theirs, and its minimum recovers the generating hyperparameters."""
    from soarbench.gp import fit_pooled
    from soarbench.gp.hypers import pooled_nlml_and_grad

    rng = np.random.default_rng(4)
    ls, sf2, sn2 = np.array([1.5, 0.6, 3.0]), 2.0, 0.01
    lo, span = np.array([0.0, -np.pi, 0.0]), np.array([10.0, 2 * np.pi, 20.0])
    periods = [None, 2 * np.pi, None]
    sets = []
    for n in (260, 240):
        X = lo + span * rng.random((n, 3))
        K = ref.kernel(X, X, ls, sf2, {1}) + 1e-9 * np.eye(n)
        y = np.linalg.cholesky(K) @ rng.standard_normal(n) + np.sqrt(sn2) * rng.standard_normal(n)
        sets.append((X, y))
    th = np.log([1.0, 1.0, 2.0, 1.5, 0.02])
    f, g = pooled_nlml_and_grad(th, sets, periods)
    parts = [nlml_and_grad(th, X, y, periods) for X, y in sets]
    assert f == parts[0][0] + parts[1][0]
    np.testing.assert_array_equal(g, parts[0][1] + parts[1][1])
    hp, nlml = fit_pooled(sets, periods=periods, n_starts=2, seed=0)
    np.testing.assert_allclose(hp.length_scales, ls, rtol=0.2)
    assert 0.5 * sn2 < hp.noise_var < 2.0 * sn2 and 0.5 * sf2 < hp.signal_var < 2.0 * sf2
    # one set through the pooled path is the single-set fit, bit for bit
    single, single_nlml = fit_hyperparameters(*sets[0], periods=periods, n_starts=1, seed=0)
    pooled_one, pooled_one_nlml = fit_pooled(sets[:1], periods=periods, n_starts=1, seed=0)
    np.testing.assert_array_equal(single.length_scales, pooled_one.length_scales)
    assert single_nlml == pooled_one_nlml
