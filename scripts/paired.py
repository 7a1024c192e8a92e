"""Two sets of trials paired by seed: successes and late energy gain, mean difference and its
95 % Student-t interval (soarbench.report.claims.paired_claim, the report's headline statistic).

    python scripts/paired.py RUNS_A:AGENT_A RUNS_B:AGENT_B [--out FILE.md]

Each side is a runs dir and the agent name of its trials there (the COMPLETED runs of that agent,
one configuration: a runs dir holding two configurations of one agent is refused).
Used by docs/tuning/fair_test.md for the ablations (egp_full against egp_full_noinfo, the
zero and the neutral prior mean).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from soarbench.report.claims import paired_claim, per_trial
from soarbench.store import load_episodes


def trials_of(side: str, label: str) -> pd.DataFrame:
    runs, _, agent = side.rpartition(":")
    eps = load_episodes(runs, status="COMPLETED", agent=agent)
    if eps.empty:
        sys.exit(f"error: no COMPLETED {agent} runs under {runs}")
    if eps["group_hash"].nunique() > 1:
        sys.exit(f"error: {runs} holds {eps['group_hash'].nunique()} configurations of {agent}; "
                 "pair one with one (a runs dir each)")
    return per_trial(eps.assign(agent=label))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    la, lb = (s.rpartition(":")[2] for s in (args.a, args.b))
    if la == lb:
        la, lb = f"{la} (A)", f"{lb} (B)"
    trials = pd.concat([trials_of(args.a, la), trials_of(args.b, lb)])
    lines = [f"A = {args.a}, B = {args.b}", ""]
    for column, what in (("successes", "successes"), ("energy_late", "J/kg per step")):
        holds, evidence = paired_claim(trials, la, lb, column, what)
        lines.append(f"- {column}: A better: {holds}. {evidence}")
    text = "\n".join(lines)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
