"""Point-mass glider with wind and wind gradient (Lawrance & Sukkarieh, ICRA 2011, eqs. 1-11).

## Description

A coordinated-flight point mass (no sideslip) flying through a wind field ``W(R)`` with local
gradient ``J_w``. Lift is whatever holds the commanded flight-path rate, limited by the lift
coefficient and the load factor; drag is parabolic (PHYSICS.md section 3). One call to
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

## Actions and limits (PHYSICS.md section 4)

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

from dataclasses import dataclass
from typing import Any

import numpy as np

N_STATE = 7
N_ACTIONS = 9
# (roll_cmd, pitch_cmd) in {-1, 0, +1} for each action index: index = 3 * roll_index + pitch_index.
ACTION_COMMANDS = np.array([[r - 1, p - 1] for r in range(3) for p in range(3)], dtype=np.int64)

# Airspeed floor (m/s) in the rate denominators only: keeps the equations finite if a glider is
# ever slowed to a standstill (the limits and the stall guard keep real flights far above it).
_MIN_AIRSPEED_MPS = 0.5


@dataclass(frozen=True)
class Airframe:
    """Glider platform: the paper's Appendix Table 3 (RnR SBXC); fields as ``AirframeConfig``."""

    name: str = "sbxc"  # airframe label
    cd0: float = 0.012  # parasitic drag coefficient
    wing_area_m2: float = 0.95677  # wing reference area
    aspect_ratio: float = 19.54  # wing aspect ratio
    oswald: float = 0.85  # Oswald's efficiency factor
    mass_kg: float = 5.44  # vehicle mass
    n_max: float = 2.0  # maximum positive load factor
    n_min: float = 0.0  # maximum negative load factor (0: no negative lift)
    cl_max: float = 1.2  # maximum lift coefficient
    max_roll_rate_dps: float = 30.0  # maximum roll rate (deg/s)
    max_bank_deg: float = 60.0  # platform maximum roll angle
    max_climb_angle_deg: float = 50.0  # maximum air-relative climb angle
    stall_speed_mps: float = 9.54  # stall speed (1-g stall at CL = 1.0)
    max_airspeed_mps: float = 36.6  # maximum allowable airspeed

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


class GliderModel:
    """Batched point-mass glider; see the module docstring."""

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

    # ------------------------------------------------------------------ commands and limits
    def commands(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll-rate and flight-path-rate commands (rad/s), each (n,), of action indices (n,)."""
        actions = np.asarray(actions)
        if actions.size and (actions.min() < 0 or actions.max() >= N_ACTIONS):
            raise ValueError("actions must be integers in 0..8")
        cmd = ACTION_COMMANDS[actions.astype(np.int64)]
        return cmd[..., 0] * self.roll_rate_rps, cmd[..., 1] * self.pitch_rate_rps

    def _wind(self, pos_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.wind_field is None:
            n = pos_m.shape[0]
            return np.zeros((n, 3)), np.zeros((n, 3, 3))
        return self.wind_field.wind(pos_m)

    def forces(
        self, states: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Lift L (N), drag D (N), wind W (n, 3) and wind rate dW/dt (n, 3) at states (n, 7).

        ``pitch_cmd_rps`` is the flight-path-rate command after the stall guard and saturation.
        """
        return self._aero(states, pitch_cmd_rps)[:4]

    def _aero(self, states: np.ndarray, pitch_cmd_rps: np.ndarray) -> tuple[np.ndarray, ...]:
        """Forces plus the terms derivatives() reuses (e_n . dW/dt and the trig of gamma, psi)."""
        af, g = self.airframe, self.g
        v, phi, gam, psi = states[:, 3], states[:, 4], states[:, 5], states[:, 6]
        cg, sg, cp, sp = np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi)
        wind, jac = self._wind(states[:, :3])
        # Ground velocity dR/dt, then dW/dt = J_w dR/dt (written out: exact for any batch size).
        vel = np.stack([v * cg * sp + wind[:, 0], v * cg * cp + wind[:, 1], v * sg + wind[:, 2]], 1)
        if self.jacobian_transposed:
            jac = np.swapaxes(jac, 1, 2)
        dwdt = jac[:, :, 0] * vel[:, 0:1] + jac[:, :, 1] * vel[:, 1:2] + jac[:, :, 2] * vel[:, 2:3]
        en_dw = sg * sp * dwdt[:, 0] + sg * cp * dwdt[:, 1] - cg * dwdt[:, 2]

        q_s = 0.5 * self.rho * v**2 * af.wing_area_m2
        weight = af.mass_kg * g
        lift_req = af.mass_kg / np.cos(phi) * (v * pitch_cmd_rps + g * cg - en_dw)
        lift_lo = np.maximum(af.n_min * weight, -af.cl_max * q_s)
        lift_hi = np.minimum(af.n_max * weight, af.cl_max * q_s)
        lift = np.minimum(np.maximum(lift_req, lift_lo), lift_hi)
        q_s_safe = np.maximum(q_s, 1e-12)
        drag = q_s * af.cd0 + af.k_induced * lift**2 / q_s_safe
        return lift, drag, wind, dwdt, en_dw, cg, sg, cp, sp

    def derivatives(
        self, states: np.ndarray, roll_cmd_rps: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> np.ndarray:
        """Time derivative (n, 7) of states (n, 7) under held rate commands (n,) in rad/s."""
        af, g = self.airframe, self.g
        v, phi, gam = states[:, 3], states[:, 4], states[:, 5]

        if self.stall_guard:
            pitch_cmd_rps = np.where(
                (v < af.stall_speed_mps) & (pitch_cmd_rps > 0), 0.0, pitch_cmd_rps
            )
        # A command pushing past its limit is zeroed so the lift holds the angle there.
        pitch_cmd_rps = self._zero_past_limit(pitch_cmd_rps, gam, self.gamma_limit_rad)
        roll_rate = self._zero_past_limit(roll_cmd_rps, phi, self.bank_limit_rad)

        lift, drag, wind, dwdt, en_dw, cg, sg, cp, sp = self._aero(states, pitch_cmd_rps)
        ea_dw = cg * sp * dwdt[:, 0] + cg * cp * dwdt[:, 1] + sg * dwdt[:, 2]
        el_dw = -cp * dwdt[:, 0] + sp * dwdt[:, 1]
        v_den = np.maximum(v, _MIN_AIRSPEED_MPS)
        m = af.mass_kg

        out = np.empty_like(states)
        out[:, 0] = v * cg * sp + wind[:, 0]
        out[:, 1] = v * cg * cp + wind[:, 1]
        out[:, 2] = v * sg + wind[:, 2]
        out[:, 3] = -drag / m - g * sg - ea_dw
        out[:, 4] = roll_rate
        gamma_dot = (lift * np.cos(phi) / m - g * cg + en_dw) / v_den
        # Lift limits can leave a residual rate past the limit; zero it too (PHYSICS.md 4).
        out[:, 5] = self._zero_past_limit(gamma_dot, gam, self.gamma_limit_rad)
        out[:, 6] = (lift * np.sin(phi) / m + el_dw) / (v_den * cg)
        return out

    @staticmethod
    def _zero_past_limit(rate: np.ndarray, angle: np.ndarray, limit: float) -> np.ndarray:
        past = ((angle >= limit) & (rate > 0)) | ((angle <= -limit) & (rate < 0))
        return np.where(past, 0.0, rate)

    # ------------------------------------------------------------------ integration
    def _clip_angles(self, states: np.ndarray) -> np.ndarray:
        states[:, 4] = np.clip(states[:, 4], -self.bank_limit_rad, self.bank_limit_rad)
        states[:, 5] = np.clip(states[:, 5], -self.gamma_limit_rad, self.gamma_limit_rad)
        return states

    def step_commands(
        self, states: np.ndarray, roll_cmd_rps: np.ndarray, pitch_cmd_rps: np.ndarray
    ) -> np.ndarray:
        """One RL step (dt_s) of states (n, 7) under held rate commands (n,) in rad/s."""
        x = np.array(states, dtype=np.float64, copy=True)
        if x.ndim != 2 or x.shape[1] != N_STATE:
            raise ValueError(f"states must have shape (n, 7), got {x.shape}")
        h = self.h_s
        for _ in range(self.n_substeps):
            k1 = self.derivatives(x, roll_cmd_rps, pitch_cmd_rps)
            k2 = self.derivatives(x + 0.5 * h * k1, roll_cmd_rps, pitch_cmd_rps)
            k3 = self.derivatives(x + 0.5 * h * k2, roll_cmd_rps, pitch_cmd_rps)
            k4 = self.derivatives(x + h * k3, roll_cmd_rps, pitch_cmd_rps)
            x = self._clip_angles(x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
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
