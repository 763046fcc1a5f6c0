"""The child process of one run: run the experiment, write its result atomically.

``run_child`` is the target of a spawned process (a fresh interpreter: no
state shared with the server but the two synchronisation objects).  It never
touches the store; it reports progress through a shared double, polls a
cancel event, and leaves exactly one outcome on disk:

* success: ``curves.json``, ``fit.json``, ``model.json``,
  ``snapshots.ndjson`` (realization 0's packing snapshots, the run's largest
  part: about 0.3 MB per 1000-disk snapshot; an index line, then one line per
  snapshot, see ``service.snapshots``) and, written last, ``summary.json``
  (its presence marks a complete result);
* failure or cancellation: ``error.json`` with the exception type and message.

Every file is written to a temporary name, flushed to disk and renamed over
the target (``os.replace`` is atomic on POSIX), so a reader sees either the
old file or the whole new one.  The process makes itself the leader of a new
process group, so the dispatcher can stop the run with everything it spawned
(local ensemble workers included) in one ``killpg``; a watchdog thread does
the same when the server dies, since the run will be repeated by the next
server and must not keep computing.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Optional

__all__ = ["RESULT_PARTS", "SUMMARY", "ERROR", "run_child", "write_json_atomic", "write_bytes_atomic",
           "clear_outcome", "split_result", "part_file", "encode_part", "json_safe"]

#: Result parts, in write order (files: ``part_file``); ``summary`` last marks completion.
RESULT_PARTS = ("curves", "fit", "model", "snapshots", "summary")
SUMMARY = "summary.json"
ERROR = "error.json"


def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` with numpy values as Python ones and NaN/inf as None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return json_safe(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def part_file(part: str) -> str:
    """The file name of a result part: ``<part>.json``, the snapshots apart."""
    from .snapshots import FILE

    return FILE if part == "snapshots" else f"{part}.json"


def encode_part(part: str, value: dict) -> bytes:
    """The stored bytes of a part of ``split_result``."""
    if part == "snapshots":
        from .snapshots import encode_snapshots

        return encode_snapshots(value.get("snapshots"))
    return json.dumps(value, allow_nan=False, separators=(",", ":")).encode()


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and ``os.replace``."""
    write_bytes_atomic(path, json.dumps(obj, allow_nan=False, separators=(",", ":")).encode())


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def clear_outcome(run_dir: Path) -> None:
    """Remove the files of an earlier attempt (results, error, temporaries)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return
    outcome = {ERROR} | {part_file(part) for part in RESULT_PARTS}
    for path in run_dir.iterdir():
        if path.name in outcome or path.name.endswith(".tmp"):
            path.unlink(missing_ok=True)


def split_result(doc: dict) -> dict[str, dict]:
    """The result document of ``ExperimentResult.to_json`` as the stored parts,
    each a JSON object (the API answers with it plus the run id)."""
    parts = {
        "curves": ("curves", "failures"),
        "fit": ("fit", "fit_error", "prediction_error"),
        "model": ("model",),
        "snapshots": ("snapshots",),
        "summary": ("config", "failures", "prediction_error", "provenance"),
    }
    return {part: {key: doc.get(key) for key in keys} for part, keys in parts.items()}


def _watch_parent(ppid: int, period: float = 0.5) -> None:
    """Kill this run's process group once the server that started it is gone."""
    def watch():
        while True:
            if os.getppid() != ppid:
                os.killpg(os.getpgrp(), signal.SIGKILL)
            time.sleep(period)

    threading.Thread(target=watch, name="biaxdem-parent-watch", daemon=True).start()


def run_child(run_id: str, config_json: str, run_dir: str, progress_value, cancel_event,
              ppid: int, workers: Optional[int] = None, dask_address: Optional[str] = None) -> None:
    """Run one experiment (the target of the spawned process)."""
    if hasattr(os, "setpgrp"):
        os.setpgrp()
        _watch_parent(ppid)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)

    def progress(fraction: float) -> None:
        try:
            progress_value.value = min(max(float(fraction), 0.0), 1.0)
        except (TypeError, ValueError):
            pass

    def cancel() -> bool:
        return cancel_event.is_set()

    try:
        from solver.config import ExperimentConfig
        from solver.experiment import run_experiment

        config = ExperimentConfig.model_validate_json(config_json)
        result = run_experiment(config, workers=workers, dask_address=dask_address,
                                progress=progress, cancel=cancel)
        parts = split_result(json_safe(result.to_json()))
        for part in RESULT_PARTS:
            write_bytes_atomic(run_dir / part_file(part), encode_part(part, parts[part]))
    except BaseException as exc:  # noqa: BLE001 - every failure is recorded as data
        write_json_atomic(run_dir / ERROR, {
            "type": type(exc).__name__,
            "message": str(exc) or type(exc).__name__,
            "traceback": traceback.format_exc(limit=20),
        })
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
