"""Statistics over trials: small pure functions on (trials, episodes) arrays.

### Description
The paper (section 8, Figures 4-6) plots, at each episode, the mean over the 10 trials of an
agent with a 95 % Student-t interval formed *across trials at that episode*:
mean +- t(0.975, n - 1) * s / sqrt(n), s with ddof = 1. The robustness view (rliable style) puts the
interquartile mean (the mean of the middle 50 % of trials, ``trim_mean(x, 0.25)``) beside it, with
a bootstrap interval from a fixed random state, so a report is reproducible to the last digit.

### Shapes
Every function takes ``x`` of shape ``(n_trials, n_episodes)`` (any trailing shape works: the
statistic runs along axis 0, the trials) and returns arrays of shape ``(n_episodes,)``. A row is
one trial (one seed), a column one episode, 1-based in the logs and 0-based here.

### Single trial
With one trial there is no spread to estimate: the interval bounds are NaN, never zero width.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95  # the paper's interval level (section 8.1)
IQM_CUT = 0.25  # trimmed from each end for the interquartile mean
BOOTSTRAP_RESAMPLES = 9999  # scipy's default; fixed seed below makes it deterministic
BOOTSTRAP_SEED = 0
BCA_FALLBACK = "percentile"  # where BCa is undefined for trials that differ (bootstrap_interval)


def mean_t_interval(
    x: np.ndarray, confidence: float = CONFIDENCE
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials and its Student-t interval, per episode.

    x: (n_trials, n_episodes). Returns (mean, lo, hi), each (n_episodes,). The half-width is
    t.ppf((1 + confidence) / 2, n - 1) * sem(x, ddof=1); lo and hi are NaN when n_trials < 2.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n == 0:
        raise ValueError(f"no trials: x has shape {x.shape}")
    mean = x.mean(axis=0)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return mean, nan, nan.copy()
    sem = stats.sem(x, axis=0, ddof=1)
    # t.ppf rather than t.interval: the same bounds, and identical trials (sem = 0) give a
    # zero-width interval instead of t.interval's NaN
    half = stats.t.ppf(0.5 + confidence / 2.0, n - 1) * sem
    return mean, mean - half, mean + half


def iqm(x: np.ndarray) -> np.ndarray:
    """Interquartile mean over trials: trim_mean(x, 0.25) along axis 0. x: (n_trials, ...)."""
    return stats.trim_mean(np.asarray(x, dtype=float), IQM_CUT, axis=0)


def _iqm_axis(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(x, IQM_CUT, axis=axis)


def bootstrap_interval(
    x: np.ndarray,
    statistic: str = "iqm",
    confidence: float = CONFIDENCE,
    n_resamples: int = BOOTSTRAP_RESAMPLES,
    method: str = "BCa",
    seed: int = BOOTSTRAP_SEED,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimate and bootstrap interval over trials, per episode.

    x: (n_trials, n_episodes); statistic "iqm" or "mean"; method as scipy.stats.bootstrap
    ("BCa", "percentile", "basic"). Trials are resampled with replacement from
    ``np.random.default_rng(seed)``, one draw of trial indices per resample shared by every
    episode column (scipy's batching), so each column's interval is the one a call on that
    column alone gives. Returns (point, lo, hi), each
    (n_episodes,). Columns whose trials are all equal get lo = hi = point (every resample
    gives the same value; BCa would divide by zero). Where BCa is undefined though the trials
    differ (the point estimate at the edge of the bootstrap distribution, e.g. the IQM of ten
    0/1 outcomes with one or two 1s: scipy returns NaN), that column gets the percentile interval
    of the same resamples instead (``BCA_FALLBACK``). lo, hi are NaN when n_trials < 2.
    """
    x = np.asarray(x, dtype=float)
    fn: Any
    if statistic == "iqm":
        fn = _iqm_axis
    elif statistic == "mean":
        fn = np.mean
    else:
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")
    point = fn(x, axis=0)
    n = x.shape[0]
    lo = np.full(point.shape, np.nan)
    hi = np.full(point.shape, np.nan)
    if n < 2:
        return point, lo, hi
    flat = x.reshape(n, -1)
    const = np.all(flat == flat[:1], axis=0)
    lo_f, hi_f = lo.reshape(-1), hi.reshape(-1)
    lo_f[const] = point.reshape(-1)[const]
    hi_f[const] = point.reshape(-1)[const]
    if (~const).any():
        with warnings.catch_warnings():
            # BCa at tiny n can warn about its acceleration estimate; the bounds are still used
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (flat[:, ~const],),
                fn,
                n_resamples=n_resamples,
                vectorized=True,
                axis=0,
                confidence_level=confidence,
                method=method,
                rng=np.random.default_rng(seed),
            )
        lo_f[~const] = res.confidence_interval.low
        hi_f[~const] = res.confidence_interval.high
        undefined = ~const & (np.isnan(lo_f) | np.isnan(hi_f)) & np.isfinite(flat).all(axis=0)
        if method == "BCa" and undefined.any():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                alt = stats.bootstrap(
                    (flat[:, undefined],), fn, n_resamples=n_resamples, vectorized=True, axis=0,
                    confidence_level=confidence, method=BCA_FALLBACK,
                    rng=np.random.default_rng(seed))
            lo_f[undefined] = alt.confidence_interval.low
            hi_f[undefined] = alt.confidence_interval.high
    return point, lo_f.reshape(point.shape), hi_f.reshape(point.shape)


def cumulative(x: np.ndarray) -> np.ndarray:
    """Running total along episodes: x (n_trials, n_episodes) -> (n_trials, n_episodes)."""
    return np.cumsum(np.asarray(x, dtype=float), axis=1)


def interval_episodes(n_episodes: int, index: int, every: int = 5) -> np.ndarray:
    """1-based episodes at which agent number ``index`` (0-based) shows its interval.

    The paper's Figures 4-6: every ``every`` episodes, each agent offset by one episode from the
    previous so the bars do not overlap, and every agent at the last episode. Agent 0 gets
    every, 2 every, ...; agent j gets every + j, 2 every + j, ... (j taken modulo every).
    """
    j = index % every
    eps = np.arange(every + j, n_episodes + 1, every)
    if n_episodes >= 1 and (eps.size == 0 or eps[-1] != n_episodes):
        eps = np.append(eps, n_episodes)
    return eps.astype(int)


def count_labels(labels: np.ndarray, categories: tuple[str, ...]) -> dict[str, int]:
    """How many entries of ``labels`` (any shape, strings) equal each category."""
    labels = np.asarray(labels).astype(str)
    return {c: int(np.count_nonzero(labels == c)) for c in categories}
