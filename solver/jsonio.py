"""JSON cleaning and atomic file writes: the one home of both.

Used by the solver's outputs (results.json, CSV, report, packings) and by
the service's run directories, so that every file biaxdem writes is either
the old version or the complete new one, never a torn mix:

* ``clean`` turns numpy scalars and arrays into Python numbers and lists,
  tuples into lists, keys into strings, and non-finite floats into ``None``
  (strict JSON has no NaN or Infinity).
* ``write_bytes_atomic`` writes a temporary file in the target's directory,
  fsyncs it, renames it over the target (``os.replace`` is atomic on POSIX)
  and fsyncs the directory so that the rename itself survives a power cut.
  On any failure (disk full, say) the temporary file is removed and the
  error propagates unchanged.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["clean", "dumps", "encode", "write_bytes_atomic", "write_text_atomic", "write_json_atomic"]


def clean(obj: Any) -> Any:
    """``obj`` as strict-JSON-safe Python data (NaN and +/-inf become None)."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def dumps(obj: Any, indent: int | None = None) -> str:
    """Strict JSON text of ``clean(obj)``; compact unless ``indent`` is given."""
    separators = (",", ":") if indent is None else (",", ": ")
    return json.dumps(clean(obj), allow_nan=False, indent=indent, separators=separators)


def encode(obj: Any) -> bytes:
    """Compact strict JSON of ``clean(obj)`` as UTF-8 bytes."""
    return dumps(obj).encode()


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # a platform without directory file descriptors
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename,
    fsync of the directory); the temporary file never outlives a failure."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)
    return path


def write_text_atomic(path, text: str) -> Path:
    """``write_bytes_atomic`` of UTF-8 text."""
    return write_bytes_atomic(path, text.encode())


def write_json_atomic(path, obj: Any, indent: int | None = None) -> Path:
    """``write_bytes_atomic`` of ``dumps(obj, indent)``."""
    return write_bytes_atomic(path, dumps(obj, indent).encode())
