"""REST bodies of the data link (``/api/datalink``, docs/datalink.md "REST and stream").

Link rows are the issue's shape (``src``, ``dst``, ``sent``, ``delivered``, ``dropped`` by
cause, latency percentiles, RSSI, SNR, distance; and the throughput); ``kind`` says whether
the row is an inter-UAV link or one direction of a node's ground link. Plain pydantic (no
fastapi here, ARCHITECTURE.md).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

LinkKindName = Literal["inter_uav", "ground"]


class _Response(BaseModel):
    model_config = ConfigDict(frozen=True)


class LinkRow(_Response):
    kind: LinkKindName
    src: str
    dst: str
    sent: int
    delivered: int
    dropped: dict[str, int]
    """Drops by cause (``range``, ``snr``, ``queue``, ``collision``, ``jamming``, ``line_of_sight``, ``channel``)."""
    latency_ms_p50: float | None
    latency_ms_p95: float | None
    rssi_dbm: float | None
    snr_db: float | None
    distance_m: float | None
    throughput_bps: float | None = None


class LinkList(_Response):
    time_s: float
    links: list[LinkRow]


class GroundStationView(_Response):
    name: str
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    north_m: float
    east_m: float
    down_m: float
    camps: list[str]


class JammerView(_Response):
    name: str
    kind: Literal["zone", "transmitter"]
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    north_m: float
    east_m: float
    down_m: float
    radius_m: float | None
    eirp_dbm: float | None
    active: bool
    forced: bool | None
    """``None``: on its schedule; ``True``/``False``: switched on or off at run time."""


class DatalinkOverview(_Response):
    time_s: float
    inter_uav_modelled: bool
    """``False``: every inter-UAV message arrives at the next boundary (no radio model)."""
    ground_link_modelled: bool
    """``False``: the MAVLink links are ideal (no ground stations, or the ground link off)."""
    ground_stations: list[GroundStationView]
    jammers: list[JammerView]


class NodeLinkView(_Response):
    node_id: str
    camp: str
    time_s: float
    inter_uav: dict[str, Any]
    """The node's radio: channel, frequency, messages sent and received, queue drops, totals over its links."""
    ground: dict[str, Any] | None
    """Its ground link (station, distance, levels both ways, connected, both radios' RADIO_STATUS);
    ``None`` when the ground link is not modelled."""


class JammerSwitch(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    active: bool | None = Field(description="true: force on; false: force off; null: back to its schedule")
