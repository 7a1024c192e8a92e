"""fastexp: exp within one ulp, the same bits whatever the vector width, refusals in place."""

from __future__ import annotations

import os
from pathlib import Path

import numba
import numpy as np
import pytest

import soarbench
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


def test_the_look_ahead_tables_take_this_exp_bit_for_bit():
    """k_and_w's compiled rows call fastexp's loop (a cached numba function that inlines another
    module's: soarbench/__init__.py keys numba's cache by the compiled sources, so an edit of
    fastexp.py recompiles the tables too). On one ordinary dimension k = sigma_f^2 exp(-t^2 / 2)
    with every other step exact, so the table's k is sigma_f^2 times this exp, bit for bit,
    and not numpy's exp everywhere."""
    from soarbench.gp.kernel import SquaredExponential
    from soarbench.gp.tables import k_and_w

    rng = np.random.default_rng(2)
    u, v = rng.uniform(0.0, 200.0, (7, 1)), rng.uniform(0.0, 200.0, (300, 1))
    kernel = SquaredExponential([31.0], 2.5)
    out = k_and_w(kernel, u, v, np.array([0.0]), np.array([200.0]), np.empty((7, 2, 300)))
    t = (u - v.T) / 31.0
    e = np.ascontiguousarray(-0.5 * (t * t))
    numpy_k = 2.5 * np.exp(e)
    assert exp_inplace(e)
    assert np.array_equal(out[:, 0], 2.5 * e)
    assert not np.array_equal(out[:, 0], numpy_k)  # the two exps do differ on these inputs


def test_numba_cache_folder_follows_the_compiled_sources_only(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "plain.py").write_text("x = 1\n")
    (pkg / "sub" / "fast.py").write_text("from numba import njit\ny = 2\n")
    first = soarbench.numba_cache_dir(pkg)
    assert first.parent == pkg / "__pycache__" and first.name.startswith("numba-")
    (pkg / "plain.py").write_text("x = 3\n")  # no numba in it: the compiled code is the same
    assert soarbench.numba_cache_dir(pkg) == first
    (pkg / "sub" / "fast.py").write_text("from numba import njit\ny = 4\n")
    assert soarbench.numba_cache_dir(pkg) != first
    ours = soarbench.numba_cache_dir(Path(soarbench.__file__).resolve().parent)
    if os.environ["NUMBA_CACHE_DIR"] == str(ours):  # else the environment chose its own
        assert numba.config.CACHE_DIR == str(ours)


def test_numba_cache_folder_falls_back_when_the_package_cannot_be_written(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "fast.py").write_text("from numba import njit\n")
    writable = soarbench.numba_cache_dir(pkg, fallback_root=tmp_path / "user")
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # a read-only install
    fallback = soarbench.numba_cache_dir(pkg, fallback_root=tmp_path / "user")
    assert writable.parent == pkg / "__pycache__"
    assert fallback == tmp_path / "user" / writable.name  # the same version's name


@pytest.mark.parametrize("ours", [True, False])
def test_an_inherited_cache_folder_is_recomputed_a_chosen_one_kept(tmp_path, ours):
    """A child of a process that imported soarbench inherits NUMBA_CACHE_DIR; after a source
    edit between the two it must not reuse the parent's folder. The user's own choice stays."""
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "chosen"))
    env.pop("SOARBENCH_NUMBA_CACHE_DIR", None)
    if ours:
        env["SOARBENCH_NUMBA_CACHE_DIR"] = env["NUMBA_CACHE_DIR"]
    out = subprocess.run([sys.executable, "-c", "import os, soarbench; "
                          "print(os.environ['NUMBA_CACHE_DIR'])"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    ours_now = soarbench.numba_cache_dir(Path(soarbench.__file__).resolve().parent)
    assert out == (str(ours_now) if ours else str(tmp_path / "chosen"))
