"""Offline hyperparameter fit: minimise the negative log marginal likelihood (paper section 3.1).

### Description
``NLML(theta) = 1/2 y^T K_y^-1 y + 1/2 log |K_y| + n/2 log 2 pi`` over log-parameters
``theta = [log l_1 .. log l_d, log sigma_f^2, log sigma_n^2]``, with the analytic gradient
``dNLML/dtheta_j = -1/2 tr((alpha alpha^T - K_y^-1) dK_y/dtheta_j)`` (Rasmussen & Williams eq. 5.9),
for either periodic form of the kernel.
scipy's L-BFGS-B runs from several starts: a data-driven one (length scale a quarter of each
dimension's range, sigma_f^2 = var(y), sigma_n^2 = var(y) / 100) and seeded log-uniform
perturbations of it; the best local minimum wins.

Several runs' training sets are fitted together by :func:`fit_pooled`: independent GPs sharing
the hyperparameters, whose NLML is the sum of theirs.

### Bounds (DECISION)
Length scales in [1e-3, 1e2] times the data range (at most one period on a periodic
dimension, beyond which the bearing carries no information), sigma_f^2 in [1e-4, 1e4] var(y),
sigma_n^2 in [1e-8, 10] var(y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from .kernel import SquaredExponential


@dataclass
class HyperParameters:
    """Fitted GP hyperparameters (the fields of ``soarbench.config.GPConfig``)."""

    length_scales: np.ndarray
    signal_var: float
    noise_var: float
    periods: list | None = None
    periodic: str = "images"

    def kernel(self) -> SquaredExponential:
        return SquaredExponential(self.length_scales, self.signal_var, self.periods,
                                  self.periodic)


def nlml_and_grad(theta: np.ndarray, X: np.ndarray, y: np.ndarray, periods=None,
                  periodic: str = "images") -> tuple[float, np.ndarray]:
    """NLML and its gradient in log-parameters ``[log l_1..l_d, log sf^2, log sn^2]``."""
    n, d = X.shape
    periods = [None] * d if periods is None else list(periods)
    ls = np.exp(theta[:d])
    sf2, sn2 = np.exp(theta[d]), np.exp(theta[d + 1])
    unit = SquaredExponential(ls, 1.0, periods, periodic)
    K = np.full((n, n), sf2)
    grads = []
    for m in range(d):
        f, g = unit.log_factor_grad(X[:, None, m], X[None, :, m], m)
        K *= f
        grads.append(g)  # d log k / d log l_m
    Ky = K.copy()
    Ky[np.diag_indices(n)] += sn2
    try:
        cf = sla.cho_factor(Ky, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 1e25, np.zeros_like(theta)
    alpha = sla.cho_solve(cf, y, check_finite=False)
    nlml = 0.5 * float(y @ alpha) + float(np.log(np.diag(cf[0])).sum()) + 0.5 * n * np.log(
        2.0 * np.pi)
    R = np.outer(alpha, alpha) - sla.cho_solve(cf, np.eye(n), check_finite=False)
    grad = np.empty_like(theta)
    RK = R * K
    for m in range(d):
        grad[m] = -0.5 * float(np.vdot(RK, grads[m]))
    grad[d] = -0.5 * float(RK.sum())
    grad[d + 1] = -0.5 * sn2 * float(np.trace(R))
    return nlml, grad


def fit_hyperparameters(X, y, periods=None, n_starts: int = 5, seed: int = 0,
                        periodic: str = "images") -> tuple[HyperParameters, float]:
    """Fit length scales, signal and noise variance to (X (n, d), y (n,)) by minimising the NLML.

    Returns the best ``HyperParameters`` and its NLML.
    """
    return fit_pooled([(X, y)], periods, n_starts, seed, periodic)


def pooled_nlml_and_grad(theta: np.ndarray, datasets: list, periods=None,
                         periodic: str = "images") -> tuple[float, np.ndarray]:
    """Sum of :func:`nlml_and_grad` over independent data sets sharing the hyperparameters."""
    total, grad = 0.0, np.zeros_like(theta)
    for X, y in datasets:
        f, g = nlml_and_grad(theta, X, y, periods, periodic)
        total, grad = total + f, grad + g
    return total, grad


def fit_pooled(datasets: list, periods=None, n_starts: int = 5, seed: int = 0,
               periodic: str = "images") -> tuple[HyperParameters, float]:
    """One hyperparameter set for several data sets [(X_k (n_k, d), y_k (n_k,)), ...].

    Each set is an independent GP with the shared hyperparameters (the training sets of several
    runs: their joint likelihood is the product of theirs), so the NLML is the sum of theirs and
    each set costs its own O(n_k^3), never one of the pooled size. Returns the best
    ``HyperParameters`` and the summed NLML.
    """
    sets = []
    for X, y in datasets:
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        if y.size != X.shape[0]:
            raise ValueError(f"X has {X.shape[0]} rows, y has {y.size} entries")
        sets.append((X, y))
    if not sets:
        raise ValueError("no data set to fit")
    X_all = np.vstack([X for X, _ in sets])
    y_all = np.concatenate([y for _, y in sets])
    d = X_all.shape[1]
    periods = [None] * d if periods is None else list(periods)
    span = np.ptp(X_all, axis=0)
    span = np.where(span > 0, span, 1.0)
    var_y = float(np.var(y_all)) if np.var(y_all) > 0 else 1.0
    l_hi = np.array([100.0 * s if p is None else min(100.0 * s, p)
                     for s, p in zip(span, periods, strict=True)])
    lo = np.r_[np.log(1e-3 * span), np.log(1e-4 * var_y), np.log(1e-8 * var_y)]
    hi = np.r_[np.log(l_hi), np.log(1e4 * var_y), np.log(10.0 * var_y)]
    base = np.r_[np.log(np.minimum(0.25 * span, l_hi)), np.log(var_y), np.log(0.01 * var_y)]
    rng = np.random.default_rng(seed)
    best = None
    for start in range(max(1, n_starts)):
        th0 = base if start == 0 else base + rng.uniform(-1.5, 1.5, base.size)
        th0 = np.clip(th0, lo, hi)
        res = minimize(pooled_nlml_and_grad, th0, args=(sets, periods, periodic), jac=True,
                       method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)))
        if best is None or res.fun < best.fun:
            best = res
    assert best is not None
    th = best.x
    hp = HyperParameters(np.exp(th[:d]), float(np.exp(th[d])), float(np.exp(th[d + 1])),
                         periods, periodic)
    return hp, float(best.fun)
