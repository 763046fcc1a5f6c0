"""The study half of the run store: ``StudyStore``, which ``RunStore`` holds
as ``store.studies``.

One job: the ``studies`` table's operations: submit a study with its point
runs, read and page studies, cancel, lease a study as one job, renew, finish,
release and delete it; every status change of a study moves its point runs in
the same transaction (see ``service.store``'s docstring for the rules).  It
shares the database (``service.store_db.Database``) with ``RunStore``, never
its private helpers.
"""
from __future__ import annotations

import json
import time
import uuid
from typing import Optional

from .states import TERMINAL, Conflict, InvalidTransition, RunStatus, check_transition
from .store_db import Database
from .store_schema import _COLUMNS, _Q, _R, _STUDY_COLUMNS, QueueFull

__all__ = ["StudyStore"]


class StudyStore:
    """The studies of ``db`` and their point runs."""

    def __init__(self, db: Database):
        self.db = db

    def _get(self, db, study_id: str) -> Optional[dict]:
        return self.db.one(db, study_id, "studies")

    def unfinished_of(self, db, row: dict) -> Optional[dict]:
        """The study of point run ``row`` (in the open connection ``db``) while
        that study is not finished."""
        if not row.get("study_id"):
            return None
        study = self._get(db, row["study_id"])
        return study if study is not None and study["status"] not in TERMINAL else None

    def submit(self, config: dict, points: list[tuple[str, dict, str]], name: str = "",
               max_queued: Optional[int] = None) -> dict:
        """Queue a study and its point runs (``points``: kind, config and name of
        each, in grid order); ``QueueFull`` when the queued runs and the
        points would exceed ``max_queued``."""
        now = time.time()
        study_id = uuid.uuid4().hex
        with self.db.write() as db:
            if max_queued is not None:
                queued = db.execute("SELECT COUNT(*) FROM runs WHERE status = ?", (_Q,)).fetchone()[0]
                if queued + len(points) > max_queued:
                    raise QueueFull(queued, max_queued, len(points))
            db.execute("INSERT INTO studies (id, name, config, status, created_at, updated_at) "
                       "VALUES (?, ?, ?, ?, ?, ?)", (study_id, name, json.dumps(config), _Q, now, now))
            for k, (kind, point_config, point_name) in enumerate(points):
                db.execute(
                    "INSERT INTO runs (id, name, kind, config, status, created_at, updated_at, study_id, "
                    "study_point) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (uuid.uuid4().hex, point_name, kind, json.dumps(point_config), _Q, now, now, study_id, k))
            return self._get(db, study_id)

    def queue_room(self, wanted: int, max_queued: int) -> None:
        """``QueueFull`` unless ``wanted`` more runs fit in the queue now (the
        cheap check before a study is expanded; ``submit`` checks again)."""
        with self.db.connect() as db:
            queued = db.execute("SELECT COUNT(*) FROM runs WHERE status = ?", (_Q,)).fetchone()[0]
        if queued + wanted > max_queued:
            raise QueueFull(queued, max_queued, wanted)

    def get(self, study_id: str) -> Optional[dict]:
        with self.db.connect() as db:
            return self._get(db, study_id)

    def runs(self, study_id: str, with_config: bool = False) -> list[dict]:
        """The point runs of a study, in grid order."""
        columns = _COLUMNS if with_config else tuple(c for c in _COLUMNS if c != "config")
        with self.db.connect() as db:
            return self.db.select(db, "WHERE study_id = ?", (study_id,), "ORDER BY study_point", columns)

    def page(self, offset: int = 0, limit: int = 20, status: Optional[str] = None) -> tuple[list[dict], int]:
        """Studies newest first, and the total count (of that status, if given)."""
        where, params = ("WHERE status = ?", (str(status),)) if status else ("", ())
        with self.db.connect() as db:
            total = db.execute(f"SELECT COUNT(*) FROM studies {where}", params).fetchone()[0]
            rows = self.db.select(db, where, params + (limit, offset), "ORDER BY seq DESC LIMIT ? OFFSET ?",
                                  _STUDY_COLUMNS, "studies")
        return rows, total

    def request_cancel(self, study_id: str) -> Optional[dict]:
        """Cancel a queued study and its point runs at once; flag a running one
        for its dispatcher.  As ``RunStore.request_cancel``: the row after the
        change, None for an unknown id, ``InvalidTransition`` once it has finished."""
        now = time.time()
        with self.db.write() as db:
            row = self._get(db, study_id)
            if row is None or row["status"] == RunStatus.cancelled:
                return row
            if row["status"] == RunStatus.running:
                db.execute("UPDATE studies SET cancel_requested = 1, updated_at = ? WHERE id = ?", (now, study_id))
                db.execute("UPDATE runs SET cancel_requested = 1, updated_at = ? WHERE study_id = ? AND status = ?",
                           (now, study_id, _R))
            else:
                check_transition(study_id, row["status"], RunStatus.cancelled,
                                 f"study {study_id} has already {row['status']}; nothing to cancel")
                db.execute("UPDATE studies SET cancel_requested = 1, updated_at = ? WHERE id = ?", (now, study_id))
                self.move(db, row, RunStatus.cancelled, "Cancelled", "cancelled while queued", now)
            return self._get(db, study_id)

    def delete(self, study_id: str) -> Optional[tuple[dict, list[str]]]:
        """Remove a study that is not running and its point runs (their rows;
        the caller removes the files).  Returns the study's row and its point
        runs' ids, None for an unknown id; ``Conflict`` while it runs."""
        with self.db.write() as db:
            row = self._get(db, study_id)
            if row is None:
                return None
            if row["status"] == RunStatus.running:
                raise Conflict(row["status"], f"study {study_id} is running: cancel it first, then delete it")
            points = [r[0] for r in db.execute("SELECT id FROM runs WHERE study_id = ?", (study_id,)).fetchall()]
            db.execute("DELETE FROM runs WHERE study_id = ?", (study_id,))
            db.execute("DELETE FROM studies WHERE id = ?", (study_id,))
            return row, points

    def finished_oldest_first(self) -> list[dict]:
        """The finished studies (id, status, finished_at), oldest finished first."""
        marks = ",".join("?" * len(TERMINAL))
        with self.db.connect() as db:
            rows = db.execute(f"SELECT id, status, finished_at FROM studies WHERE status IN ({marks}) "
                              "ORDER BY finished_at, seq", tuple(s.value for s in TERMINAL)).fetchall()
        return [{"id": r[0], "status": RunStatus(r[1]), "finished_at": r[2]} for r in rows]

    # -- dispatcher side ----------------------------------------------------------
    def lease_in(self, db, study: dict, owner: str, lease_seconds: float, now: float) -> dict:
        """Lease the queued ``study`` and its point runs in the open transaction ``db``."""
        self.db.lease_row(db, "studies", study, owner, lease_seconds, now)
        for point in self.db.select(db, "WHERE study_id = ? AND status = ?", (study["id"], _Q)):
            self.db.lease_row(db, "runs", point, owner, lease_seconds, now)
        return self._get(db, study["id"])

    def heartbeat(self, study_id: str, owner: str, progress: float, lease_seconds: float) -> Optional[bool]:
        """As ``RunStore.heartbeat``, for a study; its running point runs show its progress."""
        return self.db.renew("studies", study_id, owner, progress, lease_seconds)

    def finish(self, study_id: str, owner: str, status: str, error_type: Optional[str] = None,
               error_message: Optional[str] = None,
               points: Optional[dict[str, tuple[str, Optional[str], Optional[str]]]] = None) -> bool:
        """Record the outcome of ``owner``'s attempt at a study and of its point
        runs (``points``: run id -> (status, error type, message); a point not
        named takes the study's); False if it lost the lease."""
        if RunStatus(status) not in TERMINAL:
            raise InvalidTransition(study_id, RunStatus.running, status, "finish_study: status must be one of "
                                    f"{sorted(s.value for s in TERMINAL)}, got {str(status)!r}")
        now = time.time()
        points = points or {}
        with self.db.write() as db:
            row = self._get(db, study_id)
            if row is None or row["status"] != RunStatus.running or row["lease_owner"] != owner:
                return False
            check_transition(study_id, row["status"], status)
            self.db.set_outcome(db, "studies", study_id, RunStatus(status), error_type, error_message, now)
            for point in self.db.select(db, "WHERE study_id = ? AND status = ?", (study_id, _R)):
                p_status, p_type, p_msg = points.get(point["id"], (status, error_type, error_message))
                check_transition(point["id"], point["status"], p_status)
                self.db.set_outcome(db, "runs", point["id"], RunStatus(p_status), p_type, p_msg, now)
            return True

    def release(self, study_id: str, owner: str) -> bool:
        """As ``RunStore.release``, for a study and its running point runs."""
        now = time.time()
        with self.db.write() as db:
            row = self._get(db, study_id)
            if row is None or row["status"] != RunStatus.running or row["lease_owner"] != owner:
                return False
            for table, where, params in (("studies", "id = ?", (study_id,)),
                                         ("runs", "study_id = ? AND status = ?", (study_id, _R))):
                for item in self.db.select(db, f"WHERE {where}", params, columns=("id", "status"), table=table):
                    check_transition(item["id"], item["status"], RunStatus.queued)
                db.execute(f"UPDATE {table} SET status = ?, lease_owner = NULL, lease_expires = NULL, progress = 0, "
                           f"attempts = MAX(attempts - 1, 0), started_at = NULL, updated_at = ? WHERE {where}",
                           (_Q, now) + params)
            return True

    def move(self, db, row: dict, new: RunStatus, error_type, error_message, now: float) -> None:
        """Move a study (queued or stalled) and its unfinished point runs to
        ``new``, in the open transaction ``db``."""
        check_transition(row["id"], row["status"], new)
        points = [p for p in self.db.select(db, "WHERE study_id = ?", (row["id"],), columns=("id", "status"))
                  if p["status"] not in TERMINAL]
        for point in points:
            if point["status"] != new:
                check_transition(point["id"], point["status"], new)
        finished = None if new == RunStatus.queued else now
        for table, ids in (("studies", [row["id"]]), ("runs", [p["id"] for p in points])):
            for item_id in ids:
                db.execute(
                    f"UPDATE {table} SET status = ?, lease_owner = NULL, lease_expires = NULL, progress = "
                    "CASE WHEN ? = ? THEN 0 ELSE progress END, finished_at = ?, updated_at = ?, "
                    "error_type = ?, error_message = ? WHERE id = ?",
                    (new.value, new.value, _Q, finished, now, error_type, error_message, item_id))
