"""The reusable points of parameter studies, checksummed on disk.

One job: keep the result document of each computed study point (an
``ExperimentResult.to_json`` without snapshots) under its key
(``solver.study.point_key``: config, seeds and version), and give it back
only when it is exactly what was written.

Layout
------
``<directory>/<key>.json``: one line of JSON, the header ``{"format",
"key", "size", "sha256"}`` of the body, then the body, the document as
compact JSON.  A file whose header does not parse, names another key or
format, or whose body differs in size or SHA-256 from the header (an edited
value, a truncated or emptied file, a file of an older layout) is damaged:
``load`` logs it, removes it and answers None, so the point is computed
again and never served as data.  Files are written atomically
(``solver.jsonio.write_bytes_atomic``).
"""
from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Optional

from .jsonio import encode, write_bytes_atomic

__all__ = ["PointCache"]

log = logging.getLogger("biaxdem.study")

_FORMAT = 1


class PointCache:
    """A directory of computed study points (module docstring: layout)."""

    def __init__(self, directory):
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.json"

    def save(self, key: str, doc: dict) -> Path:
        """Write ``doc`` under ``key`` with its checksum, atomically."""
        body = encode(doc)
        header = {"format": _FORMAT, "key": key, "size": len(body), "sha256": hashlib.sha256(body).hexdigest()}
        self.directory.mkdir(parents=True, exist_ok=True)
        return write_bytes_atomic(self.path(key), encode(header) + b"\n" + body)

    def load(self, key: str) -> Optional[dict]:
        """The document stored under ``key``; None when absent or damaged (a
        damaged file is logged and removed)."""
        path = self.path(key)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            return self._damaged(path, f"unreadable ({exc})")
        head, _, body = data.partition(b"\n")
        try:
            header = json.loads(head)
            fields = (header["format"], header["key"], header["size"], header["sha256"])
        except (ValueError, TypeError, KeyError):
            return self._damaged(path, "no valid header")
        if fields[:2] != (_FORMAT, key):
            return self._damaged(path, f"written for format {fields[0]!r}, key {fields[1]!r}")
        if len(body) != fields[2] or hashlib.sha256(body).hexdigest() != fields[3]:
            return self._damaged(path, f"its {len(body)} bytes differ from the {fields[2]} written "
                                       "(size or SHA-256)")
        try:
            return json.loads(body)
        except ValueError as exc:  # pragma: no cover - the checksum matched what was written
            return self._damaged(path, f"not JSON ({exc})")

    @staticmethod
    def _damaged(path: Path, why: str) -> None:
        log.warning("study point cache: %s is damaged (%s): computing the point again", path, why)
        try:
            path.unlink()
        except OSError:
            pass
        return None

    def __repr__(self) -> str:
        return f"PointCache({str(self.directory)!r})"
