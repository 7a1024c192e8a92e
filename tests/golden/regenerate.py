"""Rewrite the golden logs: ``python -m tests.golden.regenerate [NAME ...]`` (default: every case).

When this is legitimate: only when a change is *meant* to alter what a run computes, for example a
corrected equation, a new decision of the learner, or a changed value in a case's pinned YAML.
Say in the commit message which change it is and why the old trajectory was wrong or is no longer
wanted, and look at the diff of the CSV files (where the flight departs, by how much).

When it is not: to make tests/test_golden.py pass after a refactor, a speed-up, a dependency
upgrade, a move to another machine or a config restructuring. Those must reproduce the stored
logs (values to the tolerance stated in ``trajectory.py``, everything else exactly); a failure
there is a finding to explain, not a file to refresh.

The pinned YAML files are inputs and are never rewritten here. Each written file is read back and
must equal what was flown, so the CSV round trip itself loses nothing.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from tests.golden import trajectory as gt


def regenerate(name: str) -> list[Path]:
    """Fly case ``name`` and write its logs; return the files written."""
    with tempfile.TemporaryDirectory() as tmp:
        logs = gt.fly(name, Path(tmp))
    written = []
    for table in gt.TABLES:
        path = gt.log_path(name, table)
        gt.write_log(logs[table], path)
        diff = gt.first_difference(gt.read_log(path, table), logs[table], value_rtol=0.0)
        if diff is not None:
            raise RuntimeError(f"{path}: the CSV round trip changed a value: {diff}")
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    names = (sys.argv[1:] if argv is None else argv) or list(gt.CASES)
    unknown = [n for n in names if n not in gt.CASES]
    if unknown:
        print(f"unknown golden case(s) {', '.join(unknown)}: choose from {', '.join(gt.CASES)}",
              file=sys.stderr)
        return 2
    for name in names:  # the runner caps BLAS at the config's blas_threads (1) itself
        for path in regenerate(name):
            print(f"wrote {path}")
    import json

    gt.PLATFORM_FILE.write_text(json.dumps(gt.platform(), indent=2) + "\n")
    print(f"wrote {gt.PLATFORM_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
