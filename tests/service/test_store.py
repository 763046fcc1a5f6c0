"""The SQLite run store: atomic leases, lease ownership, stalled-run retry."""
from __future__ import annotations

import threading

import pytest

from service.store import QueueFull, RunStore


@pytest.fixture
def store(tmp_path):
    return RunStore(tmp_path / "runs.sqlite3")


def _submit(store, n=1, **kw):
    return [store.submit("isotropic", {"k": i}, name=f"r{i}", **kw)["id"] for i in range(n)]


def test_wal_mode_and_schema_survive_reopening(store, tmp_path):
    ids = _submit(store, 2)
    again = RunStore(tmp_path / "runs.sqlite3")
    assert [r["id"] for r in again.page()[0]] == ids[::-1]
    with again.db.connect() as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_concurrent_leases_never_hand_out_a_run_twice(store):
    ids = _submit(store, 40)
    leased, lock = [], threading.Lock()

    def worker(owner):
        while (row := store.lease(owner, 60.0)) is not None:
            with lock:
                leased.append(row["id"])

    threads = [threading.Thread(target=worker, args=(f"w{k}",)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(leased) == sorted(ids)
    assert store.counts()["running"] == 40


def test_leases_go_oldest_first_and_count_attempts(store):
    first, second = _submit(store, 2)
    row = store.lease("a", 60.0)
    assert row["id"] == first and row["status"] == "running" and row["attempts"] == 1
    assert store.lease("a", 60.0)["id"] == second
    assert store.lease("a", 60.0) is None


def test_only_the_lease_owner_heartbeats_and_finishes(store):
    (run_id,) = _submit(store)
    store.lease("a", 60.0)
    assert store.heartbeat(run_id, "a", 0.4, 60.0) is False
    assert store.get(run_id)["progress"] == pytest.approx(0.4)
    assert store.heartbeat(run_id, "b", 0.9, 60.0) is None
    assert store.finish(run_id, "b", "succeeded") is False
    store.request_cancel(run_id)
    assert store.heartbeat(run_id, "a", 0.5, 60.0) is True
    assert store.finish(run_id, "a", "cancelled", "Cancelled", "stopped") is True
    row = store.get(run_id)
    assert (row["status"], row["error_type"], row["lease_owner"]) == ("cancelled", "Cancelled", None)


def test_expired_lease_is_requeued_then_failed_after_max_attempts(store):
    (run_id,) = _submit(store)
    for attempt in (1, 2):
        row = store.lease("a", 0.0)  # expires at once
        assert row["attempts"] == attempt
        assert store.requeue_stalled(max_attempts=3) == [(run_id, "queued")]
        assert store.get(run_id)["status"] == "queued"
    store.lease("a", 0.0)
    assert store.requeue_stalled(max_attempts=3) == [(run_id, "failed")]
    row = store.get(run_id)
    assert row["status"] == "failed" and row["error_type"] == "Interrupted" and "3 times" in row["error_message"]


def test_live_lease_is_not_requeued_except_at_startup(store):
    (run_id,) = _submit(store)
    store.lease("a", 3600.0)
    assert store.requeue_stalled(max_attempts=3) == []
    assert store.requeue_stalled(max_attempts=3, now=float("inf")) == [(run_id, "queued")]


def test_stalled_run_flagged_for_cancel_is_cancelled(store):
    (run_id,) = _submit(store)
    store.lease("a", 0.0)
    store.request_cancel(run_id)
    assert store.requeue_stalled(max_attempts=3) == [(run_id, "cancelled")]


def test_release_gives_the_attempt_back(store):
    (run_id,) = _submit(store)
    store.lease("a", 60.0)
    assert store.release(run_id, "a") is True
    row = store.get(run_id)
    assert (row["status"], row["attempts"], row["started_at"]) == ("queued", 0, None)


def test_queue_cap_counts_queued_runs_only(store):
    ids = _submit(store, 2, max_queued=2)
    with pytest.raises(QueueFull):
        _submit(store, 1, max_queued=2)
    store.lease("a", 60.0)  # one leaves the queue
    _submit(store, 1, max_queued=2)
    assert store.counts()["queued"] == 2 and len(ids) == 2


def test_finish_rejects_a_non_terminal_status(store):
    (run_id,) = _submit(store)
    store.lease("a", 60.0)
    with pytest.raises(ValueError, match="finish"):
        store.finish(run_id, "a", "queued")
