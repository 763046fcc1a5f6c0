"""Slow and idle clients against a real server (``python -m service`` in a
subprocess, raw sockets on loopback): half-sent request heads are cut off,
trickled bodies answered 408, connections beyond the cap answered 503 at
once, and the service keeps answering /livez throughout and after."""
from __future__ import annotations

import socket
import time

import httpx
import pytest

HEAD = b"GET /livez HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "


def _connect(server) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=30)
    sock.settimeout(30)
    return sock


def _read_until_closed(sock) -> bytes:
    """Everything the server sends until it closes (socket timeout: 30 s)."""
    data = b""
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return data
        data += chunk


@pytest.fixture
def slow_server(server_factory):
    return server_factory(request_timeout_seconds=1, max_connections=20, keep_alive_seconds=1).start()


def test_half_sent_heads_are_cut_off_and_the_service_keeps_answering(slow_server):
    slow = []
    for _ in range(15):
        sock = _connect(slow_server)
        sock.sendall(HEAD)  # never finished
        slow.append(sock)
    # while they hang, a real request is answered
    assert httpx.get(slow_server.url + "/livez", timeout=10).status_code == 200
    # each one is closed by the server without an answer (its head never completed)
    for sock in slow:
        assert _read_until_closed(sock) == b""
        sock.close()
    # a client trickling its head a byte at a time is cut off as well
    sock = _connect(slow_server)
    closed = False
    for byte in HEAD:
        try:
            sock.sendall(bytes([byte]))
        except OSError:
            closed = True
            break
        time.sleep(0.1)
    if not closed:
        assert _read_until_closed(sock) == b""
    sock.close()
    assert httpx.get(slow_server.url + "/livez", timeout=10).status_code == 200


def test_connections_beyond_the_cap_are_answered_503(slow_server):
    held = [_connect(slow_server) for _ in range(20)]
    for sock in held:
        sock.sendall(HEAD)
    extra = _connect(slow_server)
    answer = _read_until_closed(extra)
    assert answer.startswith(b"HTTP/1.1 503"), answer
    for sock in held:
        _read_until_closed(sock)
        sock.close()
    assert httpx.get(slow_server.url + "/livez", timeout=10).status_code == 200


def test_a_trickled_body_is_answered_408(slow_server):
    sock = _connect(slow_server)
    sock.sendall(b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 b"Content-Length: 100\r\n\r\n{\"config\":")
    answer = _read_until_closed(sock)
    sock.close()
    assert answer.startswith(b"HTTP/1.1 408"), answer
    assert b"did not arrive within 1 s" in answer


def test_an_idle_keep_alive_connection_is_closed(slow_server):
    sock = _connect(slow_server)
    sock.sendall(b"GET /livez HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    answer = _read_until_closed(sock)  # answered, then closed once idle
    sock.close()
    assert answer.startswith(b"HTTP/1.1 200")
