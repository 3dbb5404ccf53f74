"""The scenario's ``datalink:`` section: radios, their presets, ground stations and jammers.

``datalink: null`` (the default) keeps every link ideal. A ``datalink`` block models the
radio between UAVs (``inter_uav``) and, when it names ground stations, the MAVLink ground
link between each node and its station (``ground_link``). Every radio is a :class:`RadioSpec`:
a preset for a common UAV radio (:data:`RADIO_PRESETS`, each number with its source) with
any field overridden. The modulation names, propagation models, antenna patterns, channel
plans and line-of-sight modes are defined here once; ``imflysim.datalink`` imports them.
docs/datalink.md has the model and the sources; docs/scenarios.md a worked example.
"""

from __future__ import annotations

import copy
import enum
import math
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from imflysim.schema.base import Strict
from imflysim.schema.sensors import ZonePoint

_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,47}$"


class ModulationKind(enum.StrEnum):
    GFSK = "gfsk"
    """Binary GFSK with non-coherent detection (SiK radios: Si1000/Si4432)."""
    LORA = "lora"
    """LoRa chirp spread spectrum (Semtech SX127x)."""
    OFDM = "ofdm"
    """IEEE 802.11a/g OFDM, 20 MHz channels."""


class PropagationModel(enum.StrEnum):
    FREE_SPACE = "free_space"
    """Friis: 20·log10(4πd/λ)."""
    LOG_DISTANCE = "log_distance"
    """Free space to ``reference_distance_m``, then ``10·n·log10(d/d0)``."""
    TWO_RAY = "two_ray"
    """The direct ray and one ground-reflected ray (reflection coefficient −1), summed coherently."""


class AntennaPattern(enum.StrEnum):
    OMNI = "omni"
    """The same gain in every direction."""
    DIPOLE = "dipole"
    """A vertical half-wave dipole: full gain at the horizon, a null straight up and down."""
    SECTOR = "sector"
    """A directional antenna (patch, panel, Yagi) pointed at ``azimuth_deg``/``elevation_deg``."""


class ChannelPlan(enum.StrEnum):
    PER_CAMP = "per_camp"
    """Each camp on its own channel (camp k on channel k, in scenario order)."""
    SHARED = "shared"
    """Every node on channel 0."""


class LineOfSightMode(enum.StrEnum):
    DIFFRACTION = "diffraction"
    """Terrain in the way attenuates (ITU-R P.526 knife edge at the worst obstacle)."""
    BLOCK = "block"
    """Terrain in the way blocks the link."""
    OFF = "off"
    """No line-of-sight test (no radio horizon either)."""


class DropCause(enum.StrEnum):
    """Why a message or datagram did not arrive (the keys of ``dropped`` in the statistics)."""

    RANGE = "range"
    """Beyond the radio's hard ``max_range_m``."""
    SNR = "snr"
    """Lost to noise: the packet error rate at the link's SNR (path loss, shadowing, thermal noise)."""
    QUEUE = "queue"
    """The sender's transmit queue was full."""
    COLLISION = "collision"
    """Another transmission on the channel overlapped it (or the receiver was transmitting)."""
    JAMMING = "jamming"
    """Lost only because a jammer raised the noise floor."""
    LINE_OF_SIGHT = "line_of_sight"
    """Lost only because terrain (or the Earth's bulge) is in the way."""
    CHANNEL = "channel"
    """The addressee listens on another channel (a camp's own channel)."""


LORA_BANDWIDTHS_HZ = (
    7_800.0,
    10_400.0,
    15_600.0,
    20_800.0,
    31_250.0,
    41_700.0,
    62_500.0,
    125_000.0,
    250_000.0,
    500_000.0,
)
OFDM_RATES_BPS = (6e6, 9e6, 12e6, 18e6, 24e6, 36e6, 48e6, 54e6)


class GfskSpec(Strict):
    """Binary GFSK (non-coherent detection), as SiK radios run it."""

    kind: Literal[ModulationKind.GFSK] = ModulationKind.GFSK
    data_rate_bps: float = Field(64_000.0, ge=1_000.0, le=1_000_000.0)
    """Air data rate. SiK: ``AIR_SPEED`` (default 64 kbps)."""
    bandwidth_hz: float = Field(64_000.0, ge=1_000.0, le=2_000_000.0)
    """Receiver noise bandwidth: the SNR is measured in it (Eb/N0 = SNR · bandwidth / rate)."""


class LoraSpec(Strict):
    """LoRa (Semtech SX127x): spreading factor, bandwidth, coding rate, packet format."""

    kind: Literal[ModulationKind.LORA] = ModulationKind.LORA
    spreading_factor: int = Field(9, ge=6, le=12)
    bandwidth_hz: float = 125_000.0
    """One of the SX127x bandwidths: 7.8, 10.4, 15.6, 20.8, 31.25, 41.7, 62.5, 125, 250, 500 kHz."""
    coding_rate: int = Field(1, ge=1, le=4)
    """CR 4/(4 + coding_rate): 1 = 4/5 … 4 = 4/8."""
    preamble_symbols: int = Field(8, ge=6, le=65_535)
    explicit_header: bool = True
    crc: bool = True

    @field_validator("bandwidth_hz")
    @classmethod
    def _sx127x_bandwidth(cls, v: float) -> float:
        if v not in LORA_BANDWIDTHS_HZ:
            raise ValueError(f"{v:g} Hz is not a LoRa bandwidth ({', '.join(f'{b:g}' for b in LORA_BANDWIDTHS_HZ)})")
        return float(v)


class OfdmSpec(Strict):
    """IEEE 802.11a/g OFDM in a 20 MHz channel at one of the eight legacy rates."""

    kind: Literal[ModulationKind.OFDM] = ModulationKind.OFDM
    data_rate_bps: float = 6e6
    """PHY rate: 6, 9, 12, 18, 24, 36, 48 or 54 Mbps. Broadcast and multicast frames go at a basic
    rate (6 Mbps in 802.11g/s meshes)."""
    erp_signal_extension: bool = True
    """2.4 GHz (ERP-OFDM, 802.11g): 6 µs of signal extension after each frame."""

    @field_validator("data_rate_bps")
    @classmethod
    def _legacy_rate(cls, v: float) -> float:
        if v not in OFDM_RATES_BPS:
            rates = ", ".join(f"{r / 1e6:g}" for r in OFDM_RATES_BPS)
            raise ValueError(f"{v:g} bit/s is not an 802.11a/g rate ({rates} Mbps)")
        return float(v)


ModulationSpec = Annotated[GfskSpec | LoraSpec | OfdmSpec, Field(discriminator="kind")]


class AntennaSpec(Strict):
    gain_dbi: float = Field(2.15, ge=-20.0, le=40.0)
    """Peak gain (a half-wave dipole: 2.15 dBi)."""
    pattern: AntennaPattern = AntennaPattern.DIPOLE
    azimuth_deg: float = Field(0.0, ge=0.0, lt=360.0)
    """``sector``: where it points, degrees true."""
    elevation_deg: float = Field(0.0, ge=-90.0, le=90.0)
    """``sector``: boresight elevation above the horizon."""
    beamwidth_deg: float = Field(65.0, gt=0.0, le=360.0)
    """``sector``: half-power beamwidth (both planes)."""
    front_to_back_db: float = Field(25.0, ge=0.0, le=60.0)
    """``sector``: the largest attenuation off boresight (3GPP TR 36.814's A_m = 25 dB)."""


class TdmSpec(Strict):
    """SiK's time-division duplex: the two radios of a pair transmit in alternate windows."""

    window_s: float = Field(gt=0.0, le=1.0)
    silence_s: float = Field(ge=0.0, le=1.0)


class RadioPreset(enum.StrEnum):
    SIK_915 = "sik_915"
    WIFI_MESH_2G4 = "wifi_mesh_2g4"
    LORA_868 = "lora_868"


def sik_tdm_timing(air_rate_bps: float, max_window_ms: int = 131) -> dict[str, float]:
    """The TDM window and silence SiK computes for an air rate (SiK firmware ``tdm.c: tdm_init``,
    no Golay ECC): 16 µs ticks, ``ticks_per_byte = (8 + 8e6/rate)/16 + 1``, a window for three
    full 250-byte packets, a silence of two packet latencies, capped by ``MAX_WINDOW`` and 0x1fff."""
    ticks_per_byte = int((8 + int(8_000_000 / air_rate_bps)) // 16) + 1
    packet_latency = (8 + 10 // 2) * ticks_per_byte + 13
    window = 3 * (packet_latency + 250 * ticks_per_byte)
    window = min(window, (1_000_000 // 16) * 4 // 10, max_window_ms * (1000 // 16), 0x1FFF)
    return {"window_s": window * 16e-6, "silence_s": 2 * packet_latency * 16e-6}


RADIO_PRESETS: dict[RadioPreset, dict[str, Any]] = {
    RadioPreset.SIK_915: {
        # 3DR / Holybro SiK telemetry radio (HopeRF HM-TRP: Si1000 = Si4432 radio), SiK firmware defaults.
        "frequency_hz": 915e6,  # the 915 MHz ISM band (SiK MIN_FREQ 915000 kHz)
        "channel_spacing_hz": 500e3,
        "tx_power_dbm": 20.0,  # SiK TXPOWER default 20 (100 mW)
        "antenna": {"gain_dbi": 2.15, "pattern": "dipole"},  # the stock whip: a half-wave dipole
        "noise_figure_db": 9.1,  # fitted: Si4432 sensitivity (BER 0.1 %): −108 dBm at 40, −104 at 100 kbps
        "modulation": {"kind": "gfsk", "data_rate_bps": 64_000.0, "bandwidth_hz": 64_000.0},  # AIR_SPEED 64
        "frame_overhead_bytes": 14,  # preamble 5, sync 2, header 2, length 1, TDM trailer 2, CRC 2
        "max_frame_payload_bytes": 250,  # MAX_PACKET_LENGTH 252 − the 2-byte trailer
        "detect_bytes": 2,  # a packet is seen (and can count as an rx error) once its sync word is
        "queue_limit_bytes": 1850,  # the serial receive buffer (serial.c RX_BUFF_MAX)
        "base_latency_s": 0.0,
        "tdm": sik_tdm_timing(64_000.0),  # tdm.c at 64 kbps: 114 ms windows, 4.2 ms silences
        "max_range_m": 40_000.0,  # beyond two-ray reach (25 km at PER 50 %, 2 m mast, UAV at 100 m) by 3σ
    },
    RadioPreset.WIFI_MESH_2G4: {
        # An 802.11g/s mesh radio on 2.4 GHz channel 6; broadcasts at the 6 Mbps basic rate.
        "frequency_hz": 2.437e9,
        "channel_spacing_hz": 25e6,  # channels 1, 6, 11 do not overlap
        "tx_power_dbm": 20.0,
        "antenna": {"gain_dbi": 2.15, "pattern": "dipole"},
        "noise_figure_db": 10.0,  # IEEE 802.11's sensitivity assumptions (NF 10 dB + 5 dB margin)
        "modulation": {"kind": "ofdm", "data_rate_bps": 6e6},
        "frame_overhead_bytes": 64,  # MAC header 24, LLC/SNAP 8, FCS 4, IPv4 20, UDP 8
        "max_frame_payload_bytes": 1472,  # a 1500-byte MTU less IPv4 and UDP
        "detect_bytes": 0,
        "queue_limit_bytes": 1_500_000,  # Linux txqueuelen 1000 frames of 1500 bytes
        "base_latency_s": 95.5e-6,  # DIFS 28 µs + mean backoff 7.5 slots × 9 µs (ERP, short slot)
        "tdm": None,
        "max_range_m": 5_000.0,  # beyond free-space reach (2.6 km at PER 50 %) by 2.9σ of shadowing
    },
    RadioPreset.LORA_868: {
        # Semtech SX1276 at 868.1 MHz (EU868), LoRaWAN-style SF9 / 125 kHz / CR 4/5.
        "frequency_hz": 868.1e6,
        "channel_spacing_hz": 200e3,  # EU868 868.1 / 868.3 / 868.5 MHz
        "tx_power_dbm": 14.0,  # with 2.15 dBi: 16.15 dBm EIRP, the EU868 limit (LoRaWAN RP002)
        "antenna": {"gain_dbi": 2.15, "pattern": "dipole"},
        "noise_figure_db": 6.0,  # Semtech AN1200.22: sensitivity = −174 + 10·log10(BW) + NF + SNR
        "modulation": {"kind": "lora", "spreading_factor": 9, "bandwidth_hz": 125_000.0, "coding_rate": 1},
        "frame_overhead_bytes": 0,  # header and CRC are in the time-on-air formula
        "max_frame_payload_bytes": 255,
        "detect_bytes": 0,
        "queue_limit_bytes": 256,  # the SX1276 FIFO
        "base_latency_s": 0.0,
        "tdm": None,
        "max_range_m": 60_000.0,  # past the radio horizon of a UAV at 150 m over a 2 m mast (56 km)
    },
}
"""The radio presets. Where each number comes from is written next to it and in docs/datalink.md."""


def _deep_merge(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            if key == "modulation" and value.get("kind", out[key].get("kind")) != out[key].get("kind"):
                out[key] = copy.deepcopy(value)  # another modulation: the preset's fields do not apply
            else:
                out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


class RadioSpec(Strict):
    """One radio: a ``preset`` (default ``wifi_mesh_2g4`` between UAVs, ``sik_915`` on the ground
    link) with any field overridden; nested blocks (``antenna``, ``modulation``) merge field by field."""

    preset: RadioPreset | None = None
    frequency_hz: float = Field(ge=1e6, le=100e9)
    """Centre frequency of channel 0."""
    channel_spacing_hz: float = Field(ge=0.0, le=1e9)
    """Channel k is at ``frequency_hz + k · channel_spacing_hz``."""
    tx_power_dbm: float = Field(ge=-30.0, le=40.0)
    antenna: AntennaSpec = AntennaSpec()
    noise_figure_db: float = Field(ge=0.0, le=30.0)
    """Receiver noise figure (with the implementation loss, where a data sheet's sensitivity fixes it)."""
    modulation: ModulationSpec
    frame_overhead_bytes: int = Field(ge=0, le=4096)
    """Bytes on the air per frame besides the payload (preamble, headers, CRC)."""
    max_frame_payload_bytes: int = Field(ge=1, le=65_535)
    """Larger messages go as several frames, each with its overhead."""
    detect_bytes: int = Field(0, ge=0, le=64)
    """Leading bytes a receiver must get right to notice a packet (its ``rxerrors`` count the rest)."""
    queue_limit_bytes: int = Field(ge=1, le=1_000_000_000)
    """Transmit queue: a message that does not fit behind the bytes not yet sent is dropped."""
    base_latency_s: float = Field(ge=0.0, le=10.0)
    """Fixed delay per message (medium access, processing), besides airtime, propagation and queueing."""
    tdm: TdmSpec | None = None
    """Time-division duplex of a radio pair (SiK); ground link only."""
    max_range_m: float = Field(gt=0.0, le=1e7)
    """Hard range: no link beyond it, whatever the link budget says."""

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("preset") is None:
            return data
        try:
            preset = RadioPreset(data["preset"])
        except ValueError:
            names = ", ".join(p.value for p in RadioPreset)
            raise ValueError(f"unknown radio preset {data['preset']!r}; presets: {names}") from None
        return {
            **_deep_merge(RADIO_PRESETS[preset], {k: v for k, v in data.items() if k != "preset"}),
            "preset": preset,
        }

    @field_validator("frequency_hz", "tx_power_dbm", "noise_figure_db", "max_range_m")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be a finite number")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> RadioSpec:
        if isinstance(self.modulation, OfdmSpec) and self.frequency_hz < 2e9 and self.modulation.erp_signal_extension:
            raise ValueError("erp_signal_extension is for 2.4 GHz (ERP-OFDM); set it false below 2 GHz")
        if self.detect_bytes > self.frame_overhead_bytes + self.max_frame_payload_bytes:
            raise ValueError(f"detect_bytes ({self.detect_bytes}) exceeds a whole frame")
        return self


def radio(preset: RadioPreset | str, **overrides: Any) -> RadioSpec:
    """A :class:`RadioSpec` from a preset and overrides (what a scenario's ``{preset: …}`` gives)."""
    return RadioSpec.model_validate({"preset": preset, **overrides})


class PropagationSpec(Strict):
    """Path loss and shadowing of one kind of link (air-to-air or air-to-ground)."""

    model: PropagationModel = PropagationModel.LOG_DISTANCE
    exponent: float = Field(2.0, ge=1.0, le=6.0)
    """``log_distance``: path-loss exponent n (2 = free space)."""
    reference_distance_m: float = Field(1.0, gt=0.0, le=10_000.0)
    """``log_distance``: free space up to d0."""
    shadowing_sigma_db: float = Field(0.0, ge=0.0, le=20.0)
    """Log-normal shadowing: a zero-mean Gaussian in dB, the same both ways of a link (seeded)."""
    shadowing_correlation_s: float = Field(2.0, ge=0.0, le=3600.0)
    """A link's shadowing changes smoothly with this correlation time; 0 = a new draw every packet."""


def _air_to_air() -> PropagationSpec:
    return PropagationSpec(model=PropagationModel.LOG_DISTANCE, exponent=2.0, shadowing_sigma_db=2.0)


def _air_to_ground() -> PropagationSpec:
    return PropagationSpec(model=PropagationModel.TWO_RAY, shadowing_sigma_db=3.0)


class InterUavSpec(Strict):
    """The radio between UAVs: broadcast, multicast and unicast messages of the onboard algorithms."""

    enabled: bool = True
    """``false``: inter-UAV messages are delivered ideally (instantly, all of them)."""
    radio: RadioSpec = Field(default_factory=lambda: radio(RadioPreset.WIFI_MESH_2G4))
    group_radios: dict[str, RadioSpec] = Field(default_factory=dict)
    """Another radio for some node groups (by group name)."""
    channels: ChannelPlan = ChannelPlan.PER_CAMP
    camp_channels: dict[str, int] = Field(default_factory=dict)
    """Explicit channel per camp (overrides ``channels`` for the camps named)."""
    propagation: PropagationSpec = Field(default_factory=_air_to_air)

    @field_validator("camp_channels")
    @classmethod
    def _channel_range(cls, v: dict[str, int]) -> dict[str, int]:
        for camp, channel in v.items():
            if not 0 <= channel <= 255:
                raise ValueError(f"{camp}: channel {channel} is not in 0..255")
        return v

    @model_validator(mode="after")
    def _no_tdm(self) -> InterUavSpec:
        for where, spec in [("radio", self.radio), *((f"group_radios.{g}", r) for g, r in self.group_radios.items())]:
            if spec.tdm is not None:
                raise ValueError(
                    f"{where}: tdm is the duplex of a radio pair (the ground link); between UAVs give tdm: null"
                )
        return self


class GroundLinkSpec(Strict):
    """Each node's MAVLink link to a ground station (modelled when ``ground_stations`` are given)."""

    enabled: bool = True
    radio: RadioSpec = Field(default_factory=lambda: radio(RadioPreset.SIK_915))
    """The node's ground radio (and the stations' unless they name their own)."""
    group_radios: dict[str, RadioSpec] = Field(default_factory=dict)
    propagation: PropagationSpec = Field(default_factory=_air_to_ground)


class GroundStationSpec(Strict):
    name: Annotated[str, Field(pattern=_NAME)]
    position: ZonePoint
    antenna_height_m: float = Field(2.0, ge=0.0, le=1000.0)
    """Antenna height above the terrain."""
    radio: RadioSpec | None = None
    """The station's radio; ``null`` = the ground link's radio."""
    camps: list[str] | None = None
    """Camps it serves; ``null`` = every camp."""


class JammerSpec(Strict):
    """A jammer or interferer: a transmitter (``eirp_dbm``, propagated) or a zone (``radius_m``
    with ``noise_rise_db`` inside), active from ``start_s`` to ``end_s``, switchable at run time."""

    name: Annotated[str, Field(pattern=_NAME)]
    position: ZonePoint
    height_m: float = Field(2.0, ge=0.0, le=100_000.0)
    """Height above the terrain."""
    eirp_dbm: float | None = Field(None, ge=-30.0, le=100.0)
    """Peak EIRP; the jamming power at a receiver follows the air-to-ground path loss."""
    antenna: AntennaSpec = AntennaSpec(gain_dbi=0.0, pattern=AntennaPattern.OMNI)
    """Pattern of a transmitter jammer (its gain is already in ``eirp_dbm``)."""
    radius_m: float | None = Field(None, gt=0.0, le=1e6)
    noise_rise_db: float | None = Field(None, gt=0.0, le=100.0)
    """Zone jammer: the noise floor inside ``radius_m`` (a sphere about the position) rises this much."""
    frequency_hz: float | None = Field(None, ge=1e6, le=100e9)
    bandwidth_hz: float | None = Field(None, gt=0.0, le=10e9)
    """Band covered; ``null`` = every radio's band (a barrage jammer). A transmitter's power is
    spread evenly over the band; a receiver gets the part inside its own bandwidth."""
    start_s: float = Field(0.0, ge=0.0, le=1e7)
    end_s: float | None = Field(None, gt=0.0, le=1e7)

    @model_validator(mode="after")
    def _one_kind(self) -> JammerSpec:
        zone = self.radius_m is not None or self.noise_rise_db is not None
        if (self.eirp_dbm is not None) == zone:
            raise ValueError("give either eirp_dbm (a transmitter) or radius_m with noise_rise_db (a zone)")
        if zone and (self.radius_m is None or self.noise_rise_db is None):
            raise ValueError("a zone jammer needs both radius_m and noise_rise_db")
        if (self.frequency_hz is None) != (self.bandwidth_hz is None):
            raise ValueError("frequency_hz and bandwidth_hz go together (neither = every band)")
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self


class LineOfSightSpec(Strict):
    mode: LineOfSightMode = LineOfSightMode.DIFFRACTION
    sample_spacing_m: float = Field(30.0, gt=0.0, le=10_000.0)
    """Spacing of the terrain samples along a path (with a heightmap)."""
    max_samples: int = Field(64, ge=2, le=4096)
    """At most this many samples per path (longer paths are sampled more sparsely)."""
    k_factor: float = Field(4.0 / 3.0, ge=0.5, le=10.0)
    """Effective Earth radius factor for refraction (4/3: the standard atmosphere, ITU-R P.452)."""


class DatalinkSpec(Strict):
    """The scenario's data link (docs/datalink.md)."""

    enabled: bool = True
    """``false``: every link ideal, as with ``datalink: null``."""
    inter_uav: InterUavSpec = InterUavSpec()
    ground_link: GroundLinkSpec = GroundLinkSpec()
    ground_stations: list[GroundStationSpec] = Field(default_factory=list)
    """Where the ground stations are; none = the ground link stays ideal."""
    jammers: list[JammerSpec] = Field(default_factory=list)
    line_of_sight: LineOfSightSpec = LineOfSightSpec()

    @model_validator(mode="after")
    def _unique_names(self) -> DatalinkSpec:
        for what, names in (
            ("ground_stations", [s.name for s in self.ground_stations]),
            ("jammers", [j.name for j in self.jammers]),
        ):
            dupes = sorted({n for n in names if names.count(n) > 1})
            if dupes:
                raise ValueError(f"{what}: names must be unique, {dupes} repeat")
        return self

    @property
    def models_ground_link(self) -> bool:
        return self.enabled and self.ground_link.enabled and bool(self.ground_stations)

    def inter_uav_radio(self, group: str) -> RadioSpec:
        return self.inter_uav.group_radios.get(group, self.inter_uav.radio)

    def ground_radio(self, group: str) -> RadioSpec:
        return self.ground_link.group_radios.get(group, self.ground_link.radio)

    def check_references(self, camps: list[str], group_camps: dict[str, str]) -> list[str]:
        """Problems with the names this section refers to (camps, groups) and with groups that share
        a channel but not a modulation, as ``path: message`` lines. ``group_camps``: group → camp."""
        groups = list(group_camps)
        problems = []
        for where, table in (
            ("inter_uav.group_radios", self.inter_uav.group_radios),
            ("ground_link.group_radios", self.ground_link.group_radios),
        ):
            for name in table:
                if name not in groups:
                    problems.append(f"datalink.{where}: {name!r} is not a group ({', '.join(groups)})")
        for camp in self.inter_uav.camp_channels:
            if camp not in camps:
                problems.append(f"datalink.inter_uav.camp_channels: {camp!r} is not a camp ({', '.join(camps)})")
        for k, station in enumerate(self.ground_stations):
            for camp in station.camps or []:
                if camp not in camps:
                    problems.append(f"datalink.ground_stations[{k}].camps: {camp!r} is not a camp ({', '.join(camps)})")
        for camp in camps:
            if self.ground_stations and not any(s.camps is None or camp in s.camps for s in self.ground_stations):
                problems.append(f"datalink.ground_stations: no station serves camp {camp!r}")
        if not problems:
            channel = self.channel_of_camp(camps)
            on_air: dict[float, tuple[str, Any]] = {}
            for group, camp in group_camps.items():
                spec = self.inter_uav_radio(group)
                frequency_hz = spec.frequency_hz + channel[camp] * spec.channel_spacing_hz
                first = on_air.setdefault(frequency_hz, (group, spec.modulation))
                other = first[1]
                # 802.11 receivers decode every rate; LoRa and GFSK receivers only their own settings
                compatible = (
                    other == spec.modulation
                    if other.kind != ModulationKind.OFDM
                    else spec.modulation.kind == ModulationKind.OFDM
                )
                if not compatible:
                    problems.append(
                        f"datalink.inter_uav: groups {first[0]!r} and {group!r} share the channel at "
                        f"{frequency_hz / 1e6:g} MHz but not a modulation their radios both decode; "
                        "give them the same modulation or separate channels"
                    )
        return problems

    def channel_of_camp(self, camps: list[str]) -> dict[str, int]:
        """The inter-UAV channel index of each camp."""
        plan = {c: (k if self.inter_uav.channels == ChannelPlan.PER_CAMP else 0) for k, c in enumerate(camps)}
        plan.update(self.inter_uav.camp_channels)
        return plan
