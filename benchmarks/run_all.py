"""Run every benchmark: each ``benchmarks/bench_*.py`` module's ``main(out_dir)``.

Usage: ``python -m benchmarks.run_all [OUT_DIR] [--quick]`` (default out dir ``bench_results``).
One BLAS thread per job, as the sweeps run.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pathlib
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    args = [a for a in argv if not a.startswith("--")]
    out_dir = pathlib.Path(args[0] if args else "bench_results")
    out_dir.mkdir(parents=True, exist_ok=True)
    here = pathlib.Path(__file__).parent
    for path in sorted(here.glob("bench_*.py")):
        module = importlib.import_module(f"benchmarks.{path.stem}")
        print(f"== {path.stem}", flush=True)
        if "quick" in inspect.signature(module.main).parameters:
            module.main(out_dir, quick=quick)
        else:
            module.main(out_dir)


if __name__ == "__main__":
    main()
