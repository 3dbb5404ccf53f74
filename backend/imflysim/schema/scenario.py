"""The scenario schema: what a scenario YAML file (and ``PUT /api/scenario``) holds.

A scenario names its origin, time, physics rate, environment, camps and node groups.
Unknown fields are errors. Each node group carries its ``sensors`` block
(``schema/sensors.py``), its ``cameras`` (``schema/camera.py``), its ``onboard`` algorithm and
``formation`` (``schema/swarm.py``); the data link is the ``datalink`` section (``schema/datalink.py``),
the camps' weapons the ``engagement`` section (``schema/swarm.py``),
so the schema grows in one place. See docs/scenarios.md.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator, model_validator

from imflysim.schema.base import Strict as _Strict
from imflysim.schema.camera import CameraSpec, check_cameras
from imflysim.schema.datalink import DatalinkSpec
from imflysim.schema.px4 import AutopilotKind, Px4Spec
from imflysim.schema.sensors import EKF_MAX_GPS_LATENCY_S, GpsOutageZone, SensorsSpec
from imflysim.schema.swarm import EngagementSpec, FormationSpec, OnboardSpec
from imflysim.settings import check_distinct_tokens

_COLOR = re.compile(r"^#[0-9a-fA-F]{6}$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,47}$")


class Origin(_Strict):
    """Geodetic origin of the local frame; ``alt_m`` is the field elevation AMSL."""

    lat_deg: float = Field(ge=-89.0, le=89.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_m: float = Field(0.0, ge=-400.0, le=8000.0)


class Physics(_Strict):
    rate_hz: float = Field(120.0, ge=30.0, le=1000.0)
    """Fixed physics step rate (JSBSim dt = 1/rate_hz)."""
    snapshot_hz: float = Field(30.0, ge=1.0, le=120.0)
    """Rate at which node states are sampled into snapshots (and crash checks run)."""

    @model_validator(mode="after")
    def _divides(self) -> Physics:
        ratio = self.rate_hz / self.snapshot_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"snapshot_hz ({self.snapshot_hz}) must divide rate_hz ({self.rate_hz})")
        return self


class WindProfile(_Strict):
    """How the mean wind grows with height above the terrain: ``uniform``, the ``power_law``
    ``speed·(h/h_ref)^exponent`` (1/7 over open terrain: Hellmann; Counihan 1975) or the neutral ``log``
    law ``speed·ln(h/z0)/ln(h_ref/z0)`` (roughness z0: 0.03 m open grass, 0.5 m suburbs, 1 m and more cities)."""

    type: Literal["uniform", "power_law", "log"] = "uniform"
    reference_height_m: float = Field(10.0, gt=0.0, le=1000.0)
    """Where ``speed_mps`` is measured (10 m: the meteorological standard)."""
    exponent: float = Field(1.0 / 7.0, gt=0.0, le=1.0)
    roughness_m: float = Field(0.03, gt=0.0, le=5.0)


class Gusts(_Strict):
    """Discrete "1 − cos" gusts (MIL-F-8785C's discrete gust shape) along the mean wind: every
    ``interval_s`` a gust of ``amplitude_mps`` peak builds up and dies away over ``duration_s``; each node
    meets them at its own phase (from its seed). Random gusts are JSBSim's turbulence models."""

    amplitude_mps: float = Field(0.0, ge=0.0, le=40.0)
    duration_s: float = Field(3.0, gt=0.0, le=600.0)
    interval_s: float = Field(20.0, gt=0.0, le=3600.0)

    @model_validator(mode="after")
    def _fits(self) -> Gusts:
        if self.duration_s > self.interval_s:
            raise ValueError(f"duration_s ({self.duration_s}) must not exceed interval_s ({self.interval_s})")
        return self


class Wind(_Strict):
    speed_mps: float = Field(0.0, ge=0.0, le=40.0)
    """Mean wind at the profile's reference height."""
    from_deg: float = Field(0.0, ge=0.0, lt=360.0)
    """Direction the wind blows from (meteorological), degrees true."""
    profile: WindProfile = WindProfile()
    gusts: Gusts = Gusts()


class Turbulence(_Strict):
    type: Literal["none", "standard", "culp", "milspec", "tustin"] = "none"
    severity: Literal["none", "light", "moderate", "severe"] = "light"


WeatherPreset = Literal["calm", "breezy", "windy", "gusty", "storm"]
WEATHER_PRESETS: dict[str, dict] = {
    # Beaufort scale at 10 m (WMO): 3 gentle breeze 3.4–5.4 m/s, 5 fresh breeze 8.0–10.7, 7 near gale 13.9–17.1
    "calm": {"wind": {"speed_mps": 0.0}, "turbulence": {"type": "none"}},
    "breezy": {
        "wind": {"speed_mps": 4.0, "profile": {"type": "power_law"}},
        "turbulence": {"type": "milspec", "severity": "light"},
    },
    "windy": {
        "wind": {"speed_mps": 9.0, "profile": {"type": "power_law"}},
        "turbulence": {"type": "milspec", "severity": "moderate"},
    },
    "gusty": {
        "wind": {
            "speed_mps": 7.0,
            "profile": {"type": "power_law"},
            "gusts": {"amplitude_mps": 5.0, "duration_s": 3.0, "interval_s": 20.0},
        },
        "turbulence": {"type": "milspec", "severity": "moderate"},
    },
    "storm": {
        "wind": {
            "speed_mps": 15.0,
            "profile": {"type": "power_law"},
            "gusts": {"amplitude_mps": 10.0, "duration_s": 4.0, "interval_s": 15.0},
        },
        "turbulence": {"type": "milspec", "severity": "severe"},
    },
}
"""What ``environment.weather`` sets at once: the wind (with its profile and gusts) and the turbulence. Fields
given next to a preset override it (``weather: windy`` with ``wind: {from_deg: 270}`` blows from the west)."""


class MapImage(_Strict):
    """An optional ground image (for the referee): a file under scenarios/ and its size."""

    image: str
    width_m: float = Field(gt=0)
    height_m: float = Field(gt=0)


class Offset(_Strict):
    """A position in the local NED frame about the scenario origin, metres."""

    north_m: float = 0.0
    east_m: float = 0.0


class TerrainSpec(_Strict):
    """A heightmap under every node (physics/terrain.py): a ``file`` (NumPy ``.npy``, or a greyscale PNG whose
    top row is the northern edge) or an inline ``grid`` (rows from south to north, columns west to east), in
    metres above the field elevation (times ``scale_m``), ``resolution_m`` apart, its south-west post at
    ``south_west`` in the scenario's local frame. A GeoTIFF DEM (``.tif``, elevations AMSL) is georeferenced:
    it is resampled at ``resolution_m`` into a ``size_m`` square about the scenario origin."""

    file: str | None = None
    grid: list[list[float]] | None = None
    resolution_m: float = Field(gt=0.0, le=10_000.0)
    south_west: Offset = Offset()
    scale_m: float = Field(1.0, gt=0.0, le=10_000.0)
    """Metres per unit of the file's values (a PNG's 0–255)."""
    size_m: float | None = Field(None, gt=0.0, le=1_000_000.0)
    """GeoTIFF only: the side of the square resampled about the origin (default: the largest inside the DEM)."""

    @model_validator(mode="after")
    def _one_source(self) -> TerrainSpec:
        if (self.file is None) == (self.grid is None):
            raise ValueError("give exactly one of file or grid")
        if self.grid is not None:
            widths = {len(row) for row in self.grid}
            if len(self.grid) < 2 or len(widths) != 1 or min(widths) < 2:
                raise ValueError("grid must be at least 2 rows of the same length (at least 2)")
        return self


class EnvironmentSpec(_Strict):
    weather: WeatherPreset | None = None
    """A preset for wind, gusts and turbulence at once (:data:`WEATHER_PRESETS`); explicit fields override."""
    wind: Wind = Wind()
    turbulence: Turbulence = Turbulence()
    terrain_elevation_m: float | None = None
    """Flat terrain height AMSL; defaults to the origin's ``alt_m``."""
    map: MapImage | None = None
    terrain: TerrainSpec | None = None
    """A heightmap under the nodes (the flat ``terrain_elevation_m`` is its base); docs/scenarios.md."""
    gps_outage_zones: list[GpsOutageZone] = Field(default_factory=list)
    """Where GPS receivers have no fix (urban canyon, jamming); see docs/sensors.md."""

    @model_validator(mode="before")
    @classmethod
    def _apply_weather(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("weather") is None:
            return data
        preset = WEATHER_PRESETS.get(data["weather"])
        if preset is None:
            return data  # the Literal reports the bad name
        return _merged(preset, data)


def _merged(base: dict, over: dict) -> dict:
    """``over`` laid on ``base``, mappings merged key by key."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


class Camp(_Strict):
    name: Annotated[str, Field(pattern=_NAME.pattern)]
    color: str = "#3070ff"

    @field_validator("color")
    @classmethod
    def _hex(cls, v: str) -> str:
        if not _COLOR.match(v):
            raise ValueError(f"colour {v!r} is not #rrggbb")
        return v.lower()


LayoutKind = Literal["line", "column", "grid", "circle", "diamond", "echelon", "wedge"]


class Layout(_Strict):
    """How a group's nodes are placed about ``center`` (see sim/layout.py)."""

    type: LayoutKind = "line"
    spacing_m: float = Field(30.0, gt=0.0, le=10_000.0)
    center: Offset = Offset()


MissionCommand = Literal[
    "takeoff", "waypoint", "loiter_unlim", "loiter_time", "loiter_turns", "rtl", "land", "change_speed", "jump", "delay"
]
_NEEDS_POSITION = {"waypoint", "loiter_unlim", "loiter_time", "loiter_turns"}


class MissionItemSpec(_Strict):
    """One inline mission item (see docs/autopilot.md). Positions are either ``lat_deg``/``lon_deg``
    or ``north_m``/``east_m`` about the scenario origin; ``alt_m`` is above home unless
    ``alt_frame`` says ``amsl`` or ``terrain``."""

    command: MissionCommand
    lat_deg: float | None = Field(None, ge=-90.0, le=90.0)
    lon_deg: float | None = Field(None, ge=-180.0, le=180.0)
    north_m: float | None = None
    east_m: float | None = None
    alt_m: float | None = Field(None, ge=-500.0, le=10_000.0)
    alt_frame: Literal["relative", "amsl", "terrain"] = "relative"
    acceptance_m: float | None = Field(None, gt=0.0, le=1000.0)
    """Waypoint acceptance radius (MAVLink param2); default NAV_ACC_RAD."""
    hold_s: float | None = Field(None, ge=0.0, le=3600.0)
    """Waypoint hold time (param1)."""
    time_s: float | None = Field(None, ge=0.0, le=36_000.0)
    """loiter_time duration, delay duration."""
    turns: float | None = Field(None, gt=0.0, le=1000.0)
    radius_m: float | None = Field(None, ge=-10_000.0, le=10_000.0)
    """Loiter radius (negative: counter-clockwise); default NAV_LOITER_RAD."""
    speed_mps: float | None = Field(None, gt=0.0, le=100.0)
    to: int | None = Field(None, ge=0)
    """jump: index of the target item in this list."""
    repeat: int | None = Field(None, ge=-1, le=10_000)
    """jump: how many times (-1 forever)."""

    @model_validator(mode="after")
    def _consistent(self) -> MissionItemSpec:
        has_ll = self.lat_deg is not None or self.lon_deg is not None
        has_ne = self.north_m is not None or self.east_m is not None
        if has_ll and has_ne:
            raise ValueError("give either lat_deg/lon_deg or north_m/east_m, not both")
        if has_ll and (self.lat_deg is None or self.lon_deg is None):
            raise ValueError("lat_deg and lon_deg go together")
        if self.command in _NEEDS_POSITION and not (has_ll or has_ne):
            raise ValueError(f"{self.command} needs a position (lat_deg/lon_deg or north_m/east_m)")
        if self.command in _NEEDS_POSITION | {"takeoff"} and self.alt_m is None:
            raise ValueError(f"{self.command} needs alt_m")
        if self.command == "loiter_time" and self.time_s is None:
            raise ValueError("loiter_time needs time_s")
        if self.command == "delay" and self.time_s is None:
            raise ValueError("delay needs time_s")
        if self.command == "loiter_turns" and self.turns is None:
            raise ValueError("loiter_turns needs turns")
        if self.command == "change_speed" and self.speed_mps is None:
            raise ValueError("change_speed needs speed_mps")
        if self.command == "jump" and self.to is None:
            raise ValueError("jump needs to (the index of the target item)")
        return self


class MissionSpec(_Strict):
    """A node group's mission: inline ``items`` or a ``file`` (QGC WPL 110 or .plan, relative
    to the scenario file's directory), and whether to arm, take off and fly it at start."""

    items: list[MissionItemSpec] | None = None
    file: str | None = None
    autostart: bool = True
    formation: bool = True
    """Each node flies the mission shifted by its offset from the group's layout centre
    (keeps the formation); false: every node flies the same waypoints."""
    params: dict[str, float] = Field(default_factory=dict)
    """PX4 parameters set on every node of the group before the mission starts."""

    @model_validator(mode="after")
    def _one_source(self) -> MissionSpec:
        if (self.items is None) == (self.file is None):
            raise ValueError("give exactly one of items or file")
        if self.items is not None:
            if not self.items:
                raise ValueError("items is empty")
            for k, it in enumerate(self.items):
                if it.command == "jump" and it.to is not None:  # (an item without ``to`` is refused above)
                    if it.to >= len(self.items):
                        raise ValueError(f"items[{k}]: jump target {it.to} does not exist (0..{len(self.items) - 1})")
                    if it.to == k:
                        raise ValueError(f"items[{k}]: jump to itself")
        return self


class NodeGroup(_Strict):
    name: Annotated[str, Field(pattern=_NAME.pattern)]
    count: int = Field(1, ge=1, le=5000)
    model: str
    camp: str
    layout: Layout = Layout()
    positions: list[Offset] | None = None
    """Explicit positions (one per node); overrides ``layout``."""
    altitude_m: float = Field(100.0, ge=0.0, le=10_000.0)
    """Start altitude above ground; 0 starts on the ground."""
    heading_deg: float = Field(0.0, ge=0.0, lt=360.0)
    airspeed_mps: float | None = Field(None, ge=0.0, le=300.0)
    """Start airspeed (fixed wing); defaults to the model's cruise airspeed."""
    trim: bool = True
    """Start airborne nodes trimmed (fixed wing: JSBSim trim; multicopter: hover)."""
    link: Literal["sil", "hil"] = "sil"
    """Software or hardware in the loop (``hil``: PX4 on a flight controller over ``px4.serial_port``)."""
    mission: MissionSpec | None = None
    """A mission the group's autopilots fly (see docs/autopilot.md)."""
    autopilot: AutopilotKind = AutopilotKind.BUILTIN
    """Who flies the nodes: ``builtin`` (the IMFlySim autopilot, when the model carries it; ``true``),
    ``px4`` (real PX4 firmware in the loop, docs/px4.md) or ``none`` (``false``: bare JSBSim from the
    trimmed start, actuators only from the API: replays, validation)."""
    px4: Px4Spec | None = None
    """How the PX4 instances of an ``autopilot: px4`` group run (defaults when left out)."""
    sensors: SensorsSpec = SensorsSpec()
    """The group's sensor models and scheduled sensor failures (docs/sensors.md)."""
    estimator: Literal["ekf", "truth"] = "ekf"
    """What the autopilots fly on: ``ekf`` (the navigation EKF on this group's sensors, as PX4's
    EKF2) or ``truth`` (the simulated state, for experiments); docs/autopilot.md."""
    cameras: list[CameraSpec] = Field(default_factory=list, max_length=2)
    """The cameras every node of the group carries, at most one ``eo`` and one ``ir`` (docs/camera.md)."""
    onboard: OnboardSpec | None = None
    """The algorithm every node's companion computer runs (docs/swarm.md)."""
    formation: FormationSpec | None = None
    """The formation the group flies (docs/swarm.md); without ``onboard`` the nodes run the formation follower."""

    @field_validator("autopilot", mode="before")
    @classmethod
    def _autopilot_kind(cls, v: Any) -> Any:
        return AutopilotKind.parse(v)

    @field_validator("cameras")
    @classmethod
    def _one_camera_per_kind(cls, v: list[CameraSpec]) -> list[CameraSpec]:
        check_cameras(v)
        return v

    def node_ids(self) -> list[str]:
        """Ids of this group's nodes: ``<name>-1 … <name>-n``, or the name for one node."""
        return [f"{self.name}-{k + 1}" for k in range(self.count)] if self.count > 1 else [self.name]

    @model_validator(mode="after")
    def _positions_match(self) -> NodeGroup:
        if self.positions is not None and len(self.positions) != self.count:
            raise ValueError(f"positions has {len(self.positions)} entries but count is {self.count}")
        serial = self.autopilot is AutopilotKind.PX4 and self.px4 is not None and self.px4.serial_port is not None
        if self.link == "hil" and not serial:
            raise ValueError(
                "link 'hil' needs autopilot: px4 with px4.serial_port (a flight controller in HITL "
                "mode, docs/px4.md); use 'sil'"
            )
        if serial and self.link != "hil":
            raise ValueError("px4.serial_port is HITL: set link: hil")
        if serial and self.count != 1:
            raise ValueError(f"px4.serial_port connects one flight controller; this group has count {self.count}")
        if self.mission is not None and self.autopilot is AutopilotKind.NONE:
            raise ValueError("a mission needs the autopilot (autopilot: none flies without one)")
        if self.mission is not None and self.autopilot is AutopilotKind.PX4:
            raise ValueError(
                "mission: a PX4 group gets its missions from a ground station over MAVLink "
                "(the console, QGroundControl, MAVSDK); leave the scenario's mission out"
            )
        if self.px4 is not None and self.autopilot is not AutopilotKind.PX4:
            raise ValueError(
                f"px4: settings are given but autopilot is {self.autopilot.value!r}; "
                "set autopilot: px4 or drop the px4 block"
            )
        if self.estimator == "ekf" and self.autopilot is AutopilotKind.BUILTIN:
            off = [name for name in ("gps", "imu", "baro", "mag") if not getattr(self.sensors, name).enabled]
            if off:
                raise ValueError(
                    f"estimator 'ekf' needs the GPS, IMU, barometer and magnetometer; "
                    f"sensors.{', sensors.'.join(off)} disabled (or set estimator: truth)"
                )
            if self.sensors.gps.latency_s > EKF_MAX_GPS_LATENCY_S:
                raise ValueError(
                    f"sensors.gps.latency_s {self.sensors.gps.latency_s} s is longer than the EKF's "
                    f"delayed-state buffer compensates ({EKF_MAX_GPS_LATENCY_S} s); "
                    f"shorten it or set estimator: truth"
                )
        ids = self.node_ids()
        if self.formation is not None:
            if self.count < 2:
                raise ValueError("formation: a formation needs at least two nodes")
            if not self.autopilot:
                raise ValueError("formation: a formation needs the autopilot (autopilot: false flies without one)")
            problems = self.formation.check_group(ids)
            if problems:
                raise ValueError("; ".join(f"formation.{path}: {msg}" for path, msg in problems))
        if self.onboard is not None and not self.autopilot:
            raise ValueError("onboard: an onboard algorithm flies through the autopilot (autopilot: false has none)")
        for k, failure in enumerate(self.sensors.failures):
            unknown = [n for n in failure.nodes or [] if n not in ids]
            if unknown:
                raise ValueError(
                    f"sensors.failures[{k}].nodes: {unknown} are not nodes of group {self.name!r} "
                    f"({ids[0]} … {ids[-1]})"
                )
        return self


class Access(_Strict):
    """Access tokens this scenario brings, added to the settings' own (docs/api.md, "Who may do what").

    Never sent back: ``GET /api/scenario`` and every other dump of a scenario leave this section out,
    and no message names a token."""

    admin_token: SecretStr | None = None
    operator_tokens: dict[str, SecretStr] = {}
    """Camp → the token of that camp's operator."""
    observer_token: SecretStr | None = None
    """Reads every camp."""
    observer_tokens: dict[str, SecretStr] = {}
    """Camp → a read-only token for that camp."""

    def tokens(self) -> list[tuple[str, SecretStr]]:
        """Every token with the field that holds it (``operator_tokens.red``)."""
        out = [
            (name, t)
            for name, t in (("admin_token", self.admin_token), ("observer_token", self.observer_token))
            if t is not None
        ]
        out += [(f"operator_tokens.{camp}", t) for camp, t in self.operator_tokens.items()]
        out += [(f"observer_tokens.{camp}", t) for camp, t in self.observer_tokens.items()]
        return out

    def secret_data(self) -> dict:
        """The section as plain data with the tokens in clear (to carry it into an edited copy of the scenario)."""

        def clear(t: SecretStr | None) -> str | None:
            return None if t is None else t.get_secret_value()

        return {
            "admin_token": clear(self.admin_token),
            "observer_token": clear(self.observer_token),
            "operator_tokens": {c: clear(t) for c, t in self.operator_tokens.items()},
            "observer_tokens": {c: clear(t) for c, t in self.observer_tokens.items()},
        }

    @model_validator(mode="after")
    def _distinct(self) -> Access:
        check_distinct_tokens(self.tokens())
        return self


class MavlinkSigning(_Strict):
    """MAVLink 2 message signing keys for the scenario's nodes (docs/mavlink.md, "Message signing").

    A node with a key signs what it sends and refuses unsigned commands; a node without one
    signs nothing and accepts everything (the default, as PX4 without a key). Each key is 64 hex
    digits (the 32 bytes themselves) or a passphrase (its SHA-256 is the key, as QGroundControl
    and MAVProxy derive one). The most specific key wins: ``nodes``, then ``groups``, then
    ``camps``, then ``key``; at one level the scenario's before the settings'. Never sent back:
    every dump of a scenario leaves this section out, and no message names a key."""

    key: SecretStr | None = None
    """Every node's key."""
    camps: dict[str, SecretStr] = {}
    """Camp → the key of its nodes."""
    groups: dict[str, SecretStr] = {}
    """Group → the key of its nodes."""
    nodes: dict[str, SecretStr] = {}
    """Node id → its key."""

    def keys(self) -> list[tuple[str, SecretStr]]:
        """Every key with the field that holds it (``camps.red``)."""
        out = [("key", self.key)] if self.key is not None else []
        for table in ("camps", "groups", "nodes"):
            out += [(f"{table}.{name}", k) for name, k in getattr(self, table).items()]
        return out

    def secret_data(self) -> dict:
        """The section as plain data with the keys in clear (to carry it into an edited copy of the scenario)."""
        clear = {
            table: {n: k.get_secret_value() for n, k in getattr(self, table).items()}
            for table in ("camps", "groups", "nodes")
        }
        return {"key": None if self.key is None else self.key.get_secret_value(), **clear}

    @model_validator(mode="after")
    def _not_blank(self) -> MavlinkSigning:
        for name, key in self.keys():
            if not key.get_secret_value().strip():  # never the key itself in a message
                raise ValueError(f"{name} is empty: give 64 hex digits or a passphrase, or leave it out")
        return self


class Scenario(_Strict):
    name: Annotated[str, Field(pattern=_NAME.pattern)]
    description: str = ""
    seed: int = Field(0, ge=0, le=2**31 - 1)
    origin: Origin
    start_time: datetime = datetime(2025, 6, 1, 10, 0, tzinfo=UTC)
    """Simulated wall-clock time at t = 0 (UTC); used by sensors (sun, geomagnetism)."""
    physics: Physics = Physics()
    environment: EnvironmentSpec = EnvironmentSpec()
    camps: list[Camp] = Field(min_length=1)
    groups: list[NodeGroup] = Field(min_length=1)
    sensors: None = None
    """Was the reserved top-level section; sensors are per group now (``groups[i].sensors``)."""
    datalink: DatalinkSpec | None = None
    """The radio links between nodes and to ground stations (docs/datalink.md); ``null``: ideal links."""
    engagement: EngagementSpec | None = None
    """Weapons and how engagements between camps are judged (docs/swarm.md); ``null``: no engagements."""
    access: Access | None = Field(None, exclude=True)
    """Access tokens for this scenario (never serialised; see :class:`Access`)."""
    mavlink_signing: MavlinkSigning | None = Field(None, exclude=True)
    """MAVLink signing keys of the nodes (never serialised; see :class:`MavlinkSigning`)."""

    @field_validator("sensors", mode="before")
    @classmethod
    def _sensors_belong_to_groups(cls, v: Any) -> None:
        if v is not None:
            raise ValueError(
                "sensors are configured per node group: move this block to groups[i].sensors (docs/sensors.md)"
            )
        return None

    @field_validator("start_time")
    @classmethod
    def _utc(cls, v: datetime) -> datetime:
        return v if v.tzinfo else v.replace(tzinfo=UTC)

    @model_validator(mode="after")
    def _references(self) -> Scenario:
        camps = [c.name for c in self.camps]
        if len(set(camps)) != len(camps):
            raise ValueError(f"camp names must be unique: {camps}")
        groups = [g.name for g in self.groups]
        if len(set(groups)) != len(groups):
            raise ValueError(f"group names must be unique: {groups}")
        for g in self.groups:
            if g.camp not in camps:
                raise ValueError(f"group {g.name!r} names camp {g.camp!r}, which is not in camps {camps}")
        if self.access is not None:
            for section in ("operator_tokens", "observer_tokens"):
                for camp in getattr(self.access, section):
                    if camp not in camps:
                        raise ValueError(f"access.{section} names camp {camp!r}, which is not in camps {camps}")
        ids = [i for g in self.groups for i in g.node_ids()]
        if len(set(ids)) != len(ids):
            dupes = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"node ids collide: {dupes}; give the groups distinct names")
        if self.engagement is not None:
            problems = self.engagement.check_camps(camps)
            if problems:
                raise ValueError("; ".join(problems))
        if self.mavlink_signing is not None:
            names = {"camps": camps, "groups": groups, "nodes": ids}
            for table, known in names.items():
                unknown = sorted(set(getattr(self.mavlink_signing, table)) - set(known))
                if unknown:
                    raise ValueError(f"mavlink_signing.{table} names {unknown}, which are not {table} of this scenario")
        if self.datalink is not None:
            problems = self.datalink.check_references(camps, {g.name: g.camp for g in self.groups})
            if problems:
                raise ValueError("; ".join(problems))
        return self

    @property
    def node_count(self) -> int:
        return sum(g.count for g in self.groups)

    @property
    def terrain_elevation_m(self) -> float:
        env = self.environment.terrain_elevation_m
        return self.origin.alt_m if env is None else env
