"""Point-mass glider: airframe data, energy bookkeeping, sanity figures, limits, batching."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from soarbench.env import EnvParams
from soarbench.physics.glider import (
    ACTION_COMMANDS,
    Airframe,
    GliderModel,
    specific_energy_jpkg,
)
from soarbench.physics.thermal import StillAir, ToroidalThermal

G = 9.81
RHO = 1.225
AF = Airframe()
PARAMS = EnvParams()
DEG = np.pi / 180.0


def _state(x=150.0, y=150.0, alt=150.0, v=15.0, bank_deg=0.0, gamma_deg=0.0, heading=0.0):
    return np.array([[x, y, alt, v, bank_deg * DEG, gamma_deg * DEG, heading]])


def _random_states(rng, n, v=(9.0, 30.0)):
    return np.c_[
        rng.uniform(0, 300, (n, 2)),
        rng.uniform(20, 280, n),
        rng.uniform(*v, n),
        rng.uniform(-45, 45, n) * DEG,
        rng.uniform(-50, 50, n) * DEG,
        rng.uniform(0, 2 * np.pi, n),
    ]


# ---------------------------------------------------------------------------- airframe
def test_airframe_data_is_the_papers_appendix_table():
    # Appendix Table 3 (RnR SBXC), read off the paper, against the schema's defaults (their home).
    table = {"cd0": 0.012, "wing_area_m2": 0.95677, "aspect_ratio": 19.54, "oswald": 0.85,
             "mass_kg": 5.44, "n_max": 2.0, "n_min": 0.0, "cl_max": 1.2,
             "max_roll_rate_dps": 30.0, "max_bank_deg": 60.0, "max_climb_angle_deg": 50.0,
             "stall_speed_mps": 9.54, "max_airspeed_mps": 36.6}
    assert {k: getattr(AF, k) for k in table} == table


def test_derived_airframe_figures():
    # docs/physics.md sections 1 and 8, by hand from Table 3.
    assert AF.k_induced == pytest.approx(1 / (np.pi * 0.85 * 19.54))
    assert AF.k_induced == pytest.approx(0.019165, abs=1e-6)
    assert AF.max_lift_to_drag == pytest.approx(32.97, abs=0.01)
    assert AF.best_glide_speed_mps() == pytest.approx(10.73, abs=0.01)
    assert AF.stall_speed_clmax_mps() == pytest.approx(8.71, abs=0.01)
    assert AF.speed_at_cl_mps(1.0) == pytest.approx(9.54, abs=0.01)


# ---------------------------------------------------------------------------- still air
def _ned_rhs(af, params, roll_rate, gdot_cmd):
    """Independent still-air NED model (docs/physics.md section 3), the drag work an 8th state."""
    s_area, m = af.wing_area_m2, af.mass_kg
    k_ind = 1 / (np.pi * af.oswald * af.aspect_ratio)

    def rhs(_t, y):
        _, _, _, v, phi, gam, psi, _ = y
        q = 0.5 * RHO * v**2
        lift_req = m / np.cos(phi) * (v * gdot_cmd + G * np.cos(gam))
        lo = max(af.n_min * m * G, -af.cl_max * q * s_area)
        hi = min(af.n_max * m * G, af.cl_max * q * s_area)
        lift = min(max(lift_req, lo), hi)
        drag = q * s_area * af.cd0 + lift**2 / (q * s_area * np.pi * af.aspect_ratio * af.oswald)
        assert drag == pytest.approx(q * s_area * af.cd0 + k_ind * lift**2 / (q * s_area))
        return [
            v * np.cos(gam) * np.cos(psi),
            v * np.cos(gam) * np.sin(psi),
            -v * np.sin(gam),
            -drag / m - G * np.sin(gam),
            roll_rate,
            (lift * np.cos(phi) / m - G * np.cos(gam)) / v,
            lift * np.sin(phi) / (m * v * np.cos(gam)),
            v * drag / m,  # specific drag power, integrated: the drag work per kg
        ]

    return rhs


def test_energy_loss_equals_drag_work_and_frames_agree():
    # States and commands chosen so no angle limit or stall guard acts during the step (those are
    # the only non-smooth parts); lift limits may act (they are continuous).
    rng = np.random.default_rng(10)
    model = GliderModel(AF, PARAMS, wind=StillAir())
    n = 12
    states = np.c_[
        rng.uniform(0, 300, (n, 2)),
        rng.uniform(50, 250, n),
        rng.uniform(11.0, 30.0, n),
        rng.uniform(-10, 10, n) * DEG,
        rng.uniform(-30, 30, n) * DEG,
        rng.uniform(0, 2 * np.pi, n),
    ]
    actions = rng.integers(0, 9, n)
    out = model.step(states, actions)
    loss = specific_energy_jpkg(states, G) - specific_energy_jpkg(out, G)
    for i in range(n):
        roll_cmd, pitch_cmd = ACTION_COMMANDS[actions[i]]
        x, y, alt, v, phi, gam, psi = states[i]
        y0 = [y, x, -alt, v, phi, gam, psi, 0.0]  # box -> NED: swap x, y; z = -alt
        sol = solve_ivp(
            _ned_rhs(AF, PARAMS, roll_cmd * PARAMS.roll_rate_cmd_dps * DEG,
                     pitch_cmd * PARAMS.pitch_rate_cmd_dps * DEG),
            (0.0, 1.0),
            y0,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        end = sol.y[:, -1]
        assert loss[i] == pytest.approx(end[7], rel=1e-6)
        ned_as_box = [end[1], end[0], -end[2], end[3], end[4], end[5], np.mod(end[6], 2 * np.pi)]
        np.testing.assert_allclose(out[i], ned_as_box, rtol=0, atol=1e-6)


def test_level_flight_at_15_mps():
    model = GliderModel(AF, PARAMS)
    state = _state(v=15.0)
    # Hand calculation: q S CD0 + k (m g)^2 / (q S), power V D / m.
    qs = 0.5 * RHO * 15.0**2 * AF.wing_area_m2
    drag = qs * AF.cd0 + AF.k_induced * (AF.mass_kg * G) ** 2 / qs
    assert drag == pytest.approx(2.00, abs=0.01)
    deriv = model.derivatives(state, np.zeros(1), np.zeros(1))[0]
    energy_rate = G * deriv[2] + state[0, 3] * deriv[3]
    assert energy_rate == pytest.approx(-15.0 * drag / AF.mass_kg, rel=1e-12)
    assert energy_rate == pytest.approx(-5.50, abs=0.05)
    # One 1-s step holding the path level (action 4: hold, hold).
    out = model.step(state, np.array([4]))[0]
    assert out[2] == pytest.approx(state[0, 2], abs=1e-12) and abs(out[5]) < 1e-12
    assert out[3] == pytest.approx(14.64, abs=0.01)
    cost = specific_energy_jpkg(state, G)[0] - specific_energy_jpkg(out, G)
    assert cost == pytest.approx(5.36, abs=0.01)


def test_steady_glide_ratio_near_best_glide_speed():
    model = GliderModel(AF, PARAMS)
    v_bg = np.sqrt(2 * AF.mass_kg * G / (RHO * AF.wing_area_m2 * np.sqrt(AF.cd0 / AF.k_induced)))
    gamma = -np.arctan(2 * np.sqrt(AF.cd0 * AF.k_induced))  # the glide angle of (L/D)max
    state = np.array([[0.0, 0.0, 250.0, v_bg, 0.0, gamma, 0.5]])
    start = state.copy()
    for _ in range(20):
        state = model.step(state, np.array([4]))
    # Steady: the airspeed holds; the glide ratio is ground distance over height lost.
    assert state[0, 3] == pytest.approx(10.7, abs=0.05)
    assert abs(state[0, 3] - v_bg) < 0.01
    ratio = np.hypot(*(state[0, :2] - start[0, :2])) / (start[0, 2] - state[0, 2])
    assert ratio == pytest.approx(33.0, abs=0.3)
    lift, drag, _, _ = model.forces(state, np.zeros(1))
    assert lift[0] / drag[0] == pytest.approx(33.0, abs=0.3)


def test_a_shallower_path_cannot_be_held_steady():
    # Flying flatter than the best glide angle decelerates at every speed (no equilibrium).
    model = GliderModel(AF, PARAMS)
    gamma = -np.arctan(1 / 36.0)
    for v in (9.6, 10.7, 14.0, 25.0):
        deriv = model.derivatives(_state(v=v, gamma_deg=gamma / DEG), np.zeros(1), np.zeros(1))
        assert deriv[0, 3] < 0.0


# ---------------------------------------------------------------------------- limits
def test_bank_and_flight_path_limits_hold_under_random_actions():
    rng = np.random.default_rng(11)
    model = GliderModel(AF, PARAMS, wind=ToroidalThermal())
    states = _random_states(rng, 300)
    hit_bank = hit_gamma = False
    for _ in range(25):
        states = model.step(states, rng.integers(0, 9, len(states)))
        assert np.all(np.abs(states[:, 4]) <= 45 * DEG)
        assert np.all(np.abs(states[:, 5]) <= 50 * DEG)
        assert np.all((states[:, 6] >= 0) & (states[:, 6] < 2 * np.pi))
        hit_bank |= bool(np.any(np.abs(states[:, 4]) == 45 * DEG))
        hit_gamma |= bool(np.any(np.abs(states[:, 5]) == 50 * DEG))
        assert np.all(np.isfinite(states))
    assert hit_bank and hit_gamma  # the limits were actually exercised


def test_lift_never_exceeds_cl_or_load_factor_limits():
    rng = np.random.default_rng(12)
    model = GliderModel(AF, PARAMS, wind=ToroidalThermal())
    states = _random_states(rng, 5000, v=(2.0, 45.0))
    pitch = rng.choice([-10, 0, 10], 5000) * DEG
    lift, _, _, _ = model.forces(states, pitch)
    qs = 0.5 * RHO * states[:, 3] ** 2 * AF.wing_area_m2
    assert np.all(lift <= AF.cl_max * qs * (1 + 1e-12))
    assert np.all(lift <= AF.n_max * AF.mass_kg * G * (1 + 1e-12))
    assert np.all(lift >= AF.n_min * AF.mass_kg * G)
    # Both caps bind somewhere in this sample.
    assert np.any(np.isclose(lift, AF.cl_max * qs)) and np.any(np.isclose(lift, 2 * 5.44 * G))


def test_saturation_zeroes_rates_and_clips_angles():
    model = GliderModel(AF, PARAMS)
    at_limit = _state(bank_deg=45.0, gamma_deg=50.0, v=25.0)
    d = model.derivatives(at_limit, np.array([30 * DEG]), np.array([10 * DEG]))
    assert d[0, 4] == 0.0 and abs(d[0, 5]) < 1e-12  # the lift holds the angle
    # Backing off the limit is not blocked.
    d = model.derivatives(at_limit, np.array([-30 * DEG]), np.array([-10 * DEG]))
    assert d[0, 4] == pytest.approx(-30 * DEG) and d[0, 5] < 0.0
    # From 30 deg bank a roll-right step ends at 45, from 45 a roll-left step ends at 15.
    right = model.step(_state(bank_deg=30.0), np.array([7]))[0]
    assert right[4] == 45 * DEG
    left = model.step(_state(bank_deg=45.0), np.array([1]))[0]
    assert left[4] == pytest.approx(15 * DEG, abs=1e-12)
    # Pitching down at -50 deg holds -50 deg.
    dive = model.step(_state(gamma_deg=-50.0, v=20.0), np.array([3]))[0]
    assert dive[5] == -50 * DEG


def test_stall_guard_zeroes_pitch_up_below_stall_speed():
    slow = _state(v=9.3, alt=200.0)  # below 9.54 m/s and slowing
    guarded = GliderModel(AF, PARAMS)
    unguarded = GliderModel(AF, dataclasses.replace(PARAMS, stall_guard=False))
    up = guarded.derivatives(slow, np.zeros(1), np.array([10 * DEG]))
    hold = guarded.derivatives(slow, np.zeros(1), np.zeros(1))
    np.testing.assert_array_equal(up, hold)
    assert unguarded.derivatives(slow, np.zeros(1), np.array([10 * DEG]))[0, 5] > hold[0, 5]
    # Over a whole step the airspeed stays below stall, so pitch-up equals hold exactly.
    out_up = guarded.step(slow, np.array([5]))
    np.testing.assert_array_equal(out_up, guarded.step(slow, np.array([4])))
    rate = PARAMS.pitch_rate_cmd_dps * DEG  # the commanded flight-path rate, for 1 s
    assert unguarded.step(slow, np.array([5]))[0, 5] > out_up[0, 5] + 0.2 * rate
    # Above stall speed the guard does nothing; pitch-down is never blocked.
    fast = _state(v=12.0)
    np.testing.assert_array_equal(
        guarded.step(fast, np.array([5])), unguarded.step(fast, np.array([5]))
    )
    assert guarded.step(slow, np.array([3]))[0, 5] < -0.5 * rate


# ---------------------------------------------------------------------------- batching
def test_batched_step_equals_one_by_one_exactly():
    rng = np.random.default_rng(13)
    model = GliderModel(AF, PARAMS, wind=ToroidalThermal(3.0, 100.0, 3.0))
    states = _random_states(rng, 64)
    actions = rng.integers(0, 9, 64)
    batch = model.step(states, actions)
    singles = np.concatenate([model.step(states[i : i + 1], actions[i : i + 1]) for i in range(64)])
    assert batch.tobytes() == singles.tobytes()
    # Any leading shape.
    grid = model.step(states.reshape(8, 8, 7), actions.reshape(8, 8))
    assert grid.reshape(64, 7).tobytes() == batch.tobytes()
    assert model.step(states[:0], actions[:0]).shape == (0, 7)


def test_no_wind_mode_equals_still_air_field():
    rng = np.random.default_rng(14)
    states = _random_states(rng, 100)
    actions = rng.integers(0, 9, 100)
    a = GliderModel(AF, PARAMS, wind=None).step(states, actions)
    b = GliderModel(AF, PARAMS, wind=StillAir()).step(states, actions)
    assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError):
        GliderModel(AF, PARAMS).step(states[:1], np.array([9]))


# ---------------------------------------------------------------------------- in the thermal
def _pitch_hold_speed(state, v_ref=12.0):
    """Pitch index (0, 1, 2) steering the flight-path angle toward a speed-holding target."""
    gamma_target = (-2.0 + 3.0 * (state[3] - G * np.sin(state[5]) - v_ref)) * DEG
    reached = state[5] + np.array([-10, 0, 10]) * DEG
    return int(np.argmin(np.abs(reached - gamma_target)))


def _circle(offset_m, v=12.0, steps=23):
    """Circle right at 45 deg bank around a point offset_m east of the core; climb rate (m/s)."""
    thermal = ToroidalThermal()
    model = GliderModel(AF, PARAMS, wind=thermal)
    radius = v**2 / (G * np.tan(45 * DEG))
    state = np.array([150.0 + offset_m + radius, 150.0, 100.0, v, 45 * DEG, -2.5 * DEG, np.pi])
    for _ in range(2):  # settle speed and flight path first
        state = model.step(state[None], np.array([3 + _pitch_hold_speed(state, v)]))[0]
    track, energy = [state], [specific_energy_jpkg(state, G)]
    for _ in range(steps):
        state = model.step(state[None], np.array([3 + _pitch_hold_speed(state, v)]))[0]
        track.append(state)
        energy.append(specific_energy_jpkg(state, G))
    track = np.array(track)
    climb = (track[-1, 2] - track[0, 2]) / steps
    d_core = np.hypot(track[:, 0] - 150.0, track[:, 1] - 150.0)
    return climb, (energy[-1] - energy[0]) / steps, d_core, track, radius


def _expected_climb(d_core_m, v_mps):
    """Mean updraft at the track's distances minus the 45-deg-bank sink rate (hand formulas)."""
    w_up = 3.0 * np.sinc(np.asarray(d_core_m) / 100.0)
    qs = 0.5 * RHO * v_mps**2 * AF.wing_area_m2
    lift = AF.mass_kg * G / np.cos(45 * DEG)
    sink = v_mps * (qs * AF.cd0 + AF.k_induced * lift**2 / qs) / (AF.mass_kg * G)
    return w_up.mean() - sink


def test_circling_on_the_core_climbs_about_2_4_mps():
    climb, gain, d_core, track, radius = _circle(0.0)
    assert np.all((track[:, 3] > 11.0) & (track[:, 3] < 13.0))
    assert d_core.max() < radius + 2.0
    assert climb == pytest.approx(2.4, abs=0.1)
    assert climb == pytest.approx(_expected_climb(d_core, track[:, 3].mean()), abs=0.05)
    assert gain == pytest.approx(23.0, abs=1.5)


@pytest.mark.parametrize("offset_m", [35.0, 40.0])
def test_circling_off_the_core_climbs_less(offset_m):
    # docs/physics.md section 8: a circle centred about 45 m from the core, ranging 20-60 m,
    # climbs about 1.6-1.9 m/s, about 15 J/kg per step. The vertical-wind gradient makes the
    # circle drift a few metres outward, so the flown circle is measured. By the hand formula the
    # 1.6-1.9 band holds for circles centred 30-40 m out; 15 J/kg (1.55 m/s) for one centred about
    # 43 m out.
    climb, gain, d_core, track, _ = _circle(offset_m)
    flown_centre_m = np.hypot(*(track[:, :2].mean(axis=0) - 150.0))
    assert np.all((track[:, 3] > 11.0) & (track[:, 3] < 13.0))
    assert 35.0 <= flown_centre_m <= 46.0
    assert d_core.min() > 20.0 and d_core.max() < 62.0
    assert climb == pytest.approx(_expected_climb(d_core, track[:, 3].mean()), abs=0.05)
    assert gain == pytest.approx(G * climb, abs=1.0)
    if offset_m == 35.0:  # ranges 20-60 m
        assert 1.6 <= climb <= 1.9
    else:  # centred about 43 m
        assert gain == pytest.approx(15.1, abs=1.0)


def test_far_outside_the_thermal_the_glider_sinks():
    thermal = ToroidalThermal()
    model = GliderModel(AF, PARAMS, wind=thermal)
    windy = np.array([[0.0, 0.0, 200.0, 15.0, 0.0, 0.0, 225 * DEG]])  # heading away, d > 200 m
    still = GliderModel(AF, PARAMS)
    calm = windy.copy()
    for _ in range(40):
        windy = model.step(windy, np.array([3 + _pitch_hold_speed(windy[0])]))
        calm = still.step(calm, np.array([3 + _pitch_hold_speed(calm[0])]))
    assert windy[0, 2] < 200.0 - 5.0
    assert specific_energy_jpkg(windy, G)[0] < specific_energy_jpkg(_state(alt=200.0), G)[0]
    np.testing.assert_array_equal(windy, calm)  # no wind out there at all
    # In the sink ring (d = 143 m) it loses height faster than in still air.
    ring = np.array([[150.0 + 143.0, 150.0, 200.0, 11.0, 45 * DEG, -2.5 * DEG, np.pi]])
    ring_still = ring.copy()
    for _ in range(3):
        ring = model.step(ring, np.array([4]))
        ring_still = still.step(ring_still, np.array([4]))
    assert ring[0, 2] < ring_still[0, 2] - 1.0


def test_wind_rate_and_energy_rate_in_the_thermal():
    # dW/dt = J_w dR/dt with dR/dt the ground velocity, and docs/physics.md section 8:
    # de/dt = -V D / m + g w_up - V e_a . dW/dt, with e_a from the NED formula mapped to the box.
    thermal = ToroidalThermal(3.0, 100.0, 2.0)  # small k: a real radial flow and gradient
    rng = np.random.default_rng(15)
    states = _random_states(rng, 200)
    states[:, :3] = np.c_[rng.uniform(60, 240, (200, 2)), rng.uniform(110, 190, 200)]
    pitch = rng.choice([-10.0, 0.0, 10.0], 200) * DEG
    for transposed in (False, True):
        model = GliderModel(AF, PARAMS, wind=thermal, jacobian_transposed=transposed)
        lift, drag, wind, dwdt = model.forces(states, pitch)
        w_true, jac = thermal.wind(states[:, :3])
        v, gam, psi = states[:, 3], states[:, 5], states[:, 6]
        e_a_ned = np.c_[np.cos(gam) * np.cos(psi), np.cos(gam) * np.sin(psi), -np.sin(gam)]
        e_a = np.c_[e_a_ned[:, 1], e_a_ned[:, 0], -e_a_ned[:, 2]]
        ground = v[:, None] * e_a + w_true
        jac_used = np.swapaxes(jac, 1, 2) if transposed else jac
        np.testing.assert_allclose(dwdt, np.einsum("nij,nj->ni", jac_used, ground), atol=1e-12)
        np.testing.assert_array_equal(wind, w_true)
    model = GliderModel(AF, PARAMS, wind=thermal)
    lift, drag, wind, dwdt = model.forces(states, np.zeros(200))
    deriv = model.derivatives(states, np.zeros(200), np.zeros(200))
    e_rate = G * deriv[:, 2] + states[:, 3] * deriv[:, 3]
    expected = (
        -states[:, 3] * drag / AF.mass_kg
        + G * thermal.w_up(states[:, :3])
        - states[:, 3] * np.einsum("ni,ni->n", e_a, dwdt)
    )
    np.testing.assert_allclose(e_rate, expected, rtol=1e-10, atol=1e-10)
    assert np.abs(dwdt).max() > 0.05
    # The transposed-Jacobian option changes the flight in a non-symmetric field.
    actions = rng.integers(0, 9, 200)
    flipped = GliderModel(AF, PARAMS, wind=thermal, jacobian_transposed=True)
    assert not np.array_equal(model.step(states, actions), flipped.step(states, actions))


class _UnflownField:
    """A wind field as a newcomer might add one: its own kind number (99) and parameter vector,
    but no branch for that kind in the compiled dispatch ``thermal.wind_at``."""

    centre_m = np.array([150.0, 150.0, 150.0])

    def jit_params(self):
        return 99, np.array([3.0, 100.0])


def test_a_wind_kind_the_compiled_dispatch_does_not_know_is_refused_not_flown_as_still_air():
    """A kind with no branch in wind_at once fell through to still air: the glider sank in what
    the field's own w_up called a 3 m/s core. It is refused when the model is made, one line."""
    from soarbench.physics import thermal

    with pytest.raises(ValueError) as e:
        GliderModel(AF, PARAMS, wind=_UnflownField())
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("wind kind 99 has no branch in "
                                              "soarbench.physics.thermal.wind_at")
    with pytest.raises(ValueError):  # the compiled dispatch itself
        thermal._wind_batch(99, np.array([3.0, 100.0]), np.zeros((1, 3)))
    # the kinds it knows still fly: still air stays zero, the thermal lifts on its core
    assert not thermal._wind_batch(thermal.WIND_NONE, np.zeros(0), np.zeros((1, 3)))[0].any()
    core = np.array([[150.0, 150.0, 150.0]])
    assert ToroidalThermal().wind(core)[0][0, 2] == pytest.approx(3.0)
