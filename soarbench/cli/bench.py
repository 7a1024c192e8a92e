"""``soarbench bench``: the benchmarks of a source checkout (benchmarks/), written to a folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from soarbench.cli.app import UsageError, app, fail
from soarbench.cli.console import check_writable


@app.command()
def bench(
    out_dir: Annotated[Path, typer.Argument(
        help="Folder of the tables (make bench writes docs/bench).")] = Path("bench_results"),
    quick: Annotated[bool, typer.Option("--quick", help="Small sizes, for a smoke test.")] = False,
) -> None:
    """Run the benchmarks (benchmarks/run_all.py of a source checkout) into OUT_DIR."""
    import importlib
    import importlib.util

    sys.path.insert(0, str(Path.cwd()))
    try:
        found = importlib.util.find_spec("benchmarks.run_all") is not None
    except ModuleNotFoundError:
        found = False
    if not found:  # bad input (exit 2, one line): the command was given where it cannot run
        fail("benchmarks are not importable from here: run soarbench bench from the root of "
              "a source checkout of soarbench")
    try:
        check_writable(out_dir, "OUT_DIR")
    except UsageError as exc:
        fail(str(exc))
    importlib.import_module("benchmarks.run_all").main(
        [str(out_dir), *(["--quick"] if quick else [])])
