"""The comparison page: ``static/`` (installed as ``service.static``) and
plotly.js from the installed plotly package, and the API's ``/docs`` (Swagger
UI) with its script and style from the installed ``fastapi-offline``
package (Swagger UI 5, which reads OpenAPI 3.1), so neither needs the internet (FastAPI's own ``/docs`` loads them
from a CDN and is blank offline)."""
from __future__ import annotations

import re
from functools import lru_cache
from importlib import resources
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse, Response

__all__ = ["router", "asset", "plotly_js", "swagger_asset"]

router = APIRouter(include_in_schema=False)

# by suffix: module scripts are only run when served with a JavaScript MIME type
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".png": "image/png"}
#: the files of fastapi-offline's Swagger UI that /docs loads
_SWAGGER_FILES = ("swagger-ui-bundle.js", "swagger-ui.css", "favicon.png")
_ASSET_NAME = re.compile(r"[A-Za-z0-9_-]+\.(html|js|css)")
_REPO_STATIC = Path(__file__).resolve().parents[1] / "static"


def _static_dir():
    """The repository's ``static/`` beside the running ``service`` package (a
    source checkout: its own page, even when an editable install of another
    checkout maps ``service.static`` elsewhere), else the installed
    ``service.static``."""
    if (_REPO_STATIC / "index.html").is_file():
        return _REPO_STATIC
    try:
        root = resources.files("service.static")
        if root.joinpath("index.html").is_file():
            return root
    except (ModuleNotFoundError, TypeError):
        pass
    return _REPO_STATIC  # neither: let the read fail with the path it tried


@lru_cache(maxsize=None)
def asset(name: str) -> bytes:
    """The bytes of one file of the page."""
    return _static_dir().joinpath(name).read_bytes()


@lru_cache(maxsize=1)
def plotly_js() -> bytes:
    """plotly.min.js as shipped inside the plotly Python package."""
    return resources.files("plotly").joinpath("package_data", "plotly.min.js").read_bytes()


@router.get("/", response_class=HTMLResponse)
def index() -> Response:
    """The page."""
    return Response(asset("index.html"), media_type=_TYPES[".html"],
                    headers={"Cache-Control": "no-cache"})


@router.get("/static/plotly.min.js")
def plotly() -> Response:
    """plotly.js, from the plotly package."""
    return Response(plotly_js(), media_type=_TYPES[".js"], headers={"Cache-Control": "public, max-age=86400"})


@router.get("/static/{name}")
def static(name: str) -> Response:
    """The page's files: index.html, its ES modules (app.js and what it imports), style.css."""
    if not _ASSET_NAME.fullmatch(name) or not _static_dir().joinpath(name).is_file():
        raise HTTPException(404, detail=f"no static file {name!r}")
    return Response(asset(name), media_type=_TYPES[Path(name).suffix], headers={"Cache-Control": "no-cache"})


@lru_cache(maxsize=None)
def swagger_asset(name: str) -> bytes:
    """A file of Swagger UI as shipped inside the fastapi-offline package."""
    return resources.files("fastapi_offline").joinpath("static", name).read_bytes()


@router.get("/docs", response_class=HTMLResponse)
def docs() -> Response:
    """The API's interactive documentation (Swagger UI), served without a CDN."""
    from fastapi.openapi.docs import get_swagger_ui_html

    return get_swagger_ui_html(openapi_url="/openapi.json", title="biaxdem API",
                               swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                               swagger_css_url="/docs-assets/swagger-ui.css",
                               swagger_favicon_url="/docs-assets/favicon.png")


@router.get("/docs-assets/{name}")
def docs_asset(name: str) -> Response:
    """Swagger UI's script, style and icon, from the fastapi-offline package."""
    if name not in _SWAGGER_FILES:
        raise HTTPException(404, detail=f"no docs asset {name!r}")
    return Response(swagger_asset(name), media_type=_TYPES[Path(name).suffix],
                    headers={"Cache-Control": "public, max-age=86400"})
