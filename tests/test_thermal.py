"""Toroidal thermal: published profile, active region, radial flow, analytic Jacobian."""

import numpy as np
import pytest

from soarbench.physics.thermal import StillAir, ToroidalThermal

CENTRE = np.array([150.0, 150.0, 150.0])


def _points_at_distance(d_m, alt_m=150.0, bearing_rad=0.3):
    d_m = np.asarray(d_m, dtype=float)
    return np.c_[
        CENTRE[0] + d_m * np.sin(bearing_rad),
        CENTRE[1] + d_m * np.cos(bearing_rad),
        np.full_like(d_m, alt_m),
    ]


def test_updraft_profile_matches_physics_table():
    # docs/physics.md section 2, paper values w_core = 3, R = 100, k = 100.
    d = np.array([0.0, 25.0, 50.0, 75.0, 100.0, 143.0, 200.0])
    published = np.array([3.00, 2.70, 1.91, 0.90, 0.00, -0.65, 0.00])
    thermal = ToroidalThermal(3.0, 100.0, 100.0)
    for alt in (150.0, 20.0, 290.0):  # the column barely tapers over the box for k = 100
        np.testing.assert_allclose(thermal.w_up(_points_at_distance(d, alt)), published, atol=0.01)
    # The wind's vertical component is the same quantity.
    wind, _ = thermal.wind(_points_at_distance(d))
    np.testing.assert_allclose(wind[:, 2], published, atol=0.01)


def test_updraft_formula_with_height_taper():
    # Hand formula: w = w_core * 0.5 (1 + cos(pi Z / (k R))) * sin(pi d / R) / (pi d / R).
    w_core, big_r, k = 2.5, 80.0, 3.0
    thermal = ToroidalThermal(w_core, big_r, k)
    rng = np.random.default_rng(1)
    d = rng.uniform(1.0, 200.0, 50)
    z = rng.uniform(-100.0, 100.0, 50)
    pts = _points_at_distance(d, 0.0, 1.1)
    pts[:, 2] = CENTRE[2] + z
    inside = d**2 + (2 * z / k) ** 2 <= (2 * big_r) ** 2
    x = np.pi * d / big_r
    expected = w_core * 0.5 * (1 + np.cos(np.pi * z / (k * big_r))) * np.sin(x) / x
    np.testing.assert_allclose(thermal.w_up(pts), np.where(inside, expected, 0.0), atol=1e-12)
    assert inside.any() and (~inside).any()


def test_zero_outside_active_region():
    thermal = ToroidalThermal(3.0, 100.0, 2.0)
    rng = np.random.default_rng(2)
    pts = CENTRE + rng.uniform(-250.0, 250.0, (400, 3))
    rel = pts - CENTRE
    outside = rel[:, 0] ** 2 + rel[:, 1] ** 2 + (2 * rel[:, 2] / 2.0) ** 2 > 200.0**2
    wind, jac = thermal.wind(pts)
    assert outside.sum() > 50 and (~outside).sum() > 50
    assert np.all(wind[outside] == 0.0) and np.all(jac[outside] == 0.0)
    assert np.all(thermal.w_up(pts)[outside] == 0.0)
    assert np.abs(wind[~outside]).max() > 0.1
    # Paper thermal: nothing beyond 200 m horizontally anywhere in the box.
    far = _points_at_distance(np.array([200.5, 230.0, 300.0]))
    paper_wind, paper_jac = ToroidalThermal().wind(far)
    assert np.all(paper_wind == 0.0) and np.all(paper_jac == 0.0)


def test_radial_flow_is_toroidal_and_tiny_for_paper_k():
    # Small k makes the radial flow visible: outflow above the centre height, inflow below
    # (inside the core ring), and the d = R limit W_r = w_core T s / (k^2 R) (box frame, up).
    w_core, big_r, k = 3.0, 100.0, 2.0
    thermal = ToroidalThermal(w_core, big_r, k)
    bearing = 0.7
    e_r = np.array([np.sin(bearing), np.cos(bearing)])
    above = _points_at_distance(np.array([50.0]), 150.0 + 40.0, bearing)
    below = _points_at_distance(np.array([50.0]), 150.0 - 40.0, bearing)
    assert thermal.wind(above)[0][0, :2] @ e_r > 0.0
    assert thermal.wind(below)[0][0, :2] @ e_r < 0.0
    s = 40.0
    taper = 0.5 * (1 + np.cos(np.pi * s / (k * big_r)))
    at_ring = _points_at_distance(np.array([big_r]), 150.0 + s, bearing)
    w_r = thermal.wind(at_ring)[0][0, :2] @ e_r
    assert w_r == pytest.approx(w_core * taper * s / (k**2 * big_r), rel=1e-9)
    # Continuity through d = R, from the unsimplified formula W_r = w_up * s / (k^2 (R - d)).
    for eps in (1e-3, -1e-3):
        near = _points_at_distance(np.array([big_r + eps]), 150.0 + s, bearing)
        w_up = thermal.w_up(near)[0]
        assert thermal.wind(near)[0][0, :2] @ e_r == pytest.approx(
            w_up * s / (k**2 * (big_r - (big_r + eps))), rel=1e-6
        )
    # Paper values: |W_r| < 1e-3 m/s everywhere in the box.
    grid = np.stack(np.meshgrid(*[np.linspace(0, 300, 31)] * 3), -1).reshape(-1, 3)
    assert np.abs(ToroidalThermal().wind(grid)[0][:, :2]).max() < 1e-3


@pytest.mark.parametrize("k", [100.0, 2.0, 0.7])
def test_analytic_jacobian_matches_central_differences(k):
    thermal = ToroidalThermal(3.0, 100.0, k, centre_m=(140.0, 160.0, 150.0))
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(0, 300, (2000, 2)), rng.uniform(100, 200, 2000)]
    rel = pts - thermal.centre_m
    d = np.hypot(rel[:, 0], rel[:, 1])
    margin = (2 * 100.0) ** 2 - d**2 - (2 * rel[:, 2] / k) ** 2
    keep = (d > 1.0) & (np.abs(margin) > 50.0)  # away from the axis and the region's edge
    pts = pts[keep][:300]
    _, jac = thermal.wind(pts)
    h = 1e-4
    numeric = np.empty_like(jac)
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        numeric[:, :, j] = (thermal.wind(pts + step)[0] - thermal.wind(pts - step)[0]) / (2 * h)
    assert np.abs(jac).max() > 1e-3
    np.testing.assert_allclose(jac, numeric, atol=1e-6, rtol=0)


def test_jacobian_on_axis_is_finite_and_vertical_part_correct():
    thermal = ToroidalThermal()
    wind, jac = thermal.wind(np.array([[150.0, 150.0, 150.0], [150.0, 150.0, 170.0]]))
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(wind))
    assert wind[0, 2] == pytest.approx(3.0)
    # d(w_up)/d(alt) at the axis from the taper: -w_core 0.5 sin(pi s/(kR)) pi/(kR).
    s, kr = 20.0, 100.0 * 100.0
    assert jac[1, 2, 2] == pytest.approx(-3.0 * 0.5 * np.sin(np.pi * s / kr) * np.pi / kr)


def test_still_air_is_zero():
    pts = np.random.default_rng(4).uniform(0, 300, (7, 3))
    wind, jac = StillAir().wind(pts)
    assert wind.shape == (7, 3) and jac.shape == (7, 3, 3)
    assert not wind.any() and not jac.any() and not StillAir().w_up(pts).any()


def test_rejects_bad_shapes():
    with pytest.raises(ValueError):
        ToroidalThermal().wind(np.zeros(3))
