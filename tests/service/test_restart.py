"""Restart survival with a real server: SIGKILL during a run, start again on the
same data directory, and the interrupted run completes with the same curves as
an uninterrupted run of the same experiment, computing again only the
realizations that had not finished."""
from __future__ import annotations

import json
import os
import re

import httpx
import pytest

from service.rundir import RunDir
from svc_helpers import poll, tiny, wait_for

# a few seconds of computing: long enough to be killed in the middle, with
# realization 1 (about 1 s) longer than the run's watchdog period (0.5 s)
RESTART_CONFIG = tiny(pure_shear={"test": "pure_shear", "strain": 0.15, "duration": 12.0, "n_records": 40})


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def test_sigkill_mid_run_then_restart(server_factory, tmp_path):
    data_dir = tmp_path / "data"
    server = server_factory(data_dir).start()
    with httpx.Client(base_url=server.url, timeout=10.0) as api:
        interrupted = api.post("/api/runs", json={"name": "interrupted", "config": RESTART_CONFIG}).json()
        # same experiment, queued behind it (one run at a time): it will run uninterrupted
        reference = api.post("/api/runs", json={"name": "reference", "config": RESTART_CONFIG}).json()
        wait_for(api, interrupted["id"], ("running",), timeout=60, predicate=lambda r: r["progress"] >= 0.1)
        assert api.get(f"/api/runs/{reference['id']}").json()["status"] == "queued"
        # killed just after realization 0 (of 2, run one after the other) is stored
        run_dir = RunDir(data_dir / "runs", interrupted["id"])
        poll(lambda: list(run_dir.realizations_path.glob("*.npz")), "realization 0 on disk")
    server.kill()

    # the run's process group dies with the server (no orphan keeps computing);
    # until it has, it may still store realization 1, so count only after
    pids = [int(p) for p in re.findall(r"run \w+: started \(attempt 1, pid (\d+)\)", server.log())]
    assert pids, server.log()
    poll(lambda: not _alive(pids[0]), "the run's process to die with the killed server")
    # realization 0 was stored (realization 1 too, if it finished within the
    # watchdog's period; deterministic either way), the result was not written
    stored = len(list(run_dir.realizations_path.glob("*.npz")))
    assert stored >= 1 and not run_dir.complete

    restarted = server_factory(data_dir).start()
    with httpx.Client(base_url=restarted.url, timeout=10.0) as api:
        done = wait_for(api, interrupted["id"], timeout=90)
        assert done["status"] == "succeeded", done["error"]
        assert done["attempts"] == 2
        ref = wait_for(api, reference["id"], timeout=90)
        assert ref["status"] == "succeeded" and ref["attempts"] == 1
        curves = api.get(f"/api/runs/{interrupted['id']}/curves").json()["curves"]
        ref_curves = api.get(f"/api/runs/{reference['id']}/curves").json()["curves"]
        assert curves == ref_curves  # deterministic for a seed: bit-identical JSON
        assert curves["pure_shear"]["n_ok"] == 2
        fit = api.get(f"/api/runs/{interrupted['id']}/fit").json()
        assert fit == {**api.get(f"/api/runs/{reference['id']}/fit").json(), "run_id": interrupted["id"]}
        model = api.get(f"/api/runs/{interrupted['id']}/model").json()
        assert model == {**api.get(f"/api/runs/{reference['id']}/model").json(), "run_id": interrupted["id"]}
    # the second attempt reused the finished realization, the reference computed both
    provenance = json.loads(run_dir.read_part("summary"))["provenance"]
    assert provenance["resumed_realizations"] == stored
    assert [r["resumed"] for r in provenance["realizations"]] == [True, stored == 2]
    ref_dir = RunDir(data_dir / "runs", reference["id"])
    assert json.loads(ref_dir.read_part("summary"))["provenance"]["resumed_realizations"] == 0
    assert not run_dir.realizations_path.exists()  # the written result supersedes the store
    restarted.stop()
    assert restarted.process.returncode == 0


def test_graceful_shutdown_gives_the_running_run_back(make_client):
    long = tiny(kind="pure_shear", pure_shear={"test": "pure_shear", "strain": 0.1, "duration": 60.0,
                                               "n_records": 20})
    client = make_client()
    run = client.post("/api/runs", json={"config": long}).json()
    wait_for(client, run["id"], ("running",), predicate=lambda r: r["progress"] > 0)
    client.__exit__(None, None, None)  # lifespan shutdown: the child is stopped, the run released
    row = client.app.state.store.get(run["id"])
    assert (row["status"], row["attempts"], row["lease_owner"]) == ("queued", 0, None)


def test_second_server_on_the_same_data_dir_refuses_to_start(make_client):
    from service.dispatcher import DataDirLocked

    make_client()
    with pytest.raises(DataDirLocked, match="in use by another biaxdem server"):
        make_client()
