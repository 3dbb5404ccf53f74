"""The pages anyone may load (plain HTML, no build step): ``GET /`` the landing page linking the referee,
console and API; ``GET /signin`` the sign-in page; ``GET /favicon.ico`` the site icon (SVG), which every browser
asks for; ``GET /openapi.json`` and ``GET /docs`` the API description. None of them carries simulation data:
what the pages show comes from the API, under the access policy."""

from __future__ import annotations

import functools
import html
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, Response

import imflysim
from imflysim.api.auth import PUBLIC, GuardedRoute

router = APIRouter(tags=["pages"], dependencies=[PUBLIC], route_class=GuardedRoute)
TEMPLATES = Path(__file__).resolve().parent.parent / "templates"


@functools.lru_cache(maxsize=4)
def page_html(name: str) -> str:
    return (TEMPLATES / name).read_text(encoding="utf-8").replace("{{version}}", html.escape(imflysim.__version__))


def landing_html() -> str:
    return page_html("index.html")


@router.get(
    "/", summary="Landing page: links to the referee, the console and the API docs", response_class=HTMLResponse
)
def landing() -> HTMLResponse:
    return HTMLResponse(landing_html())


@router.get(
    "/signin",
    summary="Sign-in page: a token kept as this browser's cookie (for the referee and the pages)",
    response_class=HTMLResponse,
)
def signin() -> HTMLResponse:
    return HTMLResponse(page_html("signin.html"))


FAVICON = (
    '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 32 32">'
    '<rect width="32" height="32" rx="6" fill="#1b1f24"/>'
    '<path d="M16 4 L25 26 L16 20 L7 26 Z" fill="#2f6fdf" stroke="#fff" stroke-width="1.5"/></svg>'
)


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> Response:
    return Response(FAVICON, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"})


@router.get("/openapi.json", include_in_schema=False)
def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs", include_in_schema=False)
def docs(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{request.app.title} - API")
