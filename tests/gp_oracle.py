"""Independent reference GP for the GP tests: dense formulas, scipy solves, no incremental state."""

import numpy as np
import scipy.linalg as sla


def wrapped(d):
    """Wrapped angle difference by complex rotation (independent of the package's wrap)."""
    return np.angle(np.exp(1j * d))


def kernel(A, B, ls, sf2, periodic):
    """Dense squared-exponential block with the bearing columns wrapped."""
    A = np.atleast_2d(A)
    B = np.atleast_2d(B)
    D = np.zeros((A.shape[0], B.shape[0]))
    for m, l in enumerate(ls):
        d = A[:, None, m] - B[None, :, m]
        if m in periodic:
            d = wrapped(d)
        D += (d / l) ** 2
    return sf2 * np.exp(-0.5 * D)


def posterior(X, y, Xs, ls, sf2, sn2, periodic):
    """Mean, variance and alpha by dense scipy solves."""
    Ky = kernel(X, X, ls, sf2, periodic) + sn2 * np.eye(len(X))
    alpha = sla.solve(Ky, y, assume_a="pos")
    Ks = kernel(Xs, X, ls, sf2, periodic)
    mean = Ks @ alpha
    var = sf2 - np.einsum("ij,ji->i", Ks, sla.solve(Ky, Ks.T, assume_a="pos"))
    return mean, var, alpha
