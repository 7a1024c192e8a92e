"""The ``soarbench`` command line (Typer): train, runs, verify, report, sweep-table, compare,
fit-hypers, tune, bench.

Modules: ``app`` (the Typer app, one-line errors, ``UsageError``), ``jobs`` (a ``train`` command
line to its checked job list), ``console`` (what the commands print), ``train``, ``commands``
(the database and report commands), ``tune``, ``bench``; this package only gathers them.

## train

``soarbench train [OVERRIDES]`` passes Hydra overrides through. ``key=a..b`` becomes the integers
a to b (``seed=0..9``); any sweep value (``agent=egp_full,random``, ``agent.alpha=0.1,0.3``) makes
the launch a sweep, and every launch uses Hydra's multirun layout. Before anything is launched the
job list is expanded (by Hydra's own sweeper logic), every job's config is composed against the
typed schema and range-checked, and the list is printed; bad input gets one line and exit code 2
with nothing written. The sweep folder is ``runs_dir/<experiment>-<agent>-<hash>``, the hash taken
over the jobs' config hashes, so the same command finds the same folders again.

Launcher: joblib (one job per core, one BLAS thread per job) for a sweep; a single job runs in this
process (basic launcher) with a rich progress bar. ``hydra/launcher=...`` chooses another.

## Exit codes

0 every run COMPLETED (or left alone because another live process runs it); 1 a run FAILED or was
INTERRUPTED; 2 bad input (nothing written); 130 interrupted from the keyboard.
"""

from __future__ import annotations

# each module registers its commands on the app, in the order `soarbench --help` lists them
# isort: off
from soarbench.cli import train  # noqa: F401
from soarbench.cli import commands  # noqa: F401
from soarbench.cli import tune  # noqa: F401
from soarbench.cli import bench  # noqa: F401
# isort: on
from soarbench.cli.app import UsageError, app
from soarbench.cli.jobs import expand_jobs, expand_ranges, sweep_name
from soarbench.cli.tune import parse_coordinate

__all__ = ["UsageError", "app", "expand_jobs", "expand_ranges", "parse_coordinate", "sweep_name"]
