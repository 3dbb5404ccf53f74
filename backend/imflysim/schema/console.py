"""Console REST models: what ``/api/console/…`` accepts and returns (docs/console.md).

Every fan-out answers with a result per node (``results``), never all-or-nothing.
Mission items are MAVLink-shaped (``MISSION_ITEM_INT`` semantics, positions in
degrees and metres), as the autopilot stores them. Like the rest of ``schema/``, this
module is plain pydantic and must not import fastapi.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from imflysim.schema.api import NodeMavlink

MissionFormat = Literal["wpl", "plan", "csv"]
ParamFormat = Literal["params", "parm", "txt", "yaml"]
"""``params``: QGC/PX4 ``.params`` (tab separated: vehicle id, component id, name, value, type);
``parm``: ArduPilot's ``.parm`` / ``.param`` (``NAME VALUE`` or ``NAME,VALUE``, ``#`` comments);
``txt``: ``NAME=value`` lines; ``yaml``: a mapping ``NAME: value``."""
ParamTypeCode = Literal[1, 2, 3, 4, 5, 6, 9]
"""MAV_PARAM_TYPE: 1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 9 REAL32 (PX4 uses 6 and 9)."""
ParamName = Annotated[str, Field(min_length=1, max_length=16, pattern=r"^[A-Za-z0-9_]+$")]

LinkState = Literal["waiting", "connected", "lost"]
"""``waiting``: no heartbeat yet; ``connected``: a heartbeat within the last 3 s; ``lost``: heard before, silent now."""

CommandName = Literal[
    "arm", "disarm", "takeoff", "mission_start", "hold", "continue", "rtl", "land", "set_mode", "goto"
]

TIMEOUT_DOC = "Seconds of silence before a request is sent again (each exchange is retried `retries` times)."


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Response(BaseModel):
    model_config = ConfigDict(frozen=True)


class CampSelection(_Request):
    """Every node of one camp (as the scenario's camps name them, or an external node's)."""

    camp: str = Field(min_length=1, max_length=64)


MAX_SELECTION = 10_000
"""Node ids one request may name (docs/api.md, "Limits")."""
NodeSelection = (
    Annotated[list[Annotated[str, Field(min_length=1, max_length=64)]], Field(max_length=MAX_SELECTION)]
    | Literal["all"]
    | CampSelection
)
"""Node ids, ``"all"`` (every node the caller may see), or ``{"camp": name}``."""
FileName = Annotated[
    str | None, Field(max_length=255, description="Where the text came from (a file's name), for error messages")
]


# -- nodes -------------------------------------------------------------------------
class RadioInfo(_Response):
    """The node's telemetry radio as its ground radio reports it (SiK RADIO_STATUS, system 51), in dBm
    by SiK's scale (``dBm = register/1.9 − 127``, as QGroundControl shows it)."""

    rssi_dbm: float
    """What the ground radio hears from the node's radio."""
    remote_rssi_dbm: float
    """What the node's radio hears from the ground radio."""
    noise_dbm: float
    remote_noise_dbm: float
    margin_db: float
    """The weaker direction's signal above its noise: the link's quality (below ~10 dB packets start to go)."""
    txbuf_pct: int
    rxerrors: int
    age_s: float
    """Seconds since the ground radio last reported (about 1 Hz; it reports while the air link is down too)."""


class LinkInfo(_Response):
    state: LinkState
    address: str
    """``host:port`` the console talks to (a node's console port, 15060+i by default; an external one's as given)."""
    system_id: int | None
    """MAVLink system id (learned from the first heartbeat for external endpoints)."""
    heartbeat_age_s: float | None
    """Seconds since the last heartbeat; ``null`` before the first."""
    rx_messages: int
    rx_malformed: int
    tx_messages: int
    radio: RadioInfo | None = None
    """The ground link's radio figures, when a telemetry radio reports them (the data link modelled)."""


class Telemetry(_Response):
    """What the node's MAVLink stream last said; ``null`` until the message arrived."""

    mode: str | None = None
    """PX4 flight mode (``hold``, ``mission``, ``rtl``, …, docs/console.md), or ``px4:MAIN.SUB``."""
    armed: bool | None = None
    system_status: str | None = None
    landed: str | None = None
    vehicle_type: str | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    alt_rel_m: float | None = None
    """Altitude above home."""
    heading_deg: float | None = None
    groundspeed_mps: float | None = None
    airspeed_mps: float | None = None
    climb_mps: float | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    gps_fix_type: int | None = None
    """GPS_FIX_TYPE: 0–1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed."""
    satellites: int | None = None
    mission_current: int | None = None
    mission_count: int | None = None
    """Items in the node's mission (MISSION_CURRENT ``total``; 0 from senders that predate the field)."""
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_amsl_m: float | None = None
    messages: list[str] = []
    """Last STATUSTEXT messages, newest last."""


class ConsoleNode(_Response):
    node_id: str
    camp: str
    group: str = ""
    external: bool = False
    """Added by address (an external PX4 SITL or vehicle), not a node of the scenario."""
    link: LinkInfo
    telemetry: Telemetry
    shard: int | None = None
    """The shard host the node flies in (``GET /api/sim/workers``); ``null`` for an external endpoint."""
    shard_host: str | None = None
    """The machine its shard runs on."""
    host: str | None = None
    """The address its MAVLink endpoint answers on (``null``: external, or no endpoint)."""
    mavlink: NodeMavlink | None = None
    """Its MAVLink endpoint's ports (PX4 SITL layout) for QGroundControl and MAVSDK; ``null``: external."""


class ExternalNodeRequest(_Request):
    """Add an external MAVLink endpoint (e.g. a PX4 SITL instance) by address."""

    node_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$")]
    host: str = "127.0.0.1"
    port: int = Field(ge=1, le=65535)
    """The endpoint's UDP port to send to (PX4 SITL: its GCS port 18570+i)."""
    camp: str = "external"
    system_id: int | None = Field(None, ge=1, le=255)
    """Leave out to take the first autopilot heartbeat's system id."""


# -- parameters -------------------------------------------------------------------
class ParamPushRequest(_Request):
    nodes: NodeSelection
    params: dict[ParamName, float] = Field(min_length=1, max_length=MAX_SELECTION)
    """``{"MPC_XY_CRUISE": 8.0, …}``; integer parameters take whole numbers."""
    types: dict[ParamName, ParamTypeCode] = {}
    """The MAV_PARAM_TYPE a parameter has in its file (``ParamFile.types``). The PARAM_SET carries it; a node
    whose parameter has another type refuses it (``refused``, type mismatch — QGroundControl skips it too)."""
    read_back: bool = True
    """Read every value back by name after the set (the PARAM_VALUE echo is checked too)."""
    timeout_s: float = Field(0.5, gt=0, le=10, description=TIMEOUT_DOC)
    retries: int = Field(3, ge=0, le=10)

    @model_validator(mode="after")
    def _types_name_params(self) -> ParamPushRequest:
        stray = sorted(set(self.types) - set(self.params))
        if stray:
            raise ValueError(f"types names parameters that params does not: {', '.join(stray)}")
        return self


class ParamOutcome(_Response):
    name: str
    requested: float
    value: float | None
    """The node's value after the push (read back); ``null`` without an answer."""
    previous: float | None = None
    status: Literal["ok", "refused", "no_answer", "unknown"]
    """``refused``: the node kept ``value``; ``unknown``: the node has no such parameter."""
    message: str = ""


class NodeParamResult(_Response):
    node_id: str
    status: Literal["ok", "refused", "no_answer", "partial", "error"]
    """``ok``: every value verified; ``refused``/``partial``: some values were not taken; ``no_answer``: the node
    never answered."""
    message: str = ""
    params: list[ParamOutcome] = []
    elapsed_s: float = 0.0


class ParamPushResponse(_Response):
    results: list[NodeParamResult]
    ok_count: int
    elapsed_s: float


class ParamReadRequest(_Request):
    nodes: NodeSelection
    names: list[Annotated[str, Field(min_length=1, max_length=16)]] | None = Field(None, max_length=MAX_SELECTION)
    """Names to read; ``null`` reads every parameter (PARAM_REQUEST_LIST)."""
    timeout_s: float = Field(0.5, gt=0, le=10, description=TIMEOUT_DOC)
    retries: int = Field(3, ge=0, le=10)


class ParamValue(_Response):
    value: float
    type: Literal["int32", "float"]
    mav_type: int
    """The MAV_PARAM_TYPE the node reported (PX4: 6 INT32, 9 REAL32)."""


class NodeParamValues(_Response):
    node_id: str
    status: Literal["ok", "partial", "no_answer", "error"]
    message: str = ""
    values: dict[str, ParamValue] = {}


class ParamReadResponse(_Response):
    results: list[NodeParamValues]
    elapsed_s: float


class ParamFile(_Response):
    """A parsed parameter file: name → value, and name → MAV_PARAM_TYPE where the file says (``.params``)."""

    params: dict[str, float]
    types: dict[str, ParamTypeCode] = {}


class ParamFileRequest(_Request):
    format: ParamFormat
    content: str = Field(max_length=5_000_000)
    filename: FileName = None


class ParamExportRequest(_Request):
    format: ParamFormat
    params: dict[str, float]
    types: dict[str, ParamTypeCode] = {}
    """MAV_PARAM_TYPE per parameter, written as given in the ``params`` format's type column (a value its type
    cannot hold is refused); a parameter without one is written INT32 (6) when whole, else REAL32 (9)."""


# -- missions ----------------------------------------------------------------------
NAN_DOC = '``null``: NaN, MAVLink\'s "default / unchanged" (QGroundControl writes null for it too).'


class MissionItemModel(BaseModel):
    """One mission item (``MISSION_ITEM_INT`` semantics; ``seq`` is the list position)."""

    model_config = ConfigDict(extra="forbid")

    command: int = Field(16, ge=0, le=65535)
    """MAV_CMD: 16 waypoint, 22 takeoff, 17–19 loiter, 20 return, 21 land, 178 change speed, 177 jump."""
    frame: int = Field(3, ge=0, le=21)
    """MAV_FRAME: 3 global, altitude relative to home (default); 0 global AMSL; 2 mission (no position)."""
    param1: float | None = Field(0.0, description=NAN_DOC)
    param2: float | None = Field(0.0, description=NAN_DOC)
    param3: float | None = Field(0.0, description=NAN_DOC)
    param4: float | None = Field(0.0, description=NAN_DOC)
    lat_deg: float = Field(0.0, ge=-90, le=90)
    lon_deg: float = Field(0.0, ge=-180, le=180)
    alt_m: float | None = Field(
        0.0,
        description="Metres in the item's frame; " + NAN_DOC + " Only an item "
        "without a position (a camera command) may have it.",
    )
    autocontinue: bool = True

    @field_validator("param1", "param2", "param3", "param4", "alt_m")
    @classmethod
    def _finite_or_nan(cls, v: float | None) -> float:
        if v is None:
            return math.nan
        if math.isinf(v):
            raise ValueError("must be finite (null or NaN means 'default / unchanged' where MAVLink allows it)")
        return v


class HomePosition(BaseModel):
    """A planned home: WPL's seq 0, a ``.plan``'s ``plannedHomePosition``, a node's HOME_POSITION."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_amsl_m: float = Field(allow_inf_nan=False)


class NedOffset(_Request):
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0


class SlotOffset(_Request):
    """A formation slot in the leader's frame: ahead along the path, to the right, below."""

    forward_m: float = 0.0
    right_m: float = 0.0
    down_m: float = 0.0


class Formation(_Request):
    """Per-node offsets for one mission flown by many nodes.

    ``ned``: fixed north/east/down offsets. ``slots``: offsets in the leader's frame,
    turned with the path at every waypoint. ``pattern`` generates slots from the
    order of ``nodes`` (``line`` abreast, ``column`` in trail, ``wedge``, ``echelon``
    to the right) with ``spacing_m``; the first node flies the mission as given.
    Nodes without an offset fly the mission unchanged.
    """

    type: Literal["ned", "slots", "pattern"]
    offsets: dict[str, NedOffset] = {}
    slots: dict[str, SlotOffset] = {}
    pattern: Literal["line", "column", "wedge", "echelon"] = "line"
    spacing_m: float = Field(30.0, gt=0, le=10_000)


class MissionPushRequest(_Request):
    nodes: NodeSelection
    format: MissionFormat | None = None
    """With ``content``: the file's format."""
    content: str | None = Field(None, max_length=5_000_000)
    """The file's text (QGC WPL 110, QGC .plan, or CSV ``lat,lon,alt[,speed]``)."""
    items: list[MissionItemModel] | None = Field(None, max_length=2000)
    """Or the items themselves."""
    formation: Formation | None = None
    altitude_separation_m: float = Field(0.0, ge=-1000, le=1000)
    """Node k of ``nodes`` (0-based, in the order given) flies ``k × altitude_separation_m`` higher."""
    verify: bool = True
    """Download each node's mission after the upload and compare it item by item."""
    timeout_s: float = Field(0.5, gt=0, le=10, description=TIMEOUT_DOC)
    retries: int = Field(3, ge=0, le=10)


class NodeMissionResult(_Response):
    node_id: str
    status: Literal["ok", "refused", "no_answer", "mismatch", "error"]
    message: str = ""
    item_count: int = 0
    elapsed_s: float = 0.0


class MissionPushResponse(_Response):
    results: list[NodeMissionResult]
    ok_count: int
    item_count: int
    ignored: list[str] = []
    """What is not flown, said out loud: a .plan's geofence and rally points, a WPL seq-0 line that is not a
    waypoint, the items the nodes step over (camera, gimbal, land-start …)."""
    elapsed_s: float


class MissionFileRequest(_Request):
    format: MissionFormat
    content: str = Field(max_length=5_000_000)
    filename: FileName = None


class MissionFile(_Response):
    """A parsed mission file."""

    items: list[MissionItemModel]
    home: HomePosition | None = None
    """The file's planned home (WPL's seq 0, a .plan's plannedHomePosition); ``null`` when it has none (CSV)."""
    ignored: list[str] = []
    """What of the file is not flown (see ``MissionPushResponse.ignored``)."""


class MissionExportRequest(_Request):
    format: MissionFormat
    items: list[MissionItemModel] = Field(max_length=2000)
    home: HomePosition | None = None
    """Written as WPL's seq 0 / the .plan's plannedHomePosition; WPL and .plan are refused without one."""


class FileText(_Response):
    content: str
    filename: str


class NodeMission(_Response):
    node_id: str
    items: list[MissionItemModel]
    home: HomePosition | None = None
    """The node's home (HOME_POSITION), ``null`` until it has reported one."""


# -- commands ----------------------------------------------------------------------
class CommandRequest(_Request):
    """A command to many nodes. ``args`` per command (docs/console.md):

    - ``arm``/``disarm``: ``{"force": false}``
    - ``takeoff``: ``{"alt_rel_m": 30}`` (above home) or ``{"alt_amsl_m": …}``; none: MIS_TAKEOFF_ALT
    - ``mission_start``: ``{"first": 0}``
    - ``set_mode``: ``{"mode": "hold" | "mission" | "rtl" | "land" | "takeoff" | "posctl" | "offboard" | …}``
    - ``goto``: ``{"lat_deg": …, "lon_deg": …, "alt_amsl_m": … (optional), "speed_mps": … (optional)}``
    - ``hold``, ``continue`` (resume the mission), ``rtl``, ``land``: no arguments
    """

    nodes: NodeSelection
    command: CommandName
    args: dict[str, Any] = {}
    timeout_s: float = Field(0.5, gt=0, le=10, description=TIMEOUT_DOC)
    retries: int = Field(3, ge=0, le=10)


class NodeCommandResult(_Response):
    node_id: str
    status: Literal[
        "accepted", "denied", "temporarily_rejected", "unsupported", "failed", "in_progress", "no_answer", "error"
    ]
    ok: bool
    message: str = ""
    elapsed_s: float = 0.0


class CommandResponse(_Response):
    results: list[NodeCommandResult]
    ok_count: int
    elapsed_s: float


# -- the page's map -------------------------------------------------------------------
class MapConfig(_Response):
    """What the console page's map may show besides its offline grid."""

    tiles_url: str | None
    """An XYZ tile template (``{z}/{x}/{y}``), or ``null``: no online tiles."""
    attribution: str


# -- who am I -----------------------------------------------------------------------
class WhoAmI(_Response):
    role: Literal["admin", "operator", "observer"]
    camp: str | None
    """The operator's (or a camp observer's) camp; ``null`` for the referee/admin and an all-camps observer."""
    auth: bool
    """Whether tokens are configured (false: an open console on a loopback bind)."""
