"""Run states: the one definition of a run's statuses, the moves between them,
and the one exception type (``Conflict``) that the app answers with 409.

The store's SQL check is generated from ``RunStatus`` (``sql_check``), the
REST schemas use the enum itself, and the store calls ``check_transition``
before every status change, so a move that is not in ``TRANSITIONS`` can
happen nowhere::

    queued  -> running | cancelled
    running -> queued (stalled or released) | succeeded | failed | cancelled

Terminal statuses have no way out.  Cancelling a cancelled run is not a move
(it is idempotent); cancelling a succeeded or failed one is a conflict.

A status says whether the job finished and its results are served; the
``RunOutcome`` says what it found, and is what every view shows.  One
outcome is not a status of its own: a run whose simulations all finished
but whose identification failed has status ``succeeded`` (its curves,
validation ensembles and snapshots are served) and outcome
``identification_failed``; the store keeps the identification's error type
and message in the run's error columns, so ``run_outcome`` tells it from a
complete success without reading the result::

    queued | running | failed | cancelled -> the outcome of the same name
    succeeded, no error recorded          -> succeeded
    succeeded, an error recorded          -> identification_failed
"""
from __future__ import annotations

from enum import Enum
from typing import Optional

__all__ = ["RunStatus", "RunOutcome", "TERMINAL", "TRANSITIONS", "Conflict", "InvalidTransition",
           "check_transition", "run_outcome", "sql_check"]


class RunStatus(str, Enum):
    """A run's status (a ``str``: compares, formats and stores as its value)."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


class RunOutcome(str, Enum):
    """What a run found (module docstring): its status, or for a succeeded
    run whose identification failed, ``identification_failed``."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    identification_failed = "identification_failed"
    failed = "failed"
    cancelled = "cancelled"

    def __str__(self) -> str:
        return self.value


def run_outcome(status: str, error_type: Optional[str]) -> RunOutcome:
    """The outcome of a run with ``status`` and recorded ``error_type``."""
    if RunStatus(status) == RunStatus.succeeded and error_type:
        return RunOutcome.identification_failed
    return RunOutcome(RunStatus(status).value)


TERMINAL = frozenset({RunStatus.succeeded, RunStatus.failed, RunStatus.cancelled})

TRANSITIONS: dict[RunStatus, frozenset[RunStatus]] = {
    RunStatus.queued: frozenset({RunStatus.running, RunStatus.cancelled}),
    RunStatus.running: frozenset({RunStatus.queued, RunStatus.succeeded, RunStatus.failed, RunStatus.cancelled}),
    RunStatus.succeeded: frozenset(),
    RunStatus.failed: frozenset(),
    RunStatus.cancelled: frozenset(),
}


class Conflict(Exception):
    """The request does not fit the run's status (answered 409 with
    ``{"detail": {"status": ..., "msg": ...}}``)."""

    def __init__(self, status: Optional[str], msg: str):
        super().__init__(msg)
        self.status = None if status is None else str(status)
        self.msg = msg

    def detail(self) -> dict:
        return {"status": self.status, "msg": self.msg}


class InvalidTransition(Conflict, ValueError):
    """A status change that ``TRANSITIONS`` does not allow."""

    def __init__(self, run_id: str, current: str, target: str, msg: Optional[str] = None):
        super().__init__(current, msg or f"run {run_id} is {current}: it cannot become {target}")
        self.run_id = run_id
        self.target = str(target)


def check_transition(run_id: str, current: str, target: str, msg: Optional[str] = None) -> None:
    """Raise ``InvalidTransition`` unless ``current -> target`` is allowed."""
    if RunStatus(target) not in TRANSITIONS[RunStatus(current)]:
        raise InvalidTransition(run_id, current, target, msg)


def sql_check(column: str = "status") -> str:
    """The SQL ``CHECK`` clause that keeps ``column`` within ``RunStatus``."""
    values = ",".join(f"'{status.value}'" for status in RunStatus)
    return f"CHECK ({column} IN ({values}))"
