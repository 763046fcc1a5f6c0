"""Reliability (service): wall-clock limit and bootstrap cap, DELETE
and retention, free-space threshold, failed writes as the run's error, result
files checked when served, orphaned workers reaped, list summaries."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from service.rundir import RunDir
from svc_helpers import _import_path, poll, tiny, wait_for

LONG = tiny(kind="pure_shear", pure_shear={"test": "pure_shear", "strain": 0.1, "duration": 60.0, "n_records": 20})
QUICK = tiny(kind="isotropic")


# -- 2. cost caps: wall clock and bootstrap ------------------------------------------------
def test_run_over_the_wall_clock_limit_fails_clearly(make_client):
    client = make_client(max_run_seconds=1.0)
    run = client.post("/api/runs", json={"config": LONG}).json()
    done = wait_for(client, run["id"], timeout=30)
    assert done["status"] == "failed" and done["error"]["type"] == "TimeLimitExceeded"
    assert "wall-clock limit of 1 s" in done["error"]["message"]
    assert client.get("/api/limits").json()["max_run_seconds"] == 1.0


def test_bootstrap_count_is_capped(make_client):
    client = make_client(dispatch=False, max_bootstrap=100)
    r = client.post("/api/runs", json={"config": tiny(fit={**tiny()["fit"], "n_bootstrap": 5000})})
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "config", "fit", "n_bootstrap"] and err["ctx"]["limit"] == 100
    assert client.post("/api/runs", json={"config": tiny()}).status_code == 202  # 20 resamples


# -- 3. DELETE, retention, free space ------------------------------------------------------
def test_delete_a_run_and_its_files(client, make_client):
    run = client.post("/api/runs", json={"config": QUICK}).json()
    assert wait_for(client, run["id"])["status"] == "succeeded"
    run_dir = RunDir(client.app.state.settings.runs_dir, run["id"])
    assert run_dir.complete
    assert client.delete(f"/api/runs/{run['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}").status_code == 404 and not run_dir.path.exists()
    assert client.delete(f"/api/runs/{run['id']}").status_code == 404


def test_a_running_run_is_not_deleted(client):
    run = client.post("/api/runs", json={"config": LONG}).json()
    wait_for(client, run["id"], ("running",))
    r = client.delete(f"/api/runs/{run['id']}")
    assert r.status_code == 409 and "cancel it first" in r.json()["detail"]["msg"]
    client.post(f"/api/runs/{run['id']}/cancel")
    wait_for(client, run["id"], timeout=20)
    assert client.delete(f"/api/runs/{run['id']}").status_code == 204


def test_retention_keeps_the_newest_finished_runs(make_client):
    client = make_client(keep_runs=1)
    ids = [client.post("/api/runs", json={"config": QUICK}).json()["id"] for _ in range(2)]
    assert wait_for(client, ids[1])["status"] == "succeeded"
    # the dispatcher applies the retention rule after it has marked the run
    # finished, and removes a run's row before its files: wait for both
    old_dir = client.app.state.settings.runs_dir / ids[0]
    poll(lambda: client.get(f"/api/runs/{ids[0]}").status_code == 404 and not old_dir.exists(),
         "the retention rule to remove the older run")
    assert client.get("/api/runs").json()["total"] == 1


def test_retention_by_bytes(make_client):
    client = make_client(dispatch=False, keep_bytes=1)
    store, settings = client.app.state.store, client.app.state.settings
    ids = []
    for k in range(3):
        run_id = store.submit("isotropic", {})["id"]
        store.lease("t", 60.0)
        RunDir(settings.runs_dir, run_id).prepare().write_result({"curves": {"k": k}})
        store.finish(run_id, "t", "succeeded")
        ids.append(run_id)
    store.submit("isotropic", {})  # queued: never removed by the retention rule
    from service.dispatcher import Dispatcher

    assert Dispatcher(settings, store).retain() == ids  # oldest finished first, all above 1 byte
    assert client.get("/api/runs").json()["total"] == 1


def test_new_runs_are_refused_when_the_disk_is_nearly_full(make_client):
    client = make_client(dispatch=False, min_free_bytes=10**18)
    r = client.post("/api/runs", json={"config": QUICK})
    assert r.status_code == 507 and "BIAXDEM_MIN_FREE_BYTES" in r.json()["detail"]
    assert client.get("/api/runs").json()["total"] == 0


# -- 4. a failed write is the run's error ----------------------------------------------------
def test_failed_write_is_the_runs_error_not_a_crash(make_client, monkeypatch):
    import service.dispatcher
    import svc_helpers

    monkeypatch.setattr(service.dispatcher, "run_child", svc_helpers.run_child_without_disk)
    client = make_client()
    run = client.post("/api/runs", json={"config": QUICK}).json()
    done = wait_for(client, run["id"], timeout=60)
    assert done["status"] == "failed", done
    assert done["error"]["type"] == "ResultWriteError", done["error"]
    assert "could not write the run's result" in done["error"]["message"]
    assert "File too large" in done["error"]["message"]
    run_dir = client.app.state.settings.runs_dir / run["id"]
    assert not [p.name for p in run_dir.iterdir() if p.name.endswith(".tmp")]  # temporaries removed


# -- 5. result files checked when served -----------------------------------------------------
@pytest.fixture
def finished(client):
    config = tiny(kind="isotropic", isotropic={**tiny()["isotropic"], "snapshots": 3})
    run = client.post("/api/runs", json={"config": config}).json()
    assert wait_for(client, run["id"])["status"] == "succeeded"
    return client, run["id"], RunDir(client.app.state.settings.runs_dir, run["id"])


def _damaged(r, what):
    assert r.status_code == 500, r.text
    detail = r.json()["detail"]  # a JSON answer that says what happened
    assert detail["type"] == "DamagedResult" and what in detail["msg"]


def test_damaged_result_file_is_a_clear_error(finished):
    client, run_id, run_dir = finished
    path = run_dir.part_path("curves")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated: a 200 would carry invalid JSON
    _damaged(client.get(f"/api/runs/{run_id}/curves"), "curves")
    path.write_bytes(data.replace(b"1", b"2", 1))  # same size, other bytes
    _damaged(client.get(f"/api/runs/{run_id}/curves"), "curves")
    path.write_bytes(data)
    assert client.get(f"/api/runs/{run_id}/curves").status_code == 200
    (run_dir.path / RunDir.MANIFEST).write_text("{not json")
    _damaged(client.get(f"/api/runs/{run_id}/fit"), "manifest")


def test_damaged_validation_part_is_a_clear_error(finished):
    client, run_id, run_dir = finished
    assert client.get(f"/api/runs/{run_id}/validation").json()["validation"] == {}
    path = run_dir.part_path("validation")
    path.write_bytes(path.read_bytes()[:-1])
    _damaged(client.get(f"/api/runs/{run_id}/validation"), "validation")
    path.unlink()
    r = client.get(f"/api/runs/{run_id}/validation")
    assert r.status_code == 404 and "missing" in r.json()["detail"]


def test_damaged_snapshot_index_is_a_clear_error(finished):
    client, run_id, run_dir = finished
    path = run_dir.part_path("snapshots")
    data = path.read_bytes()
    assert client.get(f"/api/runs/{run_id}/snapshots/2").status_code == 200
    path.write_bytes(data[:10] + b"#" + data[11:])  # index line garbled, size unchanged
    _damaged(client.get(f"/api/runs/{run_id}/snapshots"), "snapshot index")
    _damaged(client.get(f"/api/runs/{run_id}/snapshots/0"), "snapshot index")
    head, rest = data.split(b"\n", 1)
    path.write_bytes(head + b"\n" + rest[:-20] + b"x" * 20)  # last snapshot damaged
    assert client.get(f"/api/runs/{run_id}/snapshots/0").status_code == 200
    _damaged(client.get(f"/api/runs/{run_id}/snapshots/2"), "snapshot 2")


# -- 6. orphaned workers are reaped -----------------------------------------------------------
_SUBREAPER = textwrap.dedent('''
    import ctypes, json, os, signal, sys, time
    libc = ctypes.CDLL(None, use_errno=True)
    assert libc.prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER: orphans become our children
    from service.dispatcher import Dispatcher
    from service.settings import Settings
    from service.store import RunStore

    def poll(condition, what, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def stat(pid):  # (parent, process group) of a live or zombie process, None once reaped
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return int(fields[1]), int(fields[2])
        except (OSError, IndexError):
            return None

    settings = Settings(data_dir=sys.argv[1], workers_per_run=2, tick_seconds=0.05)
    store = RunStore(settings.db_path)
    dispatcher = Dispatcher(settings, store)
    run_id = store.submit("pure_shear", json.loads(sys.argv[2]))["id"]
    dispatcher.start()
    assert poll(lambda: store.get(run_id)["progress"] > 0, "the run's progress")
    # the run's child is the child of ours that leads its own process group
    pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    (child,) = [p for p in pids if stat(p) == (os.getpid(), p)]
    group = [p for p in pids if p != child and (stat(p) or (0, 0))[1] == child]
    os.killpg(child, signal.SIGKILL)  # as the dispatcher does when a lease is lost or a cancel times out
    # orphaned by the kill, the workers are ours (the subreaper's) until the dispatcher reaps them
    poll(lambda: not any(stat(p) for p in group), "the orphaned workers to be reaped")
    print(json.dumps({"group": group, "left": [p for p in group if stat(p)]}))
    dispatcher.stop()
''')


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl and /proc are Linux's")
def test_dispatcher_reaps_the_workers_it_orphans(tmp_path):
    from solver.config import ExperimentConfig

    config = ExperimentConfig.model_validate({**LONG, "shear_realizations": 2}).model_dump(mode="json")
    out = subprocess.run([sys.executable, "-c", _SUBREAPER, str(tmp_path / "data"), json.dumps(config)],
                         env={**os.environ, "PYTHONPATH": _import_path()}, capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout.strip().splitlines()[-1])
    assert found["group"], "the run had no worker processes to orphan"
    assert found["left"] == [], "orphaned workers were not reaped"


# -- 7. the list holds summaries -------------------------------------------------------------
def test_list_items_are_summaries_with_a_link(make_client):
    client = make_client(dispatch=False)
    run_id = client.post("/api/runs", json={"name": "big", "config": QUICK}).json()["id"]
    (item,) = client.get("/api/runs").json()["items"]
    assert "config" not in item and item["links"]["self"] == f"/api/runs/{run_id}"
    assert item["name"] == "big" and item["status"] == "queued"
    assert client.get(item["links"]["self"]).json()["config"]["kind"] == "isotropic"


def test_deleted_snapshots_file_is_a_missing_result_not_no_snapshots(finished):
    # the manifest lists the snapshots: their file gone is a missing part, as for every other part
    client, run_id, run_dir = finished
    assert len(client.get(f"/api/runs/{run_id}/snapshots").json()["snapshots"]) == 3
    run_dir.part_path("snapshots").unlink()
    for path in (f"/api/runs/{run_id}/snapshots", f"/api/runs/{run_id}/snapshots/0"):
        r = client.get(path)
        assert r.status_code == 404 and "snapshots" in r.json()["detail"] and "missing" in r.json()["detail"]
