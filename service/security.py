"""Who may ask what, decided per request: one ASGI middleware in front of the app.

In order, for every HTTP request:

1. **Trusted host** (DNS rebinding): the Host header must be one that
   ``Settings.host_trusted`` accepts (on a loopback bind: loopback names and
   addresses only), else 400.
2. **Cross-site writes** (CSRF): a state-changing request (any method but
   GET, HEAD, OPTIONS) whose ``Sec-Fetch-Site`` is ``cross-site`` or
   ``same-site``, or whose ``Origin`` is not this service's own origin, is
   refused with 403.  Requests without either header (curl, scripts) pass.
3. **Authentication**: with a token configured, writes (and, with
   ``token_for_reads``, reads under ``/api``) need ``Authorization: Bearer
   <token>`` (401).  Without a token, writes are accepted only from a
   loopback **socket peer** that reached a loopback address of this server
   and carries no forwarding header (``X-Forwarded-For``, ``Forwarded``,
   ``X-Real-IP``): a relayed request was made by someone else, and the ASGI
   server's proxy-header support (uvicorn ``--proxy-headers``) rewrites the
   client address from those very headers, so the address in the scope is
   not evidence.  ``auth_max_failures`` failed authentications from one
   socket peer in ``auth_window_seconds`` make its further requests 429
   until the window has passed (forwarding headers cannot spread one
   client over many addresses).
4. **Security headers** on every answer, the crash handler's 500 too (an
   exception of the app is answered here and logged, so the connection
   stays usable): ``X-Content-Type-Options: nosniff``,
   a ``Content-Security-Policy`` (``CONTENT_SECURITY_POLICY``: everything
   from this service only, ``frame-ancestors 'none'``; ``/docs`` alone may
   run Swagger UI's inline start-up script),
   ``X-Frame-Options: DENY``, ``Referrer-Policy: no-referrer``,
   ``Cross-Origin-Opener-Policy`` and ``-Resource-Policy: same-origin``.
"""
from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from collections import defaultdict, deque
from typing import Optional
from urllib.parse import urlsplit

from .settings import Settings, is_loopback

__all__ = ["SecurityGuard", "SECURITY_HEADERS", "CONTENT_SECURITY_POLICY", "FailedAuthThrottle", "socket_peer"]

log = logging.getLogger("biaxdem.service")

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: headers by which a proxy says for whom it relays a request
FORWARDING_HEADERS = (b"x-forwarded-for", b"forwarded", b"x-real-ip")

#: the page's policy: its scripts, styles and data come from this service only; plotly sets inline
#: styles (style-src 'unsafe-inline' is for those, scripts never run inline) and draws images from data: URIs
CONTENT_SECURITY_POLICY = (b"default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                           b"img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
                           b"frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'")
#: the interactive API documentation (/docs) alone: FastAPI's Swagger UI page (its files served by this
#: service) starts Swagger UI with an inline script; it shows no stored data
DOCS_CONTENT_SECURITY_POLICY = (b"default-src 'self'; script-src 'self' 'unsafe-inline'; "
                                b"style-src 'self' 'unsafe-inline'; img-src 'self' data:; connect-src 'self'; "
                                b"frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'")
_DOCS_PATHS = ("/docs", "/docs/oauth2-redirect")
SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"content-security-policy", CONTENT_SECURITY_POLICY),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
)
#: paths that stay open with token_for_reads: health checks and the page's files (they hold no data)
_OPEN_READS = ("/livez", "/readyz")


class FailedAuthThrottle:
    """Failed authentications per client address over a sliding window."""

    def __init__(self, max_failures: int, window_seconds: float):
        self.max_failures = max_failures
        self.window = window_seconds
        self._failures: dict[str, deque] = defaultdict(deque)
        self._lock = threading.Lock()

    def _prune(self, client: str, now: float) -> deque:
        times = self._failures[client]
        while times and now - times[0] > self.window:
            times.popleft()
        return times

    def retry_after(self, client: str) -> Optional[int]:
        """Seconds until ``client`` may try again, or None when it may now."""
        now = time.monotonic()
        with self._lock:
            times = self._prune(client, now)
            if len(times) < self.max_failures:
                if not times:
                    self._failures.pop(client, None)
                return None
            return max(1, int(self.window - (now - times[0])) + 1)

    def failed(self, client: str) -> None:
        with self._lock:
            self._prune(client, time.monotonic()).append(time.monotonic())


def _header(scope, name: bytes) -> Optional[str]:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


def socket_peer(scope, receive) -> Optional[str]:
    """The address of the socket's other end, or None when it cannot be known.

    ``scope["client"]`` is that address unless the ASGI server rewrote it
    from forwarding headers (uvicorn's ``ProxyHeadersMiddleware`` does, in
    place, when the request has ``X-Forwarded-For``).  uvicorn's ``receive``
    is a method of the request cycle that owns the transport, whose
    ``peername`` is the socket's; without that (another server, a test
    client), the scope's client counts only when no forwarding header is
    present.
    """
    transport = getattr(getattr(receive, "__self__", None), "transport", None)
    if transport is not None:
        try:
            peer = transport.get_extra_info("peername")
        except Exception:  # noqa: BLE001 - a transport without the information
            peer = None
        if isinstance(peer, (tuple, list)) and peer:
            return str(peer[0])
        if isinstance(peer, str):  # a Unix socket: this machine
            return "localhost"
    if any(key in FORWARDING_HEADERS for key, _ in scope.get("headers", ())):
        return None
    client = scope.get("client")
    return str(client[0]) if client else None


def _host_name(host_header: str) -> str:
    """The name of a Host header without its port (``[::1]:8000`` -> ``::1``)."""
    host = host_header.strip()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def _not_local(scope, peer: Optional[str]) -> Optional[str]:
    """Why a request is not provably made directly on this machine, or None."""
    if any(key in FORWARDING_HEADERS for key, _ in scope.get("headers", ())):
        return "the request was relayed by a proxy"
    if peer is None or not is_loopback(peer):
        return f"it comes from {peer or 'an unknown address'}"
    server = scope.get("server")
    if server and server[0] and not is_loopback(str(server[0])):
        return f"it reached the non-loopback address {server[0]}"
    return None


class SecurityGuard:
    """The ASGI middleware of this module's docstring."""

    def __init__(self, app, settings: Settings):
        self.app = app
        self.settings = settings
        self.throttle = FailedAuthThrottle(settings.auth_max_failures, settings.auth_window_seconds)

    async def _answer(self, send, status: int, detail, headers=()) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                *headers, *SECURITY_HEADERS]})
        await send({"type": "http.response.body", "body": body})

    def _cross_site(self, scope, host_header: str) -> Optional[str]:
        """Why this write looks cross-site, or None."""
        fetch_site = (_header(scope, b"sec-fetch-site") or "").strip().lower()
        if fetch_site in ("cross-site", "same-site"):
            return f"Sec-Fetch-Site is {fetch_site!r}"
        origin = _header(scope, b"origin")
        if origin is None:
            return None
        parts = urlsplit(origin.strip())
        if origin.strip().lower() == "null" or not parts.netloc:
            return f"Origin is {origin!r}"
        scheme = scope.get("scheme", "http")
        default_port = {"http": 80, "https": 443}.get(scheme)
        own = (scheme, host_header.strip().lower())

        def norm(scheme_, netloc):
            netloc = netloc.lower()
            if default_port is not None and netloc.endswith(f":{default_port}"):
                netloc = netloc[: -len(f":{default_port}")]
            return scheme_, netloc

        if norm(parts.scheme.lower(), parts.netloc) != norm(*own):
            return f"Origin {origin!r} is not this service's {scheme}://{host_header}"
        return None

    def _authenticated(self, scope, token: str) -> bool:
        given = _header(scope, b"authorization") or ""
        scheme, _, credentials = given.partition(" ")
        if scheme.lower() != "bearer":
            return False
        return secrets.compare_digest(credentials.strip().encode("utf-8", "replace"), token.encode())

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        settings = self.settings
        host_header = _header(scope, b"host") or ""
        if not settings.host_trusted(_host_name(host_header)):
            await self._answer(send, 400, f"Host {host_header!r} is not one this service answers to (DNS "
                                          "rebinding guard); add it to BIAXDEM_TRUSTED_HOSTS if it is yours")
            return
        write = scope["method"] not in SAFE_METHODS
        if write:
            why = self._cross_site(scope, host_header)
            if why is not None:
                await self._answer(send, 403, f"cross-site write refused: {why}; send it from this service's "
                                              "own page or without a browser")
                return
        peer = socket_peer(scope, receive)
        client = peer if peer is not None else "(relayed)"  # the throttle's key: unknown peers share one
        token = settings.token_value
        path = scope.get("path", "")
        needs_token = token is not None and (write or (settings.token_for_reads and path.startswith("/api")
                                                       and path not in _OPEN_READS))
        if needs_token:
            wait = self.throttle.retry_after(client)
            if wait is not None:
                await self._answer(send, 429, "too many failed authentications from this address; retry later",
                                   [(b"retry-after", str(wait).encode())])
                return
            if not self._authenticated(scope, token):
                self.throttle.failed(client)
                what = "writes" if write else "requests"
                await self._answer(send, 401, f"{what} need the header 'Authorization: Bearer <token>' with "
                                              "this service's token", [(b"www-authenticate", b"Bearer")])
                return
        elif write and token is None:
            why = _not_local(scope, peer)
            if why is not None:
                await self._answer(send, 403, f"this service has no token (BIAXDEM_TOKEN), so it accepts writes "
                                              f"made directly on this machine only ({why}); set a token to write "
                                              "from elsewhere or through a proxy")
                return

        started = False

        async def send_with_headers(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                present = {key.lower() for key, _ in message.get("headers", ())}
                extra = SECURITY_HEADERS
                if path in _DOCS_PATHS:
                    extra = [(b"content-security-policy", DOCS_CONTENT_SECURITY_POLICY),
                             *(h for h in SECURITY_HEADERS if h[0] != b"content-security-policy")]
                message = {**message, "headers": [*message.get("headers", ()),
                                                  *(h for h in extra if h[0] not in present)]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_headers)
        except Exception as exc:  # noqa: BLE001 - the crash handler: an answer, never a reset connection
            # handled here, inside Starlette's ServerErrorMiddleware, which would answer without these
            # headers and re-raise, making the ASGI server drop the keep-alive connection
            log.error("%s %s failed", scope["method"], path, exc_info=exc)
            if not started:
                await self._answer(send, 500, {"type": type(exc).__name__,
                                               "msg": "internal error; the server's log has the details"})
