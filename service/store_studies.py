"""The study half of the run store (``service.store.RunStore`` mixes it in).

One job: the ``studies`` table's operations: submit a study with its point
runs, read and page studies, cancel, lease a study as one job, renew, finish
and release it; every status change of a study moves its point runs in the
same transaction (see ``service.store``'s docstring for the rules).
"""
from __future__ import annotations

import json
import time
import uuid
from typing import Optional

from .states import TERMINAL, InvalidTransition, RunStatus, check_transition
from .store_schema import _COLUMNS, _Q, _R, _SOLO, _STUDY_COLUMNS, QueueFull

__all__ = ["StudyQueue"]


class StudyQueue:
    """Study operations over the ``RunStore`` connection helpers."""

    def submit_study(self, config: dict, points: list[tuple[str, dict, str]], name: str = "",
                     max_queued: Optional[int] = None) -> dict:
        """Queue a study and its point runs (``points``: kind, config and name of
        each, in grid order); ``QueueFull`` when the queued runs and the
        points would exceed ``max_queued``."""
        now = time.time()
        study_id = uuid.uuid4().hex
        with self._write() as db:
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
            return self._study(db, study_id)

    def get_study(self, study_id: str) -> Optional[dict]:
        with self._connect() as db:
            return self._study(db, study_id)

    def study_runs(self, study_id: str, with_config: bool = False) -> list[dict]:
        """The point runs of a study, in grid order."""
        columns = _COLUMNS if with_config else tuple(c for c in _COLUMNS if c != "config")
        with self._connect() as db:
            return self._select(db, "WHERE study_id = ?", (study_id,), "ORDER BY study_point", columns)

    def page_studies(self, offset: int = 0, limit: int = 20, status: Optional[str] = None) -> tuple[list[dict], int]:
        """Studies newest first, and the total count (of that status, if given)."""
        where, params = ("WHERE status = ?", (str(status),)) if status else ("", ())
        with self._connect() as db:
            total = db.execute(f"SELECT COUNT(*) FROM studies {where}", params).fetchone()[0]
            rows = self._select(db, where, params + (limit, offset), "ORDER BY seq DESC LIMIT ? OFFSET ?",
                                _STUDY_COLUMNS, "studies")
        return rows, total

    def request_cancel_study(self, study_id: str) -> Optional[dict]:
        """Cancel a queued study and its point runs at once; flag a running one
        for its dispatcher.  As ``request_cancel``: the row after the change,
        None for an unknown id, ``InvalidTransition`` once it has finished."""
        now = time.time()
        with self._write() as db:
            row = self._study(db, study_id)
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
                self._move_study(db, row, RunStatus.cancelled, "Cancelled", "cancelled while queued", now)
            return self._study(db, study_id)

    def lease_job(self, owner: str, lease_seconds: float) -> Optional[tuple[str, dict]]:
        """Lease the oldest queued job, a run of its own or a study (with its
        point runs): ``("run" | "study", row)``, or None when nothing is queued."""
        now = time.time()
        with self._write() as db:
            runs = self._select(db, f"WHERE status = ? AND {_SOLO}", (_Q,), "ORDER BY seq LIMIT 1")
            studies = self._select(db, "WHERE status = ?", (_Q,), "ORDER BY seq LIMIT 1", _STUDY_COLUMNS, "studies")
            if not runs and not studies:
                return None
            if runs and (not studies or runs[0]["created_at"] <= studies[0]["created_at"]):
                self._lease_row(db, "runs", runs[0], owner, lease_seconds, now)
                return "run", self._one(db, runs[0]["id"])
            study = studies[0]
            self._lease_row(db, "studies", study, owner, lease_seconds, now)
            for point in self._select(db, "WHERE study_id = ? AND status = ?", (study["id"], _Q)):
                self._lease_row(db, "runs", point, owner, lease_seconds, now)
            return "study", self._study(db, study["id"])

    def heartbeat_study(self, study_id: str, owner: str, progress: float, lease_seconds: float) -> Optional[bool]:
        """As ``heartbeat``, for a study; its running point runs show its progress."""
        return self._renew("studies", study_id, owner, progress, lease_seconds)

    def finish_study(self, study_id: str, owner: str, status: str, error_type: Optional[str] = None,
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
        with self._write() as db:
            row = self._study(db, study_id)
            if row is None or row["status"] != RunStatus.running or row["lease_owner"] != owner:
                return False
            check_transition(study_id, row["status"], status)
            self._set_outcome(db, "studies", study_id, RunStatus(status), error_type, error_message, now)
            for point in self._select(db, "WHERE study_id = ? AND status = ?", (study_id, _R)):
                p_status, p_type, p_msg = points.get(point["id"], (status, error_type, error_message))
                check_transition(point["id"], point["status"], p_status)
                self._set_outcome(db, "runs", point["id"], RunStatus(p_status), p_type, p_msg, now)
            return True

    def release_study(self, study_id: str, owner: str) -> bool:
        """As ``release``, for a study and its running point runs."""
        now = time.time()
        with self._write() as db:
            row = self._study(db, study_id)
            if row is None or row["status"] != RunStatus.running or row["lease_owner"] != owner:
                return False
            for table, where, params in (("studies", "id = ?", (study_id,)),
                                         ("runs", "study_id = ? AND status = ?", (study_id, _R))):
                for item in self._select(db, f"WHERE {where}", params, columns=("id", "status"), table=table):
                    check_transition(item["id"], item["status"], RunStatus.queued)
                db.execute(f"UPDATE {table} SET status = ?, lease_owner = NULL, lease_expires = NULL, progress = 0, "
                           f"attempts = MAX(attempts - 1, 0), started_at = NULL, updated_at = ? WHERE {where}",
                           (_Q, now) + params)
            return True

    @staticmethod
    def _set_outcome(db, table: str, item_id: str, status: RunStatus, error_type, error_message, now) -> None:
        progress_sql = ", progress = 1" if status == RunStatus.succeeded else ""
        db.execute(f"UPDATE {table} SET status = ?, finished_at = ?, updated_at = ?, error_type = ?, "
                   f"error_message = ?, lease_owner = NULL, lease_expires = NULL{progress_sql} WHERE id = ?",
                   (status.value, now, now, error_type, error_message, item_id))

    def _move_study(self, db, row: dict, new: RunStatus, error_type, error_message, now: float) -> None:
        """Move a study (queued or stalled) and its unfinished point runs to ``new``."""
        check_transition(row["id"], row["status"], new)
        points = [p for p in self._select(db, "WHERE study_id = ?", (row["id"],), columns=("id", "status"))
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
