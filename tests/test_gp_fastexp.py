"""fastexp: exp within one ulp, the same bits whatever the vector width, refusals in place."""

from __future__ import annotations

import numpy as np
import pytest

from soarbench.gp.fastexp import exp_inplace


def _ulps_from_x87(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """|y - exp(x)| in ulps of the float64 result, exp taken in x87 80-bit precision."""
    exact = np.exp(x.astype(np.longdouble))
    return np.asarray(np.abs(y.astype(np.longdouble) - exact)
                      / np.spacing(np.exp(x)).astype(np.longdouble), dtype=np.float64)


@pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="needs x87 80-bit long double")
def test_exp_is_within_one_ulp_of_the_80_bit_exp_over_its_domain():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-708.0, 709.0, 400_000), rng.uniform(-1.0, 1.0, 200_000),
                        -np.logspace(-18, np.log10(707.9), 100_000),
                        np.logspace(-18, np.log10(708.9), 100_000),
                        np.arange(-1020, 1023) * np.log(2.0)])  # near the reduction's ties
    y = x.copy()
    assert exp_inplace(y)
    err = _ulps_from_x87(x, y)
    assert err.max() < 1.0, f"{err.max():.3f} ulp at x = {x[np.argmax(err)]!r}"
    assert np.mean(y == np.exp(x)) > 0.8  # mostly numpy's bits too (its error is 0.5 ulp)


def test_exp_of_zero_is_one_and_of_sums_the_product_to_rounding():
    y = np.array([0.0, -0.0])
    assert exp_inplace(y)
    assert y.tolist() == [1.0, 1.0]
    a = np.array([-3.25, -1.5, -4.75])
    ea = a.copy()
    assert exp_inplace(ea)
    s = np.array([a.sum()])
    assert exp_inplace(s)
    assert s[0] == pytest.approx(np.prod(ea), rel=4e-16)


def test_every_element_gets_the_bits_it_gets_alone():
    """The compiled loop is vectorised in blocks of 512 with a scalar tail: an element's value
    must not depend on its place (vector lane, block, tail) in the array."""
    rng = np.random.default_rng(1)
    x = rng.uniform(-700.0, 5.0, 1537)  # three blocks and one element
    y = x.copy()
    assert exp_inplace(y)
    alone = np.empty_like(x)
    for i, xi in enumerate(x):
        one = np.array([xi])
        assert exp_inplace(one)
        alone[i] = one[0]
    assert np.array_equal(y, alone)
    z = np.ascontiguousarray(x[::-1])  # the same values in other lanes
    assert exp_inplace(z)
    assert np.array_equal(z[::-1], y)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -708.5, 709.5])
def test_an_element_outside_the_domain_leaves_the_array_unchanged(bad):
    x = np.array([[0.0, -1.0], [bad, 2.0]])
    y = x.copy()
    assert not exp_inplace(y)
    assert np.array_equal(y, x, equal_nan=True)


def test_a_strided_or_integer_array_is_refused():
    with pytest.raises(ValueError, match="C-contiguous float64"):
        exp_inplace(np.zeros((4, 4))[:, ::2])
    with pytest.raises(ValueError, match="C-contiguous float64"):
        exp_inplace(np.zeros(4, dtype=np.int64))
    assert exp_inplace(np.zeros(0))
