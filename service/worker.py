"""The child process of one run (or one study): run the experiment, write its
result atomically.

A study (``run_study_child``) is one job: ``solver.study.run_study`` puts all
realizations of all its points in one pool of work, keeps every computed point
in the data directory's shared point cache (its layout is the solver's, so a
later study reuses it), keeps the finished realizations in the study
directory's realization store (so an attempt after a crash computes only the
others), then gives each point run its ordinary result parts
(``RunDir.write_result`` of the point's document, ``StudyResult.documents``)
and writes the study's ``study.json`` (with ``.csv`` and ``.html``) last.

``run_child`` is the target of a spawned process (a fresh interpreter: no
state shared with the server but the synchronisation objects).  It never
touches the store; it reports progress through a shared double, polls a
cancel event, and leaves exactly one outcome in its ``RunDir`` (the layout
is ``service.rundir``'s): the result parts and their manifest, or
``error.json`` with the exception type and message.  Finished realizations
are kept in the run directory's realization store as they finish, so that an
attempt after a crash or a restart computes only the others (the result is
the same: realizations are deterministic for their seed).  The error is also sent
through ``error_conn``, so that a failure to write (a full disk) still
reaches the dispatcher as the run's error.

Files are written by ``solver.jsonio`` (temporary file, fsync, rename, fsync
of the directory), so a reader sees either the old file or the whole new
one.  The process makes itself the leader of a new process group, so the
dispatcher can stop the run with everything it spawned (local ensemble
workers included) in one ``killpg``; a watchdog thread does the same when
the server dies, since the run will be repeated by the next server and must
not keep computing.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Optional

from .rundir import RunDir, StudyDir

__all__ = ["run_child", "run_study_child", "ResultWriteError"]


class ResultWriteError(OSError):
    """The result could not be written (a full disk, a read-only directory)."""


def _watch_parent(ppid: int, period: float = 0.5) -> None:
    """Kill this run's process group once the server that started it is gone."""
    def watch():
        while True:
            if os.getppid() != ppid:
                os.killpg(os.getpgrp(), signal.SIGKILL)
            time.sleep(period)

    threading.Thread(target=watch, name="biaxdem-parent-watch", daemon=True).start()


def run_child(run_id: str, config_json: str, runs_dir: str, progress_value, cancel_event,
              ppid: int, workers: Optional[int] = None, dask_address: Optional[str] = None,
              error_conn=None) -> None:
    """Run one experiment (the target of the spawned process)."""
    run_dir = RunDir(runs_dir, run_id)

    def body(progress, cancel) -> None:
        from solver.config import ExperimentConfig
        from solver.experiment import run_experiment

        run_dir.path.mkdir(parents=True, exist_ok=True)
        config = ExperimentConfig.model_validate_json(config_json)
        result = run_experiment(config, workers=workers, dask_address=dask_address,
                                progress=progress, cancel=cancel, realization_store=run_dir.realizations_path,
                                stage=_stage_writer(run_dir))
        _write(run_dir, result.to_json())
        run_dir.drop_realizations()

    _as_child(run_dir, body, progress_value, cancel_event, ppid, error_conn)


def run_study_child(study_id: str, config_json: str, data_dir: str, run_ids: list, progress_value, cancel_event,
                    ppid: int, workers: Optional[int] = None, dask_address: Optional[str] = None,
                    error_conn=None) -> None:
    """Run one study (the target of the spawned process); ``run_ids``: the
    point runs, in grid order."""
    data = Path(data_dir)
    study_dir = StudyDir(data / "studies", study_id)

    def body(progress, cancel) -> None:
        from solver.study import StudyConfig, run_study

        study_dir.path.mkdir(parents=True, exist_ok=True)
        config = StudyConfig.model_validate_json(config_json)
        result = run_study(config, out_dir=data, workers=workers, dask_address=dask_address,
                           progress=progress, cancel=cancel, realization_store=study_dir.realizations_path)
        for point, run_id in zip(result.points, run_ids):
            _write(RunDir(data / "runs", run_id).prepare(), result.documents[point["key"]])
        try:
            study_dir.write_study(result)
        except OSError as exc:
            raise ResultWriteError(exc.errno, f"could not write the study's result in {study_dir.path}: "
                                              f"{exc.strerror or exc}") from exc
        study_dir.drop_realizations()

    _as_child(study_dir, body, progress_value, cancel_event, ppid, error_conn)


def _stage_writer(run_dir: RunDir, period: float = 1.0):
    """``stage(text)`` recording the run's stage in its directory at most
    every ``period`` seconds (and always when the text changes kind: the
    identification after the ensemble)."""
    last = [-float("inf"), ""]

    def stage(text: str) -> None:
        now = time.monotonic()
        if now - last[0] < period and text.split(":")[0] == last[1].split(":")[0]:
            return
        last[0], last[1] = now, text
        try:
            run_dir.write_stage(text)
        except OSError:
            pass  # a hint for the page only

    return stage


def _write(run_dir: RunDir, doc: dict) -> None:
    try:
        run_dir.write_result(doc)
    except OSError as exc:
        raise ResultWriteError(exc.errno, f"could not write the run's result in {run_dir.path}: "
                                          f"{exc.strerror or exc}") from exc


def _as_child(run_dir: RunDir, body, progress_value, cancel_event, ppid: int, error_conn) -> None:
    """``body(progress, cancel)`` in this child process; every failure is
    recorded in ``run_dir`` and sent through ``error_conn``."""
    if hasattr(os, "setpgrp"):
        os.setpgrp()
        _watch_parent(ppid)

    def progress(fraction: float) -> None:
        try:
            progress_value.value = min(max(float(fraction), 0.0), 1.0)
        except (TypeError, ValueError):
            pass

    def cancel() -> bool:
        return cancel_event.is_set()

    try:
        body(progress, cancel)
    except BaseException as exc:  # noqa: BLE001 - every failure is recorded as data
        etype, message = type(exc).__name__, str(exc) or type(exc).__name__
        if isinstance(exc, ResultWriteError):
            message = exc.strerror
        if error_conn is not None:
            try:
                error_conn.send((etype, message))
            except (OSError, ValueError):
                pass
        try:
            run_dir.write_error(etype, message, traceback.format_exc(limit=20))
        except OSError:
            pass  # the dispatcher has the error from error_conn
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
