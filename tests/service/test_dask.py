"""The service hands the realizations to an existing Dask scheduler when
configured with its address; the store stays the record of the run."""
from __future__ import annotations

import json

import pytest

from solver import jsonio

from svc_helpers import tiny, wait_for

distributed = pytest.importorskip("distributed")


@pytest.fixture
def dask_address():
    # one worker thread in this process: the realizations run here, the run's
    # child process is the client
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", scheduler_port=0, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_run_on_a_dask_scheduler(make_client, dask_address):
    """The Dask executor ran the realizations (the run's
    provenance says so) and its curves equal a local run's, bit for bit."""
    from service.rundir import RunDir
    from solver.config import ExperimentConfig
    from solver.experiment import run_experiment

    config = tiny(kind="pure_shear")
    client = make_client(dask_address=dask_address)
    run = client.post("/api/runs", json={"config": config}).json()
    done = wait_for(client, run["id"], timeout=120)
    assert done["status"] == "succeeded", done["error"]
    curves = client.get(f"/api/runs/{run['id']}/curves").json()["curves"]
    assert curves["pure_shear"]["n_ok"] == 2

    summary = json.loads(RunDir(client.app.state.settings.runs_dir, run["id"]).read_part("summary"))
    executor = summary["provenance"]["executor"]
    assert executor == {"kind": "dask", "address": dask_address, "workers": 1}
    assert [r["tests"] for r in summary["provenance"]["realizations"]] == [["pure_shear"], ["pure_shear"]]

    local = run_experiment(ExperimentConfig.model_validate(config), workers=0)
    assert local.provenance["executor"]["kind"] == "serial"
    assert curves == json.loads(jsonio.dumps(local.to_json()["curves"]))

