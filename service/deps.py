"""Typed dependencies of the routes: settings, store, dispatcher, and the
declaration of the write token (checked by ``service.security.SecurityGuard``)."""
from __future__ import annotations

from typing import Annotated, Optional

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .dispatcher import Dispatcher
from .settings import Settings
from .store import RunStore

__all__ = ["SettingsDep", "StoreDep", "DispatcherDep", "require_writer"]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> RunStore:
    return request.app.state.store


def get_dispatcher(request: Request) -> Optional[Dispatcher]:
    return request.app.state.dispatcher


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[RunStore, Depends(get_store)]
DispatcherDep = Annotated[Optional[Dispatcher], Depends(get_dispatcher)]

_bearer = HTTPBearer(auto_error=False, description="the service's write token (BIAXDEM_TOKEN)")


def require_writer(credentials: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> None:
    """Writes need ``Authorization: Bearer <token>`` whenever a token is configured
    (the OpenAPI declaration; ``SecurityGuard`` checks it before the route runs)."""
