"""The kernel and box-integral tables K(U, V), W(U, V) of few rows U against many V, in one pass.

### Description
A decision needs ``K_S = k(U, V)`` and ``W_S = W(U, V)`` (eq. 11) between the 91 distinct tree
states U and the N training states V (factored.py). Both are products over dimensions of
factors of the same differences, so they are built together: per ordinary dimension

    k_m = exp(-t^2 / 2),  w_m = exp(-t^2 / 4) F_m(c),   t = (u - v) / l,  c = (u + v) / 2,
    F_m(c) = (sqrt(pi) l / 2) [erf((hi - c) / l) - erf((lo - c) / l)]

and on a periodic dimension with the images kernel (kernel.py) the image terms
``e_j = exp(-((w + j P) / l)^2 / 2)`` of ``k`` give those of ``W``, ``exp(-((w + j P) / 2l)^2) =
sqrt(e_j)`` (infogain.py). So the exponentials of W are square roots of those of K, and the
only other work is F_m, a smooth function of the one variable c.

### One pass
For the look-ahead's state kernel (ordinary dimensions and at most one periodic dimension of the
images form) a compiled loop takes one row U_s at a time: it writes the exponents
``a_j = -(sum_m t_m^2 + t_j^2) / 2`` of each image j and the product of the F_m, turns the
exponents into ``E_j`` with a vectorised exp (fastexp.py: the same bits on every CPU) and forms
``k = sigma_f^2 sum_j E_j / Z`` and ``W = sigma_f^4 (sqrt(pi) l / Z^2) prod F_m sum_j sqrt(E_j)``,
the row's work arrays staying in the cache. Other kernels take the same formulas dimension by
dimension in numpy.

### The box factor F_m
Evaluating F_m by two erf calls per pair costs more than everything else of a decision. F_m is
entire, so it is evaluated from a table over the range of c: at nodes c_q = q h, ``h = l / 50``,
the Taylor coefficients ``F^(k)(c_q) / k!``, k = 0..7, exact (erf and the Hermite form of its
derivatives, ``erf^(k)(x) = (2 / sqrt(pi)) (-1)^(k-1) H_(k-1)(x) exp(-x^2)``), and at a pair the
degree-7 polynomial about the nearest node (|c - c_q| <= l / 100). The truncation error is
below ``(1/100)^8 / 8! max|F^(8)| l^8``, about 1e-18 of F, under float64 rounding (tested
against the erf form at 1e-14 relative, as close as two erf implementations agree).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numba import njit
from scipy.special import erf

from .fastexp import exp_blocks
from .kernel import SquaredExponential, wrap

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
_TAYLOR_TERMS = 8  # degree 7: _fused's Horner is unrolled for exactly this many terms
_NODES_PER_L = 50  # node spacing h = l / 50
_BLOCK = 64  # a table's range is widened to whole blocks of this many nodes
_SQRT_EXP_MAX = 1400.0  # beyond this t^2 exp(-t^2 / 2) may underflow: take exp(-t^2 / 4)
_TWO52 = 4503599627370496.0  # 2^52: q + 2^52 holds a whole q in [0, 2^52) in its low bits
_TWO52_BITS = 0x4330000000000000  # the bits of 2^52
# a table holds (box width) / h nodes of 8 coefficients (64 B each): at most 2^22 (256 MB) per
# dimension, a box about 83,881 length scales wide (build.check refuses wider ones up front)
MAX_TABLE_NODES = 2**22
if _TAYLOR_TERMS != 8:  # _exponents' Horner is written out term by term for these 8
    raise ImportError("_exponents' Horner is unrolled for 8 Taylor terms; unroll it anew")


def _node_range(l: float, lo: float, hi: float, c_min: float, c_max: float) -> tuple:
    """The cache key of a table: (l, lo, hi, first node, last node), the range widened to
    the box and to whole blocks of nodes."""
    h = l / _NODES_PER_L
    q_lo = int(np.floor(min(c_min, lo) / h / _BLOCK)) * _BLOCK - _BLOCK
    q_hi = int(np.ceil(max(c_max, hi) / h / _BLOCK)) * _BLOCK + _BLOCK
    return float(l), float(lo), float(hi), q_lo, q_hi


def max_box_length_scales() -> float:
    """The widest box, in length scales, whose table ``box_factor_nodes`` keeps within
    ``MAX_TABLE_NODES`` (about 83,881)."""
    return (MAX_TABLE_NODES - 4 * _BLOCK - 1) / _NODES_PER_L


def box_factor_nodes(l: float, lo: float, hi: float) -> float:
    """At least the number of nodes of the table over the box [lo, hi] at length scale l, as a
    float (infinite where the box or 1 / l overflows): what ``box_factor_table`` allocates over
    the box alone, within two blocks."""
    with np.errstate(over="ignore"):
        width = (np.float64(hi) - np.float64(lo)) / (np.float64(l) / _NODES_PER_L)
    # _node_range rounds each end out to a whole block (less than one block) and adds one
    return float(width) + 4 * _BLOCK + 1


def box_factor_table(l: float, lo: float, hi: float, c_min: float, c_max: float):
    """(c0, h, coef (Q, 8)): Taylor coefficients of F (module docstring) at c0 + q h.

    The nodes sit at integer multiples of h, so a pair's value does not depend on the range
    asked for; the range is widened to the box and to whole blocks of nodes, and the tables
    are cached (a decision asks for the same few).
    """
    return _box_factor_table(*_node_range(l, lo, hi, c_min, c_max))


@functools.lru_cache(maxsize=64)
def _stacked_tables(keys: tuple):
    """The tables of several dimensions (``_node_range`` keys) for ``_exponents``: their c0
    and h (an unused entry appended, so the arrays are never empty), the coefficients stacked
    (nodes, terms) (one element's terms share a cache line) and each table's first row."""
    tabs = [_box_factor_table(*key) for key in keys]
    c0s = np.array([t[0] for t in tabs] + [0.0])
    hs = np.array([t[1] for t in tabs] + [1.0])
    if tabs:
        coef = np.ascontiguousarray(np.vstack([t[2] for t in tabs]))
        off = np.concatenate([[0], np.cumsum([t[2].shape[0] for t in tabs])]).astype(np.int64)
    else:
        coef, off = np.zeros((1, _TAYLOR_TERMS)), np.zeros(1, dtype=np.int64)
    for a in (c0s, hs, coef, off):
        a.setflags(write=False)
    return c0s, hs, coef, off


@functools.lru_cache(maxsize=64)
def _box_factor_table(l: float, lo: float, hi: float, q_lo: int, q_hi: int):
    h = l / _NODES_PER_L
    c0 = q_lo * h
    c = h * np.arange(q_lo, q_hi + 1)
    amp = 0.5 * np.sqrt(np.pi) * l
    coef = np.empty((c.size, _TAYLOR_TERMS))
    coef[:, 0] = amp * (erf((hi - c) / l) - erf((lo - c) / l))
    # derivatives k >= 1: amp (-1/l)^k [erf^(k)(x_hi) - erf^(k)(x_lo)], x_b = (b - c) / l
    diffs = []
    for b in (hi, lo):
        x = (b - c) / l
        g = (2.0 / np.sqrt(np.pi)) * np.exp(-x * x)
        h_prev, h_cur = np.zeros_like(x), np.ones_like(x)  # H_{-1} (unused), H_0
        ders = []
        for k in range(1, _TAYLOR_TERMS):
            ders.append((-1.0) ** (k - 1) * h_cur * g)  # erf^(k)(x) uses H_{k-1}
            h_prev, h_cur = h_cur, 2.0 * x * h_cur - 2.0 * (k - 1) * h_prev
        diffs.append(ders)
    fact = 1.0
    for k in range(1, _TAYLOR_TERMS):
        fact *= k
        coef[:, k] = amp * (-1.0 / l) ** k * (diffs[0][k - 1] - diffs[1][k - 1]) / fact
    coef.setflags(write=False)
    return c0, h, coef


@njit(**_JIT)
def _mul_box_factor(out, u, v, c0, h, coef):
    """out[s, i] *= F(0.5 (u[s] + v[i])) from the Taylor table."""
    q_max = coef.shape[0] - 1
    deg = coef.shape[1] - 1
    inv_h = 1.0 / h
    for s in range(u.size):
        us = u[s]
        for i in range(v.size):
            c = 0.5 * (us + v[i])
            q = int(math.floor((c - c0) * inv_h + 0.5))
            q = min(max(q, 0), q_max)
            d = c - (c0 + q * h)
            acc = coef[q, deg]
            for k in range(deg - 1, -1, -1):
                acc = acc * d + coef[q, k]
            out[s, i] *= acc


def mul_box_factor(out: np.ndarray, u: np.ndarray, v: np.ndarray, l: float, lo: float,
                   hi: float) -> None:
    """out (len(u), len(v)) *= F_m(0.5 (u_s + v_i)) of one ordinary dimension, in place."""
    c_min = 0.5 * (float(u.min()) + float(v.min()))
    c_max = 0.5 * (float(u.max()) + float(v.max()))
    c0, h, coef = box_factor_table(l, lo, hi, c_min, c_max)
    _mul_box_factor(out, np.ascontiguousarray(u, dtype=np.float64),
                    np.ascontiguousarray(v, dtype=np.float64), c0, h, coef)


@njit(**_JIT)
def _fused_rows(U, VT, ls, ordinary, periodic, period, shifts, tab_c0, tab_h, tab_coef,
                tab_off, k_weight, w_weight, out) -> bool:
    """out[:, 0] = K, out[:, 1] = W row by row (VT is the (d, n) transpose of the training
    inputs); False, out unfinished, as soon as a row's exponent falls below -_SQRT_EXP_MAX / 2.

    Per row s, into work arrays that stay in the cache: the exponents ``E_j = -(sum over
    ordinary m of t_m^2 + t_j^2) / 2`` of each image j and the product of the F_m (written into
    W's row), then ``E_j = exp(E_j)`` (fastexp), then ``K = sum_j k_weight[j] E_j`` and
    ``W = prod F_m sum_j w_weight[j] sqrt(E_j)``, the images summed in the order j = 0, 1, ...
    Every loop but Horner's runs over the n training points with no float reduction, so the
    compiler vectorises it; Horner's reads each pair's row of the table (a gather) with its
    degree unrolled."""
    u, n = U.shape[0], VT.shape[1]
    nj = shifts.size
    coef = tab_coef.reshape(-1)  # (nodes, _TAYLOR_TERMS) row-major: a node's terms together
    t2 = np.empty(n)
    w = np.zeros(n)
    qi = np.empty(n, dtype=np.int64)
    q_float = np.empty(n)
    q_bits = q_float.view(np.int64)
    x = np.empty(n)
    E = np.empty((nj, n))
    E_flat = E.reshape(-1)
    lim = -0.5 * _SQRT_EXP_MAX  # below: sqrt(exp(a)) would lose digits to underflow
    for s in range(u):
        t2[:] = 0.0
        k_row, w_row = out[s, 0], out[s, 1]
        w_row[:] = 1.0
        for q_tab in range(ordinary.size):
            m = ordinary[q_tab]
            um, lm = U[s, m], ls[m]
            v = VT[m]
            for i in range(n):
                t = (um - v[i]) / lm
                t2[i] += t * t
            h, c0 = tab_h[q_tab], tab_c0[q_tab]
            inv_h = 1.0 / h
            base = tab_off[q_tab]
            q_max = float(tab_off[q_tab + 1] - base - 1)
            # node (its first coefficient's flat index) and offset first, then Horner; the
            # node number, a whole float in [0, 2^52), is read from the bits of qf + 2^52: no
            # float-to-integer conversion per element, which AVX2 has no vector form of (the
            # tables took 3-9 % less time so on an AMD EPYC, measured)
            for i in range(n):
                c = 0.5 * (um + v[i])
                qf = min(max(math.floor((c - c0) * inv_h + 0.5), 0.0), q_max)
                q_float[i] = qf + _TWO52
                x[i] = c - (c0 + qf * h)
            for i in range(n):
                qi[i] = (base + (q_bits[i] - _TWO52_BITS)) * _TAYLOR_TERMS
            for i in range(n):  # degree 7 (_TAYLOR_TERMS = 8), highest term first
                b = qi[i]
                xi = x[i]
                acc = coef[b + 7]
                acc = acc * xi + coef[b + 6]
                acc = acc * xi + coef[b + 5]
                acc = acc * xi + coef[b + 4]
                acc = acc * xi + coef[b + 3]
                acc = acc * xi + coef[b + 2]
                acc = acc * xi + coef[b + 1]
                acc = acc * xi + coef[b]
                w_row[i] *= acc
        if periodic >= 0:
            up, v = U[s, periodic], VT[periodic]
            for i in range(n):
                diff = up - v[i]
                w[i] = diff - period * math.floor(diff / period + 0.5)
        lp = ls[max(periodic, 0)]
        low = 0
        for j in range(nj):
            sh = shifts[j]
            e_row = E[j]
            for i in range(n):
                tj = (w[i] + sh) / lp
                e = -0.5 * (t2[i] + tj * tj)
                e_row[i] = e
                low |= e < lim
        if low:
            return False
        exp_blocks(E_flat)  # every exponent is <= 0 and >= lim, or NaN: fastexp's domain
        k_row[:] = 0.0
        for i in range(n):
            x[i] = 0.0  # the sum of the images' square roots
        for j in range(nj):
            kw, ww = k_weight[j], w_weight[j]
            e_row = E[j]
            for i in range(n):
                e = e_row[i]
                k_row[i] += kw * e
                x[i] += ww * math.sqrt(e)
        for i in range(n):
            w_row[i] = w_row[i] * x[i]
    return True


def _fused(kernel: SquaredExponential, U, V, box_lo, box_hi, out) -> bool:
    """The one-pass form (module docstring) if the kernel allows it; False otherwise."""
    periodic = [m for m, p in enumerate(kernel.periods) if p is not None]
    if len(periodic) > 1 or (periodic and not kernel.is_images(periodic[0])):
        return False
    kinds = np.zeros(kernel.dim, dtype=np.int64)
    sf2 = kernel.signal_var
    if periodic:
        m = periodic[0]
        kinds[m] = 1
        p, l = float(kernel.periods[m] or 0.0), float(kernel.length_scales[m])
        shifts_k, norm = kernel._images[m]
        J_k = (shifts_k.size - 1) // 2
        J_w = max(1, int(np.ceil(12.5 * l / p - 0.5)))  # as infogain.dim_factor
        J = max(J_k, J_w)
        js = np.arange(-J, J + 1)
        shifts = p * js.astype(np.float64)
        k_weight = np.where(np.abs(js) <= J_k, sf2 / norm, 0.0)
        w_weight = np.where(np.abs(js) <= J_w, sf2 * sf2 * np.sqrt(np.pi) * l / (norm * norm),
                            0.0)
    else:
        shifts = np.zeros(1)
        k_weight = np.array([sf2])
        w_weight = np.array([sf2 * sf2])
    keys = []
    for m in np.flatnonzero(kinds == 0).tolist():
        c_min = 0.5 * (float(U[:, m].min()) + float(V[:, m].min()))
        c_max = 0.5 * (float(U[:, m].max()) + float(V[:, m].max()))
        keys.append(_node_range(kernel.length_scales[m], float(box_lo[m]), float(box_hi[m]),
                                c_min, c_max))
    c0s, hs, tab_coef, tab_off = _stacked_tables(tuple(keys))
    pm = periodic[0] if periodic else -1
    return _fused_rows(U, np.ascontiguousarray(V.T), kernel.length_scales,
                       np.flatnonzero(kinds == 0).astype(np.int64), pm,
                       kernel.periods[pm] if periodic else 1.0, shifts, c0s, hs, tab_coef, tab_off,
                       k_weight, w_weight, out)


def k_and_w(kernel: SquaredExponential, U: np.ndarray, V: np.ndarray, box_lo, box_hi,
            out: np.ndarray) -> np.ndarray:
    """out[:, 0] = k(U, V), out[:, 1] = W(U, V) (eqs. 8, 11); out is (u, 2, n) C-contiguous,
    returned."""
    U = np.ascontiguousarray(np.atleast_2d(U), dtype=np.float64)
    V = np.ascontiguousarray(np.atleast_2d(V), dtype=np.float64)
    if _fused(kernel, U, V, box_lo, box_hi, out):
        return out
    K, W = out[:, 0], out[:, 1]
    t2 = np.zeros((U.shape[0], V.shape[0]))  # sum of t^2 over the ordinary dimensions
    d = np.empty_like(t2)
    K[...] = 1.0  # products of the periodic factors
    W[...] = 1.0
    for m in range(kernel.dim):
        l = kernel.length_scales[m]
        np.subtract(U[:, m, None], V[None, :, m], out=d)
        p = kernel.periods[m]
        if p is None:
            d /= l
            d *= d
            t2 += d
            mul_box_factor(W, U[:, m], V[:, m], l, float(box_lo[m]), float(box_hi[m]))
        elif kernel.is_images(m):
            shifts, norm = kernel._images[m]
            # images of W need |j| <= J_W (infogain.dim_factor), of k |j| <= J_K
            J_w = max(1, int(np.ceil(12.5 * l / p - 0.5)))
            J_k = (shifts.size - 1) // 2
            w = wrap(d, p)
            k_sum = np.zeros_like(t2)
            w_sum = np.zeros_like(t2)
            for j in range(-max(J_k, J_w), max(J_k, J_w) + 1):
                t = (w + j * p) / l
                t *= t
                if float(t.max()) > _SQRT_EXP_MAX:
                    e_w = np.exp(-0.25 * t)
                    np.exp(-0.5 * t, out=t)
                else:
                    np.exp(-0.5 * t, out=t)
                    e_w = np.sqrt(t)
                if abs(j) <= J_k:
                    k_sum += t
                if abs(j) <= J_w:
                    w_sum += e_w
            K *= k_sum / norm
            W *= (np.sqrt(np.pi) * l / (norm * norm)) * w_sum
        else:  # the paper-literal wrapped form
            K *= kernel.factor(U[:, m, None], V[None, :, m], m)
            from .infogain import dim_factor

            W *= dim_factor(kernel, m, U[:, m, None], V[None, :, m], box_lo[m], box_hi[m])
    if float(t2.max(initial=0.0)) > _SQRT_EXP_MAX:
        e_w = np.exp(-0.25 * t2)
        np.exp(-0.5 * t2, out=t2)
    else:
        np.exp(-0.5 * t2, out=t2)
        e_w = np.sqrt(t2)
    K *= t2
    K *= kernel.signal_var
    W *= e_w
    W *= kernel.signal_var ** 2
    return out
