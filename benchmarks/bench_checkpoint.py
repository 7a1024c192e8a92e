"""The checkpoint's write and read: ``RunStore.save_checkpoint`` and ``load_checkpoint`` of arrays
the size of an egp_full agent's at N (K_y^-1 and B, N x N each, plus its inputs), medians.

    python benchmarks/bench_checkpoint.py [OUT_DIR] [--quick]

Writes ``OUT_DIR/checkpoint.md``. The folder of the checkpoint is made beside OUT_DIR (the
same disk as the runs would be), and removed.
"""

from __future__ import annotations

import pathlib
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from benchmarks._common import run_from_command_line, write_report  # noqa: E402
from soarbench.store.rundir import RunStore  # noqa: E402


def main(out_dir: pathlib.Path, quick: bool = False) -> str:
    out_dir.mkdir(parents=True, exist_ok=True)
    n, reps = (1000, 3) if quick else (3500, 7)
    rng = np.random.default_rng(0)
    arrays = {"kinv": rng.standard_normal((n, n)), "b": rng.standard_normal((n, n)),
              "x": rng.standard_normal((n, 5))}
    mb = sum(a.nbytes for a in arrays.values()) / 1e6
    d = pathlib.Path(tempfile.mkdtemp(dir=out_dir))
    try:
        store = RunStore(d)
        save, load = [], []
        for k in range(reps):
            t = time.perf_counter()
            store.save_checkpoint(arrays, {"kind": "bench"},
                                  {"episodes_done": k + 1, "run_id": "bench", "seed": 0})
            save.append(time.perf_counter() - t)
        for _ in range(reps):
            t = time.perf_counter()
            store.load_checkpoint()
            load.append(time.perf_counter() - t)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    lines = ["# Checkpoint benchmark", "",
             f"`save_checkpoint` and `load_checkpoint` of {mb:.0f} MB of arrays (N = {n}), "
             f"medians of {reps}.", "",
             "| N | arrays (MB) | save (s) | load (s) | save (MB/s) |", "|---|---|---|---|---|",
             f"| {n} | {mb:.0f} | {statistics.median(save):.3f} | {statistics.median(load):.3f} "
             f"| {mb / statistics.median(save):.0f} |", ""]
    return write_report(out_dir, "checkpoint.md", lines)


if __name__ == "__main__":
    run_from_command_line(main)
