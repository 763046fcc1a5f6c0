"""One source for each fact (service): run states, the run directory,
the test and strain names."""
from __future__ import annotations

import sqlite3
import typing

import pytest

from service.rundir import PARTS, RunDir
from service.schemas import SnapshotInfo
from service.states import TERMINAL, TRANSITIONS, Conflict, InvalidTransition, RunStatus, check_transition
from service.store import STATUSES, RunStore
from solver.config import STRAIN_NAMES, TEST_NAMES


@pytest.fixture
def store(tmp_path):
    return RunStore(tmp_path / "runs.sqlite3")


def test_the_sql_check_is_the_enum(store):
    assert STATUSES == tuple(s.value for s in RunStatus)
    run_id = store.submit("isotropic", {})["id"]
    with store.db.connect() as db:
        for status in RunStatus:
            db.execute("UPDATE runs SET status = ? WHERE id = ?", (status.value, run_id))
        with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
            db.execute("UPDATE runs SET status = 'paused' WHERE id = ?", (run_id,))


def test_transitions_are_the_documented_ones():
    allowed = {(a, b) for a, targets in TRANSITIONS.items() for b in targets}
    assert allowed == {("queued", "running"), ("queued", "cancelled"), ("running", "queued"),
                       ("running", "succeeded"), ("running", "failed"), ("running", "cancelled")}
    for status in TERMINAL:
        for target in RunStatus:
            with pytest.raises(InvalidTransition):
                check_transition("r", status, target)
    assert issubclass(InvalidTransition, Conflict) and f"{RunStatus.queued}" == "queued"


def test_store_enforces_the_cancel_rule(store):
    done = store.submit("isotropic", {})["id"]
    store.lease("a", 60.0)
    assert store.finish(done, "a", "failed", "X", "boom")
    with pytest.raises(InvalidTransition, match="already failed"):
        store.request_cancel(done)
    queued = store.submit("isotropic", {})["id"]
    assert store.request_cancel(queued)["status"] == RunStatus.cancelled
    assert store.request_cancel(queued)["status"] == "cancelled"  # idempotent, not a move
    assert store.finish(queued, "a", "succeeded") is False  # not running: no lease to finish


def test_cancel_of_a_finished_run_is_one_409(client, tmp_path):
    from service.app import create_app  # noqa: F401 - the handler is registered by create_app
    store = client.app.state.store
    run_id = store.submit("isotropic", {})["id"]
    store.request_cancel(run_id)
    with store.db.connect() as db:
        db.execute("UPDATE runs SET status = 'succeeded' WHERE id = ?", (run_id,))
    r = client.post(f"/api/runs/{run_id}/cancel")
    assert r.status_code == 409 and r.json()["detail"]["status"] == "succeeded"


def test_the_api_lists_the_enum_and_the_solver_names(client):
    schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert schema["RunStatus"]["enum"] == list(STATUSES)
    assert typing.get_args(SnapshotInfo.model_fields["test"].annotation) == TEST_NAMES
    assert set(typing.get_args(SnapshotInfo.model_fields["strain_name"].annotation)) == set(STRAIN_NAMES.values())


def test_run_dir_layout(tmp_path):
    run_dir = RunDir(tmp_path, "abc")
    assert [RunDir.part_file(p) for p in PARTS] == ["curves.json", "fit.json", "model.json", "validation.json",
                                                    "snapshots.ndjson", "summary.json", "models.json"]
    run_dir.prepare()
    (run_dir.path / ".curves.json.1.tmp").write_text("x")
    run_dir.write_error("Boom", "it broke")
    assert run_dir.read_error() == ("Boom", "it broke") and not run_dir.complete
    manifest = run_dir.write_result({"curves": {"x": float("nan")}, "snapshots": None})
    assert run_dir.complete and set(manifest["parts"]) == set(PARTS)
    assert run_dir.read_part("curves") == b'{"curves":{"x":null},"failures":null}'
    run_dir.prepare()
    assert sorted(p.name for p in run_dir.path.iterdir()) == []
