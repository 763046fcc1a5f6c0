"""The model variants through the REST API: /models (409 until the run has
finished), and /model and /validation keep their shapes for the selected variant."""
from __future__ import annotations

import json

from service.rundir import RunDir
from service.schemas import ModelsOut, ValidationOut
from solver.config import MODEL_VARIANTS

from svc_helpers import tiny, wait_for


def test_models_are_served_and_the_selected_variant_fills_model_and_validation(client):
    paths = [{"name": "biaxial", "n_records": 24}]
    config = tiny(validation=paths, validation_realizations=2, validation_time_scale=0.1)
    config["fit"] = {**config.get("fit", {}), "model": "reversal_memory"}
    run = client.post("/api/runs", json={"config": config}).json()
    assert run["links"]["models"] == f"/api/runs/{run['id']}/models"
    early = client.get(run["links"]["models"])
    if early.status_code != 200:
        assert early.status_code == 409 and early.json()["detail"]["status"] in ("queued", "running")
    done = wait_for(client, run["id"])
    assert done["status"] == "succeeded", done["error"]
    out = client.get(run["links"]["models"]).json()
    ModelsOut.model_validate(out)
    models = out["models"]
    assert models["selected"] == "reversal_memory" and list(models["variants"]) == list(MODEL_VARIANTS)
    assert models["curve_sets"] == ["isotropic", "pure_shear", "biaxial"]
    chosen = models["variants"]["reversal_memory"]
    # /validation and /model carry the selected variant's curves, in their old shapes
    validation = client.get(run["links"]["validation"]).json()
    ValidationOut.model_validate(validation)
    assert validation["validation"]["biaxial"]["model"]["sigma_v"] == chosen["predictions"]["biaxial"]["sigma_v"]
    model = client.get(run["links"]["model"]).json()["model"]
    assert model["pure_shear"]["sigma_v"] == chosen["predictions"]["pure_shear"]["sigma_v"]
    assert "eps_v" in chosen["errors"]["biaxial"] and "sign_agrees" in chosen["errors"]["biaxial"]["eps_v"]

    # a run stored before the models part existed answers null
    run_dir = RunDir(client.app.state.settings.runs_dir, run["id"])
    manifest_path = run_dir.path / RunDir.MANIFEST
    manifest = json.loads(manifest_path.read_bytes())
    del manifest["parts"]["models"]
    manifest_path.write_text(json.dumps(manifest))
    assert client.get(run["links"]["models"]).json() == {"run_id": run["id"], "models": None}
