"""Wind fields: the toroidal thermal of Lawrance & Sukkarieh (JGCD 2011) and still air.

## Description

A thermal is a torus of rising air: a core updraft surrounded by a ring of slow sink, with an
outflow above its centre height and an inflow below it (docs/physics.md section 2, paper 7.1).
With the paper's elliptical factor k = 100 the field is in effect a vertical column, so the updraft
depends on the horizontal distance d from the core only:
``w_up(d) = w_core sin(pi d / R) / (pi d / R)`` (3.00, 2.70, 1.91, 0.90, 0.00, -0.65, 0.00 m/s at
d = 0, 25, 50, 75, 100, 143, 200 m).

## Frame

Everything here is in the box frame: position ``[x_m, y_m, alt_m]`` (x east, y north, altitude
up) and wind ``W = [east, north, up]`` in m/s. The source equations are written in NED
(z down); the conversion is exact: ``Z_ned = -(alt - alt_c)``, ``W_z,ned = -w_up``, and the
radial wind is frame-independent. The Jacobian is ``J[i, j] = dW_i / dx_j`` in the same frame,
in 1/s.

## Equations (box frame, s = alt - alt_c, u = d / R, sinc(x) = sin(pi x) / (pi x))

- active region: ``d^2 + (2 s / k)^2 <= (2 R)^2``; zero wind outside
- height taper: ``T(s) = 0.5 (1 + cos(pi s / (k R)))``
- updraft: ``w_up = w_core T(s) sinc(u)``
- radial (outward) wind: ``W_r = -W_z,ned Z_ned / (k^2 (d - R))``
  ``= w_core T(s) s sinc(u - 1) / (k^2 d)``; the second form divides out the removable
  singularity at d = R.
  At d = 0 the direction is undefined; there the horizontal wind and its horizontal derivatives are
  set to zero (a measure-zero choice; |W_r| < 1e-3 m/s for k = 100 anyway).

## Arguments

- ``w_core_mps``: core updraft at the centre height (paper: 3 m/s)
- ``radius_m``: major radius R (paper: 100 m)
- ``k``: elliptical factor (paper: 100)
- ``centre_m``: thermal centre ``(x_m, y_m, alt_m)`` in the box frame (default the box middle)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

# Compiled once per machine and cached beside the source; numpy's error model (inf/nan, no
# exceptions) and no fast-math, so the arithmetic is IEEE as in plain numpy.
JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
# Helpers called once per state from the compiled loops: inlined into their callers (numba IR),
# so a call passes no array structs and takes no reference counts (a third of an RK4 step).
JIT_INLINE: dict[str, Any] = JIT | {"inline": "always"}

# Below this horizontal distance (m) the radial direction is treated as undefined.
_AXIS_EPS_M = 1e-9
# Below this |x| the sinc derivative uses its Taylor series (cancellation otherwise).
_SINC_EPS = 1e-4

# Wind kinds understood by the compiled glider model (glider.py), with their parameter vectors.
# A new kind: its number here, its branch in wind_at, a class whose jit_params() returns both
# (README, "Adding a thermal model or an airframe"); a kind wind_at lacks is refused, not still air.
WIND_NONE = 0  # no parameters
WIND_TOROIDAL = 1  # [w_core_mps, radius_m, k, centre_x_m, centre_y_m, centre_alt_m]


@njit(**JIT)
def _sinc(x: float) -> tuple[float, float]:
    """Normalised sinc sin(pi x) / (pi x) and its derivative."""
    y = np.pi * (1.0e-20 if x == 0.0 else x)
    sinc = np.sin(y) / y
    if abs(x) < _SINC_EPS:  # the exact form cancels near 0; its Taylor series is -pi^2 x / 3
        return sinc, -(np.pi**2) * x / 3.0
    return sinc, (np.cos(np.pi * x) - sinc) / x


@njit(**JIT)
def toroidal_wind_at(px, py, pz, p, wind, jac) -> None:
    """Wind (3,) and Jacobian (3, 3) of the toroidal thermal ``p`` at one point, written in place.

    ``p`` = [w_core_mps, radius_m, k, centre_x_m, centre_y_m, centre_alt_m] (``WIND_TOROIDAL``).
    """
    wc, big_r, k = p[0], p[1], p[2]
    dx, dy, s = px - p[3], py - p[4], pz - p[5]
    d = np.hypot(dx, dy)
    wind[:] = 0.0
    jac[:, :] = 0.0
    if d**2 + (2.0 * s / k) ** 2 > (2.0 * big_r) ** 2:  # outside the active region: still air
        return
    arg = np.pi * s / (k * big_r)
    taper = 0.5 * (1.0 + np.cos(arg))
    dtaper_ds = -0.5 * np.sin(arg) * np.pi / (k * big_r)
    sinc_u, dsinc_u = _sinc(d / big_r)
    sinc_u1, dsinc_u1 = _sinc(d / big_r - 1.0)
    wind[2] = wc * taper * sinc_u
    dwup_ds = wc * dtaper_ds * sinc_u
    jac[2, 2] = dwup_ds
    if d < _AXIS_EPS_M:  # on the axis the radial direction is undefined: no horizontal terms
        return
    cos_t = dx / d  # radial unit vector, east
    sin_t = dy / d  # radial unit vector, north
    dwup_dd = wc * taper * dsinc_u / big_r
    # Radial wind F(d, s) = c(s) * g(d), c = wc T s / k^2, g = sinc(u - 1) / d.
    c = wc * taper * s / k**2
    dc_ds = wc * (taper + s * dtaper_ds) / k**2
    g = sinc_u1 / d
    dg_dd = dsinc_u1 / (big_r * d) - sinc_u1 / d**2
    f_r = c * g
    df_dd = c * dg_dd
    df_ds = dc_ds * g
    f_over_d = f_r / d
    wind[0] = f_r * cos_t
    wind[1] = f_r * sin_t
    # Horizontal block of a radial field F(d) e_r: F' e_r e_r^T + (F / d) (I - e_r e_r^T).
    jac[0, 0] = df_dd * cos_t * cos_t + f_over_d * sin_t * sin_t
    jac[0, 1] = (df_dd - f_over_d) * cos_t * sin_t
    jac[1, 0] = jac[0, 1]
    jac[1, 1] = df_dd * sin_t * sin_t + f_over_d * cos_t * cos_t
    jac[0, 2] = df_ds * cos_t
    jac[1, 2] = df_ds * sin_t
    jac[2, 0] = dwup_dd * cos_t
    jac[2, 1] = dwup_dd * sin_t


@njit(**JIT_INLINE)
def wind_at(kind, p, px, py, pz, wind, jac) -> None:
    """Wind and Jacobian of a field of ``kind`` (WIND_*) with parameters ``p``, in place.

    One branch per WIND_* kind; a kind without one raises (:func:`check_wind_kind` turns that
    into one line naming the kind), never flies as still air."""
    if kind == WIND_TOROIDAL:
        toroidal_wind_at(px, py, pz, p, wind, jac)
    elif kind == WIND_NONE:  # element by element: slice assignments cost more than the rest
        for a in range(3):
            wind[a] = 0.0
            for b in range(3):
                jac[a, b] = 0.0
    else:
        raise ValueError("wind kind without a branch in soarbench.physics.thermal.wind_at")


@njit(**JIT)
def _wind_batch(kind, p, pos):
    n = pos.shape[0]
    wind = np.zeros((n, 3))
    jac = np.zeros((n, 3, 3))
    for i in range(n):
        wind_at(kind, p, pos[i, 0], pos[i, 1], pos[i, 2], wind[i], jac[i])
    return wind, jac


def check_wind_kind(kind: int, params: np.ndarray) -> None:
    """Raise ValueError (one line) unless the compiled :func:`wind_at` has a branch for ``kind``
    (a field's ``jit_params()``): the field is evaluated once, at the box origin."""
    try:
        _wind_batch(int(kind), np.ascontiguousarray(params, dtype=np.float64), np.zeros((1, 3)))
    except ValueError:
        raise ValueError(f"wind kind {kind} has no branch in soarbench.physics.thermal.wind_at "
                         "(the compiled dispatch the glider flies): add one") from None


def _as_points(pos_m: np.ndarray) -> np.ndarray:
    pos = np.asarray(pos_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos_m must have shape (n, 3), got {pos.shape}")
    return np.ascontiguousarray(pos)


class ToroidalThermal:
    """Toroidal thermal (docs/physics.md section 2); see the module docstring."""

    def __init__(
        self,
        w_core_mps: float = 3.0,
        radius_m: float = 100.0,
        k: float = 100.0,
        centre_m: tuple[float, float, float] = (150.0, 150.0, 150.0),
    ) -> None:
        if radius_m <= 0 or k <= 0:
            raise ValueError("radius_m and k must be positive")
        self.w_core_mps = float(w_core_mps)
        self.radius_m = float(radius_m)
        self.k = float(k)
        self.centre_m = np.asarray(centre_m, dtype=np.float64).reshape(3)

    def __repr__(self) -> str:
        c = tuple(float(v) for v in self.centre_m)
        return (
            f"ToroidalThermal(w_core_mps={self.w_core_mps}, radius_m={self.radius_m}, "
            f"k={self.k}, centre_m={c})"
        )

    def jit_params(self) -> tuple[int, np.ndarray]:
        """(WIND_TOROIDAL, parameter vector) for the compiled glider model."""
        return WIND_TOROIDAL, np.concatenate([[self.w_core_mps, self.radius_m, self.k],
                                              self.centre_m])

    def w_up(self, pos_m: np.ndarray) -> np.ndarray:
        """Updraft (m/s, positive up) at each point of ``pos_m`` (n, 3)."""
        return self.wind(pos_m)[0][:, 2]

    def wind(self, pos_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wind ``W`` (n, 3) in m/s and its Jacobian ``J`` (n, 3, 3) in 1/s at ``pos_m`` (n, 3)."""
        return _wind_batch(*self.jit_params(), _as_points(pos_m))


class StillAir:
    """No wind anywhere: the same interface as :class:`ToroidalThermal`."""

    def __init__(self, centre_m: tuple[float, float, float] = (150.0, 150.0, 150.0)) -> None:
        # The centre only anchors the relative state [r_therm, psi_therm]; there is no thermal.
        self.centre_m = np.asarray(centre_m, dtype=np.float64).reshape(3)

    def __repr__(self) -> str:
        return f"StillAir(centre_m={self.centre_m.tolist()})"

    def w_up(self, pos_m: np.ndarray) -> np.ndarray:
        """Zero updraft (n,)."""
        return np.zeros(_as_points(pos_m).shape[0])

    def jit_params(self) -> tuple[int, np.ndarray]:
        """(WIND_NONE, no parameters) for the compiled glider model."""
        return WIND_NONE, np.zeros(0)

    def wind(self, pos_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Zero wind (n, 3) and zero Jacobian (n, 3, 3)."""
        n = _as_points(pos_m).shape[0]
        return np.zeros((n, 3)), np.zeros((n, 3, 3))
