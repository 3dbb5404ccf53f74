"""The access policy on every web surface: how a request carries its token, and how routes declare their need.

- The policy itself — roles, needs, the token table compared in constant time — is
  :mod:`imflysim.access`. Here a request carries a token in ``Authorization: Bearer
  <token>`` or in the ``imflysim_token`` cookie that the sign-in page sets (a browser
  cannot put a header on a websocket) — never in a URL, so never in an access log.
- **Every route declares what it needs** (:class:`~imflysim.access.Need`) with a
  :class:`Requires` dependency (``Observer``, ``Operator``, ``Admin``, ``PUBLIC``), or,
  for a mounted app, by wrapping it in :class:`Declared`. Every router uses
  :class:`GuardedRoute`, which checks the rule *before* the route reads its body; a
  websocket's dependency checks it before the route accepts; :func:`check_routes`
  refuses to build an app with a route that declares nothing (and a test walks them).
- With tokens configured: no (valid) token → 401; a role that does not reach → 403;
  another camp's node → 403, and lists and streams leave other camps out. A cookie is
  accepted only from the server's own origin for anything but a plain read (``Origin``
  is checked), so another site's page cannot act with it.
- With **no tokens at all** every surface is open (a local user's simulator), and
  :func:`check_bind` refuses to serve that on anything but a loopback address.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Annotated

from fastapi import Depends, FastAPI, Request, Response
from fastapi.requests import HTTPConnection
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts
from starlette.routing import BaseRoute, Mount, WebSocketRoute
from starlette.types import ASGIApp, Receive, Scope, Send

from imflysim.access import ANONYMOUS, Caller, Need, Policy, Role, tokens_configured
from imflysim.api.errors import refuse
from imflysim.errors import Forbidden, IMFlySimError, NotAuthenticated, NotFoundError
from imflysim.schema.scenario import Scenario
from imflysim.settings import Settings, is_loopback

__all__ = [
    "Admin",
    "Caller",
    "CallerDep",
    "Declared",
    "GuardedRoute",
    "Need",
    "Observer",
    "Operator",
    "PUBLIC",
    "Policy",
    "Requires",
    "Role",
    "UnsafeBindError",
    "auth_enabled",
    "check_bind",
    "check_routes",
    "is_loopback",
    "rule_of",
    "select",
    "source_of",
]

COOKIE = "imflysim_token"
"""The cookie the sign-in page sets (HttpOnly, SameSite=Strict): the token itself, checked like a header."""
CALLER_KEY = "imflysim.caller"
"""Where the guard leaves the resolved :class:`Caller` in the ASGI scope for the route's dependency."""
CREDENTIAL_KEY = "imflysim.credential"
"""… and the token it came with (a long-lived stream checks it again when the policy changes)."""
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def auth_enabled(settings: Settings, scenario: Scenario | None = None) -> bool:
    """Whether any token is configured (in the settings or the scenario's ``access`` section)."""
    return tokens_configured(settings, scenario)


class UnsafeBindError(IMFlySimError):
    """The server would expose open surfaces on a non-loopback address."""


def check_bind(settings: Settings, scenario: Scenario | None = None, host: str | None = None) -> None:
    """Refuse to serve on a non-loopback address without tokens (call before binding)."""
    host = settings.host if host is None else host
    if not is_loopback(host) and not auth_enabled(settings, scenario):
        raise UnsafeBindError(
            f"refusing to bind {host}: the API, the stream and the referee would be open to the network. Set "
            f"IMFLYSIM_ADMIN_TOKEN (and IMFLYSIM_OPERATOR_TOKENS / IMFLYSIM_OBSERVER_TOKEN(S)) or a scenario "
            f"access: section, or bind 127.0.0.1 (docs/api.md)"
        )


# -- the running app's policy ----------------------------------------------------------------------
class AccessControl:
    """The app's current :class:`Policy`: the settings' tokens plus the running scenario's, rebuilt when
    the scenario (and so its ``access`` section) changes; :attr:`version` counts the rebuilds."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.version = 0
        self._access_key: object = object()
        self._policy = Policy(settings)

    def policy(self, runtime) -> Policy:
        access = runtime.scenario.access if runtime is not None else None
        if access is not self._access_key:
            self._policy = Policy(self.settings, access)
            self._access_key = access
            self.version += 1
        return self._policy


def credential_of(conn: HTTPConnection) -> tuple[str | None, bool]:
    """``(token, from_cookie)`` as the request carries it: the bearer header first, else the cookie."""
    header = conn.headers.get("authorization")
    if header:
        scheme, _, value = header.partition(" ")
        return (value.strip() if scheme.lower() == "bearer" else None), False
    cookie = conn.cookies.get(COOKIE)
    return (cookie or None), bool(cookie)


def same_origin(conn: HTTPConnection) -> bool:
    """Whether the request's ``Origin`` (if it sends one) is this server's own."""
    origin = conn.headers.get("origin")
    if origin is None:
        return True
    host = conn.headers.get("host", "")
    return origin.split("://", 1)[-1].rstrip("/") == host


def policy_of(conn: HTTPConnection) -> Policy:
    return conn.app.state.access.policy(conn.app.state.runtime)


def authorize(conn: HTTPConnection, need: Need) -> Caller:
    """The caller of ``conn`` if it may do what ``need`` says; :class:`NotAuthenticated` (401) or
    :class:`Forbidden` (403) otherwise. Public routes get the caller a valid token stands for, else nobody."""
    policy = policy_of(conn)
    token, from_cookie = credential_of(conn)
    caller = policy.resolve(token)
    if need is Need.PUBLIC:
        return caller or ANONYMOUS
    if caller is None:
        what = "the token is not valid" if token else "this needs a token"
        raise NotAuthenticated(f"{what}: send Authorization: Bearer <token>, or sign in at /signin")
    if (
        policy.enabled
        and from_cookie
        and (conn.scope["type"] == "websocket" or conn.scope.get("method") not in SAFE_METHODS)
        and not same_origin(conn)
    ):
        raise Forbidden("a cross-origin request with a sign-in cookie is refused; send the token in a header")
    if not caller.reaches(need):
        raise Forbidden(f"{_NEED_WORDS[need]}; this token is {_who(caller)}")
    conn.scope[CREDENTIAL_KEY] = token
    return caller


_NEED_WORDS = {
    Need.OBSERVE: "this needs a token",
    Need.OPERATE: "this needs a camp operator's or the admin's token",
    Need.ADMIN: "only the referee/admin token may do this",
}


def _who(caller: Caller) -> str:
    camp = f" of camp {caller.camp}" if caller.camp else ""
    return f"{caller.role.value}{camp}"


def source_of(caller: Caller) -> str:
    """Who acted, as a recording's events name it: ``api:admin``, ``api:operator:red``."""
    return f"api:{caller.role.value}" + (f":{caller.camp}" if caller.camp else "")


# -- declaring and enforcing -------------------------------------------------------------------------
class Requires:
    """A route's declared need, as a dependency that gives the route its :class:`Caller`.

    A :class:`GuardedRoute` has checked it already and left the caller in the scope; a
    websocket route checks here, before it accepts."""

    def __init__(self, need: Need):
        self.need = need

    async def __call__(self, conn: HTTPConnection) -> Caller:  # async: no thread-pool hop per request
        caller = conn.scope.get(CALLER_KEY)
        if caller is None:
            caller = authorize(conn, self.need)
        return caller

    def __repr__(self) -> str:
        return f"Requires({self.need.name})"


PUBLIC = Depends(Requires(Need.PUBLIC))
"""For ``dependencies=[PUBLIC]`` on a route anyone may call."""
Observer = Annotated[Caller, Depends(Requires(Need.OBSERVE))]
Operator = Annotated[Caller, Depends(Requires(Need.OPERATE))]
Admin = Annotated[Caller, Depends(Requires(Need.ADMIN))]
CallerDep = Observer
"""The console routes' name for :data:`Observer`."""


class GuardedRoute(APIRoute):
    """An API route that checks its declared need before its handler reads a byte of the body.

    Every router of the app uses it (``APIRouter(route_class=GuardedRoute)``); its 401/403
    answers are added to its OpenAPI description."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)  # builds the handler (get_route_handler), which reads the rule
        if self.need > Need.PUBLIC:
            self.responses.setdefault(401, {"description": "No token, or not a valid one"})
            self.responses.setdefault(
                403, {"description": "The token's role does not reach this, or the node is another camp's"}
            )

    @property
    def need(self) -> Need:
        need = rule_of(self)
        if need is None:
            raise RuntimeError(
                f"route {describe(self)} declares no access rule (auth.Requires: PUBLIC, Observer, "
                "Operator or Admin), or more than one"
            )
        return need

    def get_route_handler(self):
        handler = super().get_route_handler()
        need = self.need

        async def guarded(request: Request) -> Response:
            request.scope[CALLER_KEY] = authorize(request, need)  # raises 401/403 before the body is read
            return await handler(request)

        return guarded


class Declared:
    """A mounted ASGI app (static files) with the need it declares, checked on every request."""

    def __init__(self, app: ASGIApp, need: Need):
        self.app, self.need = app, need

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket") and self.need > Need.PUBLIC:
            try:
                scope[CALLER_KEY] = authorize(HTTPConnection(scope, receive), self.need)
            except (NotAuthenticated, Forbidden) as exc:
                await refuse(scope, receive, send, exc)
                return
        await self.app(scope, receive, send)


def _requirements(dependant) -> list[Requires]:
    found = []
    for dep in dependant.dependencies:
        if isinstance(dep.call, Requires):
            found.append(dep.call)
        found += _requirements(dep)
    return found


def rule_of(route: BaseRoute) -> Need | None:
    """The need ``route`` declares (``None``: none, or more than one that disagree)."""
    if isinstance(route, (APIRoute, APIWebSocketRoute)):
        needs = {r.need for r in _requirements(route.dependant)}
        return needs.pop() if len(needs) == 1 else None
    if isinstance(route, Mount) and isinstance(route.app, Declared):
        return route.app.need
    return None


def describe(route: BaseRoute) -> str:
    methods = ",".join(sorted(getattr(route, "methods", None) or [])) or (
        "WS" if isinstance(route, (APIWebSocketRoute, WebSocketRoute)) else "MOUNT"
    )
    return f"{methods} {getattr(route, 'path', route)}"


def served_routes(app: FastAPI) -> list[tuple[str, BaseRoute]]:
    """Every route of ``app`` as it is served — included routers flattened — with its full path."""
    return [(context.path or "", context.original_route) for context in iter_route_contexts(app.routes)]


def check_routes(app: FastAPI) -> None:
    """Raise unless every route of ``app`` declares one need and is guarded (a :class:`GuardedRoute`,
    a websocket route's dependency, a :class:`Declared` mount)."""
    problems = []
    for path, route in served_routes(app):
        if rule_of(route) is None:
            problems.append(f"{describe(route)} ({path}): no access rule")
        elif isinstance(route, APIRoute) and not isinstance(route, GuardedRoute):
            problems.append(f"{describe(route)} ({path}): not a GuardedRoute (APIRouter(route_class=GuardedRoute))")
    if problems:
        raise RuntimeError("routes without a guarded access rule: " + "; ".join(problems))


# -- camps --------------------------------------------------------------------------------------------
def select(caller: Caller, selection: Iterable[str] | str, camps: Mapping[str, str]) -> list[str]:
    """The node ids a request names, checked: unknown → 404, another camp's → 403.

    ``"all"`` means every node the caller may see, in the console's order; a selection
    with a ``camp`` (``{"camp": "red"}``) every node of that camp.
    """
    if selection == "all":
        return [n for n, camp in camps.items() if caller.may_see(camp)]
    wanted = getattr(selection, "camp", None)
    if wanted is not None:
        if wanted not in camps.values():
            known = ", ".join(sorted(set(camps.values()))) or "none"
            raise NotFoundError(f"no camp {wanted!r} (camps: {known})")
        if not caller.may_see(wanted):
            raise Forbidden(f"camp {wanted!r} is another camp")
        return [n for n, camp in camps.items() if camp == wanted]
    ids = list(dict.fromkeys(selection))
    if not ids:
        raise IMFlySimError("no nodes selected")
    missing = [n for n in ids if n not in camps]
    if missing:
        raise NotFoundError(f"no node {missing[0]!r} (GET /api/console/nodes lists them)")
    foreign = [n for n in ids if not caller.may_see(camps[n])]
    if foreign:
        raise Forbidden(f"node {foreign[0]!r} belongs to another camp")
    return ids
