"""The dispatcher: a thread of the server that leases queued runs and studies
and runs each in its own child process.

A study is one job like a run (``store.lease_job`` takes the oldest queued
of either): one child runs ``solver.study.run_study`` with all the study's
realizations in one pool, and its point runs follow its status; when the
child has written the points' results, each point run succeeds (or, without
its result, fails) in the same transaction as the study.

Its loop, every ``tick_seconds``::

    reap children that exited        -> finish(succeeded | failed | cancelled)
    reap orphaned ensemble workers   -> no zombies when the server is PID 1
    heartbeat the living ones        -> lease renewed, progress stored, cancel flags
                                        read, wall-clock limit enforced
    sweep stalled leases (sometimes) -> requeue_stalled, then the retention rule
    while a slot is free and a run is queued: lease it and spawn its child

All status changes go through the store; the child only writes files.  The
dispatcher holds an exclusive lock on the data directory while it lives, so
at start-up every run still marked running belongs to a server that died: it
is requeued at once instead of waiting for its lease to expire (the lease
remains the rule for a dispatcher that hangs without dying).
"""
from __future__ import annotations

import logging
import math
import multiprocessing
import os
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from solver import jsonio

from . import procs
from .rundir import RunDir, StudyDir, delete_run, delete_study, study_size
from .settings import Settings
from .states import RunOutcome, RunStatus, run_outcome
from .store import RunStore
from .worker import run_child, run_study_child

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: leases alone protect the runs
    fcntl = None

__all__ = ["Dispatcher", "DataDirLocked"]

log = logging.getLogger("biaxdem.service")


class DataDirLocked(RuntimeError):
    """Another server's dispatcher holds this data directory."""


@dataclass
class _Active:
    run_id: str
    process: multiprocessing.process.BaseProcess
    progress: object
    cancel_event: object
    error_conn: object = None
    sent_error: Optional[tuple[str, str]] = None
    outcome: Optional[tuple] = None
    cancel_sent_at: Optional[float] = None
    timed_out: bool = False
    job: str = "run"
    started: float = field(default_factory=time.monotonic)
    last_beat: float = field(default_factory=time.monotonic)


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


class Dispatcher:
    """Leases runs from ``store`` and executes them under ``settings``."""

    def __init__(self, settings: Settings, store: RunStore):
        self.settings = settings
        self.store = store
        self.owner = f"{os.uname().nodename if hasattr(os, 'uname') else 'host'}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._ctx = multiprocessing.get_context("spawn")
        self._active: dict[str, _Active] = {}
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._lock_file = None
        self._last_sweep = 0.0
        self.heartbeat_seconds = min(1.0, settings.lease_seconds / 5.0)
        self.error: Optional[BaseException] = None

    # -- life cycle -------------------------------------------------------------------
    def start(self) -> None:
        """Lock the data directory, requeue what a dead server left running, start the loop."""
        self._lock_data_dir()
        for run_id, status in self.store.requeue_stalled(self.settings.max_attempts, now=float("inf")):
            log.warning("run %s was running when the service stopped: now %s", run_id, status)
        self._thread = threading.Thread(target=self._loop, name="biaxdem-dispatcher", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the loop; kill running children and give their runs back to the queue."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        for active in list(self._active.values()):
            self._kill(active)
            active.process.join(timeout)
            if active.job == "study":
                self.store.studies.release(active.run_id, self.owner)
            else:
                self.store.release(active.run_id, self.owner)
            self._close(active)
        self._active.clear()
        procs.reap_orphans()
        if self._lock_file is not None:
            self._lock_file.close()
            self._lock_file = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def active_runs(self) -> list[str]:
        return list(self._active)

    @staticmethod
    def lock_data_dir(data_dir: Path):
        """An open file holding the exclusive lock of ``data_dir``; raises
        ``DataDirLocked`` when another server holds it."""
        data_dir.mkdir(parents=True, exist_ok=True)
        handle = open(data_dir / "dispatcher.lock", "a+")
        if fcntl is not None:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.seek(0)
                holder = handle.read().strip() or "unknown"
                handle.close()
                raise DataDirLocked(
                    f"data directory {data_dir} is in use by another biaxdem server "
                    f"({holder}); stop it or choose another --data-dir") from None
        return handle

    def _lock_data_dir(self) -> None:
        handle = self.lock_data_dir(self.settings.data_dir)
        handle.seek(0)
        handle.truncate()
        handle.write(self.owner + "\n")
        handle.flush()
        self._lock_file = handle

    # -- the loop -----------------------------------------------------------------------
    def retry_delay(self, failures: int) -> float:
        """The wait after ``failures`` consecutive failed steps: the tick,
        doubled per failure, at most a quarter of the lease (so leases are
        still renewed in time once the store answers again)."""
        if failures <= 0:
            return self.settings.tick_seconds
        cap = max(self.settings.tick_seconds, min(5.0, self.settings.lease_seconds / 4.0))
        return min(cap, self.settings.tick_seconds * 2.0 ** min(failures, 30))

    def _loop(self) -> None:
        failures, logged = 0, (None, -math.inf)  # (type and text, when) of the last traceback logged
        while not self._stop.is_set():
            try:
                self._step()
                if failures:
                    log.warning("dispatcher: working again after %d failed steps", failures)
                self.error, failures = None, 0
            except Exception as exc:  # noqa: BLE001 - keep dispatching; /readyz shows the error
                failures += 1
                self.error = exc
                # a full disk or a broken store fails step after step the same way: one traceback per
                # distinct error a minute, a line now and then, and a growing wait instead of a spin
                signature, now = (type(exc).__name__, str(exc)), time.monotonic()
                if signature != logged[0] or now - logged[1] > 60.0:
                    log.exception("dispatcher step failed")
                    logged = (signature, now)
                elif failures % 20 == 0:
                    log.warning("dispatcher: still failing (%d steps): %s: %s", failures, *signature)
            self._stop.wait(self.retry_delay(failures))

    def _step(self) -> None:
        self._reap()
        procs.reap_orphans(keep=[a.process.pid for a in self._active.values()])
        self._heartbeat()
        now = time.monotonic()
        if now - self._last_sweep >= self.settings.lease_seconds / 2.0:
            self._last_sweep = now
            for run_id, status in self.store.requeue_stalled(self.settings.max_attempts):
                log.warning("run %s: lease expired, now %s", run_id, status)
            self.retain()
        while len(self._active) < self.settings.max_parallel_runs and not self._stop.is_set():
            leased = self.store.lease_job(self.owner, self.settings.lease_seconds)
            if leased is None:
                break
            self._launch(*leased)

    def run_dir(self, run_id: str) -> RunDir:
        return RunDir(self.settings.runs_dir, run_id)

    def study_dir(self, study_id: str) -> StudyDir:
        return StudyDir(self.settings.studies_dir, study_id)

    def _finish(self, job: str, job_id: str, status: str, etype: Optional[str] = None,
                message: Optional[str] = None, points: Optional[dict] = None) -> bool:
        if job == "study":
            return self.store.studies.finish(job_id, self.owner, status, etype, message, points)
        return self.store.finish(job_id, self.owner, status, etype, message)

    def _launch(self, job: str, row: dict) -> None:
        run_id = row["id"]
        study = job == "study"
        try:
            (self.study_dir(run_id) if study else self.run_dir(run_id)).prepare()
        except OSError as exc:
            self._finish(job, run_id, RunStatus.failed, "ResultWriteError",
                         f"could not prepare the {job}'s directory: {exc}")
            return
        progress = self._ctx.Value("d", 0.0, lock=False)
        cancel_event = self._ctx.Event()
        error_recv, error_send = self._ctx.Pipe(duplex=False)
        if study:
            point_runs = [point["id"] for point in self.store.studies.runs(run_id)]
            target, args = run_study_child, (run_id, jsonio.dumps(row["config"]), str(self.settings.data_dir),
                                             point_runs, progress, cancel_event, os.getpid())
        else:
            target, args = run_child, (run_id, jsonio.dumps(row["config"]), str(self.settings.runs_dir), progress,
                                       cancel_event, os.getpid())
        process = self._ctx.Process(
            target=target, name=f"biaxdem-{job}-{run_id[:8]}", args=args,
            kwargs={"workers": self.settings.workers_per_run, "dask_address": self.settings.dask_address,
                    "error_conn": error_send})
        try:
            process.start()
        except Exception as exc:  # noqa: BLE001 - a run that cannot start is a failed run
            error_recv.close()
            self._finish(job, run_id, RunStatus.failed, "WorkerStartError", f"could not start the {job}: {exc}")
            return
        finally:
            error_send.close()
        self._active[run_id] = _Active(run_id, process, progress, cancel_event, error_recv, job=job)
        log.info("%s %s: started (attempt %s, pid %s)", job, run_id, row["attempts"], process.pid)

    def _kill(self, active: _Active) -> None:
        """SIGKILL the run's whole process group (the child leads its own group)."""
        procs.kill_group(active.process)

    @staticmethod
    def _close(active: _Active) -> None:
        if active.error_conn is not None:
            active.error_conn.close()
        try:
            active.process.close()
        except ValueError:  # still alive after SIGKILL and the timeout: leave it to the OS
            log.error("run %s: process %s did not exit", active.run_id, active.process.pid)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        for active in list(self._active.values()):
            if active.process.exitcode is not None:
                continue
            if active.cancel_sent_at is not None and now - active.cancel_sent_at > self.settings.cancel_grace_seconds:
                self._kill(active)
                continue
            limit = self.settings.max_run_seconds
            if limit is not None and not active.timed_out and now - active.started > limit:
                log.warning("%s %s: over the wall-clock limit of %s s, stopping it", active.job, active.run_id, limit)
                active.timed_out = True
                active.cancel_event.set()
                active.cancel_sent_at = now
                continue
            if now - active.last_beat < self.heartbeat_seconds and active.cancel_sent_at is None:
                continue
            active.last_beat = now
            beat = self.store.studies.heartbeat if active.job == "study" else self.store.heartbeat
            cancel = beat(active.run_id, self.owner, active.progress.value, self.settings.lease_seconds)
            if cancel is None:
                log.warning("%s %s: lease lost, stopping its process", active.job, active.run_id)
                self._kill(active)
                active.process.join(5.0)
                del self._active[active.run_id]
            elif cancel and active.cancel_sent_at is None:
                active.cancel_event.set()
                active.cancel_sent_at = now

    def retain(self) -> list[str]:
        """Delete the oldest finished jobs beyond the retention settings
        (``keep_runs`` jobs, ``keep_bytes`` bytes of their files); returns their ids.

        A job is a run of its own or a study with its point runs: a study
        counts once towards ``keep_runs`` and with all its files towards
        ``keep_bytes``, and is deleted whole."""
        keep_runs, keep_bytes = self.settings.keep_runs, self.settings.keep_bytes
        if keep_runs is None and keep_bytes is None:
            return []
        settings = self.settings
        finished = [("run", row) for row in self.store.finished_oldest_first()]
        finished += [("study", row) for row in self.store.studies.finished_oldest_first()]
        finished.sort(key=lambda job: job[1]["finished_at"] or 0.0)

        def size(job, row) -> int:
            if keep_bytes is None:
                return 0
            if job == "run":
                return self.run_dir(row["id"]).size_bytes()
            points = [p["id"] for p in self.store.studies.runs(row["id"])]
            return study_size(settings.studies_dir, settings.runs_dir, row["id"], points)

        sizes = [size(job, row) for job, row in finished]
        count, total, removed = len(finished), sum(sizes), []
        for (job, row), nbytes in zip(finished, sizes):
            if not ((keep_runs is not None and count > keep_runs) or (keep_bytes is not None and total > keep_bytes)):
                break
            if job == "run":
                gone = delete_run(self.store, settings.runs_dir, row["id"])
            else:
                gone = delete_study(self.store, settings.studies_dir, settings.runs_dir, row["id"])
            if gone is not None:
                removed.append(row["id"])
                log.info("%s %s: deleted by the retention rule", job, row["id"])
            count, total = count - 1, total - nbytes
        return removed

    def _reap(self) -> None:
        finished = False
        for active in list(self._active.values()):
            process = active.process
            if process.exitcode is None:
                continue
            process.join()
            code = process.exitcode
            if active.outcome is None:  # decided once: the store may refuse to record it (a full disk)
                active.outcome = self._outcome(active, code)
            status, etype, message = active.outcome
            points = self._point_outcomes(active.run_id) if active.job == "study" and status == RunStatus.succeeded \
                else None
            if not self._finish(active.job, active.run_id, status, etype, message, points):
                log.warning("%s %s: finished after losing its lease; outcome dropped", active.job, active.run_id)
            else:
                self._log_outcome(active.job, active.run_id, status, etype, message, points)
            self._close(active)
            del self._active[active.run_id]
            finished = True
        if finished:
            self.retain()

    @staticmethod
    def _log_outcome(job: str, job_id: str, status: str, etype: Optional[str], message: Optional[str],
                     points: Optional[dict]) -> None:
        """One log line per finished run or study, saying its outcome
        (``service.states.run_outcome``): a warning unless it fully succeeded."""
        outcome = run_outcome(status, etype)
        if job == "study":
            unidentified = sum(1 for p_status, p_etype, _ in (points or {}).values()
                               if run_outcome(p_status, p_etype) != RunOutcome.succeeded)
            if status == RunStatus.succeeded and unidentified:
                log.warning("study %s: succeeded; %d of %d points without identification", job_id,
                            unidentified, len(points))
                return
        if outcome == RunOutcome.succeeded:
            log.info("%s %s: succeeded", job, job_id)
        elif outcome == RunOutcome.identification_failed:
            log.warning("%s %s: simulations succeeded, identification failed: %s: %s", job, job_id, etype, message)
        else:
            log.warning("%s %s: %s: %s: %s", job, job_id, outcome, etype, message)

    @staticmethod
    def _sent_error(active: _Active) -> Optional[tuple[str, str]]:
        """The ``(type, message)`` the child sent before exiting, if any (read
        once and kept: a reap whose store write fails is repeated)."""
        if active.sent_error is None:
            try:
                if active.error_conn is not None and active.error_conn.poll():
                    etype, message = active.error_conn.recv()
                    active.sent_error = (str(etype), str(message))
            except (EOFError, OSError, ValueError, TypeError):
                pass
        return active.sent_error

    def _point_outcomes(self, study_id: str) -> dict:
        """Per point run of a study that succeeded: succeeded with its result
        written, else failed."""
        out = {}
        for point in self.store.studies.runs(study_id):
            run_dir = self.run_dir(point["id"])
            if run_dir.complete:
                found = run_dir.identification_error()
                out[point["id"]] = (RunStatus.succeeded, *found) if found else (RunStatus.succeeded, None, None)
            else:
                out[point["id"]] = (RunStatus.failed, "MissingResult",
                                    f"study {study_id} finished without this point's result")
        return out

    def _outcome(self, active: _Active, code: int) -> tuple[str, Optional[str], Optional[str]]:
        run_dir = self.study_dir(active.run_id) if active.job == "study" else self.run_dir(active.run_id)
        if active.timed_out:
            limit = self.settings.max_run_seconds
            return (RunStatus.failed, "TimeLimitExceeded",
                    f"the run took longer than this service's wall-clock limit of {limit:g} s per run "
                    f"(BIAXDEM_MAX_RUN_SECONDS) and was stopped; ask for less work or raise the limit")
        if code == 0 and run_dir.complete:
            # a finished run whose identification failed keeps that error
            # beside its success: its outcome is identification_failed
            found = None if active.job == "study" else run_dir.identification_error()
            return (RunStatus.succeeded, *found) if found else (RunStatus.succeeded, None, None)
        error = self._sent_error(active) or run_dir.read_error()
        if error is not None:
            etype, message = error
            return (RunStatus.cancelled if etype == "Cancelled" else RunStatus.failed), etype, message
        if active.cancel_sent_at is not None:
            return RunStatus.cancelled, "Cancelled", "cancelled; the run did not stop in time and was killed"
        if code < 0:
            how = f"was killed by {_signal_name(code)}"
            if code == -signal.SIGKILL:
                how += " (out of memory?)"
        else:
            how = f"exited with code {code} without a result"
        return RunStatus.failed, "WorkerCrashed", f"the run's process {how}"
