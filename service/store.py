"""The run store: one SQLite table that is the record of every run and the queue.

At-least-once execution with queryable status, in the manner of procrastinate:

* ``submit`` inserts a ``queued`` row (refusing beyond the queue cap, counted
  in the same transaction);
* ``lease`` moves the oldest queued row to ``running`` under ``BEGIN
  IMMEDIATE`` (the one writer lock of SQLite, so two dispatchers never lease
  the same run), stamps the owner and a lease expiry, and counts the attempt;
* the owner renews the lease with ``heartbeat`` while the run's process lives;
* ``requeue_stalled`` puts runs whose lease expired (their dispatcher died)
  back in the queue, or fails them after ``max_attempts``;
* ``finish`` records the outcome, only for the current lease owner, so a
  dispatcher that lost its lease cannot overwrite a newer attempt.

Studies (``solver.study``) live in a second table, ``studies`` (operated by
``store.studies``, a ``service.store_studies.StudyStore``), with the
same statuses, moves and leases: a study is one job (one child process, one
pool of work) and its points are ordinary rows of ``runs`` carrying the
study's id (``study_id``, ``study_point``).  Point runs are never leased on
their own: their status follows their study's in the same transaction
(queued and running with it, then succeeded or failed per point, or
cancelled), and a point run of an unfinished study cannot be cancelled or
deleted alone.

Status moves only as ``service.states.TRANSITIONS`` allows (queued ->
running -> {succeeded, failed, cancelled}, queued -> cancelled, running ->
queued when stalled or released): every change goes through
``check_transition``, which raises ``InvalidTransition``.  The
database is in WAL mode, so readers never wait for the writer; connections
are short-lived, one per operation, which makes the store safe to share
between the event loop's thread pool and the dispatcher thread.
"""
from __future__ import annotations

import json
import time
import uuid
from typing import Optional

from .states import TERMINAL, Conflict, InvalidTransition, RunStatus, check_transition
from .store_db import Database
from .store_schema import _COLUMNS, _Q, _R, _SOLO, _STUDY_COLUMNS, STATUSES, QueueFull
from .store_studies import StudyStore

__all__ = ["RunStore", "QueueFull", "STATUSES", "TERMINAL"]


class RunStore:
    """The SQLite record of runs at ``path`` (created with its schema if
    missing); its studies are ``self.studies`` (``StudyStore``), on the same
    database."""

    def __init__(self, path, busy_timeout_s: float = 30.0):
        self.db = Database(path, busy_timeout_s)
        self.path = self.db.path
        self.studies = StudyStore(self.db)

    def _one(self, db, run_id: str) -> Optional[dict]:
        return self.db.one(db, run_id)

    def close(self) -> None:
        self.db.close()

    # -- API side -----------------------------------------------------------------
    def submit(self, kind: str, config: dict, name: str = "", max_queued: Optional[int] = None) -> dict:
        """Queue a run; raises ``QueueFull`` when ``max_queued`` runs are queued already."""
        now = time.time()
        run_id = uuid.uuid4().hex
        with self.db.write() as db:
            if max_queued is not None:
                queued = db.execute("SELECT COUNT(*) FROM runs WHERE status = ?", (_Q,)).fetchone()[0]
                if queued >= max_queued:
                    raise QueueFull(queued, max_queued)
            db.execute(
                "INSERT INTO runs (id, name, kind, config, status, created_at, updated_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (run_id, name, kind, json.dumps(config), _Q, now, now))
            return self._one(db, run_id)

    def get(self, run_id: str) -> Optional[dict]:
        with self.db.connect() as db:
            return self._one(db, run_id)

    def page(self, offset: int = 0, limit: int = 20, status: Optional[str] = None,
             with_config: bool = True, study_id: Optional[str] = None) -> tuple[list[dict], int]:
        """Runs newest first, and the total count (of that status, of that
        study's points, if given); ``with_config=False`` leaves the (possibly
        large) config column unread."""
        conditions = [(c, v) for c, v in (("status = ?", str(status) if status else None),
                                           ("study_id = ?", study_id)) if v is not None]
        where = ("WHERE " + " AND ".join(c for c, _ in conditions)) if conditions else ""
        params = tuple(v for _, v in conditions)
        columns = _COLUMNS if with_config else tuple(c for c in _COLUMNS if c != "config")
        with self.db.connect() as db:
            total = db.execute(f"SELECT COUNT(*) FROM runs {where}", params).fetchone()[0]
            rows = self.db.select(db, where, params + (limit, offset), "ORDER BY seq DESC LIMIT ? OFFSET ?",
                                columns)
        return rows, total

    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        with self.db.connect() as db:
            found = dict(db.execute("SELECT status, COUNT(*) FROM runs GROUP BY status").fetchall())
        return {status: int(found.get(status, 0)) for status in STATUSES}

    def request_cancel(self, run_id: str) -> Optional[dict]:
        """Cancel a queued run at once; flag a running one for its dispatcher.

        Returns the row after the change (unchanged when already cancelled),
        or None for an unknown id; raises ``InvalidTransition`` for a run
        that has succeeded or failed.
        """
        now = time.time()
        with self.db.write() as db:
            row = self._one(db, run_id)
            if row is None or row["status"] == RunStatus.cancelled:
                return row
            study = self.studies.unfinished_of(db, row)
            if study is not None:
                raise Conflict(row["status"], f"run {run_id} is a point of study {study['id']}: cancel the "
                                              f"study (POST /api/studies/{study['id']}/cancel)")
            if row["status"] == RunStatus.running:
                db.execute("UPDATE runs SET cancel_requested = 1, updated_at = ? WHERE id = ?", (now, run_id))
            else:
                check_transition(run_id, row["status"], RunStatus.cancelled,
                                 f"run {run_id} has already {row['status']}; nothing to cancel")
                db.execute("UPDATE runs SET status = ?, cancel_requested = 1, finished_at = ?, updated_at = ?, "
                           "error_type = 'Cancelled', error_message = 'cancelled while queued' WHERE id = ?",
                           (RunStatus.cancelled.value, now, now, run_id))
            return self._one(db, run_id)

    def delete(self, run_id: str) -> Optional[dict]:
        """Remove a run that is not running (its row; the caller removes its
        files).  Returns the removed row, None for an unknown id; raises
        ``Conflict`` for a running run (cancel it first)."""
        with self.db.write() as db:
            row = self._one(db, run_id)
            if row is None:
                return None
            if row["status"] == RunStatus.running:
                raise Conflict(row["status"], f"run {run_id} is running: cancel it first, then delete it")
            study = self.studies.unfinished_of(db, row)
            if study is not None:
                raise Conflict(row["status"], f"run {run_id} is a point of study {study['id']}, which is "
                                              f"{study['status']}: delete it once the study has finished")
            db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
            return row

    def finished_oldest_first(self) -> list[dict]:
        """The terminal runs of their own (id, status, finished_at), oldest
        finished first (a study's point runs go with their study)."""
        marks = ",".join("?" * len(TERMINAL))
        with self.db.connect() as db:
            rows = db.execute(f"SELECT id, status, finished_at FROM runs WHERE status IN ({marks}) AND {_SOLO} "
                              "ORDER BY finished_at, seq", tuple(s.value for s in TERMINAL)).fetchall()
        return [{"id": r[0], "status": RunStatus(r[1]), "finished_at": r[2]} for r in rows]

    # -- dispatcher side ----------------------------------------------------------
    def lease(self, owner: str, lease_seconds: float) -> Optional[dict]:
        """Move the oldest queued run to running for ``owner``; None if the queue is empty."""
        now = time.time()
        with self.db.write() as db:
            rows = self.db.select(db, f"WHERE status = ? AND {_SOLO}", (_Q,), "ORDER BY seq LIMIT 1")
            if not rows:
                return None
            run_id = rows[0]["id"]
            self.db.lease_row(db, "runs", rows[0], owner, lease_seconds, now)
            return self._one(db, run_id)

    def lease_job(self, owner: str, lease_seconds: float) -> Optional[tuple[str, dict]]:
        """Lease the oldest queued job, a run of its own or a study (with its
        point runs): ``("run" | "study", row)``, or None when nothing is queued."""
        now = time.time()
        with self.db.write() as db:
            runs = self.db.select(db, f"WHERE status = ? AND {_SOLO}", (_Q,), "ORDER BY seq LIMIT 1")
            studies = self.db.select(db, "WHERE status = ?", (_Q,), "ORDER BY seq LIMIT 1", _STUDY_COLUMNS,
                                     "studies")
            if not runs and not studies:
                return None
            if runs and (not studies or runs[0]["created_at"] <= studies[0]["created_at"]):
                self.db.lease_row(db, "runs", runs[0], owner, lease_seconds, now)
                return "run", self._one(db, runs[0]["id"])
            return "study", self.studies.lease_in(db, studies[0], owner, lease_seconds, now)

    def heartbeat(self, run_id: str, owner: str, progress: float, lease_seconds: float) -> Optional[bool]:
        """Renew the lease and record progress.

        Returns whether cancellation was requested, or None when ``owner`` no
        longer holds the run (its lease expired and it was requeued).
        """
        return self.db.renew("runs", run_id, owner, progress, lease_seconds)

    def _owned(self, db, run_id: str, owner: str) -> Optional[dict]:
        """The row if ``owner`` holds its lease (it is running), else None."""
        row = self._one(db, run_id)
        if row is None or row["status"] != RunStatus.running or row["lease_owner"] != owner:
            return None
        return row

    def finish(self, run_id: str, owner: str, status: str, error_type: Optional[str] = None,
               error_message: Optional[str] = None) -> bool:
        """Record the outcome of ``owner``'s attempt; False if it lost the lease.
        With ``succeeded``, an error type and message record a failed
        identification (outcome ``identification_failed``, ``service.states``)."""
        if RunStatus(status) not in TERMINAL:
            raise InvalidTransition(run_id, RunStatus.running, status, "finish: status must be one of "
                                    f"{sorted(s.value for s in TERMINAL)}, got {str(status)!r}")
        now = time.time()
        progress_sql = ", progress = 1" if status == RunStatus.succeeded else ""
        with self.db.write() as db:
            row = self._owned(db, run_id, owner)
            if row is None:
                return False
            check_transition(run_id, row["status"], status)
            db.execute(
                f"UPDATE runs SET status = ?, finished_at = ?, updated_at = ?, error_type = ?, "
                f"error_message = ?, lease_owner = NULL, lease_expires = NULL{progress_sql} WHERE id = ?",
                (RunStatus(status).value, now, now, error_type, error_message, run_id))
            return True

    def release(self, run_id: str, owner: str) -> bool:
        """Give a running run back to the queue without counting the attempt
        (graceful shutdown: the run will start again after the restart)."""
        now = time.time()
        with self.db.write() as db:
            row = self._owned(db, run_id, owner)
            if row is None:
                return False
            check_transition(run_id, row["status"], RunStatus.queued)
            db.execute(
                "UPDATE runs SET status = ?, lease_owner = NULL, lease_expires = NULL, progress = 0, "
                "attempts = MAX(attempts - 1, 0), started_at = NULL, updated_at = ? WHERE id = ?",
                (_Q, now, run_id))
            return True

    def requeue_stalled(self, max_attempts: int, now: Optional[float] = None) -> list[tuple[str, str]]:
        """Requeue running runs whose lease expired before ``now`` (default: the
        current time; ``float('inf')`` takes every running run, for a dispatcher
        that holds the data directory's lock at start-up).

        A stalled run that was flagged for cancellation is cancelled; one that
        has used ``max_attempts`` attempts fails.  Returns ``(id, new status)``.
        """
        now_wall = time.time()
        cutoff = now_wall if now is None else now
        changed = []
        with self.db.write() as db:
            for row in self.db.select(db, f"WHERE status = ? AND {_SOLO} AND (lease_expires IS NULL OR "
                                    "lease_expires < ?)", (_R, cutoff)):
                new, etype, msg = _stalled_outcome(row, "run", max_attempts)
                check_transition(row["id"], row["status"], new)
                finished = None if new == RunStatus.queued else now_wall
                db.execute(
                    "UPDATE runs SET status = ?, lease_owner = NULL, lease_expires = NULL, progress = "
                    "CASE WHEN ? = ? THEN 0 ELSE progress END, finished_at = ?, updated_at = ?, "
                    "error_type = ?, error_message = ? WHERE id = ?",
                    (new.value, new.value, _Q, finished, now_wall, etype, msg, row["id"]))
                changed.append((row["id"], new.value))
            for row in self.db.select(db, "WHERE status = ? AND (lease_expires IS NULL OR lease_expires < ?)",
                                    (_R, cutoff), columns=_STUDY_COLUMNS, table="studies"):
                new, etype, msg = _stalled_outcome(row, "study", max_attempts)
                self.studies.move(db, row, new, etype, msg, now_wall)
                changed.append((row["id"], new.value))
        return changed


def _stalled_outcome(row: dict, what: str, max_attempts: int) -> tuple:
    """(status, error type, message) of a stalled run or study: cancelled if
    that was asked, failed after ``max_attempts``, else back in the queue."""
    if row["cancel_requested"]:
        return RunStatus.cancelled, "Cancelled", "cancelled; its worker was lost before it stopped"
    if row["attempts"] >= max_attempts:
        return (RunStatus.failed, "Interrupted",
                f"the {what} was interrupted {row['attempts']} times (service restart or lost worker) "
                f"and max_attempts is {max_attempts}; resubmit it to try again")
    return RunStatus.queued, None, None
