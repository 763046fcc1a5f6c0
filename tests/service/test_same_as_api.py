"""The service gives what the Python API gives: for the
same config, the served curves, fit and model equal ``run_experiment``'s
result document, number for number (runs are deterministic for a seed),
and so do the snapshots of realization 0."""
from __future__ import annotations

import json

from solver import jsonio
from solver.config import ExperimentConfig
from solver.experiment import run_experiment
from svc_helpers import tiny, wait_for


def test_served_curves_fit_and_model_equal_the_python_api(client):
    config = tiny(isotropic={"test": "isotropic", "strain": 0.005, "duration": 0.1, "n_records": 20,
                             "snapshots": 2})
    run = client.post("/api/runs", json={"config": config}).json()
    local = json.loads(jsonio.dumps(run_experiment(ExperimentConfig.model_validate(config), workers=0).to_json()))
    done = wait_for(client, run["id"], timeout=120)
    assert done["status"] == "succeeded", done["error"]
    assert local["fit"] is not None and local["model"]["pure_shear"]

    curves = client.get(f"/api/runs/{run['id']}/curves").json()
    assert curves["curves"] == local["curves"] and curves["failures"] == local["failures"]
    fit = client.get(f"/api/runs/{run['id']}/fit").json()
    assert fit["fit"] == local["fit"]
    assert fit["fit_error"] == local["fit_error"] and fit["prediction_error"] == local["prediction_error"]
    assert client.get(f"/api/runs/{run['id']}/model").json()["model"] == local["model"]
    # and realization 0's snapshots, one by one
    listing = client.get(f"/api/runs/{run['id']}/snapshots").json()
    served = [client.get(f"/api/runs/{run['id']}/snapshots/{k}").json() for k in range(len(listing["snapshots"]))]
    assert len(served) == 2
    for snap, mine in zip(served, local["snapshots"]["isotropic"]):
        shared = set(snap) & set(mine)
        assert {"pos", "radius", "force", "branch", "contact_i", "contact_j", "rattler"} <= shared
        assert {key: snap[key] for key in shared} == {key: mine[key] for key in shared}
