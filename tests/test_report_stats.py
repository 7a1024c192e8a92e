"""soarbench.report.stats on tiny arrays whose answers are worked by hand."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from soarbench.report import stats


def test_t_interval_by_hand():
    # t(0.975, 2) = 4.303 (tables). Column 0: trials 1, 3, 5 -> mean 3, s = 2, sem = 2 / sqrt 3;
    # column 1: identical trials -> zero width; column 2: 2, 3, 4 -> s = 1, sem = 1 / sqrt 3
    x = np.array([[1.0, 7.0, 2.0], [3.0, 7.0, 3.0], [5.0, 7.0, 4.0]])
    mean, lo, hi = stats.mean_t_interval(x)
    np.testing.assert_allclose(mean, [3.0, 7.0, 3.0])
    half = np.array([4.303 * 2 / np.sqrt(3), 0.0, 4.303 / np.sqrt(3)])
    np.testing.assert_allclose(hi - mean, half, rtol=1e-4)
    np.testing.assert_allclose(mean - lo, half, rtol=1e-4)


def test_t_interval_ten_trials_uses_2262():
    # the paper's n = 10: t(0.975, 9) = 2.262 (tables); trials 0..9 -> s^2 = 82.5 / 9
    x = np.arange(10.0)[:, None]
    mean, lo, hi = stats.mean_t_interval(x)
    assert mean[0] == 4.5
    assert hi[0] - mean[0] == pytest.approx(2.262 * np.sqrt(82.5 / 9) / np.sqrt(10), rel=2e-4)


def test_single_trial_has_no_interval():
    mean, lo, hi = stats.mean_t_interval(np.array([[2.0, 5.0]]))
    np.testing.assert_array_equal(mean, [2.0, 5.0])
    assert np.isnan(lo).all() and np.isnan(hi).all()
    point, blo, bhi = stats.bootstrap_interval(np.array([[2.0, 5.0]]))
    np.testing.assert_array_equal(point, [2.0, 5.0])
    assert np.isnan(blo).all() and np.isnan(bhi).all()


def test_iqm_by_hand():
    # 8 trials: a quarter (2) cut from each end of the sorted values 1 2 | 3 4 5 6 | 7 100
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0, 5.0, 6.0, 7.0])
    assert stats.iqm(x) == 4.5
    # per column, along trials; 4 trials: one cut from each end, mean of the middle two
    x2 = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [10.0, 50.0]])
    np.testing.assert_allclose(stats.iqm(x2), [1.5, 1.0])


def test_bootstrap_percentile_matches_exact_enumeration():
    # 4 trials 0, 1, 2, 10: all 4^4 = 256 resamples enumerated. IQM = mean of the middle two.
    # IQM = 0 needs >= 3 zeros: 1 + 4 * 3 = 13 of 256 = 5.1 % > 2.5 %, so the 2.5 % point is 0;
    # likewise 10 at the top. Monte Carlo with the fixed seed must land on the same atoms.
    v = np.array([0.0, 1.0, 2.0, 10.0])
    exact = np.sort([stats.iqm(np.array(r)) for r in itertools.product(v, repeat=4)])
    assert np.mean(exact == 0.0) == 13 / 256
    assert np.percentile(exact, 2.5) == 0.0 and np.percentile(exact, 97.5) == 10.0
    point, lo, hi = stats.bootstrap_interval(v[:, None], "iqm", n_resamples=4000,
                                             method="percentile")
    assert (point[0], lo[0], hi[0]) == (1.5, 0.0, 10.0)


def test_bootstrap_mean_close_to_t_for_many_trials():
    # with 40 normal trials the BCa interval of the mean is close to the t-interval
    x = np.random.default_rng(3).normal(10.0, 2.0, (40, 2))
    m, tlo, thi = stats.mean_t_interval(x)
    p, blo, bhi = stats.bootstrap_interval(x, "mean", n_resamples=3000)
    np.testing.assert_allclose(p, m)
    np.testing.assert_allclose(bhi - blo, thi - tlo, rtol=0.15)


def test_bootstrap_is_deterministic_and_constant_columns_degenerate():
    x = np.array([[1.0, 4.0], [2.0, 4.0], [9.0, 4.0], [3.0, 4.0], [5.0, 4.0]])
    a = stats.bootstrap_interval(x, n_resamples=500)
    b = stats.bootstrap_interval(x, n_resamples=500)
    for u, w in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, w)
    assert a[1][1] == a[2][1] == 4.0
    assert a[1][0] < a[0][0] < a[2][0]


def test_cumulative_by_hand():
    np.testing.assert_array_equal(stats.cumulative([[1, 2, 3], [0, 5, 1]]), [[1, 3, 6], [0, 5, 6]])


def test_interval_episodes_offsets():
    np.testing.assert_array_equal(stats.interval_episodes(12, 0), [5, 10, 12])
    np.testing.assert_array_equal(stats.interval_episodes(12, 1), [6, 11, 12])
    np.testing.assert_array_equal(stats.interval_episodes(12, 4), [9, 12])
    np.testing.assert_array_equal(stats.interval_episodes(12, 5), [5, 10, 12])
    np.testing.assert_array_equal(stats.interval_episodes(50, 0), np.arange(5, 51, 5))
    np.testing.assert_array_equal(stats.interval_episodes(3, 0), [3])


def test_count_labels():
    labels = np.array([["success", "crash", ""], ["lateral", "success", "timeout"]])
    assert stats.count_labels(labels, ("success", "crash", "lateral", "timeout")) == {
        "success": 2, "crash": 1, "lateral": 1, "timeout": 1}


def test_bootstrap_where_bca_is_undefined_falls_back_to_the_percentile_interval():
    # ten trials, one climbs out: IQM 0 (two cut from each end of the sorted 0/1s). A resample
    # with k ones has IQM max(k - 2, 0) / 6, k ~ Binomial(10, 0.1): P(k >= 3) = 7.0 % and
    # P(k >= 4) = 1.3 %, so the 97.5 % point is 1/6 and the 2.5 % point 0 (exact). BCa is
    # undefined here (the estimate at the distribution's edge: scipy gives NaN), which the
    # tables showed as no interval at all, like a single trial
    x = np.r_[1.0, np.zeros(9)][:, None]
    point, lo, hi = stats.bootstrap_interval(x, "iqm")
    assert (point[0], lo[0], hi[0]) == (0.0, 0.0, pytest.approx(1 / 6))
    # columns where BCa is defined keep it, unchanged by the fallback of another column
    y = np.column_stack([np.arange(10.0) ** 2, x[:, 0]])
    p2, lo2, hi2 = stats.bootstrap_interval(y, "iqm")
    p1, lo1, hi1 = stats.bootstrap_interval(y[:, :1], "iqm")
    assert (lo2[0], hi2[0]) == (lo1[0], hi1[0]) and (lo2[1], hi2[1]) == (0.0, pytest.approx(1 / 6))
