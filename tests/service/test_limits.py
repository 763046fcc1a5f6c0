"""Limits with clear answers: 422 naming the field, 429, 413, 401, loopback-only writes."""
from __future__ import annotations

import pytest
from pydantic import ValidationError

from solver.config import ExperimentConfig

from service.__main__ import main as serve_main
from service.settings import Settings
from svc_helpers import tiny


@pytest.fixture
def idle(make_client):
    """A client whose dispatcher is off: submitted runs stay queued."""
    return make_client(dispatch=False)


def _locs(response) -> list[list]:
    assert response.status_code == 422, response.text
    return [err["loc"] for err in response.json()["detail"]]


@pytest.mark.parametrize("changes, loc", [
    ({"n_particles": "many"}, ["body", "config", "n_particles"]),
    ({"n_particles": 1}, ["body", "config", "n_particles"]),
    ({"seed": -1}, ["body", "config", "seed"]),
    ({"kind": "triaxial"}, ["body", "config", "kind"]),
    ({"colour": "red"}, ["body", "config", "colour"]),
    ({"material": {"k": -5}}, ["body", "config", "material", "k"]),
    # model validators report at the model; the service points at the field they name
    ({"material": {"r_min": 0.01, "r_max": 0.005}}, ["body", "config", "material", "r_min"]),
    ({"numerics": {"dt": 1.0}}, ["body", "config", "numerics", "dt"]),
    ({"isotropic": {"test": "pure_shear"}}, ["body", "config", "isotropic", "test"]),
])
def test_bad_field_is_422_naming_it(idle, changes, loc):
    assert loc in _locs(idle.post("/api/runs", json={"config": tiny(**changes)}))


def test_unknown_top_level_field_and_bad_json(idle):
    assert ["body", "priority"] in _locs(idle.post("/api/runs", json={"config": tiny(), "priority": 1}))
    r = idle.post("/api/runs", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422


@pytest.mark.parametrize("changes, loc, limit", [
    ({"n_particles": 500}, ["body", "config", "n_particles"], 150),
    ({"shear_realizations": 9}, ["body", "config", "shear_realizations"], 4),
    ({"iso_realizations": 9}, ["body", "config", "iso_realizations"], 4),
    ({"pure_shear": {"test": "pure_shear", "duration": 1000.0}}, ["body", "config", "pure_shear", "duration"],
     5_000_000),
    ({"numerics": {"dt_divisor": 2_000}}, ["body", "config", "numerics", "dt_divisor"], 5_000_000),
])
def test_run_beyond_the_caps_is_422(idle, changes, loc, limit):
    r = idle.post("/api/runs", json={"config": tiny(**changes)})
    assert _locs(r) == [loc]
    err = r.json()["detail"][0]
    assert err["type"] == "cap_exceeded" and err["ctx"]["limit"] == limit and "cap" in err["msg"]
    assert idle.get("/api/runs").json()["total"] == 0


def test_caps_count_only_the_tests_that_run(idle):
    # 9 shear realizations exceed the cap, but an isotropic run does not shear
    r = idle.post("/api/runs", json={"config": tiny(kind="isotropic", shear_realizations=9)})
    assert r.status_code == 202


#: two built-in validation paths at a tenth of their default durations
PATHS = {"validation": [{"name": "shear_reversal"}, {"name": "biaxial"}], "validation_realizations": 2,
         "validation_time_scale": 0.1}


def test_run_with_validation_paths_is_accepted(idle):
    r = idle.post("/api/runs", json={"config": tiny(**PATHS)})
    assert r.status_code == 202, r.text
    assert [p["name"] for p in r.json()["config"]["validation"]] == ["shear_reversal", "biaxial"]
    # validation_realizations above the cap count only when there are paths to run
    assert idle.post("/api/runs", json={"config": tiny(validation_realizations=9)}).status_code == 202


_V = ["body", "config", "validation"]


@pytest.mark.parametrize("changes, locs, limit", [
    ({"validation_realizations": 9}, [["body", "config", "validation_realizations"]], 4),
    ({"validation": [{"name": "shear_reversal"}, {"name": "biaxial", "duration": 1000.0}]},
     [_V + [1, "duration"]], 5_000_000),
    # the time scale lengthens every built-in path: each is named
    ({"validation_time_scale": 100.0}, [_V + [0, "duration"], _V + [1, "duration"]], 5_000_000),
    ({"validation": [{"name": "mine", "legs": [{"d_eps_xx": 0.01, "d_eps_yy": -0.01, "duration": 1000.0}]}]},
     [_V + [0, "legs"]], 5_000_000),
    ({"validation": [{"name": "iso_unloading", "n_records": 20_000}]}, [_V + [0, "n_records"]], 10_000),
])
def test_validation_path_beyond_the_caps_is_422_naming_the_field(idle, changes, locs, limit):
    r = idle.post("/api/runs", json={"config": tiny(**{**PATHS, **changes})})
    assert _locs(r) == locs, r.text
    for err in r.json()["detail"]:
        assert err["type"] == "cap_exceeded" and err["ctx"]["limit"] == limit and "cap" in err["msg"]
    assert idle.get("/api/runs").json()["total"] == 0


def test_validation_work_counts_in_the_particle_step_cap(make_client):
    # the tiny identification alone is about 5e6 particle-steps; two validation
    # paths at their default durations and 4 realizations add about 2e8
    idle = make_client(dispatch=False, max_particle_steps=2e7)
    assert idle.post("/api/runs", json={"config": tiny()}).status_code == 202
    r = idle.post("/api/runs", json={"config": tiny(**{**PATHS, "validation_time_scale": 1.0,
                                                       "validation_realizations": 4})})
    assert _locs(r) == [["body", "config", "n_particles"]]
    err = r.json()["detail"][0]
    assert err["ctx"]["limit"] == 2e7 and "validation paths" in err["msg"] and err["input"] == 60


def test_full_queue_is_429(idle):
    for _ in range(5):
        assert idle.post("/api/runs", json={"config": tiny()}).status_code == 202
    r = idle.post("/api/runs", json={"config": tiny()})
    assert r.status_code == 429 and "queue is full" in r.json()["detail"]
    assert int(r.headers["retry-after"]) > 0
    first = idle.get("/api/runs", params={"limit": 1}).json()["items"][0]["id"]
    idle.post(f"/api/runs/{first}/cancel")  # a cancelled run leaves the queue
    assert idle.post("/api/runs", json={"config": tiny()}).status_code == 202


def test_oversized_body_is_413(idle):
    body = {"name": "x" * 100, "config": tiny(), "padding": "y" * 20_000}
    r = idle.post("/api/runs", json=body)
    assert r.status_code == 413 and "16384" in r.json()["detail"]


def test_oversized_streamed_body_is_413(idle):
    # chunked transfer: no Content-Length to check, the streamed size counts
    def chunks():
        for _ in range(20):
            yield b" " * 1024

    r = idle.post("/api/runs", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert idle.get("/api/runs").json()["total"] == 0


def test_small_streamed_body_is_accepted(idle):
    import json

    data = json.dumps({"config": tiny()}).encode()
    r = idle.post("/api/runs", content=iter([data[:10], data[10:]]), headers={"content-type": "application/json"})
    assert r.status_code == 202, r.text


def test_writes_need_the_token_off_loopback(make_client):
    client = make_client(dispatch=False, host="0.0.0.0", token="s3cret-t0ken-for-writes")
    body = {"config": tiny()}
    assert client.post("/api/runs", json=body).status_code == 401
    r = client.post("/api/runs", json=body, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    ok = client.post("/api/runs", json=body, headers={"Authorization": "Bearer s3cret-t0ken-for-writes"})
    assert ok.status_code == 202
    run_id = ok.json()["id"]
    assert client.get(f"/api/runs/{run_id}").status_code == 200  # reads stay open
    assert client.post(f"/api/runs/{run_id}/cancel").status_code == 401
    assert client.post(f"/api/runs/{run_id}/cancel", headers={"Authorization": "Bearer s3cret-t0ken-for-writes"}).status_code == 200
    assert client.get("/api/limits").json()["writes_need_token"] is True


def test_no_token_off_loopback_refuses_to_start(tmp_path, monkeypatch, capsys):
    with pytest.raises(ValidationError, match="BIAXDEM_TOKEN"):
        Settings(data_dir=tmp_path, host="0.0.0.0")
    monkeypatch.delenv("BIAXDEM_TOKEN", raising=False)
    assert serve_main(["--host", "0.0.0.0", "--data-dir", str(tmp_path)]) == 2
    assert "BIAXDEM_TOKEN" in capsys.readouterr().err
    assert Settings(data_dir=tmp_path).host == "127.0.0.1"


def test_settings_from_environment(tmp_path):
    env = {"BIAXDEM_DATA_DIR": str(tmp_path), "BIAXDEM_MAX_PARTICLES": "77", "BIAXDEM_DISPATCH": "false",
           "BIAXDEM_TOKEN": "tok-9f3-0123456789ab"}
    settings = Settings.from_env(env, max_queued_runs=3)
    assert (settings.max_particles, settings.dispatch, settings.max_queued_runs) == (77, False, 3)
    assert settings.token_value == "tok-9f3-0123456789ab" and "tok-9f3-0123456789ab" not in repr(settings)


def test_zero_division_in_material_check_is_422_not_500(idle):
    # found by the schema fuzz: r_min = 5e-324 made the reduced mass underflow to 0
    # inside Material's overdamping check (a ZeroDivisionError, which pydantic
    # does not turn into a validation error): now a bounded field
    r = idle.post("/api/runs", json={"config": tiny(material={"r_min": 5e-324})})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][:4] == ["body", "config", "material", "r_min"]


# -- the preparation counts in the work, and p0 has a floor relative to k --------------
def test_preparation_counts_in_the_particle_step_cap(make_client):
    from service.limits import particle_steps, preparation_steps

    # the reviewer's run: 200 disks at a tiny pressure and a small time step, whose
    # preparation may run to max_time (about 9e6 steps per realization)
    config = tiny(n_particles=120, p0=0.011, numerics={"dt_divisor": 200})
    point = ExperimentConfig.model_validate(config)
    prep = preparation_steps(point)
    assert prep == point.stage_steps()["prepare"] > 5e6  # the terminal rate p0/gamma_L is too slow: max_time
    tests_only = sum(point.n_particles * point.realizations(t) * point.stage_steps()[t] for t in point.tests)
    assert particle_steps(point) == tests_only + point.n_particles * 2 * prep
    cap = 1e9
    assert tests_only < cap < particle_steps(point)
    client = make_client(dispatch=False, max_particle_steps=cap, max_stage_steps=20_000_000)
    r = client.post("/api/runs", json={"config": config})
    assert r.status_code == 422 and "preparation" in r.json()["detail"][0]["msg"], r.text


def test_preparation_estimate_follows_the_terminal_rate():
    from service.limits import preparation_steps

    fast, slow = (ExperimentConfig.model_validate(tiny(p0=p0)) for p0 in (100.0, 1.0))
    # p0 = 100 N/m: capped by max_strain_rate (5/s); p0 = 1 N/m: by p0/gamma_L = 0.1/s, 50 times slower
    assert preparation_steps(slow) / preparation_steps(fast) == pytest.approx(50.0, rel=1e-3)


@pytest.mark.parametrize("p0", [1e-300, 1e-320, 0.009])
def test_pressure_below_the_floor_is_422_naming_p0(idle, p0):
    r = idle.post("/api/runs", json={"config": tiny(p0=p0)})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "config", "p0"], r.text
    assert "1e-06 k" in r.json()["detail"][0]["msg"]
