"""Packing snapshots through the REST API: the list, each snapshot, the
status rules of the result parts, and the service's cap on their volume."""
from __future__ import annotations

import numpy as np
import pytest

from service.schemas import SnapshotList, SnapshotOut
from svc_helpers import TINY, tiny, wait_for

UNKNOWN = "0" * 32
N_SNAPSHOTS = {"isotropic": 3, "pure_shear": 4}


def with_snapshots(**changes) -> dict:
    config = tiny(**changes)
    for test, k in N_SNAPSHOTS.items():
        config[test] = {**TINY[test], "snapshots": k}
    return config


def stress_from_contacts(snap: dict) -> np.ndarray:
    """sigma_ab = (1/(Lx Ly)) sum_c f n_a l_b, n = l/|l| (the recorded contact stress)."""
    branch = np.asarray(snap["branch"], dtype=float)
    force = np.asarray(snap["force"], dtype=float)
    normal = branch / np.linalg.norm(branch, axis=1)[:, None]
    return np.einsum("c,ca,cb->ab", force, normal, branch) / (snap["Lx"] * snap["Ly"])


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny identification with 3 + 4 snapshots (one app for the module)."""
    from service.app import create_app
    from svc_helpers import local_client, service_settings

    settings = service_settings(tmp_path_factory.mktemp("snapshots") / "data")
    with local_client(create_app(settings)) as client:
        run = client.post("/api/runs", json={"config": with_snapshots()}).json()
        done = wait_for(client, run["id"])
        assert done["status"] == "succeeded", done["error"]
        yield client, done, settings


def test_snapshot_list_matches_the_single_realization(finished):
    client, run, _ = finished
    assert run["links"]["snapshots"] == f"/api/runs/{run['id']}/snapshots"
    listing = client.get(run["links"]["snapshots"]).json()
    SnapshotList.model_validate(listing)
    curves = client.get(run["links"]["curves"]).json()["curves"]
    assert listing["run_id"] == run["id"]
    items = listing["snapshots"]
    assert [s["index"] for s in items] == list(range(7))
    assert [s["test"] for s in items] == ["isotropic"] * 3 + ["pure_shear"] * 4
    for test, strain_name in (("isotropic", "eps_v"), ("pure_shear", "gamma")):
        mine = [s for s in items if s["test"] == test]
        single = curves[test]["single"]
        assert curves[test]["single_index"] == 0 and {s["realization"] for s in mine} == {0}
        records = [s["record"] for s in mine]
        assert records[0] == 0 and records[-1] == TINY[test]["n_records"] and records == sorted(records)
        for s in mine:
            assert s["strain_name"] == strain_name and s["n_particles"] == TINY["n_particles"]
            assert s["strain"] == single[strain_name][s["record"]]
            assert s["time"] == single["time"][s["record"]]
            assert s["sigma_v"] == pytest.approx(single["sigma_v"][s["record"]], rel=1e-14)
            assert s["sigma_dev"] == pytest.approx(single["sigma_dev"][s["record"]], rel=1e-14, abs=1e-12)
            assert s["n_contacts"] > TINY["n_particles"] // 2


def test_snapshot_contacts_sum_to_the_recorded_stress(finished):
    client, run, _ = finished
    items = client.get(run["links"]["snapshots"]).json()["snapshots"]
    curves = client.get(run["links"]["curves"]).json()["curves"]
    for info in items:
        snap = client.get(f"{run['links']['snapshots']}/{info['index']}").json()
        SnapshotOut.model_validate(snap)  # the documented response schema
        assert snap["run_id"] == run["id"] and snap["index"] == info["index"] and snap["test"] == info["test"]
        n, m = info["n_particles"], info["n_contacts"]
        assert len(snap["pos"]) == len(snap["radius"]) == len(snap["rattler"]) == len(snap["pressure"]) == n
        assert len(snap["contact_i"]) == len(snap["contact_j"]) == len(snap["branch"]) == len(snap["force"]) == m
        pos = np.asarray(snap["pos"])
        assert np.all(pos >= 0) and np.all(pos[:, 0] < snap["Lx"]) and np.all(pos[:, 1] < snap["Ly"])
        assert min(snap["contact_i"] + snap["contact_j"]) >= 0 and max(snap["contact_i"] + snap["contact_j"]) < n
        force, overlap = np.asarray(snap["force"]), np.asarray(snap["overlap"])
        assert np.all(overlap > 0)
        # eq. 5 lets the dashpot pull (Material.clip_attractive is off): a
        # negative force only on a contact that is opening while almost open,
        # its elastic force k delta below 1 % of the mean contact force
        pulling = force <= 0
        k = run["config"]["material"]["k"]
        assert np.all(k * overlap[pulling] < 0.01 * force.mean()), (force[pulling], overlap[pulling])
        # every contact counted at both its particles
        assert sum(snap["contacts_per_particle"]) == 2 * m
        single = curves[info["test"]]["single"]
        sigma = stress_from_contacts(snap)
        recorded = np.array([[single["sigma_xx"][info["record"]], single["sigma_xy"][info["record"]]],
                             [single["sigma_xy"][info["record"]], single["sigma_yy"][info["record"]]]])
        scale = abs(np.trace(recorded))
        np.testing.assert_allclose(sigma, recorded, rtol=0, atol=1e-12 * scale)
        # the branch joins x_i to the periodic image of x_j in contact
        i, j = np.asarray(snap["contact_i"]), np.asarray(snap["contact_j"])
        box = np.array([snap["Lx"], snap["Ly"]])
        gap = pos[i] - np.asarray(snap["branch"]) - pos[j]
        np.testing.assert_allclose(gap / box - np.round(gap / box), 0.0, atol=1e-9)


def test_unknown_snapshot_and_run_without_snapshots_part_are_404(finished):
    client, run, settings = finished
    url = run["links"]["snapshots"]
    r = client.get(f"{url}/7")
    assert r.status_code == 404 and "k = 0..6" in r.json()["detail"]
    assert client.get(f"{url}/-1").status_code == 422
    for path in ("/snapshots", "/snapshots/0"):
        r = client.get(f"/api/runs/{UNKNOWN}{path}")
        assert r.status_code == 404 and UNKNOWN in r.json()["detail"]
    # a run stored before snapshots existed has no snapshots part (nor a manifest entry for
    # one): an empty list.  (A listed part whose file is gone is a missing result instead.)
    import json

    run_dir = settings.runs_dir / run["id"]
    manifest_path = run_dir / "manifest.json"
    original = manifest_path.read_bytes()
    manifest = json.loads(original)
    del manifest["parts"]["snapshots"]
    part = run_dir / "snapshots.ndjson"
    hidden = part.with_name("snapshots.ndjson.hidden")
    part.rename(hidden)
    manifest_path.write_text(json.dumps(manifest))
    try:
        assert client.get(url).json() == {"run_id": run["id"], "snapshots": []}
        r = client.get(f"{url}/0")
        assert r.status_code == 404 and "it has none" in r.json()["detail"]
    finally:
        hidden.rename(part)
        manifest_path.write_bytes(original)


def test_snapshots_are_409_until_the_run_succeeds(make_client):
    client = make_client(dispatch=False)
    run = client.post("/api/runs", json={"config": with_snapshots()}).json()
    for path in ("snapshots", "snapshots/0"):
        r = client.get(f"/api/runs/{run['id']}/{path}")
        assert r.status_code == 409 and r.json()["detail"]["status"] == "queued"


def test_snapshot_volume_is_capped(make_client):
    client = make_client(max_snapshot_particles=60 * 6)
    r = client.post("/api/runs", json={"config": with_snapshots()})
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "config", "pure_shear", "snapshots"] and err["type"] == "cap_exceeded"
    assert "7 snapshots" in err["msg"]
    assert client.post("/api/runs", json={"config": tiny()}).status_code == 202  # TINY records none
    assert client.get("/api/limits").json()["max_snapshot_particles"] == 360
