"""The app factory: settings -> store, dispatcher, routes, limits, page.

``create_app(settings)`` builds a FastAPI app whose lifespan starts the
dispatcher (unless ``settings.dispatch`` is off) and stops it on shutdown.
"""
from __future__ import annotations

import json
from contextlib import asynccontextmanager
from typing import Optional

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.middleware.gzip import GZipMiddleware

from solver import __version__

from . import page, routes
from .dispatcher import Dispatcher
from .limits import refine_validation_errors
from .schemas import RunRequest
from .settings import Settings
from .store import RunStore

__all__ = ["create_app", "BodySizeLimit"]


class BodySizeLimit:
    """413 for request bodies above ``max_bytes``: a declared Content-Length is
    checked first, then the bytes actually streamed (chunked uploads have none)."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def _reject(self, send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        too_big = f"request body larger than {self.max_bytes} bytes"
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await self._reject(send, 400, "invalid Content-Length header")
                    return
                if declared > self.max_bytes:
                    await self._reject(send, 413, too_big)
                    return
        # read the body here (it is small by construction) and replay it to the app
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._reject(send, 413, too_big)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    """The service app for ``settings`` (default: ``Settings.from_env()``)."""
    settings = settings if settings is not None else Settings.from_env()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    store = RunStore(settings.db_path)
    dispatcher = Dispatcher(settings, store) if settings.dispatch else None

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if dispatcher is not None:
            dispatcher.start()
        try:
            yield
        finally:
            if dispatcher is not None:
                dispatcher.stop()

    app = FastAPI(
        title="biaxdem",
        version=__version__,
        summary="Granular packings in a periodic biaxial box: a persistent run queue, ensemble curves "
                "and the identified Magnanimo-Luding model",
        lifespan=lifespan,
        docs_url="/docs",
    )
    app.state.settings = settings
    app.state.store = store
    app.state.dispatcher = dispatcher

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": refine_validation_errors(exc.errors(), RunRequest)})

    app.include_router(routes.router)
    app.include_router(routes.health)
    app.include_router(page.router)
    # level 1: a 0.6 MB curves answer compresses in ~6 ms (level 9: ~70 ms) to nearly the same size
    app.add_middleware(GZipMiddleware, minimum_size=4096, compresslevel=1)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    return app
