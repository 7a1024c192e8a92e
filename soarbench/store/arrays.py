"""A checkpoint's arrays on disk: the small ones in one ``agent.npz``, each large one in its own
``.npy`` file beside it.

Why two kinds: a learner's state is a few N x N matrices (K_y^-1 and B, 400 MB at N = 5000)
beside a few dozen small arrays, and it is written after every episode. ``np.savez`` computes a
zip CRC-32 of every byte (about 2 GB/s here) into a new file each time, and the previous file
must be freed; a large array instead goes to a plain ``.npy`` file (numpy's own format, which
``np.load`` reads), written over the same file of the checkpoint before last in place (its pages
are reused, none freed), and checked by the XXH3-128 digest of its data (xxhash, about 20 GB/s),
its dtype and its shape, kept in ``progress.json``.

``write_arrays`` returns the manifest that goes into ``progress.json`` and the files to fsync;
``read_arrays`` checks every array against it and reads them; ``array_problems`` is the check
for ``soarbench verify`` (size always, digests with ``deep``). A manifest without
``large_arrays`` (checkpoints from before the split) means every array is in ``agent.npz``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import xxhash

from soarbench.store.atomic import zip_crcs
from soarbench.store.schemas import ARRAYS_FILE

LARGE_BYTES = 1 << 20  # an array of this many bytes or more gets its own .npy file
LARGE_KEY = "large_arrays"  # progress.json: key -> {file, bytes, dtype, shape, xxh3_128}


def npy_name(key: str) -> str:
    """The file of a large array: ``gp/Ki`` -> ``gp.Ki.npy``."""
    return key.replace("/", ".") + ".npy"


def digest(a: np.ndarray) -> str:
    """XXH3-128 of a C-contiguous array's data bytes, as hex."""
    return xxhash.xxh3_128_hexdigest(a.data.cast("B"))


BLOCK_BYTES = 4 << 20  # a large array is written and hashed through a buffer of this size


def _write_npy(f, a: np.ndarray, buf: np.ndarray) -> str:
    """Write ``a`` to the open file ``f`` as a .npy file; the XXH3-128 of its data (hex).

    The GP's matrices are views into larger buffers (not contiguous): they go through ``buf``
    a block of rows at a time, each block copied, written and hashed while it is in cache,
    with no copy of the whole array made.
    """
    header = {"descr": np.lib.format.dtype_to_descr(a.dtype), "fortran_order": False,
              "shape": a.shape}
    np.lib.format.write_array_header_1_0(f, header)
    h = xxhash.xxh3_128()
    if a.flags.c_contiguous:
        data = a.data.cast("B")
        f.write(data)
        h.update(data)
        return h.hexdigest()
    rows = a.reshape(a.shape[0], -1)  # a view for the 2-D matrices here
    row_bytes = rows[0].nbytes
    per_block = max(1, BLOCK_BYTES // row_bytes)
    if per_block * row_bytes > buf.nbytes:  # one row is over BLOCK_BYTES
        buf = np.empty(per_block * row_bytes, np.uint8)
    block = buf[:per_block * row_bytes].view(a.dtype).reshape(per_block, rows.shape[1])
    for i in range(0, rows.shape[0], per_block):
        out = block[:min(per_block, rows.shape[0] - i)]
        np.copyto(out, rows[i:i + len(out)])
        data = out.data.cast("B")
        f.write(data)
        h.update(data)
    return h.hexdigest()


def write_arrays(folder: Path, arrays: dict[str, np.ndarray]) -> tuple[dict[str, Any], list[Path]]:
    """Write ``arrays`` into ``folder`` (not yet fsynced); (manifest, the files written).

    A large array's file left in ``folder`` by an earlier checkpoint is overwritten in place and
    cut to its new length; files of arrays this checkpoint no longer has are removed.
    """
    small = {k: v for k, v in arrays.items() if np.asarray(v).nbytes < LARGE_BYTES}
    large = {k: np.asarray(v) for k, v in arrays.items() if k not in small}
    buf = np.empty(BLOCK_BYTES, np.uint8)
    npz = folder / ARRAYS_FILE
    with open(npz, "wb") as f:  # small: the zip's CRC-32s cost little
        np.savez(f, **small)  # type: ignore[arg-type]  # numpy's stub: **kwds are arrays
    manifest: dict[str, Any] = {"arrays_bytes": npz.stat().st_size, "arrays_crc32": zip_crcs(npz)}
    entries: dict[str, dict[str, Any]] = {}
    for key, a in large.items():
        path = folder / npy_name(key)
        with open(path, "r+b" if path.exists() else "wb") as f:
            hexdigest = _write_npy(f, a, buf)
            f.truncate()
            size = f.tell()
        entries[key] = {"file": path.name, "bytes": size, "dtype": a.dtype.str,
                        "shape": list(a.shape), "xxh3_128": hexdigest}
    keep = {e["file"] for e in entries.values()}
    for stale in folder.glob("*.npy"):
        if stale.name not in keep:
            stale.unlink()
    manifest[LARGE_KEY] = entries
    return manifest, [npz, *(folder / e["file"] for e in entries.values())]


def _large_problem(folder: Path, key: str, entry: dict[str, Any], a: np.ndarray | None) -> str:
    """'' when the file (and, given, its array ``a``) is what the manifest records."""
    path = folder / entry["file"]
    if not path.is_file():
        return f"{path}: missing"
    if path.stat().st_size != entry["bytes"]:
        return (f"{path}: {path.stat().st_size} bytes, progress.json records {entry['bytes']}")
    if a is not None and (a.dtype.str != entry["dtype"] or list(a.shape) != entry["shape"]
                          or digest(np.ascontiguousarray(a)) != entry["xxh3_128"]):
        return f"{path}: not the array progress.json records ({key}: dtype, shape or XXH3-128)"
    return ""


def read_arrays(folder: Path, manifest: dict[str, Any]) -> dict[str, np.ndarray]:
    """Every array of the checkpoint in ``folder``, each checked against ``manifest``.

    Raises ValueError (one line naming the file) for an array that is not what was written.
    """
    npz = folder / ARRAYS_FILE
    if "arrays_bytes" in manifest and npz.stat().st_size != manifest["arrays_bytes"]:
        raise ValueError(f"{npz}: not the size progress.json records")
    if manifest.get("arrays_crc32") is not None and zip_crcs(npz) != manifest["arrays_crc32"]:
        raise ValueError(f"{npz}: not the arrays progress.json records (CRC-32s)")
    with np.load(npz, allow_pickle=False) as z:  # each array's CRC-32 checked
        arrays = {k: z[k] for k in z.files}
    for key, entry in (manifest.get(LARGE_KEY) or {}).items():
        problem = _large_problem(folder, key, entry, None)
        if problem:
            raise ValueError(problem)
        a = np.load(folder / entry["file"], allow_pickle=False)
        problem = _large_problem(folder, key, entry, a)
        if problem:
            raise ValueError(problem)
        arrays[key] = a
    return arrays


def array_problems(folder: Path, manifest: dict[str, Any], deep: bool) -> list[str]:
    """The large arrays' problems, one line each: each file present and of its recorded size,
    and with ``deep`` read whole against its digest, dtype and shape."""
    out = []
    for key, entry in (manifest.get(LARGE_KEY) or {}).items():
        problem = _large_problem(folder, key, entry, None)
        if not problem and deep:
            try:
                a = np.load(folder / entry["file"], allow_pickle=False)
            except Exception as exc:  # noqa: BLE001 -- a torn header raises several types
                problem = f"{folder / entry['file']}: unreadable ({type(exc).__name__})"
            else:
                problem = _large_problem(folder, key, entry, a)
        if problem:
            out.append(problem)
    return out
