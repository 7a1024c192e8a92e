"""Atomic files: a reader sees the old file or the new one, never a torn one.

Parquet files cannot be appended to and a killed writer leaves an unreadable file, so every file
is written whole to a hidden temporary name beside its target (``.<name>.<pid>-<thread>.tmp``),
flushed to disk, and moved into place with ``os.replace`` (atomic on one filesystem).
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

TMP_SUFFIX = ".tmp"


def tmp_path(path: Path) -> Path:
    # pid and thread in the name: two writers of one file never share a temporary file
    return path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}{TMP_SUFFIX}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a hidden temporary file beside ``path``, then ``os.replace`` it; a write
    that fails (a full disk, a signal, ``path`` a directory) removes its temporary file."""
    path = Path(path)
    tmp = tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_output(path: str | Path, data: bytes) -> None:
    """A file the user named (a command's ``--out``): atomically (:func:`atomic_write_bytes`)
    when it is a regular file or not there yet; written straight into it when it is a device or
    a pipe (``/dev/stdout``, ``/dev/null``, a FIFO), which a rename would replace with a file."""
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        with open(path, "wb") as f:
            f.write(data)
        return
    atomic_write_bytes(path, data)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def write_parquet(table: pa.Table, path: str | Path) -> str:
    """Write a whole Parquet file atomically (schema metadata kept), each data page with its
    CRC so that :func:`read_parquet` finds a page garbled on disk; returns the file's SHA-256.

    The page CRCs do not cover the page headers (which hold the page's min/max statistics): a
    garbled header can still read back, so the run's record keeps the file's SHA-256 too."""
    import hashlib

    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, write_page_checksum=True)
    data = buf.getvalue().to_pybytes()
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def rows_sha256(table: pa.Table, schema: pa.Schema) -> str | None:
    """SHA-256 of a table's rows in ``schema`` (column names and values as JSON, floats by their
    shortest exact repr): the same rows give the same digest whatever the Parquet bytes, which
    another pyarrow version may encode otherwise. None unless the table has exactly the schema's
    columns, in its order and of its types (an extra or reordered column is no match)."""
    import hashlib

    if not table.schema.remove_metadata().equals(schema.remove_metadata()):
        return None
    h = hashlib.sha256()
    for name, column in zip(table.column_names, table.columns, strict=True):
        h.update(json.dumps([name, column.to_pylist()], default=str).encode())
    return h.hexdigest()


def read_parquet(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """A whole Parquet file, its page CRCs verified where it has them."""
    return pq.read_table(path, columns=columns, page_checksum_verification=True)


SELF_SHA256 = "record_sha256"  # the key of a JSON record's checksum of its other fields


def json_digest(obj: dict[str, Any]) -> str:
    """SHA-256 of ``obj`` without its ``SELF_SHA256`` key, in a canonical JSON text."""
    import hashlib

    data = {k: v for k, v in obj.items() if k != SELF_SHA256}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def atomic_write_checked_json(path: str | Path, obj: dict[str, Any]) -> None:
    """:func:`atomic_write_json` with a checksum of the content inside (``SELF_SHA256``): a
    byte garbled on disk that still leaves valid JSON is found by :func:`checksum_ok`."""
    atomic_write_json(path, {**obj, SELF_SHA256: json_digest(obj)})


def checksum_ok(obj: dict[str, Any]) -> bool:
    """False when ``obj`` carries a checksum that does not match it (none: True, an older or
    hand-written file)."""
    return SELF_SHA256 not in obj or obj[SELF_SHA256] == json_digest(obj)


def zip_crcs(path: str | Path) -> dict[str, int]:
    """Member name -> CRC-32 of a zip (.npz), from its central directory (a read of its end)."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return {i.filename: i.CRC for i in z.infolist()}


def read_json(path: str | Path) -> dict[str, Any] | None:
    """The JSON object in ``path``; None when it is missing, unreadable or not an object."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None
