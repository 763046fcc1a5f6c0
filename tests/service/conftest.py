"""Fixtures of the service tests: an in-process client, a real server process."""
from __future__ import annotations

import pytest

from service.app import create_app
from svc_helpers import ServerProcess, local_client, service_settings


@pytest.fixture
def make_client(tmp_path):
    """``make_client(**settings)``: a TestClient with the app's lifespan running."""
    clients = []

    def make(**changes):
        settings = service_settings(tmp_path / "data", **changes)
        client = local_client(create_app(settings))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in reversed(clients):
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client):
    return make_client()


@pytest.fixture
def server_factory(tmp_path):
    servers = []

    def make(data_dir=None, **env):
        server = ServerProcess(data_dir or tmp_path / "server-data", tmp_path / "server.log", **env)
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.stop()
