"""Security: per-request write protection, trusted hosts, cross-site
writes, token strength and throttling, invalid text, security headers and
tokens for reads."""
from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from service.__main__ import main as serve_main
from service.app import create_app
from service.settings import Settings
from svc_helpers import local_client, service_settings, tiny

TOKEN = "a-token-of-24-characters"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def app_factory(tmp_path):
    def make(**changes):
        return create_app(service_settings(tmp_path / "data", dispatch=False, **changes))
    return make


# -- 1. write protection decided per request ------------------------------------------
def test_tokenless_app_refuses_writes_from_other_machines(app_factory):
    # as if uvicorn served create_app() on 0.0.0.0 directly: settings say loopback, no token
    app = app_factory(trusted_hosts=["*"])
    remote = TestClient(app, base_url="http://192.168.1.20:8000", client=("192.168.1.99", 40000))
    r = remote.post("/api/runs", json={"config": tiny()})
    assert r.status_code == 403 and "BIAXDEM_TOKEN" in r.json()["detail"]
    assert remote.get("/api/runs").status_code == 200  # reads stay open
    local = local_client(app)
    assert local.post("/api/runs", json={"config": tiny()}).status_code == 202
    run_id = local.get("/api/runs").json()["items"][0]["id"]
    assert remote.post(f"/api/runs/{run_id}/cancel").status_code == 403
    assert remote.delete(f"/api/runs/{run_id}").status_code == 403


def test_remote_writes_with_the_token_are_accepted(app_factory):
    app = app_factory(host="0.0.0.0", token=TOKEN)
    remote = TestClient(app, base_url="http://192.168.1.20:8000", client=("192.168.1.99", 40000))
    assert remote.post("/api/runs", json={"config": tiny()}).status_code == 401
    assert remote.post("/api/runs", json={"config": tiny()}, headers=AUTH).status_code == 202


# -- 2. DNS rebinding --------------------------------------------------------------------
@pytest.mark.parametrize("host, ok", [("127.0.0.1:8000", True), ("localhost:8000", True), ("[::1]:8000", True),
                                      ("localhost", True), ("attacker.example:8000", False),
                                      ("192.168.1.20:8000", False), ("", False)])
def test_loopback_bind_answers_loopback_hosts_only(app_factory, host, ok):
    client = local_client(app_factory())
    r = client.get("/api/limits", headers={"Host": host})
    assert r.status_code == (200 if ok else 400), r.text
    if not ok:
        assert "BIAXDEM_TRUSTED_HOSTS" in r.json()["detail"]


def test_trusted_hosts_are_configurable(app_factory, monkeypatch, tmp_path):
    client = local_client(app_factory(trusted_hosts=["biaxdem.lan", "*.lab.example"]))
    assert client.get("/api/limits", headers={"Host": "biaxdem.lan:8000"}).status_code == 200
    assert client.get("/api/limits", headers={"Host": "a.lab.example"}).status_code == 200
    assert client.get("/api/limits", headers={"Host": "127.0.0.1:8000"}).status_code == 400
    env = {"BIAXDEM_TRUSTED_HOSTS": "a.example, b.example", "BIAXDEM_DATA_DIR": str(tmp_path / "data")}
    assert Settings.from_env(env).trusted_hosts == ["a.example", "b.example"]


# -- 3. cross-site writes (CSRF) ---------------------------------------------------------
@pytest.mark.parametrize("headers", [
    {"Origin": "http://attacker.example"},
    {"Origin": "null"},
    {"Origin": "http://127.0.0.1:9999"},
    {"Sec-Fetch-Site": "cross-site"},
    {"Sec-Fetch-Site": "same-site"},
])
def test_cross_site_writes_are_refused(app_factory, headers):
    client = local_client(app_factory())
    run_id = client.post("/api/runs", json={"config": tiny()}).json()["id"]
    # a plain form post: no body, no token, from another site's page
    r = client.post(f"/api/runs/{run_id}/cancel", headers=headers)
    assert r.status_code == 403 and "cross-site" in r.json()["detail"]
    assert client.get(f"/api/runs/{run_id}").json()["status"] == "queued"
    assert client.post("/api/runs", json={"config": tiny()}, headers=headers).status_code == 403
    assert client.delete(f"/api/runs/{run_id}", headers=headers).status_code == 403


def test_same_origin_writes_pass(app_factory):
    client = local_client(app_factory())
    same = {"Origin": "http://127.0.0.1:8000", "Sec-Fetch-Site": "same-origin"}
    run_id = client.post("/api/runs", json={"config": tiny()}, headers=same).json()["id"]
    assert client.post(f"/api/runs/{run_id}/cancel", headers=same).status_code == 200
    # a cross-site page may read nothing new either: reads are not state-changing
    assert client.get("/api/runs", headers={"Origin": "http://attacker.example"}).status_code == 200


# -- 4. token strength and throttling ----------------------------------------------------
@pytest.mark.parametrize("token", ["short", "fifteen-chars-x", " " * 20, "\t\n" * 10])
def test_weak_tokens_are_refused_at_start_up(tmp_path, monkeypatch, capsys, token):
    with pytest.raises(ValidationError, match="at least 16 characters"):
        Settings(data_dir=tmp_path, token=token)
    monkeypatch.setenv("BIAXDEM_TOKEN", token)
    assert serve_main(["--data-dir", str(tmp_path)]) == 2
    assert "at least 16 characters" in capsys.readouterr().err
    assert Settings(data_dir=tmp_path, token="x" * 16).token_value == "x" * 16


def test_failed_authentications_are_throttled(app_factory):
    app = app_factory(token=TOKEN, auth_max_failures=3, auth_window_seconds=60)
    client = local_client(app)
    bad = {"Authorization": "Bearer not-the-token-at-all"}
    for _ in range(3):
        assert client.post("/api/runs", json={"config": tiny()}, headers=bad).status_code == 401
    r = client.post("/api/runs", json={"config": tiny()}, headers=AUTH)
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    # another address is not throttled
    other = TestClient(app, base_url="http://127.0.0.1:8000", client=("127.0.0.2", 40000))
    assert other.post("/api/runs", json={"config": tiny()}, headers=AUTH).status_code == 202


# -- 5. invalid text ---------------------------------------------------------------------
@pytest.mark.parametrize("body", [
    '{"name": "\\ud800", "config": {}}',
    '{"name": "ok", "config": {"kind": "\\udfff"}}',
    '{"name": "ok", "config": {"\\ud83d": 1}}',
    '{"\\udc00": "x"}',
    '{"name": "ok", "config": {"material": {"k": "\\ud800"}}}',
])
def test_lone_surrogates_are_422(app_factory, body):
    client = local_client(app_factory())
    r = client.post("/api/runs", content=body.encode(), headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    json.loads(r.content)  # an answer that is itself valid JSON text
    assert client.get("/api/runs").json()["total"] == 0


def test_invalid_utf8_body_is_422(app_factory):
    client = local_client(app_factory())
    r = client.post("/api/runs", content=b'{"name": "\xff\xfe", "config": {}}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text


# -- 6. security headers and tokens for reads --------------------------------------------
@pytest.mark.parametrize("method, path", [("GET", "/"), ("GET", "/api/runs"), ("GET", "/api/runs/x" * 2),
                                          ("GET", "/livez"), ("POST", "/api/runs"), ("GET", "/static/app.js")])
def test_security_headers_on_every_answer(app_factory, method, path):
    client = local_client(app_factory())
    r = client.request(method, path, content=b"{}", headers={"content-type": "application/json"})
    assert r.headers["x-content-type-options"] == "nosniff"
    assert "frame-ancestors 'none'" in r.headers["content-security-policy"]
    assert r.headers["x-frame-options"] == "DENY"
    bad_host = client.get("/api/runs", headers={"Host": "attacker.example"})
    assert bad_host.status_code == 400 and bad_host.headers["x-content-type-options"] == "nosniff"


def test_token_for_reads(app_factory, tmp_path):
    with pytest.raises(ValidationError, match="TOKEN_FOR_READS"):
        Settings(data_dir=tmp_path, token_for_reads=True)
    client = local_client(app_factory(token=TOKEN, token_for_reads=True))
    assert client.get("/api/runs").status_code == 401
    assert client.get("/api/limits").status_code == 401
    assert client.get("/api/runs", headers=AUTH).status_code == 200
    assert client.get("/api/limits", headers=AUTH).json()["reads_need_token"] is True
    for path in ("/livez", "/readyz", "/"):
        assert client.get(path).status_code == 200
    # default: reads stay open with a token
    open_reads = local_client(app_factory(token=TOKEN))
    assert open_reads.get("/api/runs").status_code == 200
