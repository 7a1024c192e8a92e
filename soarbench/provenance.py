"""Where a set of results came from: command, commit, wall time, machine, per-agent run times.

``python -m soarbench.provenance --out docs/results/RUN.md --wall-s 5400 --command "make reproduce"
--runs runs/paper`` writes a Markdown note beside a committed report, so anyone can tell which code
produced it, on what machine, and how long each agent took.
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np

from soarbench.store.identity import git_commit_text


def run_commits(runs_dir: str) -> str:
    """The commits of the code the runs imported (their records' ``git_commit``, and each earlier
    attempt's in ``code_history``), comma-joined, each with ``+dirty`` when its runs' work tree
    differed from it (``git_dirty``).

    These, not HEAD when the note is written, are what produced the logs: a docs commit made while
    a long protocol ran must not be named as its code.
    """
    import pandas as pd

    from soarbench.store import load_runs

    runs = load_runs(runs_dir)
    if not len(runs) or "git_commit" not in runs:
        return "unknown"
    from soarbench.store import RECORD, read_json

    dirty = runs["git_dirty"] if "git_dirty" in runs else pd.Series(False, index=runs.index)
    pairs = set(zip(runs["git_commit"], dirty, strict=True))
    for path in runs["path"]:  # a run resumed under other code: each attempt's code
        for h in (read_json(Path(path) / RECORD) or {}).get("code_history") or []:
            if isinstance(h, dict):
                pairs.add((h.get("git_commit"), h.get("git_dirty")))
    commits = sorted({str(c) + ("+dirty" if pd.notna(d) and bool(d) else "")
                      for c, d in pairs if c})
    return ", ".join(f"`{c}`" for c in commits) or "unknown"


def machine() -> str:
    """Cores, CPU model, memory, OS and Python, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (f"{os.cpu_count()} cores ({cpu}), {mem_gb:.0f} GB, {platform.system()} "
            f"{platform.release()}, Python {platform.python_version()}, numpy {np.__version__}")


def agent_times(runs_dir: str) -> str:
    """Markdown table: per agent, runs, total and median run wall time, final training-set size."""
    from soarbench.store import DuplicateRunError, chosen_copies, load_episodes, load_runs

    runs = chosen_copies(load_runs(runs_dir))  # a run in two folders counted once
    if runs.empty:
        return "(no runs)"
    try:
        eps = load_episodes(runs_dir)
    except DuplicateRunError as exc:  # a run in two folders whose logs differ
        return f"(not read: {exc})"
    last = eps.loc[eps.groupby("run_id")["episode"].idxmax()].set_index("run_id")
    runs = runs.join(last[["n_obs", "bv_size"]], on="run_id")
    lines = ["| agent | runs | completed | total wall (min) | median run (min) | "
             "final n_obs (mean) | final bv_size (mean) |", "|---|---|---|---|---|---|---|"]
    for agent, g in runs.groupby("agent"):
        lines.append(
            f"| {agent} | {len(g)} | {(g['status'] == 'COMPLETED').sum()} | "
            f"{g['wall_s'].sum() / 60:.1f} | {g['wall_s'].median() / 60:.2f} | "
            f"{g['n_obs'].mean():.0f} | {g['bv_size'].mean():.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--wall-s", required=True, type=float, help="wall time of the training")
    ap.add_argument("--command", required=True)
    ap.add_argument("--runs", required=True)
    a = ap.parse_args(argv)
    if not Path(a.runs).is_dir():
        ap.error(f"--runs {a.runs}: not a folder; give the run database the results came from")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(
        "# Provenance of these results\n\n"
        f"- command: `{a.command}`\n- code of the runs (their records): {run_commits(a.runs)}\n"
        f"- HEAD when this note was written: `{git_commit_text()}`\n"
        f"- training wall time: {a.wall_s / 60:.1f} min (both cores, joblib launcher)\n"
        f"- machine: {machine()}\n- runs: `{a.runs}`\n\n"
        f"## Per agent\n\n{agent_times(a.runs)}\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
