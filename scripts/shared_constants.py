"""Protocol (a) of docs/tuning/fair_test_plan.md: for each shared coordinate, the option with the
best mean rank over the learners' own searches (soarbench.report.tuning.mean_ranks); a tie keeps
today's default.

    python scripts/shared_constants.py docs/tuning/fair_egp_full.json \
        docs/tuning/fair_epsilon_greedy.json

Each JSON is a ``soarbench tune --out`` log, one per learner (two of one agent are refused); the
shared coordinates are those whose options set the same single key in every log (the first four:
alpha, gamma, lambda, the noise). A search started from explicit values equal to the defaults of
the others (``tune agent.alpha=0.5 agent.gamma=0.9 ...``, docs/tuning/fair_test.md section 10)
names them after ``--as-default`` (``--as-default agent.alpha=0.5,agent.gamma=0.9``), so that
they count as those defaults.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from soarbench.report.tuning import mean_ranks


def main(paths: list[str], as_default: frozenset[str] = frozenset()) -> None:
    logs = [json.load(open(p)) for p in paths]
    seen: dict[str, str] = {}  # the mean rank is over the learners: one search each
    for path, log in zip(paths, logs, strict=True):
        agent = next((ov.split("=", 1)[1] for ov in log["coordinates"][0]["settings"][0]
                      if ov.startswith("agent=")), "the default agent")
        if agent in seen:
            sys.exit(f"error: two searches of {agent} ({seen[agent]}, {path}); the shared "
                     "constants rank one search per learner")
        seen[agent] = path
    for log in logs:  # explicit start values that are the others' defaults
        for c in log["coordinates"]:
            c["settings"] = [[ov for ov in st if ov not in as_default] for st in c["settings"]]
    for number in range(4):  # the shared coordinates
        coords = [log["coordinates"][number] for log in logs]
        keys = {ov.split("=")[0] for c in coords for s in c["settings"][1:] for ov in s
                if ov not in c["settings"][0]}
        key = keys.pop() if len(keys) == 1 else None
        values: list[str] = []
        per_learner = []
        for c in coords:
            start = c["settings"][0]
            cur = next((ov.split("=", 1)[1] for ov in start if ov.split("=")[0] == key), None)
            vals = {}
            for setting, succ, gain in zip(c["settings"], c["successes"], c["late_gain"],
                                           strict=True):
                v = next((ov.split("=", 1)[1] for ov in setting if ov.split("=")[0] == key), cur)
                vals[v or "default"] = (np.mean(succ), np.mean(gain))
            per_learner.append(vals)
            values = sorted(set(values) | set(vals))
        common = [v for v in values if all(v in pl for pl in per_learner)]
        ranks = mean_ranks([np.array([pl[v] for v in common]) for pl in per_learner])
        best = np.flatnonzero(ranks == ranks.min())
        chosen = common[best[0]] if len(best) == 1 else "default (tie)"
        print(f"{key}: " + ", ".join(f"{v} mean rank {r:.1f}" for v, r in zip(common, ranks,
                                                                                strict=True))
              + f" -> {chosen}")


if __name__ == "__main__":
    args = sys.argv[1:]
    defaults: frozenset[str] = frozenset()
    if args[:1] == ["--as-default"]:
        defaults, args = frozenset(args[1].split(",")), args[2:]
    main(args, defaults)
