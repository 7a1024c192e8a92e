"""The checkpoint's write and read: ``RunStore.save_checkpoint`` and ``load_checkpoint`` of arrays
the size of an egp_full agent's at N (K_y^-1 and B, N x N views into larger buffers as the GP
holds them, plus its inputs), medians.

    python benchmarks/bench_checkpoint.py [OUT_DIR] [--quick]

Writes ``OUT_DIR/checkpoint.md``: the runner's way (``background=True``: what the episode loop
waits for, then the commit that runs behind the next episode), the whole save in one call
(``background=False``), the single ``np.savez`` + fsync into a new file that every checkpoint
was before the large arrays got their own recycled files (for comparison), and a copy of the
arrays' bytes in memory (the floor of any write). The folder of the checkpoint is made beside
OUT_DIR (the same disk as the runs would be), and removed.
"""

from __future__ import annotations

import os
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

PAUSE_S = 0.5  # the next episode's compute, during which a background commit runs


def gp_like_arrays(n: int, rng) -> dict[str, np.ndarray]:
    """K_y^-1 and B as (n, n) views into (n + 64, n + 64) buffers, and the (n, 5) inputs."""
    out = {}
    for key in ("gp/Ki", "gp/B"):
        buf = np.empty((n + 64, n + 64))
        buf[:n, :n] = rng.standard_normal((n, n))
        out[key] = buf[:n, :n]
    out["gp/X"] = rng.standard_normal((n, 5))
    return out


def old_savez(folder: pathlib.Path, arrays: dict[str, np.ndarray], k: int) -> None:
    """One np.savez of every array into a new file, fsynced, the previous one removed."""
    path = folder / f"agent{k % 2}.npz"
    path.unlink(missing_ok=True)
    with open(path, "wb") as f:
        np.savez(f, **arrays)  # type: ignore[arg-type]
        f.flush()
        os.fsync(f.fileno())


def main(out_dir: pathlib.Path, quick: bool = False) -> str:
    out_dir.mkdir(parents=True, exist_ok=True)
    n, reps = (1000, 3) if quick else (3500, 7)
    arrays = gp_like_arrays(n, np.random.default_rng(0))
    copies = [np.ones_like(a) for a in arrays.values()]  # touched: no page faults in the floor
    mb = sum(a.nbytes for a in arrays.values()) / 1e6
    d = pathlib.Path(tempfile.mkdtemp(dir=out_dir))
    times: dict[str, list[float]] = {k: [] for k in (
        "caller", "commit", "sync", "old", "load", "copy")}
    try:
        store = RunStore(d / "bg")
        store.path.mkdir()
        sync = RunStore(d / "sync")
        sync.path.mkdir()
        for k in range(reps + 2):  # the first two make the spare the later ones reuse
            progress = {"episodes_done": k + 1, "run_id": "bench", "seed": 0}
            t = time.perf_counter()
            store.save_checkpoint(arrays, {"kind": "bench"}, progress, background=True)
            caller = time.perf_counter() - t
            time.sleep(PAUSE_S)
            t = time.perf_counter()
            store.wait_checkpoint()  # what is left of the commit after the pause
            left = time.perf_counter() - t
            t = time.perf_counter()
            sync.save_checkpoint(arrays, {"kind": "bench"}, progress)
            whole = time.perf_counter() - t
            t = time.perf_counter()
            old_savez(d, arrays, k)
            old = time.perf_counter() - t
            t = time.perf_counter()
            for a, dst in zip(arrays.values(), copies, strict=True):
                np.copyto(dst, a)
            copy = time.perf_counter() - t
            t = time.perf_counter()
            store.load_checkpoint()
            load = time.perf_counter() - t
            if k >= 2:
                for key, v in (("caller", caller), ("commit", left), ("sync", whole),
                               ("old", old), ("copy", copy), ("load", load)):
                    times[key].append(v)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    lines = ["# Checkpoint benchmark", "",
             f"Checkpoints of {mb:.0f} MB of arrays (N = {n}: K_y^-1 and B as views into larger "
             f"buffers, as the GP holds them), medians of {reps} after two that make the spare; "
             f"{PAUSE_S} s between a background save and its join (the next episode's compute).",
             "", "| N | arrays (MB) | episode loop waits (s) | commit left after the pause (s) "
             "| whole save, one call (s) | np.savez + fsync, the earlier format (s) "
             "| copy in memory (s) | loop wait / copy | load (s) |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| {n} | {mb:.0f} | {med['caller']:.3f} | {med['commit']:.3f} | {med['sync']:.3f} "
             f"| {med['old']:.3f} | {med['copy']:.3f} | {med['caller'] / med['copy']:.1f} "
             f"| {med['load']:.3f} |", ""]
    return write_report(out_dir, "checkpoint.md", lines)


if __name__ == "__main__":
    run_from_command_line(main)
