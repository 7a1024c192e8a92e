"""A scripted thermalling pilot: the check that the task is solvable (docs/physics.md section 6).

## Description

Three rules, each choosing the command whose one-step result lands nearest a target:

- roll: outside ``capture_radius_m`` of the thermal centre, bank toward it (target bank
  ``steer_gain * psi_therm``, limited to the bank limit); inside it, circle right at
  ``circle_bank_deg``.
- pitch: move the flight-path angle toward
  ``gamma_base_deg + gamma_per_mps_deg * (V_a - v_ref_mps)``, with the airspeed anticipated one
  step ahead (``V_a - g sin(gamma) dt``) because with 10 deg/s flight-path steps the airspeed
  otherwise oscillates.

It needs no learning and no wind knowledge beyond the centre's position, as the learners have.

## Arguments

- ``state``: full glider state (7,), box frame (see :mod:`soarbench.physics.glider`)
- ``centre_xy``: thermal centre ``(x_m, y_m)``
- ``params``: ``soarbench.env.EnvParams`` (or any object with its fields)
- keyword constants: see the signature of :func:`expert_action`

## Returns

The action index ``3 * roll_index + pitch_index`` (0..8).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from soarbench.physics import libm

# The keyword constants of expert_action and the sign each must have ("positive" or "any"). Their
# values live in one place, conf/agent/expert.yaml (agent.params), checked by soarbench.build.check.
EXPERT_CONSTANTS = {
    "capture_radius_m": "positive",
    "circle_bank_deg": "any",
    "steer_gain": "any",
    "gamma_base_deg": "any",
    "gamma_per_mps_deg": "any",
    "v_ref_mps": "positive",
}


def _closest_command(angle_rad: float, target_rad: float, rate_rps: float, limit_rad: float) -> int:
    """Index 0, 1, 2 (-, 0, +) of the rate command whose clipped one-step angle is nearest."""
    reached = np.clip(angle_rad + rate_rps * np.array([-1.0, 0.0, 1.0]), -limit_rad, limit_rad)
    miss = np.abs(reached - target_rad)
    # Prefer holding (index 1) on ties, then the lower index.
    order = np.array([1, 0, 2])
    return int(order[np.argmin(miss[order])])


def expert_action(
    state: np.ndarray,
    centre_xy: Any,
    params: Any,
    *,
    capture_radius_m: float,
    circle_bank_deg: float,
    steer_gain: float,
    gamma_base_deg: float,
    gamma_per_mps_deg: float,
    v_ref_mps: float,
) -> int:
    """Action (0..8) of the scripted pilot at full state (7,); see the module docstring."""
    x_m, y_m, _, airspeed_mps, bank_rad, gamma_rad, heading_rad = np.asarray(state, float)
    east, north = centre_xy[0] - x_m, centre_xy[1] - y_m
    r_therm_m = float(libm.hypot(east, north))
    psi_therm = float(np.pi - np.mod(np.pi - (libm.atan2(east, north) - heading_rad), 2 * np.pi))

    bank_limit = np.deg2rad(params.bank_limit_deg)
    if r_therm_m <= capture_radius_m:
        bank_target = np.deg2rad(circle_bank_deg)
    else:
        bank_target = float(np.clip(steer_gain * psi_therm, -bank_limit, bank_limit))
    roll_index = _closest_command(
        bank_rad, bank_target, np.deg2rad(params.roll_rate_cmd_dps) * params.dt_s, bank_limit
    )

    v_next = airspeed_mps - params.g_mps2 * math.sin(gamma_rad) * params.dt_s  # C library
    gamma_limit = np.deg2rad(params.gamma_limit_deg)
    gamma_target = np.deg2rad(gamma_base_deg + gamma_per_mps_deg * (v_next - v_ref_mps))
    pitch_index = _closest_command(
        gamma_rad,
        float(np.clip(gamma_target, -gamma_limit, gamma_limit)),
        np.deg2rad(params.pitch_rate_cmd_dps) * params.dt_s,
        gamma_limit,
    )
    return 3 * roll_index + pitch_index
