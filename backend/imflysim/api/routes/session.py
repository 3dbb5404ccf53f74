"""``/api/session``: who the caller is, and a browser's sign-in and sign-out (a cookie).

A browser cannot put an ``Authorization`` header on a websocket (the referee, the
stream), so the sign-in page posts the token here once and the answer sets it as the
``imflysim_token`` cookie: HttpOnly (page scripts cannot read it), SameSite=Strict (other
sites' pages do not send it), Secure over HTTPS; the access policy then reads it like
the header (:mod:`imflysim.api.auth`). A token that is not valid sets nothing (401).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

from imflysim.api.auth import COOKIE, PUBLIC, GuardedRoute, Observer, policy_of
from imflysim.errors import NotAuthenticated
from imflysim.schema.api import SessionRequest
from imflysim.schema.console import WhoAmI

router = APIRouter(prefix="/session", tags=["session"], route_class=GuardedRoute)


def who(caller, enabled: bool) -> WhoAmI:
    return WhoAmI(role=caller.role.value, camp=caller.camp, auth=enabled)


@router.get("", summary="The caller's role and camp", response_model=WhoAmI)
def whoami(caller: Observer, request: Request) -> WhoAmI:
    return who(caller, policy_of(request).enabled)


@router.post(
    "",
    summary="Sign in: check a token and keep it in this browser's cookie",
    response_model=WhoAmI,
    dependencies=[PUBLIC],
    responses={401: {"description": "The token is not valid; nothing was set"}},
)
def sign_in(body: SessionRequest, request: Request) -> JSONResponse:
    policy = policy_of(request)
    token = body.token.get_secret_value()
    caller = policy.resolve(token)
    if caller is None:
        raise NotAuthenticated("the token is not valid (nothing was set)")
    response = JSONResponse(who(caller, policy.enabled).model_dump())
    if policy.enabled:
        response.set_cookie(
            COOKIE, token, httponly=True, samesite="strict", secure=request.url.scheme == "https", path="/"
        )
    return response


@router.delete("", summary="Sign out: forget this browser's cookie", status_code=204, dependencies=[PUBLIC])
def sign_out(request: Request) -> Response:
    response = Response(status_code=204)
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https")
    return response
