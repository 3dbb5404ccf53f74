"""The scenario's sensor sections: a ``sensors:`` block per node group and GPS outage zones.

Every parameter of every sensor model (``imflysim.sensors``) is here with its default;
an omitted field takes the default, so ``sensors: {}`` (or no block) fits a group with
the default parts. The defaults come from real parts; the data sheet or paper behind
each number is written next to it and in docs/sensors.md. Where a data sheet gives a
tolerance (``±x``) it is read as 3σ. The names of the sensors and failure kinds
(:class:`SensorName`, :class:`FailureKind`) and the bias axes of each sensor
(:data:`BIAS_AXES`) are defined here once; the models import them.
"""

from __future__ import annotations

import enum
import math

from pydantic import Field, model_validator

from imflysim.schema.base import Strict

_G0 = 9.80665
_DEG = math.pi / 180.0


class SensorName(enum.StrEnum):
    """One sensor channel of a node (what a failure command names, as PX4's ``failure`` unit)."""

    GPS = "gps"
    ACCEL = "accel"
    GYRO = "gyro"
    BARO = "baro"
    MAG = "mag"
    AIRSPEED = "airspeed"
    RANGEFINDER = "rangefinder"


class FailureKind(enum.StrEnum):
    """What a failure does to a sensor channel (PX4's ``failure`` types: off, stuck, wrong, garbage, ok)."""

    STOP = "stop"
    """No more samples (PX4 ``off``)."""
    FREEZE = "freeze"
    """Samples keep coming with the last value (PX4 ``stuck``)."""
    BIAS_STEP = "bias_step"
    """A constant offset is added to the output (PX4 ``wrong``)."""
    NOISE_BURST = "noise_burst"
    """The noise is multiplied by ``noise_factor`` (PX4 ``garbage``, bounded)."""
    RESTORE = "restore"
    """Ends every failure of the channel on the named nodes (PX4 ``ok``)."""


BIAS_AXES: dict[SensorName, tuple[int, str]] = {
    SensorName.GPS: (3, "m, north/east/down"),
    SensorName.ACCEL: (3, "m/s², body FRD"),
    SensorName.GYRO: (3, "rad/s, body FRD"),
    SensorName.MAG: (3, "gauss, body FRD"),
    SensorName.BARO: (1, "Pa"),
    SensorName.AIRSPEED: (1, "Pa"),
    SensorName.RANGEFINDER: (1, "m"),
}
"""How many values a ``bias_step`` of each channel takes, and their unit and frame."""


class GpsLossSpec(Strict):
    """Burst loss of GPS messages: a Gilbert–Elliott channel (Gilbert 1960, Elliott 1963).

    Each node's channel is Good or Bad; a message is lost with ``loss_in_good`` or
    ``loss_in_bad``. The transition probabilities per GPS message follow from the
    long-run ``rate`` and the mean number of messages the channel stays Bad
    (``mean_burst_samples``). With the default 0 and 1, a Bad stay is exactly one burst
    of lost messages.
    """

    rate: float = Field(0.0, ge=0.0, lt=1.0)
    """Long-run fraction of GPS messages lost."""
    mean_burst_samples: float = Field(1.0, ge=1.0, le=1e6)
    """Mean length of a Bad stay, in GPS messages."""
    loss_in_good: float = Field(0.0, ge=0.0, le=1.0)
    loss_in_bad: float = Field(1.0, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _reachable(self) -> GpsLossSpec:
        if self.rate == 0.0:
            return self
        if self.loss_in_bad <= self.loss_in_good:
            raise ValueError(f"loss_in_bad ({self.loss_in_bad}) must exceed loss_in_good ({self.loss_in_good})")
        if not self.loss_in_good <= self.rate <= self.loss_in_bad:
            raise ValueError(
                f"rate {self.rate} must lie between loss_in_good ({self.loss_in_good}) "
                f"and loss_in_bad ({self.loss_in_bad})"
            )
        p_bad = self.bad_fraction
        if self.good_to_bad_probability > 1.0:
            raise ValueError(
                f"rate {self.rate} with mean_burst_samples {self.mean_burst_samples} needs the channel "
                f"Bad {p_bad:.0%} of the time with bursts that short: make mean_burst_samples at least "
                f"{p_bad / (1.0 - p_bad):.3g}"
            )
        return self

    @property
    def bad_fraction(self) -> float:
        """Stationary probability of the Bad state."""
        if self.rate == 0.0:
            return 0.0
        return (self.rate - self.loss_in_good) / (self.loss_in_bad - self.loss_in_good)

    @property
    def bad_to_good_probability(self) -> float:
        return 1.0 / self.mean_burst_samples

    @property
    def good_to_bad_probability(self) -> float:
        p_bad = self.bad_fraction
        return 0.0 if p_bad == 0.0 else self.bad_to_good_probability * p_bad / (1.0 - p_bad)


EKF_MAX_GPS_LATENCY_S = 2.0
"""The longest GPS latency the EKF's delayed-state buffer compensates (``autopilot/ekf.py``'s
``BUFFER_S``); a group flying on the EKF may not configure a longer one (``estimator: truth`` may)."""


class GpsSpec(Strict):
    """A u-blox M8/M9-class receiver (defaults: u-blox NEO-M8N data sheet, UBX-15031086)."""

    enabled: bool = True
    rate_hz: float = Field(5.0, ge=1.0, le=25.0)
    """Navigation rate. NEO-M8N: up to 10 Hz with one GNSS, 5 Hz with concurrent GNSS."""
    latency_s: float = Field(0.2, ge=0.0, le=10.0)
    """From the instant a fix is valid to its delivery (the issue's 200 ms)."""
    horizontal_sigma_m: float = Field(2.12, ge=0.0, le=1000.0)
    """1σ per horizontal axis. NEO-M8N: 2.5 m CEP; CEP = 1.1774 σ for a circular Gaussian."""
    horizontal_time_constant_s: float = Field(60.0, gt=0.0, le=86_400.0)
    """First-order Gauss–Markov correlation time (PX4's SITL GPS plugin uses 60 s)."""
    vertical_sigma_m: float = Field(3.5, ge=0.0, le=1000.0)
    """1σ vertical. u-blox gives no vertical figure; VDOP runs 1.5–2 × HDOP under an open sky."""
    vertical_time_constant_s: float = Field(60.0, gt=0.0, le=86_400.0)
    velocity_sigma_mps: float = Field(0.05, ge=0.0, le=100.0)
    """1σ per NED axis, white. NEO-M8N: velocity accuracy 0.05 m/s."""
    satellites: int = Field(16, ge=4, le=64)
    """Satellites used with a fix (an open-sky multi-GNSS count)."""
    uere_m: float = Field(2.35, gt=0.0, le=1000.0)
    """User equivalent range error: HDOP = eph / UERE, VDOP = epv / UERE (default HDOP 0.9)."""
    loss: GpsLossSpec = GpsLossSpec()


class InertialAxisSpec(Strict):
    """Shared shape of the accelerometer and gyroscope parameters (see :class:`AccelSpec`)."""

    scale_factor_sigma: float = Field(0.5e-2 / 3, ge=0.0, le=0.5)
    """1σ of each axis' scale factor error, a fraction. ICM-42688-P: sensitivity tolerance ±0.5 %."""


class AccelSpec(InertialAxisSpec):
    """Accelerometer (TDK InvenSense ICM-42688-P data sheet DS-000347 unless said otherwise)."""

    noise_density_mps2_per_sqrt_hz: float = Field(70e-6 * _G0, ge=0.0, le=1.0)
    """White noise density: 70 µg/√Hz."""
    bias_random_walk_mps3_per_sqrt_hz: float = Field(6.0e-3, ge=0.0, le=1.0)
    """Not in the data sheet: the value PX4's SITL IMU plugin uses for a MEMS part (2 × 3e-3)."""
    turn_on_bias_sigma_mps2: float = Field(20e-3 * _G0 / 3, ge=0.0, le=10.0)
    """Zero-g offset ±20 mg."""
    range_mps2: float = Field(16 * _G0, gt=0.0, le=10_000.0)
    """Full scale ±16 g: outputs saturate there."""


class GyroSpec(InertialAxisSpec):
    """Gyroscope (TDK InvenSense ICM-42688-P data sheet DS-000347 unless said otherwise)."""

    noise_density_radps_per_sqrt_hz: float = Field(2.8e-3 * _DEG, ge=0.0, le=1.0)
    """White noise density: 0.0028 °/s/√Hz."""
    bias_random_walk_radps2_per_sqrt_hz: float = Field(2 * 4.0 / 3600.0 * _DEG, ge=0.0, le=1.0)
    """Not in the data sheet: the value PX4's SITL IMU plugin uses for a MEMS part (2 × 4 °/h/√h)."""
    turn_on_bias_sigma_radps: float = Field(0.5 * _DEG / 3, ge=0.0, le=1.0)
    """Zero-rate offset ±0.5 °/s."""
    range_radps: float = Field(2000 * _DEG, gt=0.0, le=1000.0)
    """Full scale ±2000 °/s."""


class ImuSpec(Strict):
    enabled: bool = True
    rate_hz: float | None = Field(None, ge=10.0, le=8000.0)
    """Output rate; ``null`` = one sample per physics step."""
    accel: AccelSpec = AccelSpec()
    gyro: GyroSpec = GyroSpec()


class BaroSpec(Strict):
    """Barometer (TE MS5611-01BA03 data sheet unless said otherwise)."""

    enabled: bool = True
    rate_hz: float = Field(50.0, ge=1.0, le=1000.0)
    """A pressure and a temperature conversion at OSR 4096 take 2 × 9.04 ms."""
    noise_pa: float = Field(1.2, ge=0.0, le=1000.0)
    """1σ per sample: resolution 0.012 mbar RMS at OSR 4096."""
    bias_random_walk_pa_per_sqrt_s: float = Field(0.5, ge=0.0, le=100.0)
    """Slow drift. Not in the data sheet (long-term stability is −1 mbar/year); an engineering
    value: about 12 Pa (1 m) in ten minutes, the thermal drift seen in flight."""
    turn_on_bias_sigma_pa: float = Field(50.0, ge=0.0, le=10_000.0)
    """Absolute accuracy ±1.5 mbar at 25 °C."""
    temperature_noise_c: float = Field(0.01, ge=0.0, le=10.0)
    """Temperature resolution 0.002–0.012 °C RMS depending on OSR."""
    temperature_offset_sigma_c: float = Field(0.8 / 3, ge=0.0, le=50.0)
    """Temperature accuracy ±0.8 °C at 25 °C."""


class MagSpec(Strict):
    """Magnetometer (Honeywell HMC5883L data sheet unless said otherwise)."""

    enabled: bool = True
    rate_hz: float = Field(75.0, ge=1.0, le=1000.0)
    """Highest continuous-mode output rate: 75 Hz."""
    noise_gauss: float = Field(2e-3, ge=0.0, le=1.0)
    """1σ per axis: noise floor 2 mG."""
    hard_iron_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant body-frame offset from magnetised parts near the sensor (vehicle dependent)."""
    soft_iron: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    """3 × 3 matrix applied to the body-frame field (vehicle dependent; identity = none)."""
    range_gauss: float = Field(8.0, gt=0.0, le=100.0)
    """Full scale ±8 G."""

    @model_validator(mode="after")
    def _invertible(self) -> MagSpec:
        if not all(math.isfinite(v) for v in (*self.hard_iron_gauss, *(x for row in self.soft_iron for x in row))):
            raise ValueError("hard_iron_gauss and soft_iron must be finite numbers")
        a = self.soft_iron
        det = (
            a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
        )
        if abs(det) < 1e-6:
            raise ValueError(f"soft_iron must be invertible (its determinant is {det:.3g})")
        return self


class AirspeedSpec(Strict):
    """Differential-pressure airspeed sensor (TE MS4525DO-DS5AI001DP, ±1 psi, unless said otherwise)."""

    enabled: bool | None = None
    """``null``: fitted on fixed-wing groups only; ``true``/``false`` decide for the group."""
    rate_hz: float = Field(50.0, ge=1.0, le=1000.0)
    noise_pa: float = Field(1.5, ge=0.0, le=1000.0)
    """1σ per sample. The data sheet gives accuracy, not noise: about 1.4 counts of the 14-bit
    output (1.05 Pa per count over 2 psi)."""
    offset_pa: float = Field(0.0, ge=-1000.0, le=1000.0)
    """Constant zero offset left after calibration."""
    turn_on_offset_sigma_pa: float = Field(1.0, ge=0.0, le=1000.0)
    """Random zero offset per node at start (residual of PX4's ground calibration)."""
    bias_random_walk_pa_per_sqrt_s: float = Field(0.05, ge=0.0, le=100.0)
    """Zero drift; an engineering value (the data sheet's temperature error band is ±1 % of span)."""
    range_pa: float = Field(6894.76, gt=0.0, le=100_000.0)
    """±1 psi."""


class RangefinderSpec(Strict):
    """Downward rangefinder (Garmin LIDAR-Lite v3 data sheet); optional: ``enabled: true`` fits one."""

    enabled: bool = False
    rate_hz: float = Field(50.0, ge=1.0, le=1000.0)
    noise_m: float = Field(0.025, ge=0.0, le=10.0)
    """Accuracy ±2.5 cm (above 1 m), read as 1σ."""
    min_range_m: float = Field(0.0, ge=0.0, le=100.0)
    max_range_m: float = Field(40.0, gt=0.0, le=10_000.0)
    """Range 0–40 m (70 % reflective target)."""

    @model_validator(mode="after")
    def _ordered(self) -> RangefinderSpec:
        if self.min_range_m >= self.max_range_m:
            raise ValueError(f"min_range_m ({self.min_range_m}) must be below max_range_m ({self.max_range_m})")
        return self


class SensorFailureSpec(Strict):
    """A scheduled failure: at ``at_s`` of simulated time, ``kind`` hits ``sensor`` on ``nodes``."""

    sensor: SensorName
    kind: FailureKind
    at_s: float = Field(ge=0.0, le=1e7)
    duration_s: float | None = Field(None, gt=0.0, le=1e7)
    """How long it lasts; ``null`` = until the end (or a ``restore``)."""
    nodes: list[str] | None = None
    """Node ids of this group; ``null`` = every node of the group."""
    bias: list[float] | None = None
    """``bias_step``: the offset, one value per axis of the sensor (see :data:`BIAS_AXES`)."""
    noise_factor: float | None = Field(None, ge=0.0, le=1e6)
    """``noise_burst``: what the noise is multiplied by."""

    @model_validator(mode="after")
    def _fits_kind(self) -> SensorFailureSpec:
        axes, unit = BIAS_AXES[self.sensor]
        if self.kind == FailureKind.BIAS_STEP:
            if self.bias is None:
                raise ValueError(f"bias_step needs bias: {axes} value(s) in {unit}")
            if len(self.bias) != axes:
                raise ValueError(f"bias for {self.sensor.value} has {axes} value(s) ({unit}), not {len(self.bias)}")
            if not all(math.isfinite(b) for b in self.bias):
                raise ValueError("bias values must be finite")
        elif self.bias is not None:
            raise ValueError(f"bias belongs to bias_step, not {self.kind.value}")
        if self.kind == FailureKind.NOISE_BURST:
            if self.noise_factor is None:
                raise ValueError("noise_burst needs noise_factor")
        elif self.noise_factor is not None:
            raise ValueError(f"noise_factor belongs to noise_burst, not {self.kind.value}")
        if self.kind == FailureKind.RESTORE and self.duration_s is not None:
            raise ValueError("restore takes no duration_s")
        return self


class SensorsSpec(Strict):
    """A node group's sensors (``groups[i].sensors``); every omitted part takes its defaults."""

    gps: GpsSpec = GpsSpec()
    imu: ImuSpec = ImuSpec()
    baro: BaroSpec = BaroSpec()
    mag: MagSpec = MagSpec()
    airspeed: AirspeedSpec = AirspeedSpec()
    rangefinder: RangefinderSpec = RangefinderSpec()
    failures: list[SensorFailureSpec] = Field(default_factory=list)
    """Scheduled failures (failure injection); see docs/sensors.md."""


class ZonePoint(Strict):
    """A point of a zone: ``north_m``/``east_m`` about the scenario origin, or ``lat_deg``/``lon_deg``."""

    north_m: float | None = Field(None, ge=-1e6, le=1e6)
    east_m: float | None = Field(None, ge=-1e6, le=1e6)
    lat_deg: float | None = Field(None, ge=-90.0, le=90.0)
    lon_deg: float | None = Field(None, ge=-180.0, le=180.0)

    @model_validator(mode="after")
    def _one_pair(self) -> ZonePoint:
        ne = (self.north_m is not None, self.east_m is not None)
        ll = (self.lat_deg is not None, self.lon_deg is not None)
        if any(ne) and any(ll):
            raise ValueError("give either north_m/east_m or lat_deg/lon_deg, not both")
        if not (all(ne) or all(ll)):
            raise ValueError("give both north_m and east_m, or both lat_deg and lon_deg")
        return self


class ZoneAltitudeFrame(enum.StrEnum):
    AGL = "agl"
    """Above the terrain under the node."""
    AMSL = "amsl"
    """Above mean sea level."""


class GpsOutageCircle(Strict):
    center: ZonePoint
    radius_m: float = Field(gt=0.0, le=1e6)


class GpsOutageZone(Strict):
    """Where GPS has no fix (urban canyon, jamming): a circle or a polygon, and an altitude band.

    A node whose true position is inside the shape and inside the band when its receiver
    measures gets fix type 0 (no fix); everywhere else the receiver works.
    """

    name: str = Field("", max_length=64)
    circle: GpsOutageCircle | None = None
    polygon: list[ZonePoint] | None = None
    """Vertices in order (the last joins the first); at least three."""
    alt_min_m: float | None = Field(None, ge=-1000.0, le=100_000.0)
    """Floor of the band (``null``: none)."""
    alt_max_m: float | None = Field(None, ge=-1000.0, le=100_000.0)
    """Ceiling of the band (``null``: none)."""
    alt_frame: ZoneAltitudeFrame = ZoneAltitudeFrame.AGL
    """Whether the band is above the terrain (``agl``) or above mean sea level (``amsl``)."""

    @model_validator(mode="after")
    def _one_shape(self) -> GpsOutageZone:
        if (self.circle is None) == (self.polygon is None):
            raise ValueError("give exactly one of circle or polygon")
        if self.polygon is not None and len(self.polygon) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, not {len(self.polygon)}")
        if self.alt_min_m is not None and self.alt_max_m is not None and self.alt_min_m >= self.alt_max_m:
            raise ValueError(f"alt_min_m ({self.alt_min_m}) must be below alt_max_m ({self.alt_max_m})")
        return self
