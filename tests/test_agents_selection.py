"""Action selection (eqs. 13-20) and look-ahead depth: pure functions, checked by hand."""

import numpy as np
import pytest

from soarbench.agents.rollout import n_candidates, rollout_depth
from soarbench.agents.selection import (
    argmax_random_ties,
    energy_weight,
    epsilon_greedy,
    normalise,
    objective,
    time_weight,
    unique_argmax,
)


def test_normalise_ranges_and_zero():
    rng = np.random.default_rng(0)
    q = rng.normal(0.0, 500.0, size=(200, 9))
    qh = normalise(q)
    assert np.all(qh >= -1.0) and np.all(qh <= 1.0)
    # each row reaches magnitude 1 exactly at its largest |q|
    assert np.allclose(np.abs(qh).max(axis=1), 1.0)
    info = rng.uniform(1e-6, 3e4, size=(200, 9))
    ih = normalise(info)
    assert np.all(ih > 0.0) and np.all(ih <= 1.0)
    assert np.allclose(ih.max(axis=1), 1.0)
    with np.errstate(all="raise"):  # an all-zero row must not divide by zero
        z = normalise(np.zeros(9))
        j = objective(np.zeros(9), np.zeros(9), 0.7)
    assert np.array_equal(z, np.zeros(9)) and np.array_equal(j, np.zeros(9))
    # hand example: Q = [-4, 2, 1] -> [-1, 0.5, 0.25]
    assert np.allclose(normalise(np.array([-4.0, 2.0, 1.0])), [-1.0, 0.5, 0.25])


def test_energy_weight_values():
    e_max = 9.81 * 300 + 36.6**2 / 2
    assert energy_weight(0.0, 300.0, 0.5 * 15.0**2, e_max) == 0.0
    assert energy_weight(-3.0, 300.0, 100.0, e_max) == 0.0  # below ground: no negative weight
    top = energy_weight(300.0, 300.0, e_max, e_max)
    assert top == pytest.approx((2 / np.pi) * np.arctan(100.0), rel=1e-15)
    # mid-box at 15 m/s: h% = 50, E/E_max = (9.81*150 + 112.5) / e_max
    e = 9.81 * 150 + 112.5
    assert energy_weight(150.0, 300.0, e, e_max) == pytest.approx(
        0.63661977 * 1.550799 * e / e_max, rel=1e-6
    )
    # 1 m up, h% = 1/3: the atan term is what drives w_e to zero near the ground
    assert energy_weight(1.0, 300.0, e_max, e_max) == pytest.approx(
        (2 / np.pi) * np.arctan(1 / 3), rel=1e-12
    )


def test_time_weight_values():
    assert time_weight(0, 100.0) == 1.0
    assert time_weight(100, 100.0) == 0.5  # tau is the half-life
    assert time_weight(300, 100.0) == 0.25
    assert time_weight(50, 100.0) == pytest.approx(2 / 3)


def test_ties_are_uniform_and_only_among_maxima():
    rng = np.random.default_rng(1)
    values = np.array([0.2, 1.0, 1.0, -3.0, 1.0, 0.0, 1.0 - 1e-14, 0.5, 0.99])
    tied = [1, 2, 4, 6]  # 1 - 1e-14 is a rounding-level tie
    picks = np.array([argmax_random_ties(values, rng) for _ in range(4000)])
    assert set(np.unique(picks)) == set(tied)
    counts = np.bincount(picks, minlength=9)[tied]
    # each tied index ~ Binomial(4000, 1/4): mean 1000, sd 27.4; 5 sd bound
    assert np.all(np.abs(counts - 1000) < 5 * 27.4)
    # all-zero (start of a trial): uniform over all 9, never index 0 by default
    picks0 = np.array([argmax_random_ties(np.zeros(9), rng) for _ in range(9000)])
    c0 = np.bincount(picks0, minlength=9)
    assert np.all(np.abs(c0 - 1000) < 5 * np.sqrt(9000 * (1 / 9) * (8 / 9)))


def test_ties_row_wise_and_no_draw_without_ties():
    rng = np.random.default_rng(2)
    state = rng.bit_generator.state
    rows = np.array([[0.0, 1.0, 0.5], [3.0, 2.0, 1.0]])
    assert list(argmax_random_ties(rows, rng)) == [1, 0]
    assert rng.bit_generator.state == state  # no tie, no draw
    rows = np.array([[1.0, 1.0, 0.0], [0.0, 2.0, 1.0]])
    out = np.array([argmax_random_ties(rows, rng) for _ in range(400)])
    assert set(out[:, 0]) == {0, 1} and set(out[:, 1]) == {1}


@pytest.mark.parametrize("epsilon", [0.01, 0.2])
def test_epsilon_greedy_rate(epsilon):
    rng = np.random.default_rng(3)
    q = np.array([-5.0, 1.0, 0.3, 7.0, 2.0, -1.0, 0.0, 6.9, 3.0])  # greedy = 3
    n = 10_000
    draws = [epsilon_greedy(q, epsilon, rng) for _ in range(n)]
    actions = np.array([a for a, _ in draws])
    explored = np.array([x for _, x in draws])
    sd = np.sqrt(n * epsilon * (1 - epsilon))
    assert abs(explored.sum() - n * epsilon) < 4 * sd
    # exploring picks uniformly over all 9, so a non-greedy action has rate epsilon * 8/9
    p_off = epsilon * 8 / 9
    assert abs((actions != 3).sum() - n * p_off) < 4 * np.sqrt(n * p_off * (1 - p_off))
    assert np.all(actions[~explored] == 3)


def _depth_brute(gamma_r, gamma_thres):
    return max(k for k in range(30) if gamma_r**k > gamma_thres)


@pytest.mark.parametrize(
    "gamma_r, gamma_thres, expected",
    [(0.5, 0.2, 2), (0.5, 0.25, 1), (0.5, 0.6, 0), (0.8, 0.5, 3), (0.3, 0.05, 2), (0.6, 0.1, 4)],
)
def test_rollout_depth(gamma_r, gamma_thres, expected):
    assert rollout_depth(gamma_r, gamma_thres) == expected == _depth_brute(gamma_r, gamma_thres)


def test_rollout_depth_limits_and_candidates():
    with pytest.raises(ValueError):
        rollout_depth(0.9, 0.1)  # p = 21: unaffordable tree
    with pytest.raises(ValueError):
        rollout_depth(1.0, 0.2)
    assert n_candidates(2) == 9 + 81 + 729 == 819
    assert n_candidates(0) == 9


@pytest.mark.parametrize("values, expected", [
    ([1.0, 3.0, 2.0], 1),
    ([-5.0, -1.0, -3.0], 1),  # negative values: the largest, not the largest magnitude
    ([3.0, 3.0, 1.0], -1),  # a tie has no unique arg-max
    ([1.0, 1.0 + 1e-13, 0.5], -1),  # within TIE_ATOL after normalising: tied
    ([1.0, 1.0 + 1e-9, 0.5], 1),  # beyond it: not tied
    ([0.0, 0.0, 0.0], -1),  # the empty GP
    ([np.nan, 1.0, 0.0], -1),  # an agent without information values
])
def test_unique_argmax(values, expected):
    assert unique_argmax(np.array(values)) == expected
