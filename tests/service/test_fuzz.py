"""Property-based fuzz of the OpenAPI schema, in process (schemathesis): no
request, valid or not, gets a 5xx, and answers match the documented schema.

The app runs with its dispatcher off and small caps, so whatever the fuzzer
manages to queue is never executed (and a full queue answers 429).  Its data
directory holds one run that succeeded (a tiny identification with snapshots,
run by a session fixture, not at import), and a second fuzz sends every read
of a run to it, so that success answers are checked against their schemas
too.  A third property puts lone surrogates in every kind of
place of a run request.
"""
from __future__ import annotations

import json
import tempfile

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error
from schemathesis.generation import GenerationMode
from schemathesis.specs.openapi.checks import (content_type_conformance, response_schema_conformance,
                                               status_code_conformance)

from service.app import create_app
from svc_helpers import local_client, service_settings, tiny, wait_for

_DATA = tempfile.TemporaryDirectory(prefix="biaxdem-fuzz-")
# schemathesis calls from client "testclient" to Host "testserver": trusted here,
# and with a token, so that its writes reach validation
TOKEN = "fuzz-token-0123456789"
# cheap at import (a store, no dispatcher, no run): the schema needs only the app's spec
app = create_app(service_settings(_DATA.name, dispatch=False, max_queued_runs=20, trusted_hosts=["testserver"],
                                  token=TOKEN, auth_max_failures=10**6))
AUTH = {"Authorization": f"Bearer {TOKEN}"}
schema = schemathesis.openapi.from_asgi("/openapi.json", app)

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="session")
def finished() -> tuple[str, int]:
    """A tiny identification run to the end in the fuzzed app's data
    directory, by an app with a dispatcher of its own, once per session and
    before any fuzz test (each takes this fixture, so nothing the fuzzer
    queues is there to be dispatched); its id and snapshot count."""
    config = tiny(isotropic={"test": "isotropic", "strain": 0.005, "duration": 0.1, "n_records": 20,
                             "snapshots": 2})
    with local_client(create_app(service_settings(_DATA.name))) as client:
        run_id = client.post("/api/runs", json={"name": "finished", "config": config}).json()["id"]
        done = wait_for(client, run_id, timeout=120)
        assert done["status"] == "succeeded", done["error"]
        return run_id, len(client.get(f"/api/runs/{run_id}/snapshots").json()["snapshots"])


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
def test_api_never_answers_5xx(case, finished):
    case.call_and_validate(checks=CHECKS, headers=AUTH)


# valid requests only: every one of them must find the run and succeed
finished_schema = schemathesis.openapi.from_asgi("/openapi.json", app)
finished_schema.config.generation.update(modes=[GenerationMode.POSITIVE])


@finished_schema.include(method="GET", path_regex=r"\{run_id\}").parametrize()
@settings(max_examples=5, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
def test_finished_run_answers_match_their_schemas(case, finished):
    """Every read of a run, sent to the run that succeeded: 200, and the
    answer (curves, fit, model, snapshots, ...) conforms to its schema."""
    run_id, n_snapshots = finished
    case.path_parameters = {**case.path_parameters, "run_id": run_id}
    if "k" in case.path_parameters:
        case.path_parameters["k"] = int(case.path_parameters["k"]) % n_snapshots
    response = case.call_and_validate(checks=CHECKS, headers=AUTH)
    assert response.status_code == 200, (case.path, response.text[:500])


def test_finished_run_is_fuzzed_on_every_read(finished):
    reads = {op.path for op in (result.ok() for result in finished_schema.include(method="GET", path_regex=r"\{run_id\}")
                                .get_all_operations())}
    assert {"/api/runs/{run_id}", "/api/runs/{run_id}/curves", "/api/runs/{run_id}/fit",
            "/api/runs/{run_id}/model", "/api/runs/{run_id}/snapshots", "/api/runs/{run_id}/snapshots/{k}"} <= reads
    assert finished[1] == 2


_SURROGATES = st.text(st.characters(min_codepoint=0xD800, max_codepoint=0xDFFF), min_size=1, max_size=3)
_PLACES = [("name",), ("config", "kind"), ("config", "material", "k"), ("config", "pure_shear", "test"),
           ("config", "fit", "shear_method"), ("config",), ("config", "numerics")]


@given(bad=_SURROGATES, place=st.sampled_from(_PLACES), as_key=st.booleans(), text=st.text(max_size=5))
@settings(max_examples=60, deadline=None, derandomize=True)
def test_invalid_text_anywhere_is_422(finished, bad, place, as_key, text):
    """A lone surrogate in any value or key of a request is a 422."""
    body = {"name": "fuzz", "config": {"kind": "identification", "material": {}, "pure_shear": {}, "fit": {},
                                       "numerics": {}}}
    parent = body
    for part in place[:-1]:
        parent = parent[part]
    if as_key or not isinstance(parent.get(place[-1], ""), str):
        target = parent[place[-1]] if isinstance(parent.get(place[-1]), dict) else parent
        target[text + bad] = 1
    else:
        parent[place[-1]] = text + bad
    with TestClient(app) as client:
        r = client.post("/api/runs", content=json.dumps(body).encode(), headers={**AUTH,
                                                                                "content-type": "application/json"})
    assert r.status_code == 422, r.text
    json.loads(r.content)
