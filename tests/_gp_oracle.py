"""Independent reference GP for the GP tests (no tests here): dense formulas, scipy solves."""

import numpy as np
import scipy.linalg as sla


def wrapped(d):
    """Wrapped angle difference by complex rotation (independent of the package's wrap)."""
    return np.angle(np.exp(1j * d))


def periodised(d, l, n_images=None):
    """sum_j exp(-(d + 2 pi j)^2 / 2 l^2) over many images of the raw difference, normalised.

    Raw differences up to one period need images up to |j| = 1 + 10 l / (2 pi) for 1e-20.
    """
    if n_images is None:
        n_images = 2 + int(np.ceil(10.0 * l / (2 * np.pi)))
    j = np.arange(-n_images, n_images + 1)
    d = np.asarray(d, dtype=float)
    num = np.zeros(d.shape)
    for jj in j:  # a loop, not an (n, images) array: the Monte Carlo test has 1e6 x N entries
        t = (d + 2 * np.pi * jj) / l
        num += np.exp(-0.5 * t * t)
    return num / np.exp(-0.5 * (2 * np.pi * j / l) ** 2).sum()


def kernel(A, B, ls, sf2, periodic, form="images"):
    """Dense squared-exponential block; bearing columns periodised ("images") or wrapped."""
    A = np.atleast_2d(A)
    B = np.atleast_2d(B)
    out = np.full((A.shape[0], B.shape[0]), float(sf2))
    for m, l in enumerate(ls):
        d = A[:, None, m] - B[None, :, m]
        if m in periodic and form == "images":
            out *= periodised(d, l)
            continue
        if m in periodic:
            d = wrapped(d)
        out *= np.exp(-0.5 * (d / l) ** 2)
    return out


def posterior(X, y, Xs, ls, sf2, sn2, periodic, form="images"):
    """Mean, variance and alpha by dense scipy solves."""
    Ky = kernel(X, X, ls, sf2, periodic, form) + sn2 * np.eye(len(X))
    alpha = sla.solve(Ky, y, assume_a="pos")
    Ks = kernel(Xs, X, ls, sf2, periodic, form)
    mean = Ks @ alpha
    var = sf2 - np.einsum("ij,ji->i", Ks, sla.solve(Ky, Ks.T, assume_a="pos"))
    return mean, var, alpha

