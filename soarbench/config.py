"""Typed configuration schemas: the single description of every config value.

Hydra composes YAML from ``soarbench/conf/`` onto these dataclasses (registered in its ConfigStore
by :func:`register_configs`), so an unknown key or a wrong type fails at composition. Ranges are
checked in code by :func:`validate` before any job starts. Every field has a one-line doc; a field
marked DECISION is a choice the paper does not make (the README's "Where the paper is silent" table
lists them with their defaults).

Modules never read these objects directly: the runner turns them into plain constructor arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


@dataclass
class ThermalConfig:
    """The wind field (PHYSICS.md section 2)."""

    kind: str = "toroidal"  # "toroidal" (Lawrance & Sukkarieh 2011) or "none" (still air)
    w_core_mps: float = 3.0  # core updraft speed at the thermal's centre height (paper 7.1)
    radius_m: float = 100.0  # major radius R of the torus (paper 7.1)
    k: float = 100.0  # elliptical factor; large k makes the field a vertical column (paper 7.1)
    centre_x_m: float = 150.0  # thermal centre, east (DECISION: the middle of the box)
    centre_y_m: float = 150.0  # thermal centre, north (DECISION: the middle of the box)
    centre_alt_m: float = 150.0  # thermal centre height (DECISION; immaterial for k = 100)


@dataclass
class AirframeConfig:
    """The glider platform: the paper's Appendix Table 3 (RnR SBXC)."""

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
    max_bank_deg: float = 60.0  # platform maximum roll angle (never reached: env limit is 45)
    max_climb_angle_deg: float = 50.0  # maximum air-relative climb angle
    stall_speed_mps: float = 9.54  # stall speed (1-g stall at CL = 1.0)
    max_airspeed_mps: float = 36.6  # maximum allowable airspeed


@dataclass
class EnvConfig:
    """The soaring task: box, actions, limits, reward and episode ends (PHYSICS.md sections 4-5)."""

    box_m: float = 300.0  # side of the cubic flight box (x, y, altitude in [0, box_m])
    dt_s: float = 1.0  # one RL step (DERIVED from the paper's 5.50 J/kg per timestep)
    substep_s: float = 0.05  # RK4 substep inside a step (DECISION)
    roll_rate_cmd_dps: float = 30.0  # roll-rate command magnitude (the platform maximum)
    pitch_rate_cmd_dps: float = 10.0  # flight-path-rate command magnitude (DECISION)
    bank_limit_deg: float = 45.0  # bank saturation (paper 7.2)
    gamma_limit_deg: float = 50.0  # flight-path-angle saturation (paper 7.2)
    stall_guard: bool = True  # zero a pitch-up command while below stall speed (DECISION)
    rho_kgpm3: float = 1.225  # air density, constant (DECISION)
    g_mps2: float = 9.81  # gravity
    start_xy_min_m: float = 20.0  # start x, y drawn uniformly from [min, max] (DECISION)
    start_xy_max_m: float = 280.0
    start_alt_min_m: float = 50.0  # start altitude drawn uniformly from [min, max] (DECISION)
    start_alt_max_m: float = 250.0
    start_airspeed_mps: float = 15.0  # start airspeed, wings level, heading at the centre (DECISION)
    stall_penalty_frac: float = 0.25  # r_stall = -frac * v_stall^2 / 2 (paper eq. 24)
    crash_penalty_mult: float = 2.0  # r_crash = -mult * E_max / m (paper eq. 25)


@dataclass
class GPConfig:
    """Gaussian-process value function (paper section 3, eq. 8)."""

    name: str = "default"  # label of the hyperparameter set (and where it came from)
    # order: r_therm (m), psi_therm (rad), V_a (m/s), roll_cmd, pitch_cmd (DECISION until fitted)
    length_scales: list[float] = field(default_factory=lambda: [25.0, 0.8, 3.0, 0.8, 0.8])
    signal_var: float = 1.0e6  # sigma_f^2 in (J/kg)^2 (DECISION: sigma_f = 1000 J/kg)
    noise_var: float = 900.0  # sigma_n^2 in (J/kg)^2 (DECISION: sigma_n = 0.03 sigma_f)
    check_every: int = 0  # refactor from scratch and compare every K adds (0: never)


@dataclass
class AgentConfig:
    """A learner or reference policy (paper sections 2, 4-6; DESIGN.md section 2)."""

    name: str = MISSING  # config name: egp_full, igp_full, egp_greedy, sparse_egp, epsilon_greedy, ...
    kind: str = "gp_sarsa"  # "gp_sarsa" (Algorithm 1), "random" or "expert" (reference policies)
    selection: str = "energy"  # "energy" (w_e, eqs. 17-19), "time" (w_t, eq. 15) or "epsilon"
    rollout: str = "full"  # "full" (eq. 12), "greedy" (eq. 20) or "none"
    gp_kind: str = "exact"  # "exact" or "sparse" (Csato-Opper, section 6.2)
    alpha: float = 0.5  # SARSA step size (DECISION: chosen by sweep)
    gamma: float = 0.9  # discount (DECISION: chosen by sweep)
    lam: float = 0.8  # trace decay lambda (DECISION: chosen by sweep)
    epsilon: float = 0.01  # epsilon-greedy exploration rate (paper 8)
    tau_steps: float = 100.0  # time-weight constant tau (eq. 15)
    time_clock: str = "episode"  # w_t clock: "episode" (restarts) or "trial" (DECISION)
    gamma_r: float = 0.5  # rollout discount (DECISION)
    gamma_thres: float = 0.2  # rollout depth threshold: p = max k with gamma_r^k > thres (DECISION)
    level_gain: str = "joint"  # "joint" gain of each level or "sum" of single gains (DECISION)
    sparse_budget: int = 1000  # basis-vector budget of the sparse GP (paper 8)
    beta_tol: float | None = None  # novelty threshold; None means sigma_n^2 (paper 8)
    sparse_score: str = "loo"  # deletion score: "loo" |alpha_i|/(K^-1)_ii (DECISION)
    params: dict[str, Any] = field(default_factory=dict)  # extra constants of reference policies


@dataclass
class ExperimentConfig:
    """The protocol: how many episodes, how long each may last."""

    name: str = "paper"  # preset label
    episodes: int = 50  # episodes per trial (paper 8)
    max_steps: int = 500  # step cap per episode, logged as timeout (DECISION)


@dataclass
class RunConfig:
    """The root config of one job."""

    seed: int = 0  # trial seed: start states and every generator derive from it
    agent: AgentConfig = field(default_factory=AgentConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    thermal: ThermalConfig = field(default_factory=ThermalConfig)
    airframe: AirframeConfig = field(default_factory=AirframeConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    runs_dir: str = "runs"  # root of the run database
