"""Point-mass glider with wind and wind gradient (Lawrance & Sukkarieh, ICRA 2011, eqs. 1-11).

The paper (section 7.2) points to Lawrance's 2011 thesis for the equations; docs/physics.md
section 3 says why these are taken from the ICRA paper of the same year instead.

## Description

A coordinated-flight point mass (no sideslip) flying through a wind field ``W(R)`` with local
gradient ``J_w``. Lift is whatever holds the commanded flight-path rate, limited by the lift
coefficient and the load factor; drag is parabolic (docs/physics.md section 3). One call to
:meth:`GliderModel.step` advances a batch of any size by one RL step ``dt_s`` with classical RK4
substeps of ``substep_s``, the wind and its Jacobian evaluated at every stage.

## State (float64 array (..., 7), box frame)

| column | name | unit | meaning |
|---|---|---|---|
| 0 | x_m | m | east |
| 1 | y_m | m | north |
| 2 | alt_m | m | altitude, up |
| 3 | airspeed_mps | m/s | air-relative speed V_a |
| 4 | bank_rad | rad | bank phi, positive right wing down (turns right) |
| 5 | gamma_rad | rad | air-relative flight-path angle, positive up |
| 6 | heading_rad | rad | air-relative compass heading, clockwise from north, in [0, 2 pi) |

## Frame

The model integrates directly in the box frame. The box frame is NED with x and y swapped and z
negated, an orthogonal relabelling, so every dot product of the source equations is unchanged;
only the unit vectors are rewritten: ``e_a = [cg sp, cg cp, sg]`` (along the air-relative
velocity), ``e_n = [sg sp, sg cp, -cg]`` (the NED ``e_n``, pointing down when level) and
``e_l = [-cp, sp, 0]`` (left wing).

## Equations (q = rho V^2 / 2, dW/dt = J_w dR/dt, dR/dt = V e_a + W)

- ``L_req = m / cos(phi) (V gdot_cmd + g cos(gamma) - e_n . dW/dt)``
- ``L = clip(L_req, max(n_min m g, -CL_max q S), min(n_max m g, CL_max q S))``
- ``D = q S CD0 + k_induced L^2 / (q S)``, ``k_induced = 1 / (pi e AR)``
- ``gamma_dot = (L cos(phi) / m - g cos(gamma) + e_n . dW/dt) / V``
- ``V_dot = -D / m - g sin(gamma) - e_a . dW/dt``
- ``psi_dot = (L sin(phi) / m + e_l . dW/dt) / (V cos(gamma))``
- ``phi_dot = roll-rate command``

## Actions and limits (docs/physics.md section 4)

Action ``a`` in 0..8: ``roll_index = a // 3``, ``pitch_index = a % 3``, each 0, 1, 2 for -, 0, +;
the roll-rate command is ``(roll_index - 1) * roll_rate_cmd_dps`` and the flight-path-rate command
``(pitch_index - 1) * pitch_rate_cmd_dps``, both held for the step. Bank saturates at
``bank_limit_deg`` and the flight-path angle at ``gamma_limit_deg``: a rate that pushes past its
limit is zeroed in the derivative, and the angle is clipped after every substep. With
``stall_guard`` a positive flight-path-rate command is zeroed while ``V < stall_speed_mps``.

## Arguments

- ``airframe``: :class:`Airframe` (paper Appendix Table 3)
- ``env_params``: any object with the fields of ``soarbench.env.EnvParams`` used here (dt_s,
  substep_s, roll_rate_cmd_dps, pitch_rate_cmd_dps, bank_limit_deg, gamma_limit_deg, stall_guard,
  rho_kgpm3, g_mps2)
- ``wind``: a field with ``.wind(pos_m (n, 3)) -> (W (n, 3), J (n, 3, 3))``, or ``None`` for the
  no-wind model used by the look-ahead
- ``jacobian_transposed``: use ``J_w^T`` in dW/dt, mimicking the source code (default False)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from soarbench.config import AirframeConfig

from .thermal import JIT, JIT_INLINE, WIND_NONE, check_wind_kind, wind_at

N_STATE = 7
N_ACTIONS = 9
# (roll_cmd, pitch_cmd) in {-1, 0, +1} for each action index: index = 3 * roll_index + pitch_index.
ACTION_COMMANDS = np.array([[r - 1, p - 1] for r in range(3) for p in range(3)], dtype=np.int64)

# Airspeed floor (m/s) in the rate denominators only: keeps the equations finite if a glider is
# ever slowed to a standstill (the limits and the stall guard keep real flights far above it).
_MIN_AIRSPEED_MPS = 0.5


class Airframe(AirframeConfig):
    """Glider platform: the fields (paper Appendix Table 3, RnR SBXC) are the schema's
    ``soarbench.config.AirframeConfig``; this class adds the quantities derived from them."""

    @property
    def k_induced(self) -> float:
        """Induced-drag factor 1 / (pi e AR) (0.019165 for the SBXC)."""
        return 1.0 / (np.pi * self.oswald * self.aspect_ratio)

    @property
    def max_lift_to_drag(self) -> float:
        """Best glide ratio 1 / (2 sqrt(CD0 k_induced)) (32.97 for the SBXC)."""
        return 1.0 / (2.0 * np.sqrt(self.cd0 * self.k_induced))

    @property
    def cl_best_glide(self) -> float:
        """Lift coefficient of the best glide, sqrt(CD0 / k_induced)."""
        return float(np.sqrt(self.cd0 / self.k_induced))

    def speed_at_cl_mps(self, cl: float, rho_kgpm3: float = 1.225, g_mps2: float = 9.81) -> float:
        """1-g level-flight airspeed at lift coefficient ``cl``: sqrt(2 m g / (rho S cl))."""
        return float(np.sqrt(2.0 * self.mass_kg * g_mps2 / (rho_kgpm3 * self.wing_area_m2 * cl)))

    def stall_speed_clmax_mps(self, rho_kgpm3: float = 1.225, g_mps2: float = 9.81) -> float:
        """1-g stall speed at CL_max (8.71 m/s for the SBXC)."""
        return self.speed_at_cl_mps(self.cl_max, rho_kgpm3, g_mps2)

    def best_glide_speed_mps(self, rho_kgpm3: float = 1.225, g_mps2: float = 9.81) -> float:
        """Airspeed of the best glide (10.73 m/s for the SBXC)."""
        return self.speed_at_cl_mps(self.cl_best_glide, rho_kgpm3, g_mps2)


def specific_energy_jpkg(states: np.ndarray, g: float = 9.81) -> np.ndarray:
    """Specific energy ``g h + V_a^2 / 2`` (J/kg) of states (..., 7), airspeed-based."""
    states = np.asarray(states, dtype=np.float64)
    return g * states[..., 2] + 0.5 * states[..., 3] ** 2


def wrap_heading(heading_rad: np.ndarray) -> np.ndarray:
    """Heading wrapped to [0, 2 pi)."""
    out = np.mod(heading_rad, 2.0 * np.pi)
    # np.mod of a tiny negative number rounds to exactly 2 pi.
    return np.where(out >= 2.0 * np.pi, 0.0, out)


# Constant vector of the compiled model: its entries, by index.
(_MASS, _G, _RHO, _AREA, _CD0, _K_IND, _CL_MAX, _N_MIN, _N_MAX, _V_STALL, _BANK_LIM, _GAMMA_LIM,
 _STALL_GUARD, _JAC_T, _N_CONSTS) = range(15)


@njit(**JIT_INLINE)
def _zero_past_limit(rate: float, angle: float, limit: float) -> float:
    """A rate pushing an angle past its limit is zeroed (docs/physics.md section 4)."""
    if (angle >= limit and rate > 0.0) or (angle <= -limit and rate < 0.0):
        return 0.0
    return rate


@njit(**JIT_INLINE)
def _aero(x, pitch_cmd, c, wind_kind, wp, wind, jac, dwdt):
    """Lift, drag, e_n . dW/dt and (cos, sin) of gamma and psi of one state x (7,).

    Wind and dW/dt are written in place. ``pitch_cmd`` is the flight-path-rate command after
    the stall guard and saturation.
    """
    v, phi, gam, psi = x[3], x[4], x[5], x[6]
    cg, sg, cp, sp = np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi)
    wind_at(wind_kind, wp, x[0], x[1], x[2], wind, jac)
    # Ground velocity dR/dt, then dW/dt = J_w dR/dt (J_w^T with the source code's transpose).
    vel0 = v * cg * sp + wind[0]
    vel1 = v * cg * cp + wind[1]
    vel2 = v * sg + wind[2]
    for i in range(3):
        if c[_JAC_T] != 0.0:
            dwdt[i] = jac[0, i] * vel0 + jac[1, i] * vel1 + jac[2, i] * vel2
        else:
            dwdt[i] = jac[i, 0] * vel0 + jac[i, 1] * vel1 + jac[i, 2] * vel2
    en_dw = sg * sp * dwdt[0] + sg * cp * dwdt[1] - cg * dwdt[2]

    q_s = 0.5 * c[_RHO] * v**2 * c[_AREA]
    weight = c[_MASS] * c[_G]
    lift_req = c[_MASS] / np.cos(phi) * (v * pitch_cmd + c[_G] * cg - en_dw)
    lift_lo = max(c[_N_MIN] * weight, -c[_CL_MAX] * q_s)
    lift_hi = min(c[_N_MAX] * weight, c[_CL_MAX] * q_s)
    lift = min(max(lift_req, lift_lo), lift_hi)
    drag = q_s * c[_CD0] + c[_K_IND] * lift**2 / max(q_s, 1e-12)
    return lift, drag, en_dw, cg, sg, cp, sp


@njit(**JIT_INLINE)
def _derivative(x, roll_cmd, pitch_cmd, c, wind_kind, wp, wind, jac, dwdt, out) -> None:
    """Time derivative (7,) of one state x (7,) under held rate commands (rad/s), in ``out``."""
    v, phi, gam = x[3], x[4], x[5]
    if c[_STALL_GUARD] != 0.0 and v < c[_V_STALL] and pitch_cmd > 0.0:
        pitch_cmd = 0.0
    # A command pushing past its limit is zeroed so the lift holds the angle there.
    pitch_cmd = _zero_past_limit(pitch_cmd, gam, c[_GAMMA_LIM])
    roll_rate = _zero_past_limit(roll_cmd, phi, c[_BANK_LIM])
    lift, drag, en_dw, cg, sg, cp, sp = _aero(x, pitch_cmd, c, wind_kind, wp, wind, jac, dwdt)
    ea_dw = cg * sp * dwdt[0] + cg * cp * dwdt[1] + sg * dwdt[2]
    el_dw = -cp * dwdt[0] + sp * dwdt[1]
    v_den = max(v, _MIN_AIRSPEED_MPS)
    m = c[_MASS]
    out[0] = v * cg * sp + wind[0]
    out[1] = v * cg * cp + wind[1]
    out[2] = v * sg + wind[2]
    out[3] = -drag / m - c[_G] * sg - ea_dw
    out[4] = roll_rate
    gamma_dot = (lift * np.cos(phi) / m - c[_G] * cg + en_dw) / v_den
    # Lift limits can leave a residual rate past the limit; zero it too (docs/physics.md section 4).
    out[5] = _zero_past_limit(gamma_dot, gam, c[_GAMMA_LIM])
    out[6] = (lift * np.sin(phi) / m + el_dw) / (v_den * cg)


@njit(**JIT)
def _forces_batch(states, pitch_cmd, c, wind_kind, wp):
    n = states.shape[0]
    lift, drag = np.empty(n), np.empty(n)
    wind, dwdt = np.empty((n, 3)), np.empty((n, 3))
    jac = np.empty((3, 3))
    for i in range(n):
        lift[i], drag[i] = _aero(states[i], pitch_cmd[i], c, wind_kind, wp, wind[i], jac,
                                 dwdt[i])[:2]
    return lift, drag, wind, dwdt


@njit(**JIT)
def _derivatives_batch(states, roll_cmd, pitch_cmd, c, wind_kind, wp):
    out = np.empty_like(states)
    wind, dwdt, jac = np.empty(3), np.empty(3), np.empty((3, 3))
    for i in range(states.shape[0]):
        _derivative(states[i], roll_cmd[i], pitch_cmd[i], c, wind_kind, wp, wind, jac, dwdt,
                    out[i])
    return out


@njit(**JIT)
def _rk4_batch(states, roll_cmd, pitch_cmd, n_substeps, h, c, wind_kind, wp):
    """``n_substeps`` classical RK4 substeps of ``h`` s for each row of states (n, 7)."""
    out = states.copy()
    wind, dwdt, jac = np.empty(3), np.empty(3), np.empty((3, 3))
    k = np.empty((5, N_STATE))  # the four RK4 stages and the stage input
    k1, k2, k3, k4, tmp = k[0], k[1], k[2], k[3], k[4]
    for i in range(states.shape[0]):
        x = out[i]
        r, p = roll_cmd[i], pitch_cmd[i]
        for _ in range(n_substeps):
            _derivative(x, r, p, c, wind_kind, wp, wind, jac, dwdt, k1)
            for j in range(N_STATE):
                tmp[j] = x[j] + 0.5 * h * k1[j]
            _derivative(tmp, r, p, c, wind_kind, wp, wind, jac, dwdt, k2)
            for j in range(N_STATE):
                tmp[j] = x[j] + 0.5 * h * k2[j]
            _derivative(tmp, r, p, c, wind_kind, wp, wind, jac, dwdt, k3)
            for j in range(N_STATE):
                tmp[j] = x[j] + h * k3[j]
            _derivative(tmp, r, p, c, wind_kind, wp, wind, jac, dwdt, k4)
            for j in range(N_STATE):
                x[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            # the angles are clipped after every substep (module docstring)
            x[4] = min(max(x[4], -c[_BANK_LIM]), c[_BANK_LIM])
            x[5] = min(max(x[5], -c[_GAMMA_LIM]), c[_GAMMA_LIM])
    return out


class GliderModel:
    """Batched point-mass glider; see the module docstring.

    The equations run compiled (numba), one state at a time: a batch of one (the env) costs
    microseconds, not the per-call overhead of some hundred small numpy operations.
    """

    def __init__(
        self,
        airframe: Airframe,
        env_params: Any,
        wind: Any | None = None,
        jacobian_transposed: bool = False,
    ) -> None:
        self.airframe = airframe
        self.params = env_params
        self.wind_field = wind
        self.jacobian_transposed = bool(jacobian_transposed)
        n_sub = env_params.dt_s / env_params.substep_s
        self.n_substeps = int(round(n_sub))
        if self.n_substeps < 1 or abs(n_sub - self.n_substeps) > 1e-9:
            raise ValueError("dt_s must be a positive whole multiple of substep_s")
        self.h_s = env_params.dt_s / self.n_substeps
        self.roll_rate_rps = np.deg2rad(env_params.roll_rate_cmd_dps)
        self.pitch_rate_rps = np.deg2rad(env_params.pitch_rate_cmd_dps)
        self.bank_limit_rad = np.deg2rad(env_params.bank_limit_deg)
        self.gamma_limit_rad = np.deg2rad(env_params.gamma_limit_deg)
        self.g = float(env_params.g_mps2)
        self.rho = float(env_params.rho_kgpm3)
        self.stall_guard = bool(env_params.stall_guard)
        if wind is None:
            self._wind_kind, self._wind_params = WIND_NONE, np.zeros(0)
        elif hasattr(wind, "jit_params"):
            self._wind_kind, self._wind_params = wind.jit_params()
            check_wind_kind(self._wind_kind, self._wind_params)  # a kind wind_at flies
        else:
            raise TypeError(f"wind must be a field of soarbench.physics.thermal (with jit_params) "
                            f"or None, got {type(wind).__name__}")
        consts = np.zeros(_N_CONSTS)
        af = airframe
        consts[[_MASS, _G, _RHO, _AREA, _CD0, _K_IND, _CL_MAX, _N_MIN, _N_MAX, _V_STALL]] = (
            af.mass_kg, self.g, self.rho, af.wing_area_m2, af.cd0, af.k_induced, af.cl_max,
            af.n_min, af.n_max, af.stall_speed_mps)
        consts[[_BANK_LIM, _GAMMA_LIM, _STALL_GUARD, _JAC_T]] = (
            self.bank_limit_rad, self.gamma_limit_rad, float(self.stall_guard),
            float(self.jacobian_transposed))
        self._consts = consts

    # ------------------------------------------------------------------ commands and limits
    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll-rate and flight-path-rate commands (rad/s), each (n,), of action indices (n,)."""
        actions = np.asarray(actions)
        if actions.size and (actions.min() < 0 or actions.max() >= N_ACTIONS):
            raise ValueError("actions must be integers in 0..8")
        cmd = ACTION_COMMANDS[actions.astype(np.int64)]
        return cmd[..., 0] * self.roll_rate_rps, cmd[..., 1] * self.pitch_rate_rps

    def _jit_args(self) -> tuple:
        return self._consts, self._wind_kind, self._wind_params

    def forces(
        self, states: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Lift L (N), drag D (N), wind W (n, 3) and wind rate dW/dt (n, 3) at states (n, 7).

        ``pitch_cmd_rps`` is the flight-path-rate command after the stall guard and saturation.
        """
        states, (pitch,) = _rows(states, pitch_cmd_rps)
        return _forces_batch(states, pitch, *self._jit_args())

    def derivatives(
        self, states: np.ndarray, roll_cmd_rps: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> np.ndarray:
        """Time derivative (n, 7) of states (n, 7) under held rate commands (n,) in rad/s."""
        states, (roll, pitch) = _rows(states, roll_cmd_rps, pitch_cmd_rps)
        return _derivatives_batch(states, roll, pitch, *self._jit_args())

    # ------------------------------------------------------------------ integration
    def step_commands(
        self, states: np.ndarray, roll_cmd_rps: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> np.ndarray:
        """One RL step (dt_s) of states (n, 7) under held rate commands (n,) in rad/s."""
        x = np.asarray(states, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != N_STATE:
            raise ValueError(f"states must have shape (n, 7), got {x.shape}")
        x, (roll, pitch) = _rows(x, roll_cmd_rps, pitch_cmd_rps)
        x = _rk4_batch(x, roll, pitch, self.n_substeps, self.h_s, *self._jit_args())
        x[:, 6] = wrap_heading(x[:, 6])
        return x

    def step(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """One RL step of states (..., 7) under action indices (...,) in 0..8; same shape out."""
        states = np.asarray(states, dtype=np.float64)
        lead = states.shape[:-1]
        flat = states.reshape(-1, N_STATE)
        actions = np.broadcast_to(np.asarray(actions), lead).reshape(-1)
        roll_cmd, pitch_cmd = self.commands(actions)
        return self.step_commands(flat, roll_cmd, pitch_cmd).reshape(states.shape)


def _rows(states: np.ndarray, *per_row: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """States (n, 7) and per-row values (n,) as contiguous float64 arrays for the compiled code."""
    states = np.ascontiguousarray(states, dtype=np.float64)
    n = states.shape[0]
    return states, [np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)))
                    for v in per_row]
