"""An update in place against a copy: what the sparse admission's passes can reach.

Usage: ``python -m benchmarks.bench_inplace [OUT_DIR] [--quick]``; writes ``OUT_DIR/inplace.md``.

The sparse_egp admission's floor (bench_floors) is a copy of the matrices it updates. Its passes
over K_y^-1, B and Q are updates in place (``gp/relayout.py``), which read and write each entry
where a copy streams into another array. This sets one relayout pass (moving nothing, then with
a rank-two term, then a deletion's move) beside numpy's own in-place update ``M += 0`` and
``np.copyto`` into another array, on BV-sized matrices (1001 of a 1064-wide buffer, 9 MB) taken
four in turn, 36 MB, so that each call reads from memory and not from a 32 MB L3.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pathlib  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks._common import median_time, run_from_command_line, write_report  # noqa: E402
from soarbench.gp.relayout import relayout  # noqa: E402

CAP, N = 1064, 1001  # a sparse GP's buffer with spare capacity, a full BV set plus the new point
N_MATRICES = 4  # taken in turn: 4 x 9 MB, past the L3


def main(out_dir: pathlib.Path, quick: bool = False) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    reps = 5 if quick else 31
    rng = np.random.default_rng(0)
    mats = [rng.random((CAP, CAP)) for _ in range(N_MATRICES)]
    others = [rng.random((CAP, CAP)) for _ in range(N_MATRICES)]
    n1 = N - 1
    same = np.arange(n1, dtype=np.int64)
    p = N // 3  # a deleted row inside, then reinserted so each call sees the same shape
    delete = np.r_[0:p, p + 1:N].astype(np.int64)
    insert = np.r_[0:p, -1, p:n1].astype(np.int64)
    L, R = rng.random((n1, 2)), rng.random((n1, 2))

    def each(fn):
        return lambda: [fn(k) for k in range(N_MATRICES)]

    cases = [
        ("relayout, nothing moved", each(lambda k: relayout(mats[k], n1, same)), 1),
        ("relayout, rank-two term", each(lambda k: relayout(mats[k], n1, same, L, R)), 1),
        ("relayout, a deletion then an insertion", each(
            lambda k: (relayout(mats[k], N, delete), relayout(mats[k], n1, insert))), 2),
        ("numpy in place, M += 0", each(lambda k: mats[k][:n1, :n1].__iadd__(0.0)), 1),
        ("np.copyto into another array", each(lambda k: np.copyto(others[k], mats[k])), 1),
    ]
    rows = []
    for name, fn, passes in cases:
        fn()  # warm up (compilation)
        rows.append((name, 1e3 * median_time(fn, reps) / (N_MATRICES * passes)))
    copy_ms = rows[-1][1]
    lines = ["# An update in place against a copy", "",
             f"Median of {reps} calls, one pass over each of {N_MATRICES} matrices of {N - 1} "
             f"x {N - 1} in {CAP}-wide buffers ({CAP * CAP * 8 / 1e6:.0f} MB each), per "
             "matrix and pass.", "",
             "| pass | ms | x copy |", "|---|---|---|"]
    lines += [f"| {name} | {ms:.3f} | {ms / copy_ms:.2f} |" for name, ms in rows]
    write_report(out_dir, "inplace.md", lines)


if __name__ == "__main__":
    run_from_command_line(main)
