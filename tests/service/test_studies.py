"""Parameter studies through the REST API: a study is one job whose
points are ordinary runs, linked both ways; its result is
``solver.study.run_study``'s; caps count over the whole study; cancelling it
cancels its runs; a queued study survives a restart; a computed point is
reused by a later study."""
from __future__ import annotations

import pytest

from service.limits import particle_steps
from solver.config import ExperimentConfig, FitOptions, TestConfig
from solver.study import StudyConfig, run_study
from svc_helpers import wait_for

#: about a second per point: 100 disks, 2 + 2 realizations, short tests, the
#: loosened fit of tests/solver/helpers.py ``miniature_config``
BASE = ExperimentConfig(
    n_particles=100, iso_realizations=2, shear_realizations=2, seed=0,
    isotropic=TestConfig(test="isotropic", duration=0.1, n_records=20),
    pure_shear=TestConfig(test="pure_shear", duration=0.4, n_records=40),
    fit=FitOptions(shear_method="paper", shear_initial_window=0.01, plateau_tolerance=5.0,
                   anisotropy_min_saturation=0.5, n_bootstrap=10),
).model_dump(mode="json")


def study_body(values, field="p0", name="", base=None, **more) -> dict:
    vary = [{"field": field, "values": values}] + [{"field": f, "values": v} for f, v in more.items()]
    return {"name": name, "config": {"base": base or BASE, "vary": vary}}


def wait_study(client, study_id, statuses=("succeeded", "failed", "cancelled"), timeout=90.0,
               predicate=None) -> dict:
    return wait_for(client, study_id, statuses, timeout, predicate, collection="studies")


def test_study_points_are_linked_runs_and_the_result_is_run_study(make_client, tmp_path):
    client = make_client()
    answer = client.post("/api/studies", json=study_body([50.0, 100.0], name="pressure"))
    assert answer.status_code == 202, answer.text
    study = answer.json()
    assert answer.headers["Location"] == f"/api/studies/{study['id']}" == study["links"]["self"]
    assert study["n_points"] == 2 and [p["values"] for p in study["points"]] == [{"p0": 50.0}, {"p0": 100.0}]
    run_ids = [p["run_id"] for p in study["points"]]
    # the points are ordinary runs, in the list of runs, each linked to its study
    listed = {r["id"]: r for r in client.get("/api/runs").json()["items"]}
    for k, run_id in enumerate(run_ids):
        assert listed[run_id]["study_id"] == study["id"] and listed[run_id]["study_point"] == k
        assert listed[run_id]["links"]["study"] == study["links"]["self"]
        assert listed[run_id]["name"] == f"pressure: p0 = {[50, 100][k]}"
        assert client.get(f"/api/runs/{run_id}").json()["config"]["p0"] == [50.0, 100.0][k]
    only = client.get(f"/api/runs?study={study['id']}").json()
    assert only["total"] == 2 and {r["id"] for r in only["items"]} == set(run_ids)
    assert study["id"] in {s["id"] for s in client.get("/api/studies").json()["items"]}

    done = wait_study(client, study["id"])
    assert done["status"] == "succeeded", done["error"]
    assert done["progress"] == 1.0 and done["attempts"] == 1

    # the same as solver.study.run_study for the same config (bit for bit)
    reference = run_study(StudyConfig.model_validate(study["config"]), out_dir=tmp_path / "reference",
                          workers=0).to_json()
    timing = ("wall_seconds",)
    for got, want in zip(done["points"], reference["points"]):
        service_fields = ("index", "run_id", "run_status", "run_outcome", "links")
        assert {k: v for k, v in got.items() if k not in service_fields + timing} \
            == {k: v for k, v in want.items() if k not in timing}
        assert got["reused"] is False and got["wall_seconds"] > 0
    assert done["fits"] == reference["fits"]
    # two pressures: no exponent (a power law needs three points), and the series says so
    [series] = done["fits"]["B"]["series"]
    assert done["fits"]["B"]["log_axes"] is True and series["power_law"] is None
    assert "needs at least 3" in series["power_law_note"]
    assert done["provenance"]["realizations_run"] == 2 * 2 and done["provenance"]["points"] == 2

    # each point run succeeded and answers like any run, with the point's numbers
    for point in done["points"]:
        assert point["run_status"] == "succeeded"
        run = client.get(point["links"]["run"]).json()
        assert run["status"] == "succeeded" and run["progress"] == 1.0
        fit = client.get(point["links"]["fit"]).json()
        assert {name: est["value"] for name, est in fit["fit"]["parameters"].items()} == \
            {name: est["value"] for name, est in point["parameters"].items()}
        curves = client.get(point["links"]["curves"]).json()["curves"]
        assert curves["pure_shear"]["n_ok"] == 2 and curves["isotropic"]["n_ok"] == 2
        assert client.get(point["links"]["model"]).json()["model"]["pure_shear"] is not None
        assert client.get(point["links"]["validation"]).json()["validation"] == {}
        assert client.get(f"{point['links']['run']}/snapshots").json()["snapshots"] == []


def test_a_computed_point_is_reused_by_a_later_study(make_client):
    client = make_client()
    first = client.post("/api/studies", json=study_body([100.0])).json()
    first = wait_study(client, first["id"])
    assert first["status"] == "succeeded", first["error"]
    second = client.post("/api/studies", json=study_body([100.0], name="again")).json()
    second = wait_study(client, second["id"])
    assert second["status"] == "succeeded", second["error"]
    assert second["provenance"]["reused_points"] == 1 and second["provenance"]["realizations_run"] == 0
    [old], [new] = first["points"], second["points"]
    assert new["reused"] is True and new["key"] == old["key"] and new["run_id"] != old["run_id"]
    assert new["parameters"] == old["parameters"]
    # the reused point is a run of its own, with the same result parts
    for part in ("curves", "fit", "model"):
        got = client.get(new["links"][part]).json()
        want = client.get(old["links"][part]).json()
        assert got == {**want, "run_id": new["run_id"]}, part


def test_caps_are_counted_over_the_whole_study(make_client):
    point = ExperimentConfig.model_validate({**BASE, "p0": 100.0})
    work = particle_steps(point)
    client = make_client(dispatch=False, max_particle_steps=int(2.5 * work), max_queued_runs=6)
    # one run and a study of two points fit; three points together do not
    assert client.post("/api/runs", json={"config": {**BASE, "p0": 100.0}}).status_code == 202
    assert client.post("/api/studies", json=study_body([50.0, 100.0])).status_code == 202
    answer = client.post("/api/studies", json=study_body([50.0, 100.0, 200.0]))
    assert answer.status_code == 422
    [error] = answer.json()["detail"]
    assert error["type"] == "cap_exceeded" and error["loc"] == ["body", "config", "base", "n_particles"]
    assert "3 points" in error["msg"] and "particle-steps" in error["msg"]
    from solver.config import StudyConfig as _Study

    grid = _Study.model_validate(study_body([50.0, 100.0, 200.0])["config"]).points()
    assert error["input"] == pytest.approx(sum(particle_steps(p) for _, p in grid))
    # a per-point cap names the varied value that exceeds it, or the base field
    answer = client.post("/api/studies", json=study_body([100, 200], field="n_particles"))
    assert answer.status_code == 422
    assert [e["loc"] for e in answer.json()["detail"]] == [["body", "config", "vary", 0, "values", 1]]
    assert "n_particles = 200" in answer.json()["detail"][0]["msg"]
    answer = client.post("/api/studies", json=study_body([50.0], base={**BASE, "shear_realizations": 9}))
    assert answer.status_code == 422
    assert [e["loc"] for e in answer.json()["detail"]] == [["body", "config", "base", "shear_realizations"]]
    # an invalid study is refused by the solver's model, naming the field
    answer = client.post("/api/studies", json=study_body([1.0], field="material.colour"))
    assert answer.status_code == 422 and "colour" in answer.text
    # the points count against the queue (2 + 1 queued runs, limit 6)
    answer = client.post("/api/studies", json=study_body([60, 70, 80, 90], field="n_particles"))
    assert answer.status_code == 429 and "4 places" in answer.json()["detail"]


def test_cancelling_a_study_cancels_its_runs(make_client):
    client = make_client(dispatch=False)
    queued = client.post("/api/studies", json=study_body([50.0, 100.0])).json()
    run_id = queued["points"][0]["run_id"]
    # a point is cancelled with its study, not alone
    answer = client.post(f"/api/runs/{run_id}/cancel")
    assert answer.status_code == 409 and queued["id"] in answer.json()["detail"]["msg"]
    assert client.delete(f"/api/runs/{run_id}").status_code == 409
    answer = client.post(f"/api/studies/{queued['id']}/cancel")
    assert answer.status_code == 200 and answer.json()["status"] == "cancelled"
    for point in answer.json()["points"]:
        run = client.get(point["links"]["run"]).json()
        assert run["status"] == point["run_status"] == "cancelled" and run["error"]["type"] == "Cancelled"
    assert client.post(f"/api/studies/{queued['id']}/cancel").status_code == 200  # idempotent
    assert client.delete(f"/api/runs/{run_id}").status_code == 204  # once the study has finished

    # a running study stops at its next check, and its runs with it
    client = make_client()
    long = {**BASE, "pure_shear": {**BASE["pure_shear"], "duration": 20.0}}
    running = client.post("/api/studies", json=study_body([50.0, 100.0], base=long)).json()
    wait_study(client, running["id"], ("running",), timeout=60,
               predicate=lambda s: all(p["run_status"] == "running" for p in s["points"]))
    answer = client.post(f"/api/studies/{running['id']}/cancel")
    assert answer.status_code == 202 and answer.json()["cancel_requested"] is True
    done = wait_study(client, running["id"], timeout=30)
    assert done["status"] == "cancelled" and done["error"]["type"] == "Cancelled"
    for point in done["points"]:
        run = client.get(point["links"]["run"]).json()
        assert run["status"] == "cancelled" and run["error"]["type"] == "Cancelled"
        assert client.get(point["links"]["curves"]).status_code == 409
    assert client.post(f"/api/studies/{running['id']}/cancel").status_code == 200
    assert client.get("/api/studies/0123abc").status_code == 404


def test_a_queued_study_survives_a_restart(make_client):
    before = make_client(dispatch=False)
    study = before.post("/api/studies", json=study_body([100.0])).json()
    before.__exit__(None, None, None)  # the service stops with the study queued
    after = make_client()  # same data directory, with a dispatcher
    done = wait_study(after, study["id"])
    assert done["status"] == "succeeded", done["error"]
    assert done["points"][0]["run_status"] == "succeeded" and done["points"][0]["parameters"]["B"]["value"] > 0


def test_a_failed_simulation_fails_the_study_and_its_runs_as_data(make_client):
    client = make_client()
    # every preparation blows up at once: overlaps beyond 1e-4 of the pair radius
    blowing_up = {**BASE, "numerics": {**BASE["numerics"], "max_overlap": 1e-4}}
    study = client.post("/api/studies", json=study_body([50.0, 100.0], base=blowing_up)).json()
    done = wait_study(client, study["id"])
    assert done["status"] == "failed" and done["error"]["type"] == "SimulationError"
    assert "max_overlap" in done["error"]["message"] and done["fits"] is None
    for point in done["points"]:
        run = client.get(point["links"]["run"]).json()
        assert run["status"] == point["run_status"] == "failed"
        assert run["error"] == done["error"]
        assert client.get(point["links"]["fit"]).status_code == 409


def test_a_version_1_store_gains_the_study_columns(tmp_path):
    import sqlite3

    from service.store import RunStore

    path = tmp_path / "runs.sqlite3"
    old = RunStore(path)  # then strip it back to version 1: no studies, no study columns
    with sqlite3.connect(path) as db:
        db.execute("DROP TABLE studies")
        db.execute("DROP INDEX runs_by_study")
        db.execute("ALTER TABLE runs DROP COLUMN study_point")
        db.execute("ALTER TABLE runs DROP COLUMN study_id")
        db.execute("INSERT INTO runs (id, name, kind, config, status, created_at, updated_at) "
                   "VALUES ('a1', '', 'identification', '{}', 'queued', 1.0, 1.0)")
        db.execute("PRAGMA user_version=1")
    del old
    store = RunStore(path)
    row = store.get("a1")
    assert row["study_id"] is None and row["study_point"] is None
    assert store.lease_job("owner", 60.0)[1]["id"] == "a1"
    assert store.studies.page() == ([], 0)


def test_a_grid_larger_than_the_queue_is_refused_before_it_is_expanded(make_client, monkeypatch):
    # the reviewer's 1,184-byte body: 50 x 50 points; expanding it cost seconds of CPU on
    # the event loop before its 429.  Now counted from the raw body: 422 at vary, unexpanded.
    from solver.study import StudyConfig

    client = make_client(dispatch=False)
    assert client.post("/api/studies", json=study_body([50.0, 100.0, 200.0])).status_code == 202  # 3 of 5 queued
    expanded = []
    real = StudyConfig.points
    monkeypatch.setattr(StudyConfig, "points", lambda self: expanded.append(1) or real(self))
    body = study_body([float(v) for v in range(10, 60)], seed=list(range(50)))
    answer = client.post("/api/studies", json=body)
    assert answer.status_code == 422, answer.text
    [error] = answer.json()["detail"]
    assert error["loc"] == ["body", "config", "vary"] and "50 x 50 = 2500 points" in error["msg"]
    # a grid that fits the queue but not its room now: 429
    answer = client.post("/api/studies", json=study_body([10.0, 20.0, 30.0]))
    assert answer.status_code == 429 and "3 places" in answer.json()["detail"]
    assert expanded == []
    assert client.post("/api/studies", json=study_body([10.0, 20.0])).status_code == 202 and expanded
