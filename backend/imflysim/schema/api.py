"""REST and WebSocket models: the bodies ``/api`` accepts and returns (docs/api.md).

Models are split by direction where it matters: requests (``SpeedRequest``) are
strict, responses mirror what the runtime and :class:`~imflysim.sim.snapshot.Snapshot`
produce, in SI units with the unit in each name. The stream's binary frames are
described in docs/stream.md; its JSON node table is :class:`StreamNodeTable`.
This module must not import fastapi (ARCHITECTURE.md): the schema is plain pydantic.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr

from imflysim.schema.px4 import RC_CHANNELS_MAX, RC_PULSE_MAX_US, RC_PULSE_MIN_US
from imflysim.schema.scenario import Scenario, Turbulence, WeatherPreset, Wind

RunStateName = Literal["ready", "running", "paused"]
NodeStatusName = Literal["active", "crashed", "lost"]

SPEED_MIN = 0.01
SPEED_MAX = 1000.0


class _Response(BaseModel):
    model_config = ConfigDict(frozen=True)


# -- errors -------------------------------------------------------------------------
class ErrorResponse(_Response):
    """Every error except an invalid scenario: ``{"detail": "what went wrong"}``."""

    detail: str


class Problem(_Response):
    path: str
    """Where in the scenario, e.g. ``groups[0].model``; empty for the whole document."""
    message: str


class ScenarioProblems(_Response):
    source: str
    """The file name, or ``<request>`` for a request body."""
    problems: list[Problem]


class ScenarioErrorResponse(_Response):
    """An invalid scenario (422): what is wrong and where; nothing was changed."""

    detail: ScenarioProblems


# -- health -------------------------------------------------------------------------
class Health(_Response):
    status: Literal["ok"] = "ok"
    version: str


# -- session ------------------------------------------------------------------------
class SessionRequest(BaseModel):
    """``POST /api/session``: sign in with a token (the answer sets the browser's cookie)."""

    model_config = ConfigDict(extra="forbid")

    token: SecretStr = Field(min_length=1, max_length=1024)


# -- simulation ---------------------------------------------------------------------
class ReplayInfo(_Response):
    """The recorded run a replay server plays."""

    run: str
    """The run folder's name."""
    first_time_s: float
    last_time_s: float
    """Simulated time of the recording's first and last snapshot (``POST /api/sim/seek`` takes times in between)."""


class SimStatus(_Response):
    """The simulation's state (``GET /api/sim`` and every control action)."""

    mode: Literal["live", "replay"] = "live"
    """``replay``: the server plays a recorded run (``imflysim replay``); nothing can change it."""
    recording: str | None = None
    """The run folder being recorded now (``null``: not recording, or no run open yet)."""
    replay: ReplayInfo | None = None
    state: RunStateName
    scenario: str
    """Name of the loaded scenario."""
    time_s: float
    """Simulated time since the last reset."""
    frame: int
    """Physics frames since the last reset."""
    speed: float | None
    """Real-time multiplier setting; ``null`` means as fast as possible."""
    achieved_rtf: float
    """Simulated seconds per wall second, measured over the last couple of seconds (0 unless running)."""
    node_count: int
    crashed_count: int
    physics_rate_hz: float
    error: str | None = None
    """Set when a physics step failed (the simulation was paused)."""


class SeekRequest(BaseModel):
    """``{"time_s": 12.5}``: show a replayed run at that simulated time."""

    model_config = ConfigDict(extra="forbid")

    time_s: float = Field(allow_inf_nan=False)


class SpeedRequest(BaseModel):
    """``{"speed": 2.0}`` for ×2 real time, ``{"speed": "max"}`` or ``{"speed": null}`` for as fast as possible."""

    model_config = ConfigDict(extra="forbid")

    speed: Annotated[float, Field(strict=True, ge=SPEED_MIN, le=SPEED_MAX, allow_inf_nan=False)] | Literal["max"] | None

    @property
    def multiplier(self) -> float | None:
        return None if self.speed == "max" else self.speed


# -- scenarios ----------------------------------------------------------------------
class ScenarioApplied(_Response):
    """The scenario now loaded and the (reset) simulation status."""

    scenario: Scenario
    status: SimStatus


class ScenarioFileInfo(_Response):
    """One shipped scenario file under the scenarios directory."""

    file: str
    """File name to pass as ``PUT /api/scenario?file=``."""
    name: str | None = None
    description: str = ""
    node_count: int | None = None
    valid: bool
    error: str | None = None
    """Why the file does not load (when ``valid`` is false)."""


# -- nodes --------------------------------------------------------------------------
class NodeInfoModel(_Response):
    """Static facts about a node."""

    node_id: str
    index: int
    """0-based node index; MAVLink system id is ``index + 1``."""
    group: str
    camp: str
    color: str
    """Camp colour, ``#rrggbb``."""
    model: str
    vehicle_type: str
    link: str
    """``sil`` or ``hil``."""
    flown_by: Literal["builtin", "px4", "none"]
    """What flies it: the built-in autopilot, real PX4 (SITL, or a flight controller when ``link`` is ``hil``:
    the referee's SIL/HIL column), or nothing (``autopilot: none``, or a stock model without the inner loops)."""
    control_names: list[str]


class CompactState(_Response):
    """The few state values a node list shows."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_agl_m: float
    heading_deg: float
    groundspeed_mps: float
    airspeed_mps: float
    vel_d_mps: float


class NodeMavlink(_Response):
    """The node's MAVLink endpoint (PX4 SITL port layout, docs/mavlink.md)."""

    system_id: int
    gcs_local_port: int
    """The node sends its GCS stream from this UDP port (answers the first client that talks to it)."""
    gcs_remote_port: int
    """… to this one (QGroundControl listens on 14550)."""
    offboard_local_port: int
    offboard_remote_port: int
    """MAVSDK / offboard scripts listen here (``udpin://0.0.0.0:14540`` for node 0)."""


class NodeSummary(NodeInfoModel):
    status: NodeStatusName
    state: CompactState
    mode: str | None = None
    """Autopilot flight mode (``null``: no autopilot)."""
    armed: bool | None = None
    shard: int | None = None
    """The shard host it flies in (``GET /api/sim/workers``; ``null`` on a replay)."""
    shard_host: str | None = None
    """The machine its shard runs on."""
    host: str | None = None
    """The address its MAVLink endpoint answers on (``null``: no endpoint)."""
    mavlink: NodeMavlink | None = None
    """Its MAVLink ports and system id (``null``: no endpoint: no autopilot, or MAVLink disabled)."""


class EulerRad(_Response):
    roll: float
    pitch: float
    yaw: float


class NodeState(_Response):
    """One node's full state (mirrors ``Snapshot.node_state``; a test keeps them equal)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_agl_m: float
    position_ned_m: list[float]
    """Local NED position about the scenario origin."""
    vel_ned_mps: list[float]
    quat_wxyz: list[float]
    """Body (FRD) → NED attitude, w first."""
    euler_rad: EulerRad
    heading_deg: float
    body_rates_radps: list[float]
    airspeed_mps: float
    """Calibrated airspeed."""
    true_airspeed_mps: float
    groundspeed_mps: float
    on_ground: bool
    controls: dict[str, float]
    status: NodeStatusName
    crash_reason: str


class NodeAutopilot(_Response):
    """The node's autopilot as of the snapshot (PX4 flight mode names in lower case)."""

    mode: str
    armed: bool
    landed: bool
    mission_current: int
    """Index of the mission item being flown."""
    mission_count: int
    battery_pct: float


class GpsReading(_Response):
    """The latest delivered GPS fix (``null`` position and accuracy without a fix)."""

    time_s: float | None
    """When it was delivered (simulated time; ``null``: none yet)."""
    lat_deg: float | None
    lon_deg: float | None
    alt_amsl_m: float | None
    vel_ned_mps: list[float | None]
    fix_type: int
    """0 no fix, 3 3D fix (u-blox / PX4 numbering)."""
    satellites: int
    eph_m: float | None
    epv_m: float | None
    hdop: float | None
    vdop: float | None


class ImuReading(_Response):
    time_s: float | None
    accel_time_s: float | None
    gyro_time_s: float | None
    accel_body_mps2: list[float | None]
    """Specific force, body FRD."""
    gyro_body_radps: list[float | None]


class BaroReading(_Response):
    time_s: float | None
    pressure_pa: float | None
    temperature_c: float | None
    alt_m: float | None
    """Standard-atmosphere pressure altitude."""


class MagReading(_Response):
    time_s: float | None
    field_body_gauss: list[float | None]
    field_ned_gauss: list[float | None]
    """The IGRF-14 field at the node the reading came from (NED)."""


class AirspeedReading(_Response):
    time_s: float | None
    diff_pressure_pa: float | None
    indicated_airspeed_mps: float | None


class RangefinderReading(_Response):
    time_s: float | None
    distance_m: float | None
    valid: bool


class EstimateReading(_Response):
    """What the autopilot flies on (``source`` ``ekf``, or ``truth`` for ``estimator: truth``)."""

    time_s: float
    source: str
    lat_deg: float | None
    lon_deg: float | None
    alt_amsl_m: float | None
    vel_ned_mps: list[float | None]
    euler_deg: list[float | None]
    """Roll, pitch, yaw."""
    converged: bool
    position_valid: bool


class NodeSensors(_Response):
    """The latest sample of each of a node's sensors (``null``: not fitted) and its estimate."""

    node_id: str
    time_s: float
    """The snapshot's simulated time."""
    gps: GpsReading | None = None
    imu: ImuReading | None = None
    baro: BaroReading | None = None
    mag: MagReading | None = None
    airspeed: AirspeedReading | None = None
    rangefinder: RangefinderReading | None = None
    estimate: EstimateReading | None = None


class NodeDetail(NodeInfoModel):
    status: NodeStatusName
    frame: int
    """The snapshot frame the state belongs to."""
    state: NodeState
    autopilot: NodeAutopilot | None = None
    """``null`` for models without the IMFlySim autopilot (stock JSBSim models)."""
    mavlink: NodeMavlink | None = None
    """``null`` when the node has no MAVLink endpoint (no autopilot, or MAVLink disabled)."""


# -- stream -------------------------------------------------------------------------
class StreamNode(_Response):
    """One row of the stream's node table; row order = column order in binary frames."""

    index: int
    node_id: str
    group: str
    camp: str
    color: str
    model: str
    vehicle_type: str
    link: str


class StreamCamp(_Response):
    name: str
    color: str


class StreamOrigin(_Response):
    lat_deg: float
    lon_deg: float
    alt_m: float


class StreamNodeTable(_Response):
    """The JSON text message sent first on ``/api/stream`` and whenever the node set changes."""

    type: Literal["nodes"] = "nodes"
    format_version: int
    """Binary frame format version (header field ``version``)."""
    table_id: int
    """Frames carry this id; a frame belongs to the table with the same id."""
    hz: float
    """The frame rate this connection gets (after clamping)."""
    scenario: str
    origin: StreamOrigin
    """Origin of the local NED frame of ``north_m``/``east_m``/``down_m``."""
    fields_f64: list[str]
    """float64 columns, in order, each ``node_count`` values."""
    fields: list[str]
    """float32 columns, in order, each ``node_count`` values."""
    camps: list[StreamCamp]
    nodes: list[StreamNode]


# -- recordings ---------------------------------------------------------------------
class RecordingSummary(_Response):
    """One run folder (``GET /api/recordings``)."""

    name: str
    scenario: str
    seed: int
    state: Literal["recording", "complete", "interrupted"]
    """``interrupted``: the server that wrote it stopped without closing it (killed); its files are still readable."""
    started_unix_s: float
    ended_unix_s: float | None
    duration_s: float
    """Simulated seconds recorded."""
    node_count: int
    size_bytes: int
    tlog: bool
    """Whether it holds a MAVLink tlog per node."""


class RecordingList(_Response):
    """The server's recordings, newest first."""

    recording: bool
    """Whether this server records its runs (``imflysim serve --record``)."""
    runs: list[RecordingSummary]


# -- RC input to PX4 nodes -----------------------------------------------------------
class RcRequest(BaseModel):
    """``PUT /api/nodes/{id}/rc``: the pulse widths (µs, channel 1 first) of a PX4 node's RC transmitter
    (``px4.rc``), as many as it has; they go to PX4 as RC_CHANNELS from the next frame on."""

    model_config = {"extra": "forbid"}
    channels: list[Annotated[int, Field(ge=RC_PULSE_MIN_US, le=RC_PULSE_MAX_US)]] = Field(
        min_length=1, max_length=RC_CHANNELS_MAX
    )


class RcState(_Response):
    node_id: str
    channels: list[int]
    """What the transmitter sends now."""


# -- weather ------------------------------------------------------------------------
class WeatherRequest(BaseModel):
    """``PUT /api/sim/weather``: the weather part of a scenario's ``environment`` (docs/scenarios.md)."""

    model_config = {"extra": "forbid"}
    weather: WeatherPreset | None = None
    wind: Wind | None = None
    turbulence: Turbulence | None = None


class WeatherState(_Response):
    weather: WeatherPreset | None
    wind: Wind
    turbulence: Turbulence


# -- shard hosts (``/api/sim/workers``) ----------------------------------------------
class WorkerView(_Response):
    """One shard host: where a shard of the swarm runs (docs/architecture.md, "Shard hosting")."""

    id: int
    kind: str
    """``in-process`` (the server's own process), ``worker`` (a worker process), ``ray`` (a Ray actor)."""
    pid: int
    host: str
    """The machine's host name."""
    nodes: list[str]
    """The node ids of its shard."""
    alive: bool
    state: Literal["alive", "lost", "closed"]
    step_cost_ms: float
    """The shard's own time for its last step (inside the host)."""
    round_trip_ms: float
    """The coordinator's time for the last step, sent to answered."""
    lost_reason: str | None = None


class WorkerFaultView(_Response):
    worker: int
    kind: Literal["died", "slow", "restarted"]
    frame: int
    """The coordinator's frame when it happened."""
    detail: str
    wall_time: float
    """Unix time."""


class WorkerList(_Response):
    """``GET /api/sim/workers``: the shard hosts and what happened to them, in order."""

    host_kind: str
    workers: list[WorkerView]
    faults: list[WorkerFaultView]


# -- swarm (``/api/swarm``, ``/api/referee/score``; docs/api.md, "Swarm") ----------------------------------
class FormationSlotView(_Response):
    node: str
    slot: int
    frd_m: list[float]
    """The slot's offset from the leader: forward, right, down (metres)."""


class FormationSummaryView(_Response):
    samples: int
    rms_m: float | None
    max_rms_m: float | None
    after_s: float


class FormationView(_Response):
    group: str
    shape: str
    spacing_m: float
    vertical_separation_m: float
    control: str
    leader: str
    slots: list[FormationSlotView]
    errors_m: dict[str, float | None]
    """Each follower's distance from its slot at the latest sample (``null``: out)."""
    rms_m: float | None
    summary: FormationSummaryView
    rms_series: list[list[float | None]]
    """``[time_s, rms_m]``, the latest 600 samples (every 0.5 s)."""


class FormationChangeResult(_Response):
    group: str
    shape: str
    spacing_m: float
    vertical_separation_m: float
    time_s: float


class OnboardFaultView(_Response):
    time_s: float
    kind: str
    message: str
    traceback: str
    safe_mode: str


class OnboardNodeView(_Response):
    node: str
    state: str
    steps: int
    total_cpu_s: float
    max_cpu_s: float
    faults: int
    inbox_dropped: int
    last_fault: OnboardFaultView | None


class OnboardRestartResult(_Response):
    node: str
    restart: str


class CampScoreView(_Response):
    camp: str
    nodes: int
    survivors: int
    shots: int
    kills: int
    losses: int
    rounds_left: int


class ScoreView(_Response):
    over: bool
    winner: str | None
    reason: str
    time_s: float
    shots: int
    kills: int
    survivors: dict[str, list[str]]
    camps: list[CampScoreView]
    events: list[dict]
    """``Shot``, ``NodeOut``, ``EngagementOver`` as JSON (``type``: the event's name)."""
