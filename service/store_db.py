"""The store's database: short-lived connections to one SQLite file, the
write transaction, the row reader, and the moves that runs and studies
share (lease, renew, outcome).

``service.store.RunStore`` (the runs and the queue) and
``service.store_studies.StudyStore`` (the studies) both hold one
``Database``; neither reaches into the other's private helpers.
"""
from __future__ import annotations

import sqlite3
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional

from .states import RunStatus, check_transition
from .store_schema import _COLUMNS, _R, _RUN_COLUMNS_V2, _SCHEMA, _SCHEMA_VERSION, _STUDY_COLUMNS, _row

__all__ = ["Database"]


class Database:
    """The SQLite file at ``path`` (created with its schema if missing)."""

    def __init__(self, path, busy_timeout_s: float = 30.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.busy_timeout_s = busy_timeout_s
        with self.connect() as db:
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
        # One connection kept open for the store's lifetime, idle (never inside a transaction, so
        # checkpoints are not held back): while a connection is open SQLite keeps the -wal and -shm
        # files, so a short-lived connection never has to create and size them.  On a full disk that
        # creation fails ("disk I/O error") and every read with it; with them kept, reads go on and
        # only writes fail ("database or disk is full").
        self._keeper = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None,
                                       check_same_thread=False)
        self._keeper.execute("SELECT COUNT(*) FROM runs").fetchone()

    def close(self) -> None:
        """Close the kept connection (the store still works; see ``__init__``)."""
        keeper, self._keeper = self._keeper, None
        if keeper is not None:
            keeper.close()

    @contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None)
        try:
            db.execute("PRAGMA synchronous=NORMAL")
            db.execute("PRAGMA foreign_keys=ON")
            yield db
        finally:
            db.close()

    @contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """A write transaction that holds the writer lock from its first statement."""
        with self.connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    @staticmethod
    def select(db, where: str = "", params=(), suffix: str = "", columns=_COLUMNS, table: str = "runs") -> list[dict]:
        sql = f"SELECT {', '.join(columns)} FROM {table} {where} {suffix}"
        return [_row(r, columns) for r in db.execute(sql, params).fetchall()]

    def one(self, db, job_id: str, table: str = "runs") -> Optional[dict]:
        """The row of a run (or, with ``table="studies"``, a study), or None."""
        columns = _STUDY_COLUMNS if table == "studies" else _COLUMNS
        rows = self.select(db, "WHERE id = ?", (job_id,), columns=columns, table=table)
        return rows[0] if rows else None

    # -- moves shared by runs and studies ---------------------------------------------
    @staticmethod
    def lease_row(db, table: str, row: dict, owner: str, lease_seconds: float, now: float) -> None:
        check_transition(row["id"], row["status"], RunStatus.running)
        db.execute(f"UPDATE {table} SET status = ?, lease_owner = ?, lease_expires = ?, "
                   "attempts = attempts + 1, progress = 0, started_at = ?, updated_at = ? WHERE id = ?",
                   (_R, owner, now + lease_seconds, now, now, row["id"]))

    def renew(self, table: str, job_id: str, owner: str, progress: float, lease_seconds: float) -> Optional[bool]:
        """Renew the lease of a run or study held by ``owner`` and record its
        progress (a study's running point runs too); whether cancellation was
        requested, None when ``owner`` no longer holds it."""
        now = time.time()
        progress = min(max(float(progress), 0.0), 1.0)
        lease = (now + lease_seconds, progress, now)
        with self.write() as db:
            cur = db.execute(f"UPDATE {table} SET lease_expires = ?, progress = MAX(progress, ?), updated_at = ? "
                             "WHERE id = ? AND status = ? AND lease_owner = ?", (*lease, job_id, _R, owner))
            if cur.rowcount == 0:
                return None
            if table == "studies":
                db.execute("UPDATE runs SET lease_expires = ?, progress = MAX(progress, ?), updated_at = ? "
                           "WHERE study_id = ? AND status = ?", (*lease, job_id, _R))
            return bool(db.execute(f"SELECT cancel_requested FROM {table} WHERE id = ?", (job_id,)).fetchone()[0])

    @staticmethod
    def set_outcome(db, table: str, item_id: str, status: RunStatus, error_type, error_message, now) -> None:
        progress_sql = ", progress = 1" if status == RunStatus.succeeded else ""
        db.execute(f"UPDATE {table} SET status = ?, finished_at = ?, updated_at = ?, error_type = ?, "
                   f"error_message = ?, lease_owner = NULL, lease_expires = NULL{progress_sql} WHERE id = ?",
                   (status.value, now, now, error_type, error_message, item_id))
