"""Who may do what on the console: operator tokens per camp, an admin (referee) token.

- Tokens come from the settings (``IMFLYSIM_ADMIN_TOKEN``, ``IMFLYSIM_OPERATOR_TOKENS``
  as JSON ``{"camp": "token"}``) and travel only in the ``Authorization: Bearer``
  header — never in a URL, so they never reach an access log; settings hold them as
  ``SecretStr`` so they never appear in a repr or a log line either.
- An operator sees and commands only its camp's nodes; the admin token sees all.
  No or a wrong token → 401; another camp's node → 403.
- With no tokens configured the console is open (a local user's simulator) — and
  :func:`check_bind` refuses to serve such a console on anything but a loopback
  address; the server calls it before it binds.
"""

from __future__ import annotations

import hmac
import ipaddress
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.requests import HTTPConnection

from imflysim.errors import IMFlySimError, NotFoundError
from imflysim.settings import Settings

ADMIN, OPERATOR = "admin", "operator"


@dataclass(frozen=True)
class Caller:
    role: str  # "admin" | "operator"
    camp: str | None = None

    def may_see(self, camp: str) -> bool:
        return self.role == ADMIN or camp == self.camp


def auth_enabled(settings: Settings) -> bool:
    return settings.admin_token is not None or bool(settings.operator_tokens)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class UnsafeBindError(IMFlySimError):
    """The server would expose an open console on a non-loopback address."""


def check_bind(settings: Settings, host: str | None = None) -> None:
    """Refuse to serve on a non-loopback address without console tokens (call before binding)."""
    host = settings.host if host is None else host
    if not is_loopback(host) and not auth_enabled(settings):
        raise UnsafeBindError(
            f"refusing to bind {host}: the console would be open to the network. Set IMFLYSIM_ADMIN_TOKEN "
            f"and/or IMFLYSIM_OPERATOR_TOKENS, or bind 127.0.0.1 (docs/console.md)")


def resolve(settings: Settings, authorization: str | None) -> Caller:
    """The caller a bearer token stands for; raises 401 when auth is on and the token is absent or wrong."""
    if not auth_enabled(settings):
        return Caller(ADMIN)
    token = ""
    if authorization:
        scheme, _, value = authorization.partition(" ")
        if scheme.lower() == "bearer":
            token = value.strip()
    if token:
        given = token.encode()
        if settings.admin_token is not None and hmac.compare_digest(given, settings.admin_token.get_secret_value().encode()):
            return Caller(ADMIN)
        for camp, secret in settings.operator_tokens.items():
            if hmac.compare_digest(given, secret.get_secret_value().encode()):
                return Caller(OPERATOR, camp)
    raise HTTPException(401, "a valid console token is required (Authorization: Bearer <token>)",
                        headers={"WWW-Authenticate": "Bearer"})


def get_caller(conn: HTTPConnection) -> Caller:
    return resolve(conn.app.state.settings, conn.headers.get("authorization"))


CallerDep = Annotated[Caller, Depends(get_caller)]


def require_admin(caller: Caller) -> None:
    if caller.role != ADMIN:
        raise HTTPException(403, "only the referee/admin token may do this")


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
            raise HTTPException(403, f"camp {wanted!r} is another camp")
        return [n for n, camp in camps.items() if camp == wanted]
    ids = list(dict.fromkeys(selection))
    if not ids:
        raise IMFlySimError("no nodes selected")
    missing = [n for n in ids if n not in camps]
    if missing:
        raise NotFoundError(f"no node {missing[0]!r} (GET /api/console/nodes lists them)")
    foreign = [n for n in ids if not caller.may_see(camps[n])]
    if foreign:
        raise HTTPException(403, f"node {foreign[0]!r} belongs to another camp")
    return ids
