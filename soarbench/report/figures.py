"""The report's figures (paper Figures 4-9), drawn with matplotlib's Agg backend.

### Description
- Figures 4-6: a curve table (``tables.curve_table``) per metric: the centre line at every
  episode, the interval as error bars where ``show_interval`` is set. Reference policies are
  dashed and labelled "(not learning)". The figure draws the table's numbers and nothing else.
- Figure 7: the learned value at the best action, max over the 9 actions of Q (the GP's
  posterior mean at [r, psi, V_a, roll_cmd, pitch_cmd]), over distance and bearing to the thermal
  centre at fixed airspeeds (paper section 8.2: 10, 20, 30 and 36.6 m/s).
- Figures 8 and 9: 3-D and top views of chosen episodes of one trial, with the thermal drawn as
  its core axis and a ring of its radius R.

### Statistics stay apart
No function here computes a statistic: they take the tables of ``tables.py`` (or, for Figure 7,
a value grid from :func:`value_grid`) and return a ``matplotlib.figure.Figure``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from soarbench.config import THERMAL_FIELDS_READ  # noqa: E402

FIG7_AIRSPEEDS_MPS = (10.0, 20.0, 30.0, 36.6)  # paper Figure 7: 10 m/s steps up to V_max
COMMANDS = np.array([(r, p) for r in (-1, 0, 1) for p in (-1, 0, 1)], float)  # action = 3 r + p


def curve_figure(curves: pd.DataFrame, ylabel: str, title: str) -> Figure:
    """Figures 4-6 from a curve table (one row per group and episode)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for i, (name, c) in enumerate(curves.groupby("algorithm", sort=False)):
        ref = c["role"].iloc[0] == "reference"
        colour = f"C{i % 10}"
        ax.plot(c["episode"], c["centre"], ls="--" if ref else "-", color=colour, lw=1.4,
                label=name, gid=f"centre:{name}")
        bars = c[c["show_interval"] & c["ci_lo"].notna()]
        if len(bars):
            yerr = np.vstack([bars["centre"] - bars["ci_lo"], bars["ci_hi"] - bars["centre"]])
            eb = ax.errorbar(bars["episode"], bars["centre"], yerr=yerr, fmt="none",
                             ecolor=colour, capsize=2.5, lw=1.0)
            eb.set_label(f"_interval:{name}")
    stat = curves["statistic"].iloc[0]
    names = {"t": "95 % Student-t", "bootstrap": "95 % bootstrap (BCa)"}
    interval = names[curves["interval"].iloc[0]]
    ax.set_xlabel("episode")
    # whole episodes only (no tick at 1.2 on a 2-episode run); otherwise matplotlib's default
    # locator (AutoLocator's nbins and steps), so the 50-episode figures keep their ticks
    ax.xaxis.set_major_locator(MaxNLocator(nbins="auto", steps=[1, 2, 2.5, 5, 10], integer=True))
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}\n{stat} over trials, {interval} intervals", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def value_grid(q_values, r_m: np.ndarray, psi_rad: np.ndarray, airspeed_mps: float) -> np.ndarray:
    """max over the 9 actions of Q at each (bearing, distance): shape (len(psi_rad), len(r_m)).

    ``q_values(rel_states (m, 3)) -> (m, 9)``, rel_states columns [r_therm_m, psi_therm_rad,
    airspeed_mps] (the agent's ``q_values``, or :func:`gp_q_values`); one batched call.
    """
    rr, pp = np.meshgrid(r_m, psi_rad)  # (n_psi, n_r)
    rel = np.column_stack([rr.ravel(), pp.ravel(), np.full(rr.size, airspeed_mps)])
    return np.asarray(q_values(rel)).max(axis=1).reshape(rr.shape)


def gp_q_values(gp, prior_mean: float = 0.0):
    """q_values of a GP over the 5-D input [r, psi, V_a, roll_cmd, pitch_cmd]: its posterior mean
    at every (state, action) plus the prior mean m0 (the GP models y - m0: ``gp.prior_mean``),
    (m, 9) for m states (column a is action a)."""
    def q(rel: np.ndarray) -> np.ndarray:
        X = np.hstack([np.repeat(rel, len(COMMANDS), axis=0), np.tile(COMMANDS, (len(rel), 1))])
        mean = np.asarray(gp.predict(X)[0]).reshape(len(rel), len(COMMANDS))
        return mean + prior_mean if prior_mean else mean
    return q


def value_figure(grids: dict[float, np.ndarray], r_m: np.ndarray, psi_rad: np.ndarray,
                 title: str) -> Figure:
    """Figure 7: one panel per airspeed, a shared colour scale."""
    fig, axes = plt.subplots(1, len(grids), figsize=(3.2 * len(grids) + 1.0, 3.6), squeeze=False,
                             sharey=True, layout="constrained")
    vals = np.concatenate([g.ravel() for g in grids.values()])
    vmin, vmax = float(np.min(vals)), float(np.max(vals))
    for ax, (v, g) in zip(axes[0], grids.items(), strict=True):
        # the grid is uniform, so an image (one cell per grid point) is exact and fast to save
        dr, dp = (r_m[-1] - r_m[0]) / (len(r_m) - 1), np.degrees(psi_rad[-1] - psi_rad[0]) / (
            len(psi_rad) - 1)
        extent = (r_m[0] - dr / 2, r_m[-1] + dr / 2, np.degrees(psi_rad[0]) - dp / 2,
                  np.degrees(psi_rad[-1]) + dp / 2)
        mesh = ax.imshow(g, origin="lower", extent=extent, aspect="auto", vmin=vmin, vmax=vmax,
                         cmap="viridis", interpolation="nearest")
        mesh.set_gid(f"value:{v}")
        ax.set_title(f"V = {v:g} m/s", fontsize=10)
        ax.set_xlabel("distance to centre (m)")
    axes[0, 0].set_ylabel("bearing of the thermal centre (deg)")
    fig.colorbar(mesh, ax=list(axes[0]), label="max_a Q (J/kg)")
    fig.suptitle(title, fontsize=10)
    return fig


def _thermal_ring(thermal: dict, n: int = 96) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 2 * np.pi, n)
    return (thermal["centre_x_m"] + thermal["radius_m"] * np.sin(t),
            thermal["centre_y_m"] + thermal["radius_m"] * np.cos(t))


def flight_path(steps: pd.DataFrame, episode: int, starts: pd.DataFrame | None) -> pd.DataFrame:
    """x_m, y_m, alt_m of one episode: its start state, then the state after each step.

    The step log holds states after each transition (docs/design.md section 4); the start comes from
    the episode table's start_*_m columns when given.
    """
    s = steps[steps["episode"] == episode].sort_values("step")[["x_m", "y_m", "alt_m"]]
    if starts is not None:
        row = starts[starts["episode"] == episode]
        if len(row):
            first = pd.DataFrame({"x_m": row["start_x_m"].to_numpy(),
                                  "y_m": row["start_y_m"].to_numpy(),
                                  "alt_m": row["start_alt_m"].to_numpy()})
            s = pd.concat([first, s], ignore_index=True)
    return s.reset_index(drop=True)


def trajectory_figures(steps: pd.DataFrame, episodes: list[int], thermal: dict, box_m: float,
                       title: str, starts: pd.DataFrame | None = None) -> tuple[Figure, Figure]:
    """Figures 8 (3-D) and 9 (top view) of the chosen episodes of one trial.

    steps: the trial's step log (episode, step, x_m, y_m, alt_m, termination); starts: its
    episode table (episode, start_x_m, start_y_m, start_alt_m) or None. thermal: dict with
    kind, centre_x_m, centre_y_m, radius_m (the config's thermal fields; the ring is radius R,
    where the updraft falls to zero; a kind that reads no radius, still air, has no ring).
    """
    fig3 = plt.figure(figsize=(4.2 * len(episodes), 4.4))
    fig2, axes2 = plt.subplots(1, len(episodes), figsize=(3.8 * len(episodes), 4.0),
                               squeeze=False)
    ring_x, ring_y = _thermal_ring(thermal)
    # still air (thermal=none) has no core and no ring: only its centre, the relative state's
    # anchor, is marked
    torus = "radius_m" in THERMAL_FIELDS_READ.get(str(thermal.get("kind", "toroidal")),
                                                  ("radius_m",))
    for j, ep in enumerate(episodes):
        log = steps[steps["episode"] == ep].sort_values("step")
        end = str(log["termination"].iloc[-1]) if len(log) else ""
        head = f"episode {ep}: {len(log)} steps, {end or 'no end'}"
        s = flight_path(steps, ep, starts)
        ax = fig3.add_subplot(1, len(episodes), j + 1, projection="3d")
        ax.plot(s["x_m"], s["y_m"], s["alt_m"], color="C0", lw=1.2, gid=f"path:{ep}")
        for h in np.linspace(0, box_m, 4) if torus else ():
            ax.plot(ring_x, ring_y, np.full_like(ring_x, h), color="C3", lw=0.6, alpha=0.5)
        ax.plot([thermal["centre_x_m"]] * 2, [thermal["centre_y_m"]] * 2, [0, box_m], color="C3",
                lw=1.0, ls=":", gid="thermal:core" if torus else "thermal:anchor")
        if len(s):
            ax.scatter([s["x_m"].iloc[0]], [s["y_m"].iloc[0]], [s["alt_m"].iloc[0]], color="k",
                       s=12)
        ax.set(xlim=(0, box_m), ylim=(0, box_m), zlim=(0, box_m), xlabel="x east (m)",
               ylabel="y north (m)", zlabel="altitude (m)")
        ax.set_title(head, fontsize=9)
        a2 = axes2[0, j]
        a2.plot(s["x_m"], s["y_m"], color="C0", lw=1.2, gid=f"path:{ep}")
        if torus:
            a2.plot(ring_x, ring_y, color="C3", lw=0.8, gid="thermal:ring")
        a2.plot([thermal["centre_x_m"]], [thermal["centre_y_m"]], "C3+", ms=8)
        if len(s):
            a2.plot([s["x_m"].iloc[0]], [s["y_m"].iloc[0]], "ko", ms=3)
        a2.set(xlim=(0, box_m), ylim=(0, box_m), aspect="equal", xlabel="x east (m)",
               ylabel="y north (m)")
        a2.set_title(head, fontsize=9)
    marks = ("thermal core axis and radius R in red" if torus else
             "still air: the red axis is the centre the relative state is measured from")
    fig3.suptitle(f"{title}: flight paths ({marks}; start dot)", fontsize=10)
    fig2.suptitle(f"{title}: top view", fontsize=10)
    fig2.tight_layout()
    return fig3, fig2


def save(fig: Figure, out_dir: Path, name: str) -> list[Path]:
    """PNG and PDF of one figure; closes it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.pdf"]
    fig.savefig(paths[0], dpi=130)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths
