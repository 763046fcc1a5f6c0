"""Outcomes that say what happened, through the REST API: a run whose
identification fails is never shown as a plain success and keeps every
simulated curve set; provenance is served; a partial nested body means the
defaults with those fields changed."""
from __future__ import annotations

import logging

from solver.config import DEFAULT_SNAPSHOTS

from svc_helpers import TINY, tiny, wait_for

#: a tiny identification whose eq. 21 fit cannot pass its saturation check
UNIDENTIFIABLE = tiny(fit={**TINY["fit"], "anisotropy_min_saturation": 1e6},
                      validation=[{"name": "shear_reversal", "n_records": 20}], validation_realizations=1,
                      validation_time_scale=0.1)


def test_failed_identification_is_not_shown_as_success_and_keeps_its_validation_paths(client, caplog):
    caplog.set_level(logging.INFO, logger="biaxdem.service")
    run = client.post("/api/runs", json={"name": "unidentifiable", "config": UNIDENTIFIABLE}).json()
    done = wait_for(client, run["id"])
    # the job finished (results served), but its outcome is not a success
    assert done["status"] == "succeeded" and done["outcome"] == "identification_failed"
    assert done["error"] is None
    why = done["identification_error"]
    assert why["type"] == "FitError" and "anisotropy has not saturated" in why["message"]
    listed = client.get("/api/runs").json()["items"][0]
    assert listed["id"] == run["id"] and listed["outcome"] == "identification_failed"
    assert listed["identification_error"] == why

    fit = client.get(done["links"]["fit"]).json()
    assert fit["fit"] is None and fit["fit_error"]["advice"].startswith("raise the shear strain")
    shown = fit["presentation"]["identification"]
    assert shown["headline"].startswith("Identification failed") and "shear_reversal" in shown["headline"]
    assert shown["advice"] == f"What to change: {fit['fit_error']['advice']}."

    # every simulated curve set is kept and served: the path's ensemble without model curves
    path = client.get(done["links"]["validation"]).json()["validation"]["shear_reversal"]
    assert path["curves"]["n_ok"] == 1 and len(path["curves"]["mean"]["sigma_dev"]) == 21
    assert path["model"] is None and path["model_error"]["error_type"] == "NoModel"
    assert "FitError" in path["model_error"]["message"]
    curves = client.get(done["links"]["curves"]).json()["curves"]
    assert curves["isotropic"]["n_ok"] == 1 and curves["pure_shear"]["n_ok"] == 2

    # the server log says it too, as a warning, not "succeeded"
    lines = [r for r in caplog.records if run["id"] in r.getMessage()]
    finished = [r for r in lines if "identification failed" in r.getMessage()]
    assert finished and finished[-1].levelno == logging.WARNING
    assert not any(r.getMessage().endswith(": succeeded") for r in lines)


def test_complete_success_has_outcome_succeeded_and_serves_its_provenance(client):
    run = client.post("/api/runs", json={"config": tiny()}).json()
    done = wait_for(client, run["id"])
    assert done["status"] == done["outcome"] == "succeeded" and done["identification_error"] is None
    answer = client.get(done["links"]["provenance"])
    assert answer.status_code == 200
    prov = answer.json()["provenance"]
    from solver import __version__
    assert prov["biaxdem_version"] == __version__
    assert prov["resumed_realizations"] == 0 and prov["executor"]["kind"]
    assert prov["seeds"]["root"] == TINY["seed"]
    per = prov["realizations"]
    assert [r["index"] for r in per] == [0, 1] and len(prov["seeds"]["realizations"]) == 2
    assert all(r["seed"] == s for r, s in zip(per, prov["seeds"]["realizations"]))
    assert all(r["wall_seconds"] > 0 and r["resumed"] is False for r in per)


def test_provenance_of_an_unknown_or_unfinished_run(client):
    assert client.get("/api/runs/" + "0" * 32 + "/provenance").status_code == 404
    run = client.post("/api/runs", json={"config": tiny()}).json()
    early = client.get(f"/api/runs/{run['id']}/provenance")
    if early.status_code != 200:  # it may be done already on a fast machine
        assert early.status_code == 409
    wait_for(client, run["id"])


def test_partial_nested_body_means_the_defaults_with_those_fields_changed(client):
    """{"isotropic": {"duration": 0.5}} was a 422 naming pure_shear (the
    nested model's own default test), and adding "test" set snapshots to 0."""
    only_duration = {"kind": "isotropic", "n_particles": 60, "iso_realizations": 1,
                     "isotropic": {"duration": 0.5}, "material": {"mu": 0.3}}
    r = client.post("/api/runs", json={"config": only_duration})
    assert r.status_code == 202, r.text
    config = r.json()["config"]
    assert config["isotropic"]["test"] == "isotropic" and config["isotropic"]["duration"] == 0.5
    assert config["isotropic"]["snapshots"] == DEFAULT_SNAPSHOTS["isotropic"]
    defaults = client.get("/api/defaults").json()
    assert config["material"] == {**defaults["material"], "mu": 0.3}
    assert config["pure_shear"] == defaults["pure_shear"]
    with_test = client.post("/api/runs", json={"config": {**only_duration,
                                                          "isotropic": {"test": "isotropic", "duration": 0.5}}})
    assert with_test.status_code == 202 and with_test.json()["config"]["isotropic"]["snapshots"] == 5
    # a nested field that does not exist is still refused, naming it
    bad = client.post("/api/runs", json={"config": {"isotropic": {"durration": 0.5}}})
    assert bad.status_code == 422 and "durration" in bad.text
    for run in (r.json(), with_test.json()):
        client.post(f"/api/runs/{run['id']}/cancel")


def test_partial_nested_study_body(client):
    body = {"config": {"base": {"n_particles": 60, "iso_realizations": 1, "shear_realizations": 1,
                                "pure_shear": {"duration": 0.2}},
                       "vary": [{"field": "p0", "values": [50, 100]}]}}
    r = client.post("/api/studies", json=body)
    assert r.status_code == 202, r.text
    base = r.json()["config"]["base"]
    assert base["pure_shear"]["test"] == "pure_shear" and base["pure_shear"]["snapshots"] == 11
    client.post(f"/api/studies/{r.json()['id']}/cancel")


def test_documented_example_bodies_are_valid_requests():
    """The complete run and study bodies of the docs (examples/rest/) are
    accepted as written, each nested object the defaults with its fields changed."""
    import json
    from pathlib import Path

    from service.schemas import RunRequest, StudyRequest
    from solver.config import StudyConfig

    root = Path(__file__).resolve().parents[2] / "examples" / "rest"
    run = RunRequest.model_validate(json.loads((root / "run.json").read_text()))
    assert run.config.material.mu == 0.5 and run.config.isotropic.test == "isotropic"
    assert run.config.pure_shear.snapshots == 11 and [p.name for p in run.config.validation] == [
        "shear_reversal", "biaxial"]
    body = json.loads((root / "study.json").read_text())
    StudyRequest.model_validate(body)  # accepted as written
    points = StudyConfig.model_validate(body["config"]).points()
    assert [values["p0"] for values, _ in points] == [10, 30, 100, 300, 1000]
    # a pressure study: the isotropic strain follows p0/k (eps_v = p0/k by default)
    assert [p.isotropic.strain for _, p in points] == [p.p0 / p.material.k for _, p in points]
