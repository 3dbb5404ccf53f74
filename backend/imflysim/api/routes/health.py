"""``GET /api/health``: liveness and version."""

from __future__ import annotations

from fastapi import APIRouter

import imflysim
from imflysim.api.auth import PUBLIC, GuardedRoute
from imflysim.schema.api import Health

router = APIRouter(tags=["health"], route_class=GuardedRoute)


@router.get("/health", summary="Server health and version", response_model=Health, dependencies=[PUBLIC])
def health() -> Health:
    return Health(version=imflysim.__version__)
