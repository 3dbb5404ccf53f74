"""The access policy: roles, callers and the token table, with no web framework in it.

- **Roles** (:class:`Role`): the *admin* (the referee: everything), the *operator* of a
  camp (that camp's nodes and data, console commands to them; no simulation control, no
  scenario changes) and the *observer* (read-only; every camp, or one camp).
- **Needs** (:class:`Need`): what a surface asks of its caller, in increasing order —
  nothing, any valid token, an operator's, the admin's. A role reaches up to
  :data:`REACH`.
- **Tokens** come from the settings (``admin_token``, ``operator_tokens``,
  ``observer_token``, ``observer_tokens``) and from the running scenario's ``access:``
  section (:class:`~imflysim.schema.scenario.Access`). :class:`Policy` keeps only their
  SHA-256 digests and resolves a given token by comparing its digest with every entry in
  constant time (all of them, whichever matches). Messages name the field that holds a
  token, never the token.
- No token configured anywhere: everyone is the admin (a local user's simulator); the
  server then binds loopback only (:func:`imflysim.api.auth.check_bind`), and a scenario
  that would leave a network-bound server without tokens is refused
  (:func:`check_scenario`, called by the runtime for every scenario it loads).

How the web surfaces carry tokens and declare their needs is :mod:`imflysim.api.auth`.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
from dataclasses import dataclass

from pydantic import SecretStr

from imflysim.errors import ScenarioError
from imflysim.schema.scenario import Access, Scenario
from imflysim.settings import Settings, is_loopback


class Role(str, enum.Enum):
    ADMIN = "admin"
    OPERATOR = "operator"
    OBSERVER = "observer"


class Need(enum.IntEnum):
    """What a route needs, in increasing order; a role reaches up to :data:`REACH` of it."""

    PUBLIC = 0
    """Anyone: the landing and sign-in pages, health, the console's static page, the API docs."""
    OBSERVE = 1
    """Any valid token; what it returns is filtered to the caller's camp."""
    OPERATE = 2
    """An operator (its camp's nodes) or the admin: console commands, parameter and mission pushes."""
    ADMIN = 3
    """The admin only: simulation control, scenario changes, external endpoints, the referee."""


REACH = {Role.ADMIN: Need.ADMIN, Role.OPERATOR: Need.OPERATE, Role.OBSERVER: Need.OBSERVE}


@dataclass(frozen=True)
class Caller:
    """Who is asking: a role and, for operators and camp observers, the one camp it sees."""

    role: Role
    camp: str | None = None
    """``None``: every camp (the admin, an all-camps observer, everyone when no tokens are configured)."""

    def may_see(self, camp: str) -> bool:
        return self.camp is None or camp == self.camp

    def reaches(self, need: Need) -> bool:
        return REACH[self.role] >= need


OPEN = Caller(Role.ADMIN)
"""Everyone, when no tokens are configured."""
ANONYMOUS = Caller(Role.OBSERVER, camp="")
"""A public route's caller without a valid token: sees no camp."""


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


class Policy:
    """The token table of the settings plus a scenario's ``access`` section: token → :class:`Caller`."""

    def __init__(self, settings: Settings, access: Access | None = None):
        entries: list[tuple[str, SecretStr, Caller]] = []

        def add(name: str, token: SecretStr | None, caller: Caller) -> None:
            if token is not None:
                entries.append((name, token, caller))

        for source, prefix in ((settings, "settings."), (access, "scenario access.")):
            if source is None:
                continue
            add(prefix + "admin_token", source.admin_token, Caller(Role.ADMIN))
            add(prefix + "observer_token", source.observer_token, Caller(Role.OBSERVER))
            for camp, token in source.operator_tokens.items():
                add(f"{prefix}operator_tokens.{camp}", token, Caller(Role.OPERATOR, camp))
            for camp, token in source.observer_tokens.items():
                add(f"{prefix}observer_tokens.{camp}", token, Caller(Role.OBSERVER, camp))
        seen: dict[bytes, tuple[str, Caller]] = {}
        for name, token, caller in entries:
            digest = _digest(token.get_secret_value())
            if digest in seen and seen[digest][1] != caller:  # the message never names the token
                raise ValueError(f"{name} is the same token as {seen[digest][0]}: every role needs a token of its own")
            seen.setdefault(digest, (name, caller))
        self._table: tuple[tuple[bytes, Caller], ...] = tuple((d, c) for d, (_, c) in seen.items())

    @property
    def enabled(self) -> bool:
        return bool(self._table)

    def resolve(self, token: str | None) -> Caller | None:
        """The caller ``token`` stands for (``None``: no such token); everyone when no tokens are configured."""
        if not self._table:
            return OPEN
        if not token:
            return None
        given = _digest(token)
        found: Caller | None = None
        for digest, caller in self._table:  # every entry, matched or not: the time does not say which
            if hmac.compare_digest(given, digest):
                found = caller
        return found


def scenario_policy_problems(settings: Settings, scenario: Scenario) -> list[tuple[str, str]]:
    """Why ``scenario`` cannot be the running one under ``settings`` (empty: it can).

    A token of the scenario may not be another role's token in the settings, and a server
    bound off loopback may not lose its last token by loading a scenario."""
    try:
        policy = Policy(settings, scenario.access)
    except ValueError as exc:
        return [("access", str(exc))]
    if not policy.enabled and not is_loopback(settings.host):
        return [
            (
                "access",
                f"the server listens on {settings.host} and has no token left without this section; "
                "a network bind needs tokens (docs/api.md)",
            )
        ]
    return []


def check_scenario(settings: Settings, scenario: Scenario, source: str) -> None:
    problems = scenario_policy_problems(settings, scenario)
    if problems:
        raise ScenarioError(source, problems)


def tokens_configured(settings: Settings, scenario: Scenario | None = None) -> bool:
    """Whether any token is configured (in the settings or the scenario's ``access`` section)."""
    return settings.has_tokens or bool(
        scenario is not None and scenario.access is not None and scenario.access.tokens()
    )
