"""Typed settings for the server, from the environment (``IMFLYSIM_*``) and the CLI.

The CLI builds a :class:`Settings` with its flags as overrides; everything else reads
the one object it is handed, never the environment directly.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from pathlib import Path

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from imflysim import ports

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""The checkout (holds aircraft/, scenarios/, frontend/); valid for editable installs."""


def check_distinct_tokens(named: Iterable[tuple[str, SecretStr | None]]) -> None:
    """Every token given (``None``: not given) is non-blank and held by one role only; ValueError names the fields
    (never the token itself)."""
    seen: dict[str, str] = {}
    for name, token in named:
        if token is None:
            continue
        value = token.get_secret_value()
        if not value.strip():
            raise ValueError(f"{name} is empty: give it a token or leave it out")
        if value in seen:
            raise ValueError(f"{name} is the same token as {seen[value]}: every role needs a token of its own")
        seen[value] = name


class Settings(BaseSettings):
    """Server settings. Environment variables are ``IMFLYSIM_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="IMFLYSIM_", extra="ignore", hide_input_in_errors=True)
    """``hide_input_in_errors``: a bad setting's message never repeats the input (it may hold tokens)."""

    host: str = ports.DEFAULT_HOST
    port: int = Field(ports.DEFAULT_HTTP_PORT, ge=1, le=65535)
    referee_port: int = Field(ports.DEFAULT_REFEREE_PORT, ge=0, le=65535)
    """viser's own port; 0 disables the referee."""
    scenario: Path = PROJECT_ROOT / "scenarios" / "default.yaml"
    stream_hz: float = Field(20.0, gt=0, le=120)
    """Rate of WebSocket snapshot frames."""
    autostart: bool = False
    """Start the simulation as soon as the server is up."""
    mavlink: bool = True
    """Start a PX4-style MAVLink endpoint per node (docs/mavlink.md)."""
    mavlink_port_offset: int = Field(0, ge=0, le=46_000)
    """Shift every MAVLink port (parallel servers or test runs on one machine); the
    highest port of the first 254 nodes must stay below 65536."""
    record_dir: Path | None = None
    """Record every run into a run folder under this directory (docs/recording.md); ``None``: no recording."""
    mavlink_signing_key: SecretStr | None = None
    """MAVLink 2 signing key of every node (64 hex digits, or a passphrase whose SHA-256 is the
    key); unset: nodes do not sign, as PX4 without a key (docs/mavlink.md, "Message signing")."""
    mavlink_signing_keys: dict[str, SecretStr] = {}
    """Signing keys per camp, camp → key (``IMFLYSIM_MAVLINK_SIGNING_KEYS='{"red": "…"}'``); a
    scenario's ``mavlink_signing`` section may give keys per camp, group and node too."""
    scenarios_dir: Path = PROJECT_ROOT / "scenarios"
    aircraft_dir: Path = PROJECT_ROOT / "aircraft"
    frontend_dir: Path = PROJECT_ROOT / "frontend"
    admin_token: SecretStr | None = None
    """The referee/admin token: every surface, every camp (docs/api.md, "Who may do what")."""
    operator_tokens: dict[str, SecretStr] = {}
    """Operator tokens, camp → token (``IMFLYSIM_OPERATOR_TOKENS='{"red": "…"}'``): the camp's nodes and commands."""
    observer_token: SecretStr | None = None
    """An observer token that reads every camp (no commands, no control)."""
    observer_tokens: dict[str, SecretStr] = {}
    """Observer tokens for one camp each, camp → token: read-only, that camp's nodes only."""
    max_body_bytes: int = Field(8 << 20, ge=1024, le=256 << 20)
    """Largest HTTP request body accepted (413 beyond; file contents are capped at 5,000,000 characters)."""
    max_streams_per_client: int = Field(16, ge=1, le=10_000)
    """WebSocket streams (``/api/stream``, and the referee through the proxy, each counted apart) one client
    address may hold open at once; one more is refused with 429."""
    map_tiles_url: str = Field("https://tile.openstreetmap.org/{z}/{x}/{y}.png", max_length=500)
    """Online map tiles the console page can show under its offline grid (its **tiles**
    switch, off until the operator turns it on): an XYZ template with ``{z}``, ``{x}``,
    ``{y}``; a local tile server works offline; empty: no tiles switch."""
    map_tiles_attribution: str = Field("© OpenStreetMap contributors", max_length=200)
    workers: int = Field(1, ge=1, le=1024)
    """Shards in that many worker processes (``--workers``; 1: every shard in the server process)."""
    host_kind: str | None = Field(None, max_length=40)
    """The shard host kind by name (``sim/hosting.py``: ``worker``, ``ray``); default ``worker`` when
    ``workers`` > 1."""
    in_process_shards: int = Field(0, ge=0, le=1024)
    """Of the ``workers`` shards, this many stay in the server process (it steps them while the workers fly)."""
    barrier_timeout_s: float = Field(10.0, gt=0, le=3600)
    """How long a step waits for one shard before reporting it slow and dropping its nodes (lost)."""
    mavlink_in_hosts: bool | None = None
    """Whether a shard host in another process binds its nodes' MAVLink endpoints itself, on its machine
    (``sim/host_mavlink.py``); ``None`` (auto): Ray actors do, worker processes leave them to the server."""

    @model_validator(mode="after")
    def _tokens_distinct(self) -> Settings:
        named = [("admin_token", self.admin_token), ("observer_token", self.observer_token)]
        named += [(f"operator_tokens[{camp!r}]", t) for camp, t in self.operator_tokens.items()]
        named += [(f"observer_tokens[{camp!r}]", t) for camp, t in self.observer_tokens.items()]
        check_distinct_tokens(named)
        return self

    @property
    def has_tokens(self) -> bool:
        """Whether any access token is configured here (the scenario may add more)."""
        return (
            self.admin_token is not None
            or self.observer_token is not None
            or bool(self.operator_tokens)
            or bool(self.observer_tokens)
        )

    @property
    def referee_host(self) -> str:
        """Where viser's own port listens: the server's host when that is loopback, else loopback.

        viser has no authentication; off loopback the referee is reached only through the API
        origin's proxy, which checks the access policy (docs/referee.md)."""
        if is_loopback(self.host):
            return self.host
        return "::1" if ":" in self.host else "127.0.0.1"

    @model_validator(mode="after")
    def _signing_keys_not_blank(self) -> Settings:
        named = [("mavlink_signing_key", self.mavlink_signing_key)]
        named += [(f"mavlink_signing_keys[{camp!r}]", k) for camp, k in self.mavlink_signing_keys.items()]
        for name, key in named:
            if key is not None and not key.get_secret_value().strip():
                raise ValueError(f"{name} is empty: give 64 hex digits or a passphrase, or leave it out")
        return self

    @field_validator("map_tiles_url")
    @classmethod
    def _xyz_template(cls, value: str) -> str:
        missing = [k for k in ("{z}", "{x}", "{y}") if value and k not in value]
        if missing:
            raise ValueError(f"map_tiles_url must contain {{z}}, {{x}} and {{y}}; {', '.join(missing)} missing")
        return value


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address, IPv6 with or without brackets) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
