"""The run store's schema: the ``runs`` and ``studies`` tables, their
columns, the row decoder and the queue-full error (``service.store`` and
``service.store_studies`` share them)."""
from __future__ import annotations

import json
import sqlite3
from typing import Optional

from .states import RunStatus, sql_check

__all__ = ["STATUSES", "QueueFull"]

STATUSES = tuple(status.value for status in RunStatus)
_Q, _R = RunStatus.queued.value, RunStatus.running.value

_SCHEMA_VERSION = 2
#: the columns a queued job has, runs and studies alike (leases, attempts, cancel, outcome)
_JOB_COLUMNS = f"""
    status           TEXT    NOT NULL {sql_check("status")},
    progress         REAL    NOT NULL DEFAULT 0,
    attempts         INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    lease_owner      TEXT,
    lease_expires    REAL,
    created_at       REAL    NOT NULL,
    started_at       REAL,
    finished_at      REAL,
    updated_at       REAL    NOT NULL,
    error_type       TEXT,
    error_message    TEXT"""
_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS runs (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    name             TEXT    NOT NULL DEFAULT '',
    kind             TEXT    NOT NULL,
    config           TEXT    NOT NULL,{_JOB_COLUMNS}
);
CREATE INDEX IF NOT EXISTS runs_by_status ON runs (status, seq);
CREATE TABLE IF NOT EXISTS studies (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    name             TEXT    NOT NULL DEFAULT '',
    config           TEXT    NOT NULL,{_JOB_COLUMNS}
);
CREATE INDEX IF NOT EXISTS studies_by_status ON studies (status, seq);
"""
#: columns added to ``runs`` by schema version 2 (a version-1 store gains them)
_RUN_COLUMNS_V2 = (("study_id", "TEXT"), ("study_point", "INTEGER"))

_COLUMNS = ("seq", "id", "name", "kind", "config", "status", "progress", "attempts", "cancel_requested",
            "lease_owner", "lease_expires", "created_at", "started_at", "finished_at", "updated_at",
            "error_type", "error_message", "study_id", "study_point")
_STUDY_COLUMNS = tuple(c for c in _COLUMNS if c not in ("kind", "study_id", "study_point"))
#: runs the dispatcher leases on their own (a point run follows its study)
_SOLO = "study_id IS NULL"


class QueueFull(Exception):
    """The queue holds ``max_queued`` runs already."""

    def __init__(self, queued: int, limit: int, wanted: int = 1):
        need = "" if wanted == 1 else f"; this study needs {wanted} places, one per point"
        super().__init__(f"the queue is full ({queued} queued runs, limit {limit}{need}); retry later")
        self.queued = queued
        self.limit = limit
        self.wanted = wanted


def _row(row: Optional[sqlite3.Row], columns=_COLUMNS) -> Optional[dict]:
    if row is None:
        return None
    out = dict(zip(columns, row))
    if "config" in out:
        out["config"] = json.loads(out["config"])
    out["status"] = RunStatus(out["status"])
    if "cancel_requested" in out:
        out["cancel_requested"] = bool(out["cancel_requested"])
    return out
