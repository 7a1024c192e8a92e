"""Diagnostic: the command length scales' effect on tuning seeds (docs/results/README.md).

Usage, after the sweep the README names: ``python scripts/command_length_scales.py``
(reads runs/diag_cmd; prints one row per agent and command length-scale setting).
"""

from soarbench.store import load_episodes, load_runs, load_steps

r = load_runs("runs/diag_cmd")
r = r[r.status == "COMPLETED"]
r["cmd_ls"] = r["gp.length_scales"].map(
    lambda v: "fitted (3.44, 2.43)" if v[3] > 1 else "0.8, 0.8")
e = load_episodes("runs/diag_cmd").merge(r[["run_id", "cmd_ls"]], on="run_id")
s = load_steps("runs/diag_cmd", columns=["action"]).merge(r[["run_id", "cmd_ls"]], on="run_id")
s["corner"] = s.action.isin([0, 2, 6, 8])
late = e[e.episode >= 41]
t = e.groupby(["agent", "cmd_ls"]).agg(runs=("run_id", "nunique"),
    successes=("termination", lambda t: (t == "success").sum()),
    crashes=("termination", lambda t: (t == "crash").sum()),
    steps_per_episode=("steps", "mean"))
t["objective_41_50"] = late.groupby(["agent", "cmd_ls"]).mean_energy_gain_per_step.mean()
t["corner_share"] = s.groupby(["agent", "cmd_ls"]).corner.mean()
print(t.round(2).to_string())
