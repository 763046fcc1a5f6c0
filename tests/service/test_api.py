"""The run life cycle through the REST API (in process, the dispatcher running)."""
from __future__ import annotations

import json
import os
import signal

import pytest

from service.rundir import RunDir
from service.schemas import ValidationOut
from service.store import STATUSES
from solver.config import ExperimentConfig
from solver.measure import CURVE_NAMES

from svc_helpers import tiny, wait_for

UNKNOWN = "0" * 32


def test_identification_run_life_cycle(client):
    r = client.post("/api/runs", json={"name": "tiny", "config": tiny()})
    assert r.status_code == 202, r.text
    run = r.json()
    assert r.headers["location"] == f"/api/runs/{run['id']}" == run["links"]["self"]
    assert run["status"] in ("queued", "running") and run["name"] == "tiny" and run["kind"] == "identification"
    assert run["config"] == ExperimentConfig.model_validate(tiny()).model_dump(mode="json")

    early = client.get(f"/api/runs/{run['id']}/curves")
    if early.status_code != 200:  # the run may already be done on a fast machine
        assert early.status_code == 409 and early.json()["detail"]["status"] in ("queued", "running")

    done = wait_for(client, run["id"])
    assert done["status"] == "succeeded", done["error"]
    assert done["progress"] == 1.0 and done["attempts"] == 1 and done["error"] is None
    assert done["created_at"] <= done["started_at"] <= done["finished_at"]

    curves = client.get(done["links"]["curves"]).json()
    assert curves["run_id"] == run["id"] and curves["failures"] == []
    iso, shear = curves["curves"]["isotropic"], curves["curves"]["pure_shear"]
    assert (iso["strain_name"], shear["strain_name"]) == ("eps_v", "gamma")
    assert (iso["n_ok"], shear["n_ok"]) == (1, 2)
    for ens, points in ((iso, 21), (shear, 41)):
        for stat in ("single", "mean", "std"):
            assert set(ens[stat]) == set(CURVE_NAMES)
            assert all(len(values) == points for values in ens[stat].values())
    assert max(shear["std"]["sigma_dev"]) > 0  # two realizations differ

    fit = client.get(done["links"]["fit"]).json()
    assert fit["fit_error"] is None
    assert set(fit["fit"]["parameters"]) == {"B", "G", "s_max", "A_max", "beta_a", "A0"}
    assert fit["fit"]["parameters"]["B"]["value"] > 0
    assert set(fit["prediction_error"]) == {"isotropic", "pure_shear"}

    model = client.get(done["links"]["model"]).json()["model"]
    assert len(model["pure_shear"]["sigma_dev"]) == 41 and len(model["isotropic"]["eps_v"]) == 21
    assert model["pure_shear"]["gamma"] == shear["mean"]["gamma"]

    page = client.get("/api/runs").json()
    assert page["total"] == 1 and page["items"][0]["id"] == run["id"]
    assert client.post(f"/api/runs/{run['id']}/cancel").status_code == 409  # already succeeded


def test_single_test_kinds_have_no_fit_or_model(client):
    run = client.post("/api/runs", json={"config": tiny(kind="isotropic")}).json()
    done = wait_for(client, run["id"])
    assert done["status"] == "succeeded", done["error"]
    curves = client.get(f"/api/runs/{run['id']}/curves").json()["curves"]
    assert curves["pure_shear"] is None and curves["isotropic"]["n_ok"] == 1
    assert client.get(f"/api/runs/{run['id']}/fit").json()["fit"] is None
    assert client.get(f"/api/runs/{run['id']}/model").json()["model"] is None
    assert client.get(f"/api/runs/{run['id']}/validation").json() == {"run_id": run["id"], "validation": {}}


def test_validation_paths_are_served(client):
    """The validation paths of an identification, as ensembles with
    the model on the same grid and the error figures, at /validation."""
    paths = [{"name": "shear_reversal", "n_records": 30}, {"name": "biaxial", "n_records": 24}]
    config = tiny(validation=paths, validation_realizations=2, validation_time_scale=0.1)
    run = client.post("/api/runs", json={"config": config}).json()
    assert run["links"]["validation"] == f"/api/runs/{run['id']}/validation"
    early = client.get(run["links"]["validation"])
    if early.status_code != 200:
        assert early.status_code == 409 and early.json()["detail"]["status"] in ("queued", "running")
    done = wait_for(client, run["id"])
    assert done["status"] == "succeeded", done["error"]
    out = client.get(run["links"]["validation"]).json()
    assert out["run_id"] == run["id"] and list(out["validation"]) == ["shear_reversal", "biaxial"]
    ValidationOut.model_validate(out)  # the documented response schema
    for path, strain_name in zip(paths, ("gamma", "eps_yy")):
        got = out["validation"][path["name"]]
        curves, model = got["curves"], got["model"]
        assert curves["strain_name"] == strain_name and curves["n_ok"] == 2 and got["model_error"] is None
        points = path["n_records"] + 1
        assert len(curves["strain"]) == points and len(curves["mean"]["sigma_v"]) == points
        assert all(len(model[key]) == points for key in ("sigma_v", "sigma_dev", "A", "S", strain_name))
        assert model[strain_name] == pytest.approx(curves["strain"], abs=1e-12)
        assert got["error"]["sigma_v"] >= 0 and 0 <= got["within_band"]["sigma_dev"] <= 1
    assert "eps_v" in out["validation"]["biaxial"]["error"] and "eps_v" not in out["validation"]["shear_reversal"]["error"]
    assert min(out["validation"]["shear_reversal"]["curves"]["mean"]["gamma"]) < 0  # it went back through zero
    # the identification tests carry their within-band fractions too
    fit = client.get(run["links"]["fit"]).json()
    assert set(fit["prediction_error"]["pure_shear"]["within_band"]) >= {"sigma_v", "sigma_dev"}

    # a run stored before the validation part existed answers null, not a damaged result
    run_dir = RunDir(client.app.state.settings.runs_dir, run["id"])
    manifest_path = run_dir.path / RunDir.MANIFEST
    manifest = json.loads(manifest_path.read_bytes())
    del manifest["parts"]["validation"]
    manifest_path.write_text(json.dumps(manifest))
    assert client.get(run["links"]["validation"]).json() == {"run_id": run["id"], "validation": None}
    assert client.get(run["links"]["curves"]).status_code == 200


@pytest.mark.parametrize("path", ["", "/curves", "/fit", "/model", "/validation"])
def test_unknown_run_is_404(client, path):
    r = client.get(f"/api/runs/{UNKNOWN}{path}")
    assert r.status_code == 404 and UNKNOWN in r.json()["detail"]


def test_cancel_unknown_run_is_404(client):
    assert client.post(f"/api/runs/{UNKNOWN}/cancel").status_code == 404


def test_cancel_queued_run(make_client):
    client = make_client(dispatch=False)
    run = client.post("/api/runs", json={"config": tiny()}).json()
    r = client.post(f"/api/runs/{run['id']}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert r.json()["error"]["type"] == "Cancelled"
    assert client.post(f"/api/runs/{run['id']}/cancel").status_code == 200  # idempotent
    for part in ("curves", "fit", "model", "validation"):
        r = client.get(f"/api/runs/{run['id']}/{part}")
        assert r.status_code == 409 and r.json()["detail"]["status"] == "cancelled"


def test_cancel_running_run(client):
    # about a minute of computing if it were not cancelled
    long = tiny(kind="pure_shear", pure_shear={"test": "pure_shear", "strain": 0.1, "duration": 60.0,
                                               "n_records": 20})
    run = client.post("/api/runs", json={"config": long}).json()
    wait_for(client, run["id"], ("running",), predicate=lambda r: r["progress"] > 0)
    r = client.post(f"/api/runs/{run['id']}/cancel")
    assert r.status_code == 202 and r.json()["cancel_requested"]
    done = wait_for(client, run["id"], timeout=20)
    assert done["status"] == "cancelled" and done["error"]["type"] == "Cancelled"
    assert client.get(f"/api/runs/{run['id']}/curves").status_code == 409


def test_failed_simulation_is_data(client):
    # every preparation exceeds a tiny overlap threshold: all realizations fail
    bad = tiny(numerics={"max_overlap": 1e-9})
    run = client.post("/api/runs", json={"config": bad}).json()
    done = wait_for(client, run["id"])
    assert done["status"] == "failed"
    assert done["error"]["type"] == "SimulationError" and "realizations failed" in done["error"]["message"]
    assert client.get(f"/api/runs/{run['id']}/curves").status_code == 409


def test_crashed_worker_fails_only_its_run(client):
    long = tiny(kind="pure_shear", pure_shear={"test": "pure_shear", "strain": 0.1, "duration": 60.0,
                                               "n_records": 20})
    run = client.post("/api/runs", json={"config": long}).json()
    after = client.post("/api/runs", json={"config": tiny(kind="isotropic")}).json()
    wait_for(client, run["id"], ("running",), predicate=lambda r: r["progress"] > 0)
    child = client.app.state.dispatcher._active[run["id"]].process
    os.kill(child.pid, signal.SIGKILL)
    done = wait_for(client, run["id"], timeout=20)
    assert done["status"] == "failed" and done["error"]["type"] == "WorkerCrashed"
    assert "SIGKILL" in done["error"]["message"]
    assert wait_for(client, after["id"])["status"] == "succeeded"
    assert client.get("/readyz").json()["status"] == "ready"


def test_pagination(make_client):
    client = make_client(dispatch=False)
    ids = [client.post("/api/runs", json={"name": f"r{k}", "config": tiny()}).json()["id"] for k in range(3)]
    first = client.get("/api/runs", params={"limit": 2}).json()
    assert first["total"] == 3 and [r["id"] for r in first["items"]] == ids[::-1][:2]
    second = client.get(first["next"]).json()
    assert [r["id"] for r in second["items"]] == ids[:1] and second["next"] is None
    queued = client.get("/api/runs", params={"status": "queued"}).json()
    assert queued["total"] == 3
    assert client.get("/api/runs", params={"status": "succeeded"}).json()["total"] == 0
    assert client.get("/api/runs", params={"limit": 0}).status_code == 422
    assert client.get("/api/runs", params={"status": "bogus"}).status_code == 422


def test_defaults_come_from_the_solver_model(client):
    assert client.get("/api/defaults").json() == ExperimentConfig().model_dump(mode="json")


def test_health(make_client):
    assert make_client().get("/livez").json() == {"status": "ok"}
    ready = make_client(dispatch=False).get("/readyz")
    assert ready.status_code == 200
    body = ready.json()
    assert body["dispatcher"] == "disabled" and set(body["runs"]) == set(STATUSES)


def test_page_and_assets_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert 'src="/static/plotly.min.js"' in page.text and 'src="/static/app.js"' in page.text
    assert "cdn" not in page.text.lower()
    plotly = client.get("/static/plotly.min.js")
    assert plotly.status_code == 200 and "javascript" in plotly.headers["content-type"]
    assert len(plotly.content) > 1_000_000
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/style.css").headers["content-type"].startswith("text/css")
    assert client.get("/static/secret.txt").status_code == 404
    assert client.get("/docs").status_code == 200
    assert client.get("/openapi.json").json()["info"]["title"] == "biaxdem"


def test_frictional_run_through_the_service(client):
    """Material.mu flows from the solver model to the REST schema: a run with
    friction, prepared frictionless (prepare_mu = 0), whose curves and
    snapshots carry the frictional measures."""
    defaults = client.get("/api/defaults").json()
    assert defaults["material"]["mu"] == 0.0 and "k_t" in defaults["material"] and defaults["prepare_mu"] is None
    config = tiny(kind="pure_shear", material={**defaults["material"], "mu": 0.5}, prepare_mu=0.0,
                  pure_shear={"test": "pure_shear", "strain": 0.03, "duration": 0.1, "n_records": 10,
                              "snapshots": 2})
    run = client.post("/api/runs", json={"config": config})
    assert run.status_code == 202, run.text
    done = wait_for(client, run.json()["id"])
    assert done["status"] == "succeeded", done["error"]
    assert done["config"]["material"]["mu"] == 0.5
    shear = client.get(f"/api/runs/{done['id']}/curves").json()["curves"]["pure_shear"]
    assert max(shear["mean"]["sliding_fraction"]) > 0 and max(shear["mean"]["mobilized_friction"]) > 0
    snap = client.get(f"/api/runs/{done['id']}/snapshots/1").json()
    assert len(snap["force_t"]) == len(snap["force"]) == len(snap["sliding"]) and any(snap["force_t"])
    assert all(abs(ft) <= 0.5 * max(fn, 0.0) * (1 + 1e-12) for fn, ft in zip(snap["force"], snap["force_t"]))
    assert len(snap["omega"]) == len(snap["radius"])
    bad = client.post("/api/runs", json={"config": tiny(material={**defaults["material"], "mu": -1.0})})
    assert bad.status_code == 422
