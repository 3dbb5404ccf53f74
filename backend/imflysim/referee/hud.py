"""The heads-up display for the selected node: what a pilot's OSD would show.

Two parts. :func:`instruments_svg` draws the instruments as one SVG: an attitude
indicator (horizon rolled and pitched, a roll scale), an airspeed tape (left) and
an altitude tape (right, AMSL, with AGL beneath), the heading, and bars for battery
and link quality. The table below (:meth:`Hud.markdown`) gives the same values and
more as text. Fields come from the snapshot where the simulation has them
(airspeed, altitude, heading, ground speed, climb, attitude, status) and from
:class:`HudField` providers for the ones other subsystems own (flight mode, armed,
battery, link state) — ``n/a`` here; ``RefereeService`` registers
``live.NodeSources.hud_fields()`` with :meth:`Hud.set_field`.

Hooks:

* **estimate vs truth** — :attr:`Hud.estimate` (``(snapshot, index) →``
  :class:`NodeEstimate` or None); by default :func:`snapshot_estimate`, the node's
  EKF estimate from the snapshot's sensor rows. A node without an EKF (no autopilot,
  or ``estimator: truth``) shows truth only and says so; with an estimate the HUD
  shows the position and heading errors.
* **link quality** — :attr:`Hud.link_quality` (``(snapshot, index) → 0..1`` or
  None), for the data-link model; None draws the bar as "n/a".
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imflysim import frames
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sim.node import NodeStatus
from imflysim.sim.snapshot import SENSOR_INDEX, Snapshot

FieldFn = Callable[[Snapshot, int], str]


@dataclass(frozen=True)
class HudField:
    key: str
    title: str
    value: FieldFn


def _get(name: str):
    i = FIELD_INDEX[name]
    return lambda snap, k: float(snap.states[k, i])


def _airspeed(snap, k):
    return f"{_get('airspeed_mps')(snap, k):.1f} m/s"


def _groundspeed(snap, k):
    return f"{_get('groundspeed_mps')(snap, k):.1f} m/s"


def _altitude(snap, k):
    return f"{_get('alt_agl_m')(snap, k):.1f} m AGL · {_get('alt_amsl_m')(snap, k):.1f} m AMSL"


def _heading(snap, k):
    return f"{np.degrees(_get('yaw_rad')(snap, k)) % 360.0:05.1f}°"


def _climb(snap, k):
    return f"{-_get('vel_d_mps')(snap, k):+.1f} m/s"


def _status(snap, k):
    s = NodeStatus(int(snap.status[k])).name.lower()
    reason = snap.crash_reasons.get(k)
    return f"{s} ({reason})" if reason else s


def _na(snap, k):
    return "n/a"


def default_fields() -> list[HudField]:
    return [
        HudField("airspeed", "Airspeed", _airspeed),
        HudField("groundspeed", "Ground speed", _groundspeed),
        HudField("altitude", "Altitude", _altitude),
        HudField("heading", "Heading", _heading),
        HudField("climb", "Climb", _climb),
        HudField("status", "Status", _status),
        HudField("mode", "Mode", _na),
        HudField("armed", "Armed", _na),
        HudField("battery", "Battery", _na),
        HudField("link", "Link", _na),
    ]


@dataclass(frozen=True)
class NodeEstimate:
    """What a node's estimator believes (ENU metres, radians): the estimate-vs-truth hook's input."""

    position_enu_m: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    airspeed_mps: float | None = None


EstimateFn = Callable[[Snapshot, int], "NodeEstimate | None"]
LinkQualityFn = Callable[[Snapshot, int], "float | None"]


EKF_SOURCE = 1
"""``est_source`` of an EKF estimate (``sim/snapshot.py``: 0 none, 1 EKF, 2 truth)."""


def snapshot_estimate(snap: Snapshot, k: int) -> NodeEstimate | None:
    """Node ``k``'s EKF estimate from :attr:`Snapshot.sensor_rows` (ENU about the origin); None without an EKF."""
    if snap.estimates is None:
        return None
    row = snap.sensor_rows[k]
    if row[SENSOR_INDEX["est_source"]] != EKF_SOURCE:
        return None
    east, north, up = frames.geodetic_to_enu(
        row[SENSOR_INDEX["est_lat_deg"]],
        row[SENSOR_INDEX["est_lon_deg"]],
        row[SENSOR_INDEX["est_alt_amsl_m"]],
        *snap.origin,
    )
    return NodeEstimate(
        (float(east), float(north), float(up)),
        float(row[SENSOR_INDEX["est_roll_rad"]]),
        float(row[SENSOR_INDEX["est_pitch_rad"]]),
        float(row[SENSOR_INDEX["est_yaw_rad"]]),
    )


def _no_link_quality(snap: Snapshot, k: int) -> float | None:
    return None


class Hud:
    def __init__(self, fields: list[HudField] | None = None):
        self._fields = {f.key: f for f in (fields or default_fields())}
        self.estimate: EstimateFn = snapshot_estimate
        """The estimate-vs-truth hook (see module docstring)."""
        self.link_quality: LinkQualityFn = _no_link_quality
        """The link-quality hook (see module docstring)."""
        self.battery_pct: Callable[[Snapshot, int], float | None] = _battery_pct

    def set_field(self, field: HudField) -> None:
        """Add a field or replace the one with the same key (e.g. ``mode`` from the autopilot)."""
        self._fields[field.key] = field

    def values(self, snapshot: Snapshot, index: int) -> dict[str, str]:
        out = {}
        for f in self._fields.values():
            try:
                out[f.title] = f.value(snapshot, index)
            except Exception:
                out[f.title] = "error"
        return out

    def markdown(self, snapshot: Snapshot, index: int | None) -> str:
        if index is None or not 0 <= index < len(snapshot.nodes):
            return "*No node selected* — pick one above or click a vehicle."
        info = snapshot.nodes[index]
        lines = [f"**{info.node_id}** · {info.model} · camp {info.camp} · t = {snapshot.time_s:.1f} s", ""]
        lines += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in self.values(snapshot, index).items()]
        lines.append(f"| Estimate vs truth | {self.estimate_text(snapshot, index)} |")
        return "\n".join(lines)

    def estimate_text(self, snapshot: Snapshot, index: int) -> str:
        try:
            est = self.estimate(snapshot, index)
        except Exception:
            return "error"
        if est is None:
            return "truth only (no EKF on this node)"
        from imflysim.referee.scene import enu_positions

        err = np.asarray(est.position_enu_m, float) - enu_positions(snapshot)[index]
        yaw_err = math.degrees((est.yaw_rad - _get("yaw_rad")(snapshot, index) + math.pi) % (2 * math.pi) - math.pi)
        return f"position error {np.linalg.norm(err):.1f} m · heading error {yaw_err:+.1f}°"

    def instruments_svg(self, snapshot: Snapshot, index: int | None) -> str:
        """The selected node's instruments (see :func:`instruments_svg`); empty without a selection."""
        if index is None or not 0 <= index < len(snapshot.nodes):
            return ""
        mode = self.values(snapshot, index).get("Mode", "n/a")
        try:
            quality = self.link_quality(snapshot, index)
            battery = self.battery_pct(snapshot, index)
            est = self.estimate(snapshot, index)
        except Exception:
            quality = battery = est = None
        return instruments_svg(snapshot, index, mode=mode, battery_pct=battery, link_quality=quality, estimate=est)


def _battery_pct(snap: Snapshot, k: int) -> float | None:
    table = snap.autopilot
    if table is None or k >= len(table.mode) or table.mode[k] < 0 or not np.isfinite(table.battery[k, 2]):
        return None
    return float(table.battery[k, 2]) * 100.0


# -- the instruments ------------------------------------------------------------------

SKY, EARTH, INK = "#3d7fd6", "#8a5a2b", "#ffffff"


def _tape(x: float, value: float, unit: str, step: float, label: str, align_right: bool) -> str:
    """A vertical tape centred on ``value``: ticks every ``step``, numbers every 2 steps, a value box."""
    h, top, px_per_unit = 150.0, 25.0, 150.0 / (6 * step)
    mid = top + h / 2
    out = [f"<rect x='{x}' y='{top}' width='46' height='{h}' fill='#1b1f27' opacity='0.85' rx='3'/>"]
    first = math.floor((value - 3 * step) / step) * step
    v = first
    while v <= value + 3 * step + 1e-9:
        y = mid - (v - value) * px_per_unit
        if top <= y <= top + h:
            major = abs((v / step) % 2) < 1e-6
            tx = x + 46 if align_right else x
            dx = -8 if align_right else 8
            out.append(
                f"<line x1='{tx}' y1='{y:.1f}' x2='{tx + (dx if major else dx / 2)}' y2='{y:.1f}' "
                f"stroke='{INK}' stroke-width='1'/>"
            )
            if major:
                anchor = "end" if align_right else "start"
                lx = x + 36 if align_right else x + 10
                out.append(
                    f"<text x='{lx}' y='{y + 3:.1f}' font-size='9' fill='{INK}' text-anchor='{anchor}'>{v:g}</text>"
                )
        v += step
    out.append(f"<rect x='{x - 2}' y='{mid - 9}' width='50' height='18' fill='#000' stroke='{INK}' rx='2'/>")
    out.append(
        f"<text x='{x + 23}' y='{mid + 4}' font-size='11' font-weight='700' fill='{INK}' "
        f"text-anchor='middle'>{value:.0f}</text>"
    )
    out.append(f"<text x='{x + 23}' y='{top - 6}' font-size='9' fill='#333' text-anchor='middle'>{label} {unit}</text>")
    return "".join(out)


def _bar(x: float, y: float, label: str, fraction: float | None, text: str) -> str:
    w = 90.0
    out = [
        f"<text x='{x}' y='{y - 3}' font-size='9' fill='#333'>{html.escape(label)}</text>",
        f"<rect x='{x}' y='{y}' width='{w}' height='8' fill='#ddd' rx='2'/>",
    ]
    if fraction is not None:
        f = min(max(fraction, 0.0), 1.0)
        color = "#2fa84f" if f > 0.5 else "#e0a020" if f > 0.2 else "#d03030"
        out.append(f"<rect x='{x}' y='{y}' width='{w * f:.1f}' height='8' fill='{color}' rx='2'/>")
    out.append(f"<text x='{x + w + 4}' y='{y + 8}' font-size='9' fill='#333'>{html.escape(text)}</text>")
    return "".join(out)


def instruments_svg(
    snapshot: Snapshot,
    index: int,
    *,
    mode: str = "n/a",
    battery_pct: float | None = None,
    link_quality: float | None = None,
    estimate: NodeEstimate | None = None,
) -> str:
    """An SVG (300 × 240 px): attitude indicator, speed and altitude tapes, heading, mode, bars."""
    roll, pitch = _get("roll_rad")(snapshot, index), _get("pitch_rad")(snapshot, index)
    yaw_deg = math.degrees(_get("yaw_rad")(snapshot, index)) % 360.0
    airspeed, alt, agl = (
        _get("airspeed_mps")(snapshot, index),
        _get("alt_amsl_m")(snapshot, index),
        _get("alt_agl_m")(snapshot, index),
    )
    cx, cy, r = 150.0, 100.0, 72.0
    px_per_deg = r / 30.0
    shift = math.degrees(pitch) * px_per_deg
    roll_deg = math.degrees(roll)
    # The horizon turns opposite to the roll; pitch up moves it down.
    horizon = [
        f"<g transform='rotate({-roll_deg:.2f} {cx} {cy}) translate(0 {shift:.2f})'>",
        f"<rect x='{cx - 3 * r}' y='{cy - 3 * r}' width='{6 * r}' height='{3 * r}' fill='{SKY}'/>",
        f"<rect x='{cx - 3 * r}' y='{cy}' width='{6 * r}' height='{3 * r}' fill='{EARTH}'/>",
        f"<line x1='{cx - 3 * r}' y1='{cy}' x2='{cx + 3 * r}' y2='{cy}' stroke='{INK}' stroke-width='1.5'/>",
    ]
    for deg in (-20, -10, 10, 20):
        y = cy - deg * px_per_deg
        half = 18 if deg % 20 == 0 else 10
        horizon.append(f"<line x1='{cx - half}' y1='{y}' x2='{cx + half}' y2='{y}' stroke='{INK}' stroke-width='1'/>")
        horizon.append(f"<text x='{cx + half + 3}' y='{y + 3}' font-size='8' fill='{INK}'>{abs(deg)}</text>")
    horizon.append("</g>")
    ticks = []
    for deg in (-60, -45, -30, -20, -10, 0, 10, 20, 30, 45, 60):
        a = math.radians(deg - 90)
        r0, r1 = r - (10 if deg % 30 == 0 else 6), r
        ticks.append(
            f"<line x1='{cx + r0 * math.cos(a):.1f}' y1='{cy + r0 * math.sin(a):.1f}' "
            f"x2='{cx + r1 * math.cos(a):.1f}' y2='{cy + r1 * math.sin(a):.1f}' stroke='{INK}'/>"
        )
    pointer = (
        f"<g transform='rotate({-roll_deg:.2f} {cx} {cy})'><polygon points='{cx},{cy - r + 12} "
        f"{cx - 5},{cy - r + 21} {cx + 5},{cy - r + 21}' fill='#ffd400'/></g>"
    )
    aircraft = (
        f"<path d='M {cx - 40} {cy} h 26 l 8 8 l 6 -8 h 26' fill='none' stroke='#ffd400' stroke-width='3'/>"
        f"<circle cx='{cx}' cy='{cy}' r='2.5' fill='#ffd400'/>"
    )
    parts = [
        f"<svg class='imfly-hud' xmlns='http://www.w3.org/2000/svg' width='300' height='240' "
        f"viewBox='0 0 300 240' font-family='sans-serif' role='img' "
        f"data-roll-deg='{roll_deg:.1f}' data-pitch-deg='{math.degrees(pitch):.1f}'>",
        f"<defs><clipPath id='imfly-adi'><circle cx='{cx}' cy='{cy}' r='{r}'/></clipPath></defs>",
        f"<g clip-path='url(#imfly-adi)'>{''.join(horizon)}</g>",
        f"<circle cx='{cx}' cy='{cy}' r='{r}' fill='none' stroke='#1b1f27' stroke-width='3'/>",
        "".join(ticks),
        pointer,
        aircraft,
        _tape(6.0, airspeed, "m/s", 2.0, "IAS", align_right=False),
        _tape(248.0, alt, "m", 10.0, "ALT", align_right=True),
        f"<text x='271' y='190' font-size='9' fill='#333' text-anchor='middle'>AGL {agl:.0f}</text>",
        f"<rect x='{cx - 24}' y='2' width='48' height='16' fill='#1b1f27' rx='3'/>",
        f"<text x='{cx}' y='14' font-size='11' font-weight='700' fill='{INK}' "
        f"text-anchor='middle'>HDG {yaw_deg:03.0f}</text>",
        f"<text x='{cx}' y='{cy + r + 14}' font-size='11' font-weight='700' fill='#1b1f27' "
        f"text-anchor='middle'>{html.escape(mode.upper())}</text>",
        _bar(
            10,
            212,
            "Battery",
            None if battery_pct is None else battery_pct / 100.0,
            "n/a" if battery_pct is None else f"{battery_pct:.0f} %",
        ),
        _bar(160, 212, "Link quality", link_quality, "n/a" if link_quality is None else f"{100 * link_quality:.0f} %"),
        f"<text x='10' y='236' font-size='8' fill='#666'>"
        f"{'truth' if estimate is None else 'truth · estimate in table'}</text>",
        "</svg>",
    ]
    return "".join(parts)
