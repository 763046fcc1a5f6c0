"""Typed dependencies of the routes: settings, store, dispatcher, the write guard."""
from __future__ import annotations

import secrets
from typing import Annotated, Optional

from fastapi import Depends, HTTPException, Request, status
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


def require_writer(settings: SettingsDep,
                   credentials: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> None:
    """Writes need ``Authorization: Bearer <token>`` whenever a token is configured."""
    expected = settings.token_value
    if expected is None:
        return
    given = credentials.credentials if credentials is not None else ""
    if not secrets.compare_digest(given.encode(), expected.encode()):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail="writes need the header 'Authorization: Bearer <token>' with this service's token",
            headers={"WWW-Authenticate": "Bearer"},
        )
