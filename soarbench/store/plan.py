"""What happens to an existing run when a command asks for it: the one rule.

``plan(record, force)`` is read by the runner before it touches a run folder and by ``soarbench
train`` to print the job list, so the printed plan is what happens.

| plan | when | the runner |
|---|---|---|
| ``new`` | no record | starts at episode 1 |
| ``running elsewhere`` | a live RUNNING record (liveness rules) or lock | leaves it alone |
| ``recompute`` | ``--force-run RUN_ID`` names it | wipes the logs, starts at episode 1 |
| ``refuse`` | damaged (the checked loader's problems) | stops, one line, nothing changed |
| ``recompute`` | ``--force`` | wipes the logs, starts at episode 1 |
| ``completed (skip)`` | COMPLETED | nothing |
| ``refuse`` | it cannot resume under this code (another step-log schema) | stops, one line |
| ``resume after episode k`` | unfinished, k episodes done | continues at k + 1 |
| ``resume at step s`` | a deep-RL run's checkpoint at env step s > 0 | continues at step s |
| ``restart`` | unfinished, nothing done | starts at episode 1 |

A deep-RL run (``ppo``, ``dqn``) checkpoints every ``agent.sb3.checkpoint_every`` env steps, mid-
episode as a rule, and resumes at its checkpoint's step: its plan names that step and the
episodes finished before it, and a checkpoint before the first episode's end is resumed too.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from soarbench.store.check import RunState, way_out
from soarbench.store.liveness import is_alive
from soarbench.store.schemas import COMPLETED, SCHEMA_VERSION


class Action(StrEnum):
    NEW = "new"
    ELSEWHERE = "running elsewhere"
    RECOMPUTE = "recompute"
    SKIP = "skip"
    REFUSE = "refuse"
    RESUME = "resume"
    RESTART = "restart"


NEW, ELSEWHERE, RECOMPUTE, SKIP, REFUSE, RESUME, RESTART = Action


@dataclass(frozen=True)
class Plan:
    """What the runner does with one run: ``action``, the episodes it keeps and, for
    ``refuse``, why (one line naming the run)."""

    action: Action
    episodes_done: int = 0
    reason: str = ""
    steps_done: int | None = None  # a deep-RL run's checkpoint: env steps done (else None)

    @property
    def computes(self) -> bool:
        """Whether the runner runs episodes (as opposed to skipping or leaving it alone)."""
        return self.action in (NEW, RECOMPUTE, RESUME, RESTART)

    def __str__(self) -> str:
        return {NEW: "new", ELSEWHERE: "running elsewhere (left alone)",
                RECOMPUTE: f"recompute ({self.reason or '--force'})", SKIP: "completed (skip)",
                REFUSE: f"refused: {self.reason}",
                RESUME: f"resume after episode {self.episodes_done}" if self.steps_done is None
                else f"resume at step {self.steps_done} ({self.episodes_done} episode(s) done)",
                RESTART: "restart"}[self.action]


def schema_mismatch(run_dir: str | Path | None, record: dict[str, Any]) -> str | None:
    """Why the unfinished run in ``run_dir`` cannot resume under this code's step-log schema (its
    logs so far have other columns), or None when it can (or has nothing to resume)."""
    written = str(record.get("schema_version", SCHEMA_VERSION))
    if (record.get("status") == COMPLETED or not record.get("episodes_done")
            or written == SCHEMA_VERSION):
        return None
    if not (written.isascii() and written.isdigit() and int(written) < int(SCHEMA_VERSION)):
        # a newer schema (or no schema number): damage the checked loader names; a newer
        # soarbench's run is read and resumed by that version, never recomputed by --force
        return None
    return (f"{run_dir}: started with step-log schema {written}, this soarbench writes schema "
            f"{SCHEMA_VERSION}, so it cannot resume: rerun with --force or into another runs_dir")


def plan(record: dict[str, Any] | None, force: bool, run_dir: str | Path | None = None,
         damage: list[str] | tuple[str, ...] = (), episodes_done: int | None = None,
         force_run: bool = False, run_id: str | None = None,
         steps_done: int | None = None) -> Plan:
    """The plan for a run whose record is ``record`` (None or {} when there is none yet).

    ``damage``: the checked loader's problems (a damaged run is refused, never replanned as new);
    ``episodes_done``: the episodes really done (the checkpoint's; default the record's);
    ``force_run``: this run alone is to be recomputed, damaged or not; ``steps_done``: a
    deep-RL run's checkpoint step (None for the agents that checkpoint after every episode).
    """
    if not record and not damage:
        return Plan(NEW)
    if record and is_alive(record):
        return Plan(ELSEWHERE)
    if force_run:
        return Plan(RECOMPUTE, reason="--force-run")
    why = schema_mismatch(run_dir, record) if record else None
    if why:  # appending would mix two schemas in one run's logs; its files are judged by theirs
        return Plan(RECOMPUTE) if force else Plan(REFUSE, reason=why)
    if damage:
        rid = run_id or (record or {}).get("run_id")
        more = f" (+{len(damage) - 1} more)" if len(damage) > 1 else ""
        return Plan(REFUSE, reason=f"{damage[0]}{more}; the run is left as it is: {way_out(rid)}")
    if force:
        return Plan(RECOMPUTE)
    record = record or {}
    if record.get("status") == COMPLETED:
        return Plan(SKIP, int(record.get("episodes_done") or 0))
    done = int(record.get("episodes_done") or 0) if episodes_done is None else episodes_done
    if steps_done is not None:  # a deep-RL run resumes at its checkpoint's step
        return Plan(RESUME, done, steps_done=steps_done) if steps_done > 0 else Plan(RESTART)
    return Plan(RESUME, done) if done else Plan(RESTART)


def plan_run(state: RunState | None, force: bool, force_run: bool = False) -> Plan:
    """:func:`plan` of what the checked loader found in a run folder (None: no folder)."""
    if state is None:
        return plan(None, force, force_run=force_run)
    return plan(state.record, force, state.path, damage=state.problems,
                episodes_done=state.episodes_done, force_run=force_run, run_id=state.run_id,
                steps_done=state.steps_done)
