"""The learned value function of one trial, rebuilt from its checkpoint (for Figure 7).

### Description
The agent's checkpoint (``checkpoint/``: its arrays, ``agent.json`` and ``progress.json``) holds
the GP's incremental arrays as they are, under the key prefix ``gp/``. :func:`load_q_values`
returns a function ``q_values(rel_states (m, 3)) -> (m, 9)``, trying in turn:

1. ``soarbench.build.load_agent(run_path)``: the restored agent's own ``q_values``;
2. ``soarbench.gp.ExactGP`` / ``SparseGP.from_state_dict`` (by the saved ``kind``) on the
   ``gp/`` arrays of the checkpoint (read and checked by the store), the GP's posterior mean
   at each of the 9 actions plus the run's ``gp.prior_mean`` (read from ``run.json`` as
   stored, its neutral 0 when the run predates the field), as the agent's own ``q_values``.

When neither works the figure is skipped, and the reason is returned in one line instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from soarbench.report.figures import gp_q_values

GP_PREFIX = "gp/"  # key prefix of the GP's arrays in the gp_sarsa agent's state_dict


def gp_from_arrays(arrays: dict[str, np.ndarray]):
    """The GP of a gp_sarsa agent's checkpoint arrays, rebuilt with soarbench.gp's
    from_state_dict."""
    from soarbench import gp as gpmod

    gp_arrays = {k[len(GP_PREFIX):]: v for k, v in arrays.items() if k.startswith(GP_PREFIX)}
    if not gp_arrays:
        raise ValueError(f"no '{GP_PREFIX}' arrays (not a GP agent)")
    kind = str(gp_arrays.get("kind", "exact"))
    cls = gpmod.SparseGP if kind == "sparse" else gpmod.ExactGP
    return cls.from_state_dict(gp_arrays)


def stored_prior_mean(run_path: Path) -> float:
    """``gp.prior_mean`` of the run's config as run.json stores it (no schema check: the
    fallback serves runs the current code may not load), 0 (its neutral value) if absent."""
    from soarbench.config import GPConfig, fill_neutral
    from soarbench.store.atomic import read_json
    from soarbench.store.schemas import RECORD

    gp = ((read_json(run_path / RECORD) or {}).get("config") or {}).get("gp") or {}
    return float(fill_neutral(GPConfig, gp).get("prior_mean", 0.0))


def load_q_values(run_path: str | Path):
    """(q_values, "") or (None, reason): the trial's action values for Figure 7."""
    from soarbench.store import RunStore

    run_path = Path(run_path)
    ckpt = run_path / "checkpoint"
    if not (ckpt / "progress.json").exists():
        return None, f"no agent checkpoint in {run_path} (checkpoint/)"
    reasons = []
    try:
        from soarbench.build import load_agent

        agent = load_agent(run_path)
        if hasattr(agent, "q_values"):
            return agent.q_values, ""
        reasons.append("the restored agent has no q_values (not a learner)")
    except Exception as exc:  # e.g. a checkpoint older than the agent code: try the raw arrays
        reasons.append(f"build.load_agent failed: {exc}")
    try:
        loaded = RunStore(run_path).load_checkpoint()
        assert loaded is not None  # progress.json is there
        return gp_q_values(gp_from_arrays(loaded[0]), stored_prior_mean(run_path)), ""
    except Exception as exc:
        reasons.append(f"cannot rebuild the GP from {ckpt}: {exc}")
    return None, "; ".join(reasons)
