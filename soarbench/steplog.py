"""The step log of one episode as column buffers, and the episode-table row made from it.

Shared by the GP agents' episode loop (:mod:`soarbench.runner`) and the deep-RL loop
(:mod:`soarbench.sb3_runner`), so every agent writes the same columns with the same meaning
(docs/design.md section 4). The state columns are ``info`` after the transition; the decision
columns belong to the decision that chose the action taken in it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from soarbench import store as st
from soarbench.agents import empty_decision

STATE_COLUMNS = ("x_m", "y_m", "alt_m", "airspeed_mps", "bank_rad", "gamma_rad", "heading_rad")
# decision record keys logged per step, with the value an agent that does not report one gets
DECISION_DEFAULTS = {k: v for k, v in empty_decision().items() if k != "n_train"}


class StepLog:
    """Column buffers for the transitions of one episode, turned into one Arrow table."""

    def __init__(self, run_id: str, episode: int, max_steps: int, commands: np.ndarray):
        self.run_id, self.episode, self.n = run_id, episode, 0
        self.commands = np.asarray(commands, dtype=np.int8)
        self.cols = {f.name: np.zeros(max_steps, dtype=f.type.to_pandas_dtype())
                     for f in st.STEP_SCHEMA if f.name not in ("run_id", "termination")}
        self.termination = [""] * max_steps

    def add(self, action: int, reward: float, info: dict[str, Any],
            decision: dict[str, Any], n_obs: int) -> None:
        i = self.n
        if i >= len(self.termination):
            raise RuntimeError(f"the environment ran past max_steps={i} without truncating")
        c = self.cols
        c["episode"][i], c["step"][i] = self.episode, i + 1
        state = np.asarray(info["state"], dtype=np.float64)
        for j, name in enumerate(STATE_COLUMNS):
            c[name][i] = state[j]
        for name in ("r_therm_m", "psi_therm_rad", "w_up_mps", "energy_jpkg",
                     "energy_gain_jpkg"):
            c[name][i] = info[name]
        c["stall"][i], c["crash"][i] = bool(info["stall"]), bool(info["crash"])
        self.termination[i] = str(info["termination"])
        c["action"][i] = action
        c["roll_cmd"][i], c["pitch_cmd"][i] = self.commands[action]
        c["reward"][i] = reward
        for key, default in DECISION_DEFAULTS.items():
            c[key][i] = decision.get(key, default)
        c["n_obs"][i] = n_obs
        self.n = i + 1

    def table(self) -> pa.Table:
        n = self.n
        arrays = {"run_id": pa.array([self.run_id] * n, pa.string())}
        arrays.update({k: v[:n] for k, v in self.cols.items()})
        arrays["termination"] = pa.array(self.termination[:n], pa.string())
        return pa.table({name: arrays[name] for name in st.STEP_COLUMNS}, schema=st.STEP_SCHEMA)

    # -- a checkpoint taken mid-episode (the deep-RL loop) keeps the rows so far ---------------
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {f"steplog_{k}": v[:self.n].copy() for k, v in self.cols.items()}
        return arrays, {"episode": self.episode, "n": self.n,
                        "termination": self.termination[:self.n]}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.episode, self.n = int(meta["episode"]), int(meta["n"])
        for k, v in self.cols.items():
            v[:self.n] = arrays[f"steplog_{k}"]
        self.termination[:self.n] = list(meta["termination"])


def episode_row(run_id: str, episode: int, table: pa.Table, start_state: np.ndarray,
                n_obs: int, bv_size: int, wall_s: float) -> dict[str, Any]:
    """The episode-table row of one finished episode, from its step table."""
    rewards = table.column("reward").to_numpy()
    gains = table.column("energy_gain_jpkg").to_numpy()
    return {
        "run_id": run_id, "episode": episode, "steps": table.num_rows,
        "total_reward": float(rewards.sum()), "mean_reward_per_step": float(rewards.mean()),
        "mean_energy_gain_per_step": float(gains.mean()),
        "termination": table.column("termination")[-1].as_py(), "n_obs": int(n_obs),
        "bv_size": int(bv_size), "start_x_m": float(start_state[0]),
        "start_y_m": float(start_state[1]), "start_alt_m": float(start_state[2]),
        "wall_s": float(wall_s),
    }
