"""The app factory: settings -> store, dispatcher, routes, limits, page.

``create_app(settings)`` builds a FastAPI app whose lifespan starts the
dispatcher (unless ``settings.dispatch`` is off) and stops it on shutdown.
The app maps the service's exceptions to answers in one place each:
``Conflict`` (a request that does not fit the run's status) -> 409,
``MissingResult`` -> 404 and ``DamagedResult`` -> 500 with what happened.
Requests pass ``SecurityGuard`` (``service.security``) first.
"""
from __future__ import annotations

import asyncio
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
from .limits import non_finite_errors, refine_validation_errors
from .rundir import DamagedResult, MissingResult
from .schemas import RunRequest, StudyRequest
from .security import SecurityGuard
from .settings import ENV_PREFIX, Settings
from .states import Conflict
from .store import RunStore

__all__ = ["create_app", "BodySizeLimit"]


class BodySizeLimit:
    """413 for request bodies above ``max_bytes``: a declared Content-Length is
    checked first, then the bytes actually streamed (chunked uploads have none).
    A body that is not UTF-8 text is a 422 (in the validation-error shape), as
    any other undecodable JSON, rather than a bare 400.  A body still
    incomplete ``timeout`` seconds after the request's head is answered 408
    (and the connection closed): a client that trickles it holds no worker."""

    def __init__(self, app, max_bytes: int, timeout: Optional[float] = None):
        self.app = app
        self.max_bytes = max_bytes
        self.timeout = timeout

    async def _reject(self, send, status: int, detail) -> None:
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
        deadline = None if self.timeout is None else asyncio.get_running_loop().time() + self.timeout
        while True:
            try:
                if deadline is None:
                    message = await receive()
                else:
                    message = await asyncio.wait_for(receive(), max(0.0, deadline - asyncio.get_running_loop().time()))
            except asyncio.TimeoutError:
                await self._reject(send, 408, f"the request body did not arrive within {self.timeout:g} s")
                return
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
        try:
            text = body.decode("utf-8")
        except UnicodeDecodeError as exc:
            await self._reject(send, 422, [{"type": "json_invalid", "loc": ["body", exc.start],
                                            "msg": f"the body is not UTF-8 text (byte {exc.start})"}])
            return
        errors = _non_finite(text)
        if errors:
            await self._reject(send, 422, errors)
            return
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


def _non_finite(text: str) -> list:
    """``non_finite_errors`` of a JSON body; none for a body that is not JSON
    (FastAPI answers that one in its own way)."""
    if not text.strip():
        return []
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError):
        return []
    return non_finite_errors(doc)


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    """The service app for ``settings``.

    Without ``settings`` (an ASGI server's factory: ``uvicorn
    service.app:create_app --factory``) they come from the environment, and
    the address that server binds is its own command line's, which these
    settings cannot see: such an app needs a token (``BIAXDEM_TOKEN``), as
    any app whose bind is not provably loopback.  ``biaxdem serve`` binds
    the address it checks.
    """
    if settings is None:
        settings = Settings.from_env()
        if settings.token_value is None:
            raise RuntimeError(
                "create_app() without settings serves an ASGI server's own bind address, which the settings "
                f"cannot check for loopback: set {ENV_PREFIX}TOKEN (and BIAXDEM_TRUSTED_HOSTS), or start the "
                "service with `biaxdem serve`, which binds the address it checks")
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
            store.close()

    app = FastAPI(
        title="biaxdem",
        version=__version__,
        summary="Granular packings in a periodic biaxial box: a persistent run queue, ensemble curves "
                "and the identified Magnanimo-Luding model",
        lifespan=lifespan,
        # /docs is service.page's, with Swagger UI from a package instead of a CDN; ReDoc has no offline copy
        docs_url=None, redoc_url=None,
    )
    app.state.settings = settings
    app.state.store = store
    app.state.dispatcher = dispatcher

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        body_model = StudyRequest if request.url.path.startswith("/api/studies") else RunRequest
        return JSONResponse(status_code=422, content={"detail": refine_validation_errors(exc.errors(), body_model)})

    @app.exception_handler(Conflict)
    async def conflict(request: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": exc.detail()})

    @app.exception_handler(MissingResult)
    async def missing_result(request: Request, exc: MissingResult) -> JSONResponse:
        return JSONResponse(status_code=404, content={"detail": str(exc)})

    @app.exception_handler(DamagedResult)
    async def damaged_result(request: Request, exc: DamagedResult) -> JSONResponse:
        return JSONResponse(status_code=500, content={"detail": {"type": "DamagedResult", "msg": str(exc)}})

    app.include_router(routes.router)
    app.include_router(routes.studies)
    app.include_router(routes.health)
    app.include_router(page.router)
    # level 1: a 0.6 MB curves answer compresses in ~6 ms (level 9: ~70 ms) to nearly the same size
    app.add_middleware(GZipMiddleware, minimum_size=4096, compresslevel=1)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes, timeout=settings.request_timeout_seconds)
    app.add_middleware(SecurityGuard, settings=settings)  # outermost: before anything reads the body
    return app
