"""Finished realizations on disk, so that an interrupted ensemble computes only
the rest (resume at realization granularity).

One job: save each finished ``RealizationResult`` of an ensemble as one file
and give it back when the same realization is asked for again.  A
realization is deterministic for its task (its seed is spawned from the root
seed, ``solver.ensemble``), so a reused result is exactly the one a new
computation would give, and an experiment resumed from a store equals an
uninterrupted one bit for bit.

Layout
------
``<directory>/r<index>-<key>.npz``, one per realization, where ``key`` is the
first 20 hex digits of the SHA-256 of the task (realization index, its
``PrepareConfig``, its tests' ``TestConfig`` s) and of the solver version: a
file written for another experiment, another seed or another version is
never taken for this one.  Each file is an ``.npz`` without pickles
(``allow_pickle=False`` on reading): the arrays of the curves and snapshots
under ``c/<test>/<curve>`` and ``s/<test>/<k>/<field>``, and one ``meta``
string of JSON (index, seed, key, failures, packing diagnostics, wall time,
the scalar fields of each snapshot, and ``sha256``: the checksum of the rest
of ``meta`` and of every array, name, dtype, shape and bytes).  Floats in
JSON are written with ``repr`` and read back exactly; NaN is allowed there.
Files are written atomically (``solver.jsonio.write_bytes_atomic``), so a
crash leaves a whole file or none; a file that cannot be read back, or whose
content differs from its checksum (an edited value), is ignored (and
recomputed).

Only realizations that returned are saved: a realization lost with its
worker (``stage="worker"``) is not deterministic data and is run again.
"""
from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

from . import __version__
from .jsonio import write_bytes_atomic
from .realization import Failure, RealizationResult

__all__ = ["RealizationStore", "task_key"]

_FORMAT = 2


def _checksum(meta: dict, arrays) -> str:
    """SHA-256 of ``meta`` (without its own checksum) and of each array's
    name, dtype, shape and bytes, in name order."""
    digest = hashlib.sha256(json.dumps({k: v for k, v in meta.items() if k != "sha256"}, sort_keys=True,
                                       default=_plain).encode())
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        digest.update(f"\0{name}\0{value.dtype.str}\0{value.shape}\0".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def task_key(task) -> str:
    """The identity of a realization: a hash of its task and the solver version."""
    doc = {"format": _FORMAT, "version": __version__, "index": task.index,
           "prepare": task.prepare.model_dump(mode="json"),
           "tests": [[name, test.model_dump(mode="json")] for name, test in task.tests]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:20]


def _plain(value):
    """JSON fallback for numpy scalars and arrays (exact: float64 -> float)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in a realization file")


class RealizationStore:
    """A directory of finished realizations (module docstring: layout).

    Parameters
    ----------
    directory : str or Path
        created on the first save.
    """

    def __init__(self, directory):
        self.directory = Path(directory)

    def path(self, task) -> Path:
        return self.directory / f"r{task.index:06d}-{task_key(task)}.npz"

    def save(self, task, result) -> Path:
        """Write ``result`` (a ``RealizationResult`` of ``task``) atomically."""
        arrays: dict[str, np.ndarray] = {}
        for test, curves in result.curves.items():
            for name, values in curves.items():
                arrays[f"c/{test}/{name}"] = np.asarray(values)
        snapshots = {}
        for test, snaps in result.snapshots.items():
            snapshots[test] = []
            for k, snap in enumerate(snaps):
                scalars = {}
                for field, value in snap.items():
                    if isinstance(value, np.ndarray):
                        arrays[f"s/{test}/{k}/{field}"] = value
                    else:
                        scalars[field] = value
                snapshots[test].append({"scalars": scalars, "order": list(snap)})
        meta = {"format": _FORMAT, "key": task_key(task), "index": result.index, "seed": result.seed,
                "curves": {test: list(curves) for test, curves in result.curves.items()},
                "snapshots": snapshots, "failures": [f.to_json() for f in result.failures],
                "packing": result.packing, "wall_seconds": result.wall_seconds}
        meta["sha256"] = _checksum(json.loads(json.dumps(meta, default=_plain)), arrays)
        buffer = io.BytesIO()
        np.savez(buffer, meta=np.array(json.dumps(meta, default=_plain)), **arrays)
        self.directory.mkdir(parents=True, exist_ok=True)
        return write_bytes_atomic(self.path(task), buffer.getvalue())

    def load(self, task):
        """The saved ``RealizationResult`` of ``task``, or None (absent,
        written for another task, or unreadable)."""
        path = self.path(task)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as npz:
                meta = json.loads(str(npz["meta"]))
                if meta.get("format") != _FORMAT or meta.get("key") != task_key(task) \
                        or meta.get("index") != task.index:
                    return None
                curves = {test: {name: npz[f"c/{test}/{name}"] for name in names}
                          for test, names in meta["curves"].items()}
                snapshots = {}
                for test, snaps in meta["snapshots"].items():
                    snapshots[test] = []
                    for k, snap in enumerate(snaps):
                        fields = {field: (snap["scalars"][field] if field in snap["scalars"]
                                          else npz[f"s/{test}/{k}/{field}"]) for field in snap["order"]}
                        snapshots[test].append(fields)
                failures = [Failure(**f) for f in meta["failures"]]
                arrays = {name: npz[name] for name in npz.files if name != "meta"}
                if meta.get("sha256") != _checksum(meta, arrays):
                    return None  # edited or damaged: computed again
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
            return None  # damaged or foreign: computed again
        return RealizationResult(index=meta["index"], seed=meta["seed"], curves=curves, snapshots=snapshots,
                                 failures=failures, packing=meta["packing"], wall_seconds=meta["wall_seconds"],
                                 resumed=True)

    def __repr__(self) -> str:
        return f"RealizationStore({str(self.directory)!r})"


def as_store(store) -> Optional[RealizationStore]:
    """``store`` as a RealizationStore: None, a store, or a directory path."""
    if store is None or isinstance(store, RealizationStore):
        return store
    return RealizationStore(store)
