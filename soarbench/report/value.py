"""The learned value function of one trial, rebuilt from its checkpoint (for Figure 7).

### Description
The agent's checkpoint (``checkpoint/agent.npz`` + ``agent.json``) holds the GP's incremental
arrays as they are. :func:`load_value_model` returns any object with
``predict(X (m, 5)) -> (mean (m,), var (m,))``, trying in turn:

1. ``soarbench.store.load_agent(run_path)``: the restored agent's GP (attribute ``gp``,
   ``value_gp`` or ``model``, or the agent itself if it has ``predict``);
2. ``soarbench.gp.ExactGP.from_state_dict`` (then ``SparseGP``) on the arrays of ``agent.npz``,
   taken whole or under a ``gp.`` / ``gp/`` / ``gp_`` key prefix.

When neither works the figure is skipped and the reason is returned instead, in one line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_GP_ATTRS = ("gp", "value_gp", "model", "q_gp")
_PREFIXES = ("gp.", "gp/", "gp_", "value_gp.", "")


def _gp_of(obj):
    for name in _GP_ATTRS:
        gp = getattr(obj, name, None)
        if gp is not None and hasattr(gp, "predict"):
            return gp
    return obj if hasattr(obj, "predict") else None


def load_value_model(run_path: str | Path):
    """(model, "") or (None, reason): the trial's Q model for Figure 7."""
    run_path = Path(run_path)
    ckpt = run_path / "checkpoint" / "agent.npz"
    if not ckpt.exists():
        return None, f"no agent checkpoint in {run_path} (checkpoint/agent.npz)"
    reasons = []
    try:
        from soarbench import store

        if hasattr(store, "load_agent"):
            gp = _gp_of(store.load_agent(run_path))
            if gp is not None:
                return gp, ""
            reasons.append("store.load_agent gave an agent without a GP attribute")
    except Exception as exc:  # the checkpoint may predate the current agent code
        reasons.append(f"store.load_agent failed: {exc}")
    try:
        from soarbench import gp as gpmod

        with np.load(ckpt, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        for cls_name in ("ExactGP", "SparseGP"):
            cls = getattr(gpmod, cls_name, None)
            if cls is None or not hasattr(cls, "from_state_dict"):
                continue
            for p in _PREFIXES:
                sub = {k[len(p):]: v for k, v in arrays.items() if k.startswith(p)}
                if not sub:
                    continue
                try:
                    return cls.from_state_dict(sub), ""
                except Exception:  # not this layout; try the next prefix
                    continue
        reasons.append("no GP state_dict layout in agent.npz matched soarbench.gp")
    except Exception as exc:
        reasons.append(f"cannot read {ckpt}: {exc}")
    return None, "; ".join(reasons)
