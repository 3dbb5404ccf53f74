"""``GET /``: the landing page (plain HTML, no build step) linking the referee, console and API;
``GET /favicon.ico``: the site icon (SVG), which every browser asks for."""

from __future__ import annotations

import functools
import html
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse, Response

import imflysim

router = APIRouter(tags=["pages"])
TEMPLATE = Path(__file__).resolve().parent.parent / "templates" / "index.html"


@functools.lru_cache(maxsize=1)
def landing_html() -> str:
    return TEMPLATE.read_text(encoding="utf-8").replace("{{version}}", html.escape(imflysim.__version__))


@router.get("/", summary="Landing page: links to the referee, the console and the API docs",
            response_class=HTMLResponse)
def landing() -> HTMLResponse:
    return HTMLResponse(landing_html())


FAVICON = ('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 32 32">'
           '<rect width="32" height="32" rx="6" fill="#1b1f24"/>'
           '<path d="M16 4 L25 26 L16 20 L7 26 Z" fill="#2f6fdf" stroke="#fff" stroke-width="1.5"/></svg>')


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> Response:
    return Response(FAVICON, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"})
