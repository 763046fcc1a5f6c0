"""How the service is served: uvicorn with bounds on slow and idle clients.

One job: turn ``Settings`` into a running uvicorn server that a slow client
cannot exhaust.  uvicorn alone keeps a connection whose request head never
completes open forever (its keep-alive timer only starts after a response,
and ``limit_concurrency`` is checked only once a head has arrived), so a few
hundred half-sent requests exhaust the file descriptors.  Here:

* ``HeadTimeoutProtocol`` (uvicorn's h11 protocol) closes a connection whose
  request head is not complete ``request_timeout_seconds`` after the
  connection opened or its previous response ended, and answers a
  connection beyond ``max_connections`` open ones with an immediate 503 and
  closes it;
* ``service.app.BodySizeLimit`` answers 408 to a body still incomplete
  ``request_timeout_seconds`` after its head;
* ``timeout_keep_alive`` closes idle keep-alive connections, and
  ``limit_concurrency`` answers 503 beyond ``max_connections`` connections
  or requests in flight.

For exposure beyond a trusted network, put a reverse proxy (TLS, its own
client timeouts and rate limits) in front of the service.
"""
from __future__ import annotations

import asyncio
import logging
from typing import Optional

from uvicorn.protocols.http.h11_impl import H11Protocol

from .settings import Settings

__all__ = ["HeadTimeoutProtocol", "uvicorn_config", "serve"]

log = logging.getLogger("biaxdem.service")

_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain; charset=utf-8\r\n"
         b"connection: close\r\ncontent-length: 47\r\nretry-after: 5\r\n\r\n"
         b"too many open connections to this service; retry")


class HeadTimeoutProtocol(H11Protocol):
    """uvicorn's h11 protocol with a deadline for each request head and a cap
    on open connections (both set by ``uvicorn_config``)."""

    head_timeout: float = 10.0
    max_connections: Optional[int] = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._head_timer: Optional[asyncio.TimerHandle] = None
        if self.max_connections is not None and len(self.connections) > self.max_connections:
            transport.write(_BUSY)
            transport.close()
            return
        self._arm()

    def _waiting_for_head(self) -> bool:
        return self.cycle is None or self.cycle.response_complete

    def _arm(self) -> None:
        if self._head_timer is None:
            self._head_timer = self.loop.call_later(self.head_timeout, self._head_timed_out)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        if self._waiting_for_head() and not self.transport.is_closing():
            log.info("closing a connection whose request head took more than %g s", self.head_timeout)
            self.transport.close()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        # the deadline runs from the connection (or the last response), not from the last byte:
        # a client trickling a header a byte at a time is as slow as one that sends nothing
        if not self._waiting_for_head():
            self._disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm()

    def connection_lost(self, exc: Optional[Exception]) -> None:
        self._disarm()
        super().connection_lost(exc)


def uvicorn_config(app, settings: Settings, log_level: str = "info"):
    """The ``uvicorn.Config`` of the service for ``settings``."""
    import uvicorn

    protocol = type("BoundHeadTimeoutProtocol", (HeadTimeoutProtocol,),
                    {"head_timeout": settings.request_timeout_seconds,
                     "max_connections": settings.max_connections})
    return uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level, http=protocol,
                          limit_concurrency=settings.max_connections,
                          timeout_keep_alive=settings.keep_alive_seconds)


def serve(app, settings: Settings, log_level: str = "info") -> bool:
    """Serve ``app`` until interrupted; whether the server started (as
    ``uvicorn.run``: the interrupt that stopped it, which uvicorn raises again
    after its graceful shutdown, ends the serving, not the process)."""
    import uvicorn

    server = uvicorn.Server(uvicorn_config(app, settings, log_level))
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    return server.started
