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

Studies (``solver.study``) live in a second table, ``studies``, with the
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
import sqlite3
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional

from .states import TERMINAL, Conflict, InvalidTransition, RunStatus, check_transition
from .store_schema import (_COLUMNS, _Q, _R, _RUN_COLUMNS_V2, _SCHEMA, _SCHEMA_VERSION, _SOLO, _STUDY_COLUMNS,
                           STATUSES, QueueFull, _row)
from .store_studies import StudyQueue

__all__ = ["RunStore", "QueueFull", "STATUSES", "TERMINAL"]

class RunStore(StudyQueue):
    """The SQLite record of runs at ``path`` (created with its schema if missing)."""

    def __init__(self, path, busy_timeout_s: float = 30.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.busy_timeout_s = busy_timeout_s
        with self._connect() as db:
            # WAL is a property of the database file: set once, kept across connections
            db.execute("PRAGMA journal_mode=WAL")
            version = db.execute("PRAGMA user_version").fetchone()[0]
            if version > _SCHEMA_VERSION:
                raise RuntimeError(f"{self.path}: store schema version {version} is newer than this "
                                   f"biaxdem ({_SCHEMA_VERSION}); upgrade biaxdem")
            db.executescript(_SCHEMA)
            have = {r[1] for r in db.execute("PRAGMA table_info(runs)").fetchall()}
            for name, kind in _RUN_COLUMNS_V2:
                if name not in have:
                    db.execute(f"ALTER TABLE runs ADD COLUMN {name} {kind}")
            db.execute("CREATE INDEX IF NOT EXISTS runs_by_study ON runs (study_id, study_point)")
            db.execute(f"PRAGMA user_version={_SCHEMA_VERSION}")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None)
        try:
            db.execute("PRAGMA synchronous=NORMAL")
            db.execute("PRAGMA foreign_keys=ON")
            yield db
        finally:
            db.close()

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """A write transaction that holds the writer lock from its first statement."""
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    @staticmethod
    def _select(db, where: str = "", params=(), suffix: str = "", columns=_COLUMNS, table: str = "runs") -> list[dict]:
        sql = f"SELECT {', '.join(columns)} FROM {table} {where} {suffix}"
        return [_row(r, columns) for r in db.execute(sql, params).fetchall()]

    def _study(self, db, study_id: str) -> Optional[dict]:
        rows = self._select(db, "WHERE id = ?", (study_id,), columns=_STUDY_COLUMNS, table="studies")
        return rows[0] if rows else None

    def _unfinished_study_of(self, db, row: dict) -> Optional[dict]:
        """The study of point run ``row`` while that study is not finished."""
        if not row.get("study_id"):
            return None
        study = self._study(db, row["study_id"])
        return study if study is not None and study["status"] not in TERMINAL else None

    def _one(self, db, run_id: str) -> Optional[dict]:
        rows = self._select(db, "WHERE id = ?", (run_id,))
        return rows[0] if rows else None

    # -- API side -----------------------------------------------------------------
    def submit(self, kind: str, config: dict, name: str = "", max_queued: Optional[int] = None) -> dict:
        """Queue a run; raises ``QueueFull`` when ``max_queued`` runs are queued already."""
        now = time.time()
        run_id = uuid.uuid4().hex
        with self._write() as db:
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
        with self._connect() as db:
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
        with self._connect() as db:
            total = db.execute(f"SELECT COUNT(*) FROM runs {where}", params).fetchone()[0]
            rows = self._select(db, where, params + (limit, offset), "ORDER BY seq DESC LIMIT ? OFFSET ?",
                                columns)
        return rows, total

    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        with self._connect() as db:
            found = dict(db.execute("SELECT status, COUNT(*) FROM runs GROUP BY status").fetchall())
        return {status: int(found.get(status, 0)) for status in STATUSES}

    def request_cancel(self, run_id: str) -> Optional[dict]:
        """Cancel a queued run at once; flag a running one for its dispatcher.

        Returns the row after the change (unchanged when already cancelled),
        or None for an unknown id; raises ``InvalidTransition`` for a run
        that has succeeded or failed.
        """
        now = time.time()
        with self._write() as db:
            row = self._one(db, run_id)
            if row is None or row["status"] == RunStatus.cancelled:
                return row
            study = self._unfinished_study_of(db, row)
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
        with self._write() as db:
            row = self._one(db, run_id)
            if row is None:
                return None
            if row["status"] == RunStatus.running:
                raise Conflict(row["status"], f"run {run_id} is running: cancel it first, then delete it")
            study = self._unfinished_study_of(db, row)
            if study is not None:
                raise Conflict(row["status"], f"run {run_id} is a point of study {study['id']}, which is "
                                              f"{study['status']}: delete it once the study has finished")
            db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
            return row

    def finished_oldest_first(self) -> list[dict]:
        """The terminal runs (id, status, finished_at), oldest finished first."""
        marks = ",".join("?" * len(TERMINAL))
        with self._connect() as db:
            rows = db.execute(f"SELECT id, status, finished_at FROM runs WHERE status IN ({marks}) "
                              "ORDER BY finished_at, seq", tuple(s.value for s in TERMINAL)).fetchall()
        return [{"id": r[0], "status": RunStatus(r[1]), "finished_at": r[2]} for r in rows]

    # -- dispatcher side ----------------------------------------------------------
    def lease(self, owner: str, lease_seconds: float) -> Optional[dict]:
        """Move the oldest queued run to running for ``owner``; None if the queue is empty."""
        now = time.time()
        with self._write() as db:
            rows = self._select(db, f"WHERE status = ? AND {_SOLO}", (_Q,), "ORDER BY seq LIMIT 1")
            if not rows:
                return None
            run_id = rows[0]["id"]
            self._lease_row(db, "runs", rows[0], owner, lease_seconds, now)
            return self._one(db, run_id)

    @staticmethod
    def _lease_row(db, table: str, row: dict, owner: str, lease_seconds: float, now: float) -> None:
        check_transition(row["id"], row["status"], RunStatus.running)
        db.execute(f"UPDATE {table} SET status = ?, lease_owner = ?, lease_expires = ?, "
                   "attempts = attempts + 1, progress = 0, started_at = ?, updated_at = ? WHERE id = ?",
                   (_R, owner, now + lease_seconds, now, now, row["id"]))

    def heartbeat(self, run_id: str, owner: str, progress: float, lease_seconds: float) -> Optional[bool]:
        """Renew the lease and record progress.

        Returns whether cancellation was requested, or None when ``owner`` no
        longer holds the run (its lease expired and it was requeued).
        """
        return self._renew("runs", run_id, owner, progress, lease_seconds)

    def _renew(self, table: str, job_id: str, owner: str, progress: float,
               lease_seconds: float) -> Optional[bool]:
        """Renew the lease of a run or study held by ``owner`` and record its
        progress (a study's running point runs too); whether cancellation was
        requested, None when ``owner`` no longer holds it."""
        now = time.time()
        progress = min(max(float(progress), 0.0), 1.0)
        lease = (now + lease_seconds, progress, now)
        with self._write() as db:
            cur = db.execute(f"UPDATE {table} SET lease_expires = ?, progress = MAX(progress, ?), updated_at = ? "
                             "WHERE id = ? AND status = ? AND lease_owner = ?", (*lease, job_id, _R, owner))
            if cur.rowcount == 0:
                return None
            if table == "studies":
                db.execute("UPDATE runs SET lease_expires = ?, progress = MAX(progress, ?), updated_at = ? "
                           "WHERE study_id = ? AND status = ?", (*lease, job_id, _R))
            return bool(db.execute(f"SELECT cancel_requested FROM {table} WHERE id = ?", (job_id,)).fetchone()[0])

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
        with self._write() as db:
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
        with self._write() as db:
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
        with self._write() as db:
            for row in self._select(db, f"WHERE status = ? AND {_SOLO} AND (lease_expires IS NULL OR "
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
            for row in self._select(db, "WHERE status = ? AND (lease_expires IS NULL OR lease_expires < ?)",
                                    (_R, cutoff), columns=_STUDY_COLUMNS, table="studies"):
                new, etype, msg = _stalled_outcome(row, "study", max_attempts)
                self._move_study(db, row, new, etype, msg, now_wall)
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
