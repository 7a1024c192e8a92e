"""Where the runs are: every folder under a root that holds a run record, or a run's logs."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from soarbench.store.schemas import CHECKPOINT, RECORD, RUN_LOGS, STEPS_DIR

_SKIP_DIRS = {STEPS_DIR, CHECKPOINT, ".hydra", ".submitit"}


def iter_run_dirs(runs_dir: str | Path = "runs") -> Iterator[Path]:
    """Every folder under ``runs_dir`` holding a run.json, or a run's logs or checkpoint without
    one (a damaged run: the checked loader names it, so it is never silently left out); sorted,
    log folders not entered."""
    root = Path(runs_dir)
    if not root.is_dir():
        return
    for dirpath, dirnames, filenames in os.walk(root):
        logs = RECORD in filenames or any(n in filenames or n in dirnames for n in RUN_LOGS)
        dirnames[:] = sorted(d for d in dirnames if d not in _SKIP_DIRS and not d.startswith("."))
        if logs:
            yield Path(dirpath)
