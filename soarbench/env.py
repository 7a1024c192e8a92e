"""The thermal-soaring task as a Gymnasium env (paper section 7, docs/physics.md sections 4-5).

## Description

A glider starts somewhere in a 300 m cubic box holding one toroidal thermal and must gain enough
energy to leave through the top. Each step it chooses one of nine roll-rate x flight-path-rate
commands, held for ``dt_s`` (1 s). ``import soarbench`` registers the id
``soarbench/ThermalSoaring-v0`` with a lazy entry point, so
``gymnasium.make("soarbench/ThermalSoaring-v0")`` gives the paper's setting and only then loads
this module and the compiled physics.

## Action space

``Discrete(9)``: ``a = 3 * roll_index + pitch_index``, each index 0, 1, 2 for -, 0, +; roll rate
+-30 deg/s, flight-path rate +-2.5 deg/s (a DECISION, docs/physics.md section 4: the tuning sweep in
docs/tuning chose 2.5 over the earlier 10, ``pitch_rate_cmd_dps``). Bank saturates at +-45 deg and
the flight-path angle at +-50 deg; with ``stall_guard`` no command asks a glider below stall speed
to climb.

## Observation space

``Box([0, -pi, 0], [r_max + 100 dt, pi, 100], float64)`` (r_max: distance from the centre to
the farthest box corner; the last state may lie one step outside the box): the relative state of
paper eq. 27, ``[r_therm_m, psi_therm_rad, airspeed_mps]``: horizontal distance to the thermal
centre, bearing of the centre relative to the heading in (-pi, pi] (positive: the centre lies to
the right), and airspeed. The full glider state (box frame, see
:mod:`soarbench.physics.glider`) is in ``info["state"]``.

## Rewards

``r = (e_after - e_before) + stall * r_stall + crash * r_crash`` (paper eqs. 24-26; eq. 26's
``E_i / m`` is read as the specific energy gained in the step, as section 7.3's text defines the
reward and section 8's -5.5 J/kg per step confirms, not the energy level), with the
specific energy ``e = g h + V_a^2 / 2`` (J/kg), ``r_stall = -stall_penalty_frac * v_stall^2 / 2``
(-11.38 J/kg) when ``V_a < v_stall`` at the end of the step (recoverable), and
``r_crash = -crash_penalty_mult * E_max / m`` (-7225.56 J/kg), ``E_max / m = g box + v_max^2 / 2``.

## Starting state

``x, y ~ U[20, 280] m``, ``h ~ U[50, 250] m``, 15 m/s, wings level, level flight path, heading at
the thermal centre; drawn from ``numpy.random.default_rng([seed, episode])`` alone, so every agent
sees the same start for the same (seed, episode). ``reset(seed=s, options={"episode": k})`` gives
episode k (1-based) of trial s; ``reset(seed=s)`` starts trial s at episode 1; ``reset()`` moves
to the next episode of the current trial (the first trial seed, if none is given, comes from the
env's own generator).

## Episode end

Checked on the state at the end of each step, first match wins: ``crash`` (h <= 0, terminated,
r_crash applies), ``success`` (h >= box, out through the top, terminated), ``lateral`` (x or y
outside [0, box], terminated), ``timeout`` (``max_steps`` steps, truncated).
``info["termination"]`` names it ('' while the episode runs).

## Arguments

- ``thermal``: wind field (default :class:`ToroidalThermal` with the paper's values)
- ``airframe``: :class:`Airframe` (default the SBXC of the paper's Table 3)
- ``params``: :class:`EnvParams` (default the values of docs/physics.md)
- ``max_steps``: step cap per episode (default 500)
- ``render_mode``: None or ``"rgb_array"``

``gymnasium.make(ENV_ID, max_episode_steps=K)`` sets the env's own step cap to K (the
registration adds :class:`StepCapFromTimeLimit` outside Gymnasium's ``TimeLimit``), so an episode
cut at K steps ends as ``timeout`` like one cut at the env's own cap.

## Rendering

``render_mode="rgb_array"``: ``render()`` returns an (H, W, 3) uint8 top view of the box: the
thermal's core axis and its ring of radius R (zero updraft), the track of the current episode, the
glider's position coloured by altitude, with episode, step and altitude written in. Drawn with
matplotlib's Agg canvas (no screen), so ``gymnasium.wrappers.RecordVideo`` records it.

## Info

``state`` (7,), ``energy_jpkg``, ``energy_max_jpkg``, ``alt_m``, ``box_m``, ``stall``, ``crash``,
``termination``, ``w_up_mps``, ``r_therm_m``, ``psi_therm_rad``, ``energy_gain_jpkg`` (0.0 at
reset).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from soarbench import ENV_ID  # noqa: F401  (re-exported: the id this env is registered under)
from soarbench.config import EnvConfig
from soarbench.physics import libm
from soarbench.physics.glider import (
    ACTION_COMMANDS,
    N_ACTIONS,
    Airframe,
    GliderModel,
    specific_energy_jpkg,
)
from soarbench.physics.thermal import ToroidalThermal

# How an episode ends (the episode table's `termination`; "" while it goes on).
TERMINATIONS = ("success", "crash", "lateral", "timeout")
# Upper bound of the observed airspeed (m/s): the box's whole potential energy turned into speed
# gives under 80 m/s, so no reachable state exceeds it (keeps the observation Box finite).
OBS_AIRSPEED_MAX_MPS = 100.0


# The task's constants: the schema's EnvConfig is their only definition (fields, units, defaults).
EnvParams = EnvConfig


def wrap_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Angle wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle_rad, dtype=np.float64), 2.0 * np.pi)


def relative_state(states: np.ndarray, centre_xy_m: np.ndarray) -> np.ndarray:
    """Relative state (..., 3) ``[r_therm_m, psi_therm_rad, airspeed_mps]`` of states (..., 7)."""
    states = np.asarray(states, dtype=np.float64)
    east = centre_xy_m[0] - states[..., 0]
    north = centre_xy_m[1] - states[..., 1]
    bearing = libm.atan2(east, north)  # compass bearing of the centre, clockwise from north
    return np.stack(
        [libm.hypot(east, north), wrap_pi(bearing - states[..., 6]), states[..., 3]], axis=-1
    )


class LookaheadModel:
    """The no-wind glider model for look-ahead rollouts, with the task's relative state.

    ``step(states (n, 7), actions (n,)) -> (n, 7)`` uses the same dynamics and limits as the env
    without wind; ``relative_state`` maps full states to ``[r_therm, psi_therm, V_a]``;
    ``action_commands`` (9, 2) holds (roll_cmd, pitch_cmd) in {-1, 0, +1} per action;
    ``state_box()`` bounds the GP input ``[r_therm, psi_therm, V_a, roll_cmd, pitch_cmd]``.
    """

    n_actions = N_ACTIONS

    def __init__(
        self, airframe: Airframe, params: EnvParams, centre_xy_m: tuple[float, float]
    ) -> None:
        self.airframe = airframe
        self.params = params
        self.centre_xy_m = np.asarray(centre_xy_m, dtype=np.float64).reshape(2)
        self.model = GliderModel(airframe, params, wind=None)
        self.action_commands = ACTION_COMMANDS.copy()

    def step(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """One no-wind step of states (n, 7) under actions (n,)."""
        return self.model.step(states, actions)

    def relative_state(self, states: np.ndarray) -> np.ndarray:
        """``[r_therm_m, psi_therm_rad, airspeed_mps]`` (n, 3) of states (n, 7)."""
        return relative_state(states, self.centre_xy_m)

    def state_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (5,), hi (5,)) of the GP input box (docs/design.md section 2)."""
        box = self.params.box_m
        corners = np.array([[0.0, 0.0], [0.0, box], [box, 0.0], [box, box]])
        r_max = float(np.max(np.hypot(*(corners - self.centre_xy_m).T)))
        lo = np.array([0.0, -np.pi, self.airframe.stall_speed_mps, -1.0, -1.0])
        hi = np.array([r_max, np.pi, self.airframe.max_airspeed_mps, 1.0, 1.0])
        return lo, hi


class SoaringEnv(gym.Env):
    """Glider in a thermal; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # 10 steps of 1 s per second

    def __init__(
        self,
        thermal: Any | None = None,
        airframe: Airframe | None = None,
        params: EnvParams | None = None,
        max_steps: int = 500,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: SoaringEnv renders only 'rgb_array'")
        if max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        self.thermal = ToroidalThermal() if thermal is None else thermal
        self.airframe = Airframe() if airframe is None else airframe
        self.params = EnvParams() if params is None else params
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self._track_xy_m: list[np.ndarray] = []  # positions of the current episode (rendering)
        self._canvas: Any = None  # the Agg figure, made on the first render()
        self.model = GliderModel(self.airframe, self.params, wind=self.thermal)
        self.centre_xy_m = np.asarray(self.thermal.centre_m, dtype=np.float64)[:2].copy()

        p, af = self.params, self.airframe
        self.energy_max_jpkg = p.g_mps2 * p.box_m + 0.5 * af.max_airspeed_mps**2
        self.stall_penalty_jpkg = -p.stall_penalty_frac * 0.5 * af.stall_speed_mps**2
        self.crash_penalty_jpkg = -p.crash_penalty_mult * self.energy_max_jpkg

        self.action_space = spaces.Discrete(N_ACTIONS)
        # The last state of an episode may lie one step's travel outside the box.
        r_max_m = self.lookahead_model().state_box()[1][0] + OBS_AIRSPEED_MAX_MPS * p.dt_s
        self.observation_space = spaces.Box(
            low=np.array([0.0, -np.pi, 0.0]),
            high=np.array([r_max_m, np.pi, OBS_AIRSPEED_MAX_MPS]),
            dtype=np.float64,
        )
        self.trial_seed: int | None = None
        self.episode = 0
        self.steps = 0
        self.state: np.ndarray | None = None
        self._done = True

    # ------------------------------------------------------------------ helpers
    def lookahead_model(self) -> LookaheadModel:
        """The no-wind model the agents roll out with."""
        return LookaheadModel(self.airframe, self.params, tuple(self.centre_xy_m))

    def start_state(self, seed: int, episode: int) -> np.ndarray:
        """Start state (7,) of episode ``episode`` of trial ``seed``, from (seed, episode) alone."""
        p = self.params
        rng = np.random.default_rng([int(seed), int(episode)])
        x_m, y_m = rng.uniform(p.start_xy_min_m, p.start_xy_max_m, size=2)
        alt_m = rng.uniform(p.start_alt_min_m, p.start_alt_max_m)
        heading = libm.atan2(self.centre_xy_m[0] - x_m, self.centre_xy_m[1] - y_m)
        heading_rad = float(np.mod(heading, 2.0 * np.pi))
        return np.array([x_m, y_m, alt_m, p.start_airspeed_mps, 0.0, 0.0, heading_rad])

    def observe_state(self, state: np.ndarray) -> tuple[np.ndarray, dict]:
        """(observation, info) the env returns at full state ``state`` (7,) mid-episode (no
        stall, no end, zero gain), without changing the env: for re-evaluating logged states."""
        state = np.asarray(state, dtype=np.float64)
        return (relative_state(state, self.centre_xy_m),
                self._info_at(state, False, False, "", 0.0))

    def _info(self, stall: bool, crash: bool, termination: str, gain_jpkg: float) -> dict:
        assert self.state is not None, "reset() first"
        return self._info_at(self.state, stall, crash, termination, gain_jpkg)

    def _info_at(self, s: np.ndarray, stall: bool, crash: bool, termination: str,
                 gain_jpkg: float) -> dict:
        rel = relative_state(s, self.centre_xy_m)
        return {
            "state": s.copy(),
            "energy_jpkg": float(specific_energy_jpkg(s, self.params.g_mps2)),
            "energy_max_jpkg": float(self.energy_max_jpkg),
            "alt_m": float(s[2]),
            "box_m": float(self.params.box_m),
            "stall": bool(stall),
            "crash": bool(crash),
            "termination": termination,
            "w_up_mps": float(self.thermal.w_up(s[None, :3])[0]),
            "r_therm_m": float(rel[0]),
            "psi_therm_rad": float(rel[1]),
            "energy_gain_jpkg": float(gain_jpkg),
        }

    def _obs(self) -> np.ndarray:
        assert self.state is not None, "reset() first"
        return relative_state(self.state, self.centre_xy_m)

    def episode_end(self, state: np.ndarray, steps: int) -> str:
        """Episode-end label after ``steps`` steps: crash, success, lateral, timeout or ''."""
        box = self.params.box_m
        if state[2] <= 0.0:
            return "crash"
        if state[2] >= box:
            return "success"
        if not (0.0 <= state[0] <= box and 0.0 <= state[1] <= box):
            return "lateral"
        if steps >= self.max_steps:
            return "timeout"
        return ""

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.trial_seed = int(seed)
            self.episode = 0
        elif self.trial_seed is None:
            self.trial_seed = int(self.np_random.integers(0, 2**31 - 1))
        options = options or {}
        episode = int(options.get("episode", self.episode + 1))
        if episode < 1:
            raise ValueError("options['episode'] counts from 1")
        self.episode = episode
        self.steps = 0
        self.state = self.start_state(self.trial_seed, episode)
        self._done = False
        self._track_xy_m = [self.state[:2].copy()]
        return self._obs(), self._info(False, False, "", 0.0)

    def step(self, action):
        if self.state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an int in 0..8, got {action!r}")
        g = self.params.g_mps2
        e_before = float(specific_energy_jpkg(self.state, g))
        self.state = self.model.step(self.state[None, :], np.array([int(action)]))[0]
        if not np.all(np.isfinite(self.state)):
            # a config with absurd magnitudes (a 1e300 m/s thermal, say) would otherwise log
            # NaN states and rewards as if they were a flight
            raise FloatingPointError(
                f"the glider's state is not finite after step {self.steps + 1} "
                f"({self.state.tolist()}): the thermal, airframe or env values are out of any "
                "physical range")
        self.steps += 1
        self._track_xy_m.append(self.state[:2].copy())
        e_after = float(specific_energy_jpkg(self.state, g))

        stall = bool(self.state[3] < self.airframe.stall_speed_mps)
        termination = self.episode_end(self.state, self.steps)
        crash = termination == "crash"
        gain = e_after - e_before
        reward = gain + stall * self.stall_penalty_jpkg + crash * self.crash_penalty_jpkg
        terminated = termination in ("crash", "success", "lateral")
        truncated = termination == "timeout"
        self._done = terminated or truncated
        info = self._info(stall, crash, termination, gain)
        return self._obs(), float(reward), terminated, truncated, info


    def episode_state(self) -> dict[str, Any]:
        """Where the env stands (trial, episode, step, glider state) as plain data, so a
        checkpoint taken mid-episode can put it back with :meth:`set_episode_state`."""
        return {"trial_seed": self.trial_seed, "episode": self.episode, "steps": self.steps,
                "state": None if self.state is None else [float(v) for v in self.state],
                "done": self._done, "track_xy_m": [list(map(float, p)) for p in self._track_xy_m]}

    def set_episode_state(self, d: dict[str, Any]) -> None:
        self.trial_seed = None if d["trial_seed"] is None else int(d["trial_seed"])
        self.episode, self.steps, self._done = int(d["episode"]), int(d["steps"]), bool(d["done"])
        self.state = None if d["state"] is None else np.array(d["state"], dtype=np.float64)
        self._track_xy_m = [np.array(p, dtype=np.float64) for p in d.get("track_xy_m", [])]

    def render(self) -> np.ndarray | None:
        """The top view as an (H, W, 3) uint8 array (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._canvas is None:
            self._canvas = _TopView(self.params.box_m, self.centre_xy_m,
                                    getattr(self.thermal, "radius_m", None))
        state = self.start_state(0, 1) if self.state is None else self.state
        track = np.array(self._track_xy_m) if self._track_xy_m else state[None, :2]
        return self._canvas.draw(track, state, self.episode, self.steps)

    def close(self) -> None:
        self._canvas = None
        super().close()


class _TopView:
    """A persistent matplotlib Agg figure of the box seen from above; ``draw`` updates it."""

    SIZE_PX = 480

    def __init__(self, box_m: float, centre_xy_m: np.ndarray, ring_radius_m: float | None):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle

        self.box_m = box_m
        dpi = 80
        fig = Figure(figsize=(self.SIZE_PX / dpi, self.SIZE_PX / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.1, 0.08, 0.85, 0.85))
        ax.set_xlim(0.0, box_m)
        ax.set_ylim(0.0, box_m)
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.plot(*centre_xy_m, marker="+", color="tab:red", markersize=12)  # the core axis
        if ring_radius_m is not None:
            ax.add_patch(Circle(tuple(centre_xy_m), ring_radius_m, fill=False, color="tab:red",
                                linestyle="--", linewidth=1.0))
        (self.track,) = ax.plot([], [], color="tab:blue", linewidth=1.5)
        (self.glider,) = ax.plot([], [], marker="o", markersize=8, linestyle="none")
        self.text = ax.set_title("")
        self.cmap = _altitude_colours()

    def draw(self, track_xy_m: np.ndarray, state: np.ndarray, episode: int, step: int
             ) -> np.ndarray:
        self.track.set_data(track_xy_m[:, 0], track_xy_m[:, 1])
        self.glider.set_data([state[0]], [state[1]])
        self.glider.set_color(self.cmap(float(np.clip(state[2] / self.box_m, 0.0, 1.0))))
        self.text.set_text(f"episode {episode}  step {step}  altitude {state[2]:.0f} m")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _altitude_colours():
    from matplotlib import colormaps

    return colormaps["viridis"]


class StepCapFromTimeLimit(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Makes ``gymnasium.make(..., max_episode_steps=K)`` set the env's own step cap to K.

    The registration puts this wrapper outside Gymnasium's ``TimeLimit``; it reads the limit from
    there and hands it to :class:`SoaringEnv`, so an episode cut at K steps is labelled
    ``timeout`` (``info["termination"]``, the episode table) instead of ending unnamed. Without a
    ``TimeLimit`` it changes nothing.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        limit = _time_limit_of(env)
        if limit is not None:
            soaring = env.unwrapped
            assert isinstance(soaring, SoaringEnv)
            asked = (soaring.spec.kwargs if soaring.spec is not None else {}).get("max_steps")
            if asked is not None and int(asked) != limit:
                raise ValueError(f"max_steps={asked} and max_episode_steps={limit} disagree: "
                                 "give one of them")
            if limit < 1:
                raise ValueError("max_episode_steps must be at least 1")
            soaring.max_steps = int(limit)


def _time_limit_of(env: gym.Env) -> int | None:
    """``max_episode_steps`` of the outermost ``TimeLimit`` around ``env``, or None."""
    from gymnasium.wrappers import TimeLimit

    while isinstance(env, gym.Wrapper):
        if isinstance(env, TimeLimit):
            return int(env._max_episode_steps)
        env = env.env
    return None
