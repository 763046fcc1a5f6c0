"""A study's life after it has run: its size in the list, DELETE with its point
runs and every file (409 while it runs), and the retention rule counting
studies as jobs."""
from __future__ import annotations

import time

from service.rundir import RunDir, StudyDir
from test_studies import study_body, wait_study


def _files(path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else 0


def test_a_finished_study_is_deleted_with_its_point_runs(make_client, tmp_path):
    client = make_client()
    study = client.post("/api/studies", json=study_body([100.0], name="one point")).json()
    done = wait_study(client, study["id"])
    assert done["status"] == "succeeded", done
    data = tmp_path / "data"
    run_id = done["points"][0]["run_id"]
    study_dir, run_dir = StudyDir(data / "studies", study["id"]).path, RunDir(data / "runs", run_id).path
    listed = client.get("/api/studies").json()["items"][0]
    assert listed["size_bytes"] == _files(study_dir) + _files(run_dir) > 0
    assert client.delete("/api/studies/0123abc").status_code == 404
    assert client.delete(f"/api/studies/{study['id']}").status_code == 204
    assert client.get(f"/api/studies/{study['id']}").status_code == 404
    assert client.get(f"/api/runs/{run_id}").status_code == 404
    assert not study_dir.exists() and not run_dir.exists()
    assert client.delete(f"/api/studies/{study['id']}").status_code == 404


def test_a_running_study_is_not_deleted(make_client):
    from test_studies import BASE

    client = make_client()
    long = {**BASE, "pure_shear": {**BASE["pure_shear"], "duration": 20.0}}
    study = client.post("/api/studies", json=study_body([50.0], base=long)).json()
    wait_study(client, study["id"], ("running",), timeout=60)
    answer = client.delete(f"/api/studies/{study['id']}")
    assert answer.status_code == 409 and "cancel it first" in answer.json()["detail"]["msg"]
    client.post(f"/api/studies/{study['id']}/cancel")
    wait_study(client, study["id"], timeout=30)
    assert client.delete(f"/api/studies/{study['id']}").status_code == 204


def test_retention_deletes_the_oldest_finished_study_whole(make_client, tmp_path):
    client = make_client(keep_runs=1)
    first = client.post("/api/studies", json=study_body([100.0], name="first")).json()
    first_run = wait_study(client, first["id"])["points"][0]["run_id"]
    second = client.post("/api/studies", json=study_body([80.0], name="second")).json()
    assert wait_study(client, second["id"])["status"] == "succeeded"
    # the retention rule runs once a job has finished: the older study goes with its point run
    gone = tmp_path / "data" / "studies" / first["id"]
    deadline = time.monotonic() + 30
    while gone.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.get(f"/api/studies/{first['id']}").status_code == 404
    assert client.get(f"/api/runs/{first_run}").status_code == 404
    assert not (tmp_path / "data" / "studies" / first["id"]).exists()
    assert not (tmp_path / "data" / "runs" / first_run).exists()
    assert client.get(f"/api/studies/{second['id']}").json()["status"] == "succeeded"


def test_an_interrupted_study_resumes_per_realization(make_client):
    # stopped mid-study (the server's shutdown kills its process), then served again:
    # the realizations finished before are read back, not recomputed
    from test_studies import BASE

    # long enough that the study cannot finish between the progress seen (a tick
    # late) and the shutdown: at 1.5 s the faster kernel finished it within the window
    slow = {**BASE, "pure_shear": {**BASE["pure_shear"], "duration": 6.0}}
    first = make_client()
    study = first.post("/api/studies", json=study_body([50.0, 100.0], base=slow)).json()
    wait_study(first, study["id"], ("running",), timeout=60, predicate=lambda s: s["progress"] >= 0.3)
    first.__exit__(None, None, None)
    again = make_client()
    done = wait_study(again, study["id"], timeout=120)
    assert done["status"] == "succeeded", done
    provenance = done["provenance"]
    assert provenance["resumed_realizations"] >= 1, provenance
    from solver.ensemble import make_tasks
    from solver.study import StudyConfig

    points = StudyConfig.model_validate(study["config"]).points()
    # a point the first attempt finished whole (ensemble and fit, cached) is reused as a
    # point; every realization of the others is either read back or run
    assert len(done["points"]) == len(points)
    total = sum(len(make_tasks(point)) for (_, point), summary in zip(points, done["points"])
                if not summary["reused"])
    assert provenance["reused_points"] == sum(summary["reused"] for summary in done["points"])
    assert provenance["resumed_realizations"] + provenance["realizations_run"] == total
