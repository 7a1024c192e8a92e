"""``python -m soarbench.report RUNS_DIR --out DIR``: the report without the Typer CLI.

Exit code 0 on success; 2 with one line on stderr when the input is bad (:class:`ReportError`).
"""

from __future__ import annotations

import argparse
import sys

from soarbench.report import ReportError, build_report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m soarbench.report", description=__doc__)
    p.add_argument("runs_dir", nargs="?", default="runs")
    p.add_argument("--out", default="report")
    p.add_argument("--ci", default="t", choices=("t", "bootstrap"))
    p.add_argument("--skip-bad", action="store_true")
    p.add_argument("--figure7-run", default=None)
    a = p.parse_args(argv)
    try:
        res = build_report(a.runs_dir, a.out, ci=a.ci, skip_bad=a.skip_bad,
                           figure7_run=a.figure7_run)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for note in res.notes:
        print(f"note: {note}")
    print(f"report written to {res.out_dir / 'index.html'} ({len(res.files)} files)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
