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
@pytest.mark.parametrize("token", ["short", "fifteen-chars-x"])
def test_weak_tokens_are_refused_at_start_up(tmp_path, monkeypatch, capsys, token):
    with pytest.raises(ValidationError, match="at least 16 characters"):
        Settings(data_dir=tmp_path, token=token)
    monkeypatch.setenv("BIAXDEM_TOKEN", token)
    assert serve_main(["--data-dir", str(tmp_path)]) == 2
    assert "at least 16 characters" in capsys.readouterr().err
    assert Settings(data_dir=tmp_path, token="0123456789abcdef").token_value == "0123456789abcdef"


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


# -- forwarded addresses, the socket peer, tokens that cannot work, Host off loopback ---
def test_tokenless_writes_ignore_forwarded_addresses(app_factory):
    # a client relayed by a proxy (or claiming so) is not this machine, whatever it says
    app = app_factory(trusted_hosts=["*"])
    client = local_client(app)
    for header in ({"X-Forwarded-For": "127.0.0.1"}, {"Forwarded": "for=127.0.0.1"}, {"X-Real-IP": "127.0.0.1"}):
        r = client.post("/api/runs", json={"config": tiny()}, headers=header)
        assert r.status_code == 403 and "proxy" in r.json()["detail"], header
    # a loopback client that reached a non-loopback address of the server (a 0.0.0.0 bind)
    lan = TestClient(app, base_url="http://192.168.1.20:8000", client=("127.0.0.1", 40000))
    assert lan.post("/api/runs", json={"config": tiny()}).status_code == 403
    assert client.post("/api/runs", json={"config": tiny()}).status_code == 202


def test_app_from_an_asgi_servers_factory_needs_a_token(tmp_path, monkeypatch):
    monkeypatch.setenv("BIAXDEM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("BIAXDEM_DISPATCH", "false")
    monkeypatch.delenv("BIAXDEM_TOKEN", raising=False)
    with pytest.raises(RuntimeError, match="BIAXDEM_TOKEN"):
        create_app()
    monkeypatch.setenv("BIAXDEM_TOKEN", TOKEN)
    assert create_app().state.settings.token_value == TOKEN


def _uvicorn(tmp_path, *args, env=(), app="service.app:create_app", factory=True):
    """uvicorn serving ``app`` with ``args`` in a subprocess, on a port it picks (``--port 0``)."""
    import os
    import subprocess
    import sys

    from svc_helpers import _import_path

    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), _import_path()]),
               "BIAXDEM_DATA_DIR": str(tmp_path / "data"), "BIAXDEM_DISPATCH": "false"}
    environ.pop("BIAXDEM_TOKEN", None)
    environ.update(dict(env))
    log = open(tmp_path / "uvicorn.log", "ab")
    process = subprocess.Popen([sys.executable, "-m", "uvicorn", app, *(["--factory"] if factory else []),
                                "--port", "0", *args], env=environ, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return process, tmp_path / "uvicorn.log"


def _wait_listening(process, log, timeout=30.0):
    """The port the server listens on, from its start line; None if it exited first."""
    import re
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        bound = re.search(r"Uvicorn running on http://[\d.]+:(\d+)", log.read_text(errors="replace"))
        if bound:
            return int(bound.group(1))
        if process.poll() is not None:
            return None
        time.sleep(0.1)
    raise AssertionError(f"uvicorn not listening after {timeout} s:\n{log.read_text()}")


def test_proxy_headers_server_without_token_does_not_start(tmp_path):
    # the reviewer's command: a public bind that trusts every forwarded address, no token
    process, log = _uvicorn(tmp_path, "--host", "0.0.0.0", "--proxy-headers", "--forwarded-allow-ips", "*")
    try:
        assert _wait_listening(process, log) is None
        assert process.wait(20) != 0
        assert "BIAXDEM_TOKEN" in (tmp_path / "uvicorn.log").read_text()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)


def test_throttle_counts_the_socket_peer_behind_proxy_headers(tmp_path):
    # uvicorn rewrites the client address from X-Forwarded-For (it trusts 127.0.0.1 by
    # default): varying it must not reset the failed-authentication count
    import httpx

    process, log = _uvicorn(tmp_path, "--host", "127.0.0.1", "--proxy-headers",
                            env={"BIAXDEM_TOKEN": TOKEN, "BIAXDEM_AUTH_MAX_FAILURES": "3"})
    try:
        port = _wait_listening(process, log)
        url = f"http://127.0.0.1:{port}/api/runs"
        codes = []
        for k in range(6):
            r = httpx.post(url, json={"config": tiny()}, timeout=10,
                           headers={"Authorization": "Bearer wrong-token-wrong-token", "X-Forwarded-For": f"10.9.8.{k}"})
            codes.append(r.status_code)
        assert codes == [401, 401, 401, 429, 429, 429], codes
        # a forwarded loopback address does not make a tokenless-looking write local either
        r = httpx.post(url, json={"config": tiny()}, timeout=10,
                       headers={"Authorization": f"Bearer {TOKEN}", "X-Forwarded-For": "127.0.0.1"})
        assert r.status_code == 429
    finally:
        process.terminate()
        process.wait(20)


@pytest.mark.parametrize("token, why", [
    (f" {TOKEN} ", "printable ASCII"), (f"{TOKEN}\n", "printable ASCII"), ("tökén-with-ümläuts-xyz", "printable ASCII"),
    ("x" * 16, "trivially guessable"), ("abababababababababab", "trivially guessable"), ("change-me", "at least 16"),
])
def test_tokens_that_cannot_work_are_refused_at_start_up(tmp_path, monkeypatch, capsys, token, why):
    with pytest.raises(ValidationError, match=why):
        Settings(data_dir=tmp_path, token=token)
    monkeypatch.setenv("BIAXDEM_TOKEN", token)
    assert serve_main(["--data-dir", str(tmp_path)]) == 2
    assert "secrets.token_urlsafe(32)" in capsys.readouterr().err


def test_a_generated_token_authenticates(app_factory):
    import secrets

    token = secrets.token_urlsafe(32)
    client = local_client(app_factory(token=token))
    assert client.post("/api/runs", json={"config": tiny()},
                       headers={"Authorization": f"Bearer {token}"}).status_code == 202


@pytest.mark.parametrize("host, ok", [("localhost:8000", True), ("192.168.1.20:8000", True), ("[fe80::1]:8000", True),
                                      ("attacker.example:8000", False), ("biaxdem.lan", False)])
def test_off_loopback_default_answers_addresses_not_names(app_factory, host, ok):
    # with a token and no BIAXDEM_TRUSTED_HOSTS, a rebound name must not read the API
    client = TestClient(app_factory(host="0.0.0.0", token=TOKEN), base_url="http://192.168.1.20:8000",
                        client=("192.168.1.99", 40000))
    r = client.get("/api/runs", headers={"Host": host})
    assert r.status_code == (200 if ok else 400), r.text
    named = TestClient(app_factory(host="0.0.0.0", token=TOKEN, trusted_hosts=["biaxdem.lan"]),
                       base_url="http://biaxdem.lan", client=("192.168.1.99", 40000))
    assert named.get("/api/runs").status_code == 200


# -- non-finite numbers, and the crash handler's answer ---------------------------------
@pytest.mark.parametrize("literal", ["1e999", "Infinity", "-Infinity", "NaN"])
@pytest.mark.parametrize("field", ["n_particles", "seed", "p0"])
def test_non_finite_study_values_are_422_naming_the_field(app_factory, literal, field):
    client = local_client(app_factory())
    body = ('{"config": {"base": %s, "vary": [{"field": "%s", "values": [%s]}]}}'
            % (json.dumps(tiny()), field, literal))
    r = client.post("/api/studies", content=body.encode(), headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "config", "vary", 0, "values", 0]
    assert r.headers["x-content-type-options"] == "nosniff"


def test_non_finite_run_field_is_422_naming_it(app_factory):
    client = local_client(app_factory())
    body = json.dumps({"config": tiny()}).replace('"strain": 0.15', '"strain": 1e999')
    r = client.post("/api/runs", content=body.encode(), headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "config", "pure_shear", "strain"]


def _crashing_app_module(tmp_path):
    (tmp_path / "crashing_app.py").write_text(
        "from service.app import create_app\n"
        "from service.settings import Settings\n"
        "import os\n"
        "app = create_app(Settings(data_dir=os.environ['BIAXDEM_DATA_DIR'], dispatch=False))\n"
        "@app.get('/api/boom')\n"
        "def boom():\n"
        "    raise OverflowError('cannot convert float infinity to integer')\n")


def test_crash_answer_carries_security_headers_and_keeps_the_connection(tmp_path):
    import httpx

    _crashing_app_module(tmp_path)
    process, log = _uvicorn(tmp_path, app="crashing_app:app", factory=False)
    try:
        port = _wait_listening(process, log)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
            r = client.get("/api/boom")
            assert r.status_code == 500 and r.json()["detail"]["type"] == "OverflowError"
            assert r.headers["x-content-type-options"] == "nosniff"
            assert "default-src 'self'" in r.headers["content-security-policy"]
            # the same keep-alive connection answers the next request
            assert client.get("/livez").status_code == 200
            assert client.get("/api/boom").status_code == 500
        assert "OverflowError" in (tmp_path / "uvicorn.log").read_text()
    finally:
        process.terminate()
        process.wait(20)


def test_content_security_policy_allows_this_service_only(app_factory):
    client = local_client(app_factory())
    page = client.get("/").headers["content-security-policy"]
    assert "default-src 'self'" in page and "script-src 'self';" in page and "http" not in page
    # the Swagger UI page alone may run its inline start-up script (it shows no stored data)
    docs = client.get("/docs").headers["content-security-policy"]
    assert "script-src 'self' 'unsafe-inline'" in docs and "http" not in docs
    assert "unsafe-inline" not in page.split("script-src", 1)[1].split(";", 1)[0]
