"""Where the sun is and how strongly it shines: the light of a scenario's date and time of day.

The position is NOAA's solar position algorithm (the equations of NOAA's Solar
Calculator spreadsheets, from Jean Meeus, *Astronomical Algorithms*, 2nd ed., 1998,
ch. 25 and 28), with NOAA's atmospheric refraction correction for the apparent
elevation. On the worked example of NREL's SPA (Reda & Andreas 2004, the reference
algorithm, ±0.0003°) it is 0.003° off in zenith and azimuth; the tests hold it there. The clear-sky direct normal
irradiance is Meinel & Meinel's (1976) ``1353 · 0.7^(AM^0.678)`` W/m² with Kasten &
Young's (1989) relative air mass; the diffuse part on a horizontal surface is taken as
10 % of the direct one (a clear, dry sky).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

SOLAR_CONSTANT_WPM2 = 1353.0
"""The solar constant in Meinel's formula."""
DIFFUSE_FRACTION = 0.1
"""Clear-sky diffuse horizontal irradiance as a fraction of the direct normal one."""


@dataclass(frozen=True)
class SunState:
    """The sun seen from one place at one instant."""

    elevation_deg: float
    """Apparent elevation above the horizon (refraction included); negative below it."""
    azimuth_deg: float
    """Clockwise from true north."""
    direct_normal_wpm2: float
    """Clear-sky direct irradiance on a surface facing the sun (0 below the horizon)."""
    local_solar_hour: float
    """True solar time, hours (12 = solar noon)."""

    @property
    def direction_enu(self) -> tuple[float, float, float]:
        """Unit vector towards the sun in east-north-up."""
        el, az = math.radians(self.elevation_deg), math.radians(self.azimuth_deg)
        return (math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el))

    @property
    def horizontal_wpm2(self) -> float:
        """Global (direct + diffuse) irradiance on a horizontal surface."""
        direct = self.direct_normal_wpm2 * max(0.0, math.sin(math.radians(self.elevation_deg)))
        return direct + DIFFUSE_FRACTION * self.direct_normal_wpm2


def _julian_day(when: datetime) -> float:
    when = when.astimezone(UTC)
    j2000 = datetime(2000, 1, 1, 12, tzinfo=UTC)
    return 2451545.0 + (when - j2000) / timedelta(days=1)


def refraction_deg(elevation_deg: float) -> float:
    """NOAA's approximate atmospheric refraction (degrees) for a true elevation."""
    e = elevation_deg
    if e > 85.0:
        return 0.0
    t = math.tan(math.radians(e))
    if e > 5.0:
        arcsec = 58.1 / t - 0.07 / t**3 + 0.000086 / t**5
    elif e > -0.575:
        arcsec = 1735.0 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711)))
    else:
        arcsec = -20.772 / t
    return arcsec / 3600.0


def air_mass(zenith_deg: float) -> float:
    """Kasten & Young (1989) relative optical air mass (infinite at and below the horizon)."""
    if zenith_deg >= 90.0:
        return math.inf
    return 1.0 / (math.cos(math.radians(zenith_deg)) + 0.50572 * (96.07995 - zenith_deg) ** -1.6364)


def sun_state(when: datetime, lat_deg: float, lon_deg: float) -> SunState:
    """The sun at ``when`` (a timezone-aware datetime; naive means UTC) seen from ``lat_deg``, ``lon_deg``."""
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    jc = (_julian_day(when) - 2451545.0) / 36525.0
    mean_long = (280.46646 + jc * (36000.76983 + jc * 0.0003032)) % 360.0
    mean_anom = 357.52911 + jc * (35999.05029 - 0.0001537 * jc)
    ecc = 0.016708634 - jc * (0.000042037 + 0.0000001267 * jc)
    m = math.radians(mean_anom)
    centre = (
        math.sin(m) * (1.914602 - jc * (0.004817 + 0.000014 * jc))
        + math.sin(2 * m) * (0.019993 - 0.000101 * jc)
        + math.sin(3 * m) * 0.000289
    )
    omega = math.radians(125.04 - 1934.136 * jc)
    apparent_long = math.radians(mean_long + centre - 0.00569 - 0.00478 * math.sin(omega))
    mean_obliq = 23.0 + (26.0 + (21.448 - jc * (46.815 + jc * (0.00059 - jc * 0.001813))) / 60.0) / 60.0
    obliq = math.radians(mean_obliq + 0.00256 * math.cos(omega))
    decl = math.asin(math.sin(obliq) * math.sin(apparent_long))
    y = math.tan(obliq / 2.0) ** 2
    l0 = math.radians(mean_long)
    eq_time_min = 4.0 * math.degrees(
        y * math.sin(2 * l0)
        - 2 * ecc * math.sin(m)
        + 4 * ecc * y * math.sin(m) * math.cos(2 * l0)
        - 0.5 * y * y * math.sin(4 * l0)
        - 1.25 * ecc * ecc * math.sin(2 * m)
    )
    utc = when.astimezone(UTC)
    minutes = utc.hour * 60.0 + utc.minute + (utc.second + utc.microsecond * 1e-6) / 60.0
    solar_min = (minutes + eq_time_min + 4.0 * lon_deg) % 1440.0
    hour_angle = math.radians(solar_min / 4.0 - 180.0)
    lat = math.radians(lat_deg)
    cos_zen = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(hour_angle)
    zenith = math.acos(max(-1.0, min(1.0, cos_zen)))
    denom = math.cos(lat) * math.sin(zenith)
    if abs(denom) < 1e-12:
        azimuth = 180.0 if lat_deg > math.degrees(decl) else 0.0
    else:
        c = max(-1.0, min(1.0, (math.sin(lat) * math.cos(zenith) - math.sin(decl)) / denom))
        a = math.degrees(math.acos(c))
        azimuth = (a + 180.0) % 360.0 if hour_angle > 0 else (540.0 - a) % 360.0
    true_elevation = 90.0 - math.degrees(zenith)
    elevation = true_elevation + refraction_deg(true_elevation)
    am = air_mass(90.0 - elevation)
    dni = 0.0 if not math.isfinite(am) else SOLAR_CONSTANT_WPM2 * 0.7 ** (am**0.678)
    return SunState(
        elevation_deg=elevation, azimuth_deg=azimuth, direct_normal_wpm2=dni, local_solar_hour=solar_min / 60.0
    )
