"""Squared-exponential covariance with periodic dimensions.

### Description
The value-function prior of the paper, eq. 8:
``k(x, x') = sigma_f^2 exp(-1/2 sum_m d_m(x, x')^2 / l_m^2)``, one length scale per input dimension.
On a periodic dimension (the bearing psi_therm, period P = 2 pi) the paper says only that the
distance must respect the wrap-around (section 3.1). Two forms are offered (``periodic``):

- ``"images"`` (default, DECISION): the periodisation of the 1-D Gaussian,
  ``sum_j exp(-(w + j P)^2 / 2 l^2) / Z`` with ``w`` the wrapped difference and ``Z`` the same sum
  at ``w = 0`` (so ``k(x, x) = sigma_f^2``). Its Fourier coefficients are all positive, so it is
  positive definite for every length scale; images beyond 1e-17 are dropped. For l = 0.8 rad it
  differs from the wrapped form by at most 4.5e-4 sigma_f^2.
- ``"wrapped"`` (the paper read literally): ``exp(-w^2 / 2 l^2)``. Not positive definite: at
  l = 0.8 rad, 400 bearings around one circle already give a Gram eigenvalue of -3.6e-3
  sigma_f^2, below sigma_n^2 = 9e-4 sigma_f^2 of gp=default's noise, so K_y can be indefinite;
  the GP's Schur-complement guard then keeps its inverse usable but no longer exact.

### Batched evaluation
``k(A, B)`` builds the (n, m) block as a product of tables over groups of dimensions. When A has
few distinct rows in a group (the look-ahead sends 91 distinct states times 9 actions, the
commands take only -1, 0, +1) the table is computed on the distinct rows and gathered, so the cost
of a (C, N) block is two small tables, two gathers and a product (see ``row_groups``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def wrap(d: np.ndarray, period: float) -> np.ndarray:
    """Wrapped difference: ``d`` mapped to ``[-period/2, period/2)``."""
    return d - period * np.floor(d / period + 0.5)


def unique_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of A (lexicographic order) and the inverse index, via 1-D sorts.

    Same result as ``np.unique(A, axis=0, return_inverse=True)``, several times faster: each
    column is ranked alone, the ranks are combined into one integer code per row.
    """
    n, d = A.shape
    if n == 0:
        return A[:0], np.zeros(0, dtype=np.int64)
    code = np.zeros(n, dtype=np.int64)
    span = 1
    for m in range(d):
        uq, inv = np.unique(A[:, m], return_inverse=True)
        if span * uq.size >= 2 ** 62:  # codes would overflow: fall back to the general sort
            uq_rows, inv_rows = np.unique(A, axis=0, return_inverse=True)
            return uq_rows, inv_rows.reshape(-1)
        code = code * uq.size + inv.reshape(-1)
        span *= uq.size
    _, first, inv = np.unique(code, return_index=True, return_inverse=True)
    return A[first], inv.reshape(-1)


def row_groups(A: np.ndarray, max_frac: float = 0.25):
    """Split A's columns into runs of consecutive dimensions with few distinct rows.

    Returns a list of (dims, distinct_rows or None, inverse or None); None means "use A's own
    rows" (no gain from deduplication). A look-ahead batch (91 states x 9 actions) splits into
    the state dimensions (91 distinct rows) and the commands (9), so a (C, N) block costs two
    small tables, two gathers and a product.
    """
    n, d = A.shape
    if n == 1:  # one row: every dimension in one group, computed on the row itself (the same
        return [(list(range(d)), None, None)]  # numbers as one distinct row gathered back)
    limit = max(1, int(max_frac * n))
    groups: list[tuple[list[int], np.ndarray | None, np.ndarray | None]] = []
    m = 0
    while m < d:
        dims = [m]
        uq, inv = unique_rows(A[:, dims])
        while m + 1 < d:
            cand = dims + [m + 1]
            uq2, inv2 = unique_rows(A[:, cand])
            if uq2.shape[0] > limit:
                break
            dims, uq, inv = cand, uq2, inv2
            m += 1
        if uq.shape[0] > limit:
            groups.append((dims, None, None))
        else:
            groups.append((dims, uq, inv.reshape(-1)))
        m += 1
    return groups


def product_of_tables(A: np.ndarray, table) -> np.ndarray:
    """prod over row_groups(A) of table(dims, rows) gathered back to A's rows: (n, m)."""
    out: np.ndarray | None = None
    for dims, uq, inv in row_groups(A):
        t = table(dims, A[:, dims] if uq is None else uq)
        if inv is not None:
            t = t[inv]
        if out is None:
            out = t
        else:
            out *= t
    if out is None:
        raise ValueError("a kernel over zero dimensions")
    return out


# images on each side of a periodic dimension's kernel: every decision's state tables evaluate
# 2 J + 1 exponentials per pair, so J = 512 (a length scale of about 58 periods) costs some 300
# times the protocol's J = 1; a longer length scale is refused (build.check) rather than filling
# the memory at the first decision. Nothing is lost: from two periods on, the images kernel is
# flat over the circle to float64's precision (its first Fourier term, exp(-2 pi^2 l^2 / P^2) of
# the constant, is below 1e-34)
MAX_IMAGES = 512


def image_count(length_scale: float, period: float) -> float:
    """J of the images form (images -J..J, every dropped one below 1e-17 of the nearest): at
    least 1; a float, infinite where the ratio overflows, so a caller can compare it first."""
    with np.errstate(over="ignore"):
        ratio = np.float64(8.84) * np.float64(length_scale) / np.float64(period) - 0.5
    return float(max(1.0, np.ceil(ratio)))


def max_images_length_scale(period: float, digits: int | None = None) -> float:
    """The longest length scale whose images form needs at most ``MAX_IMAGES`` per side;
    with ``digits``, rounded down to that many significant digits (a value to print: rounded
    to nearest, 364.2684 showed as 364.3, which needs 513 images)."""
    lim = (MAX_IMAGES + 0.5) * period / 8.84
    if digits is None:
        return lim
    scale = 10.0 ** (digits - 1 - int(np.floor(np.log10(lim))))
    return float(np.floor(lim * scale) / scale)


class SquaredExponential:
    """Squared-exponential kernel, ARD length scales, optional periodic dimensions (eq. 8).

    Args:
        length_scales: (d,) positive length scale per input dimension (input units).
        signal_var: sigma_f^2, the prior variance k(x, x).
        periods: length-d sequence of None (ordinary dimension) or the period of a wrapped one.
        periodic: "images" (positive definite, default) or "wrapped" (paper-literal).
    """

    def __init__(self, length_scales, signal_var: float, periods: Sequence | None = None,
                 periodic: str = "images"):
        self.length_scales = np.asarray(length_scales, dtype=np.float64).reshape(-1).copy()
        if np.any(self.length_scales <= 0.0):
            raise ValueError(f"length_scales must be positive, got {self.length_scales}")
        self.signal_var = float(signal_var)
        if self.signal_var <= 0.0:
            raise ValueError(f"signal_var must be positive, got {signal_var}")
        d = self.length_scales.size
        periods = [None] * d if periods is None else list(periods)
        if len(periods) != d:
            raise ValueError(f"periods has {len(periods)} entries, length_scales has {d}")
        self.periods = [None if p is None else float(p) for p in periods]
        # NaN marks an ordinary dimension; kept as an array so state_dict can store it
        self.period_array = np.array([np.nan if p is None else p for p in self.periods])
        if periodic not in ("images", "wrapped"):
            raise ValueError(f"periodic must be 'images' or 'wrapped', got {periodic!r}")
        self.periodic = periodic
        # images: j = -J..J with every dropped term below 1e-17 (exp(-39) of the nearest)
        self._images = {}
        for m, p in enumerate(self.periods):
            if p is not None and periodic == "images":
                J = image_count(float(self.length_scales[m]), p)
                if not J <= MAX_IMAGES:
                    raise ValueError(f"length scale {self.length_scales[m]!r} on a dimension of "
                                     f"period {p!r} needs {J:.3g} images on each side, at most "
                                     f"{MAX_IMAGES} (a length scale of at most "
                                     f"{max_images_length_scale(p, 6):.6g})")
                J = int(J)
                shifts = p * np.arange(-J, J + 1)
                norm = float(np.exp(-0.5 * (shifts / self.length_scales[m]) ** 2).sum())
                self._images[m] = (shifts, norm)

    @property
    def dim(self) -> int:
        return self.length_scales.size

    def __repr__(self) -> str:
        return (f"SquaredExponential(length_scales={self.length_scales.tolist()}, "
                f"signal_var={self.signal_var}, periods={self.periods}, "
                f"periodic={self.periodic!r})")

    def is_images(self, m: int) -> bool:
        """True if dimension m uses the periodic-images form."""
        return m in self._images

    def factor(self, a: np.ndarray, b: np.ndarray, m: int) -> np.ndarray:
        """Unit-variance 1-D kernel factor of dimension m, broadcasting a against b."""
        l = self.length_scales[m]
        if m in self._images:
            shifts, norm = self._images[m]
            w = wrap(a - b, float(self.periods[m] or 0.0))  # images dims have a period
            out: np.ndarray | float = 0.0
            for sh in shifts:
                t = (w + sh) / l
                out = out + np.exp(-0.5 * t * t)
            return np.asarray(out / norm)
        t = self.diff(a, b, m) / l
        return np.exp(-0.5 * t * t)

    def log_factor_grad(self, a: np.ndarray, b: np.ndarray, m: int):
        """(factor, d log factor / d log l_m) of dimension m, for the NLML gradient."""
        l = self.length_scales[m]
        if m in self._images:
            shifts, norm = self._images[m]
            w = wrap(a - b, float(self.periods[m] or 0.0))  # images dims have a period
            t2s = [((w + sh) / l) ** 2 for sh in shifts]
            tmin = t2s[0]
            for t2 in t2s[1:]:
                tmin = np.minimum(tmin, t2)
            num = 0.0
            dnum = 0.0
            for t2 in t2s:  # shifted by the nearest image: no 0/0 at tiny length scales
                e = np.exp(-0.5 * (t2 - tmin))
                num = num + e
                dnum = dnum + t2 * e
            t02 = (shifts / l) ** 2
            e0 = np.exp(-0.5 * t02)
            dlog_norm = float((t02 * e0).sum() / e0.sum())
            return np.exp(-0.5 * tmin) * num / norm, dnum / num - dlog_norm
        t2 = (self.diff(a, b, m) / l) ** 2
        return np.exp(-0.5 * t2), t2

    def diff(self, a: np.ndarray, b: np.ndarray, m: int) -> np.ndarray:
        """Difference in dimension m, wrapped if periodic (broadcasting a against b)."""
        d = a - b
        p = self.periods[m]
        return d if p is None else wrap(d, p)

    def scaled_sqdist(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(n, m) sum over dimensions of d_m^2 / l_m^2."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        B = np.atleast_2d(np.asarray(B, dtype=np.float64))
        out = np.zeros((A.shape[0], B.shape[0]))
        for m in range(self.dim):
            t = self.diff(A[:, m, None], B[None, :, m], m) / self.length_scales[m]
            out += t * t
        return out

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return self.k(A, B)

    def k(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(n, m) covariance block k(A_i, B_j), built from grouped tables (see row_groups)."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        B = np.atleast_2d(np.asarray(B, dtype=np.float64))

        def table(dims, rows):
            D = np.zeros((rows.shape[0], B.shape[0]))
            image_dims = []
            for j, m in enumerate(dims):
                if m in self._images:
                    image_dims.append((j, m))
                    continue
                t = self.diff(rows[:, j, None], B[None, :, m], m) / self.length_scales[m]
                D += t * t
            D *= -0.5
            np.exp(D, out=D)
            for j, m in image_dims:
                D *= self.factor(rows[:, j, None], B[None, :, m], m)
            return D

        out = product_of_tables(A, table)
        out *= self.signal_var
        return out

    def diag(self, A: np.ndarray) -> np.ndarray:
        """(n,) k(A_i, A_i) = sigma_f^2 (stationary kernel)."""
        return np.full(np.atleast_2d(A).shape[0], self.signal_var)

    def with_params(self, length_scales=None, signal_var=None) -> SquaredExponential:
        """A copy with some parameters replaced."""
        return SquaredExponential(
            self.length_scales if length_scales is None else length_scales,
            self.signal_var if signal_var is None else signal_var,
            periodic=self.periodic,
            periods=self.periods,
        )

    def sub(self, dims, signal_var: float | None = None) -> SquaredExponential:
        """The kernel restricted to some dimensions (same periodic form)."""
        dims = list(dims)
        return SquaredExponential(self.length_scales[dims],
                                  self.signal_var if signal_var is None else signal_var,
                                  [self.periods[m] for m in dims], self.periodic)
