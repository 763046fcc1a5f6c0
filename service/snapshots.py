"""The stored snapshots part of a run: one file that the API reads one
snapshot at a time.

A 1000-disk run's snapshots are about 5 MB of JSON and a 20 000-disk one's
100 MB, while the page asks for one snapshot per slider move; so the part is
not one JSON document but ``snapshots.ndjson``:

* line 1, the index: ``{"format": FORMAT, "snapshots": [entry, ...]}``, each
  entry the list item of the API (``SnapshotInfo``) plus ``offset`` and
  ``length``, the byte range of that snapshot's line counted from the start
  of line 2, and ``sha256``, the hash of those bytes (checked when served);
* then one line per snapshot: a JSON object, the snapshot of
  ``ExperimentResult.to_json()["snapshots"]`` with ``index``, ``test``,
  ``strain_name`` and ``strain`` added.

Snapshots are numbered k = 0, 1, ... over the tests in the order of
``solver.config.TEST_NAMES``, then in record order.  Listing reads line 1;
an item is one seek and one read, with no parsing (the run id is spliced in).
The file's name and place are ``service.rundir.RunDir``'s.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Optional

from solver.config import STRAIN_NAMES, TEST_NAMES

__all__ = ["FORMAT", "encode_snapshots", "read_index", "read_snapshot", "public_entry"]

FORMAT = "biaxdem-snapshots/1"


def _info(index: int, test: str, snap: dict) -> dict:
    sxx, syy = snap.get("sigma_xx"), snap.get("sigma_yy")
    strain_name = STRAIN_NAMES[test]
    return {
        "index": index, "test": test, "realization": snap.get("realization", 0), "record": snap["record"],
        "strain_name": strain_name, "strain": snap.get(strain_name), "time": snap["time"],
        "n_particles": len(snap["radius"]), "n_contacts": len(snap["force"]),
        "sigma_v": None if sxx is None or syy is None else 0.5 * (sxx + syy),
        "sigma_dev": None if sxx is None or syy is None else 0.5 * (sxx - syy),
    }


def encode_snapshots(by_test: Optional[dict]) -> bytes:
    """The part's bytes for ``{"isotropic": [...] or None, "pure_shear": ...}``
    (JSON-safe snapshots, as in ``ExperimentResult.to_json``)."""
    by_test = by_test or {}
    entries, lines, offset = [], [], 0
    for test in TEST_NAMES:
        for snap in by_test.get(test) or ():
            info = _info(len(entries), test, snap)
            line = json.dumps({key: info[key] for key in ("index", "test", "strain_name", "strain")} | snap,
                              allow_nan=False, separators=(",", ":")).encode() + b"\n"
            entries.append({**info, "offset": offset, "length": len(line) - 1,
                            "sha256": hashlib.sha256(line[:-1]).hexdigest()})
            lines.append(line)
            offset += len(line)
    head = json.dumps({"format": FORMAT, "snapshots": entries}, allow_nan=False, separators=(",", ":")).encode()
    return b"".join([head, b"\n", *lines])


def read_index(path: Path, sha256: Optional[str] = None) -> Optional[list[dict]]:
    """The index entries of the part at ``path``; None if there is no such file
    (a run stored before snapshots existed).  ``ValueError`` when the index
    line is not a valid index (or its hash is not ``sha256``, if given)."""
    try:
        with open(path, "rb") as f:
            line = f.readline()
    except FileNotFoundError:
        return None
    if sha256 is not None and hashlib.sha256(line.rstrip(b"\n")).hexdigest() != sha256:
        raise ValueError("its index line differs from the one written")
    head = json.loads(line)
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise ValueError(f"{path.name} is not a {FORMAT} file")
    entries = head.get("snapshots")
    if not isinstance(entries, list) or not all(
            isinstance(e, dict) and isinstance(e.get("offset"), int) and isinstance(e.get("length"), int)
            for e in entries):
        raise ValueError("its index has no valid list of snapshots")
    return entries


def read_snapshot(path: Path, entry: dict) -> bytes:
    """The stored JSON object of one snapshot (``entry`` from ``read_index``);
    ``ValueError`` when the bytes are not those written."""
    with open(path, "rb") as f:
        f.readline()
        f.seek(f.tell() + entry["offset"])
        data = f.read(entry["length"])
    expected = entry.get("sha256")
    if len(data) != entry["length"] or (expected is not None and hashlib.sha256(data).hexdigest() != expected):
        raise ValueError("its bytes differ from those written")
    return data


def public_entry(entry: dict) -> dict:
    """An index entry as the API lists it (without its byte range)."""
    return {key: value for key, value in entry.items() if key not in ("offset", "length", "sha256")}
