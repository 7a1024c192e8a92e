"""Where the information term changed the choice, over whole trials, read from the step logs.

Usage: ``python scripts/exploration_log.py RUNS_DIR [AGENT ...] [--out=FILE.md]``.

Step-log schema 2 records, for each decision, the arg-max of Qbar alone (``greedy_action``) and
of I_total alone (``info_action``), beside the action taken. This script needs no agent state and
no recomputation: for every learner under RUNS_DIR (or the named agents) it prints, per block of
10 episodes and pooled over the trials,

- ``decisions``: decisions with a defined greedy action (its Qbar maximum not tied);
- ``changed``: the share of them where the action taken is not the greedy one (the information
  term, or an epsilon draw, overruled Qbar);
- ``pitch_down_info``: the share of decisions whose information arg-max is a pitch-down action;
- ``pitch_down_greedy``: the same for the greedy action;
- ``changed_to_lower_pitch``: of the changed decisions, the share where the action taken pitches
  lower than the greedy one (a dive instead of a climb, or level instead of a climb);
- ``omega``: the mean weight of the information term.

Pitch index: ``action % 3`` (0 down, 1 hold, 2 up; docs/physics.md section 4).
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

from soarbench import store
from soarbench.report.tables import to_markdown

COLUMNS = ["episode", "action", "greedy_action", "info_action", "omega"]
LEARNERS = ("egp_full", "igp_full", "egp_greedy", "sparse_egp", "epsilon_greedy")


def block_table(steps: pd.DataFrame) -> pd.DataFrame:
    """Rows of ``steps`` (one per decision) summarised per 10-episode block; see the docstring."""
    s = steps[steps["greedy_action"] >= 0].copy()
    s["block"] = (s["episode"] - 1) // 10 * 10 + 1
    s["changed"] = s["action"] != s["greedy_action"]
    s["pitch_down_info"] = (s["info_action"] >= 0) & (s["info_action"] % 3 == 0)
    s["pitch_down_greedy"] = s["greedy_action"] % 3 == 0
    s["lower"] = s["changed"] & (s["action"] % 3 < s["greedy_action"] % 3)
    g = s.groupby("block")
    out = pd.DataFrame({
        "decisions": g.size(),
        "changed": g["changed"].mean(),
        "pitch_down_info": g["pitch_down_info"].mean(),
        "pitch_down_greedy": g["pitch_down_greedy"].mean(),
        "changed_to_lower_pitch": g["lower"].sum() / g["changed"].sum().replace(0, np.nan),
        "omega": g["omega"].mean(),
    })
    out.index = [f"{b}-{b + 9}" for b in out.index]
    out.index.name = "episodes"
    return out


def main(argv: list[str]) -> None:
    out_file = next((a.split("=", 1)[1] for a in argv if a.startswith("--out=")), None)
    args = [a for a in argv if not a.startswith("--")]
    runs_dir, agents = args[0], args[1:] or list(LEARNERS)
    parts = []
    for agent in agents:
        steps = store.load_steps(runs_dir, columns=COLUMNS, agent=agent, status=store.COMPLETED)
        if steps.empty:
            continue
        if "greedy_action" not in steps or steps["greedy_action"].isna().all():
            raise SystemExit(f"{runs_dir}: the {agent} logs have no greedy_action column "
                             "(written before step-log schema 2)")
        n_trials = steps["seed"].nunique()
        table = block_table(steps)
        parts.append(f"### {agent} ({n_trials} trials)\n\n"
                     + to_markdown(table.reset_index(), digits=3))
    text = "\n".join(parts)
    print(text)
    if out_file:
        with open(out_file, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main(sys.argv[1:])
