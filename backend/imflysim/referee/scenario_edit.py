"""Scenario edits made in the referee panel, as plain data.

The panel edits a *base* scenario (the running one, or a file picked from
``scenarios/``): weather (wind speed and direction, turbulence), the start date and
time, and per group its model, node count and SIL/HIL. :func:`edits_from` reads the
editable fields out of a scenario mapping, :func:`apply_edits` writes them into a
copy; validation is the Runtime's (the same path as ``PUT /api/scenario``), so a
bad edit is refused with the schema's message and nothing changes.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

HIL_UNAVAILABLE = "hil (unavailable)"
"""How HIL is offered until the HIL bridge exists; applying it is refused by the schema."""
LINK_OPTIONS = ("sil", HIL_UNAVAILABLE)
TURBULENCE_TYPES = ("none", "standard", "culp", "milspec", "tustin")
TURBULENCE_SEVERITIES = ("none", "light", "moderate", "severe")


@dataclass
class GroupEdit:
    name: str
    camp: str
    model: str
    count: int
    link: str = "sil"


@dataclass
class ScenarioEdits:
    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    turbulence_type: str = "none"
    turbulence_severity: str = "light"
    start_time: str = ""
    groups: list[GroupEdit] = field(default_factory=list)


def _time_text(value: Any) -> str:
    if isinstance(value, datetime):
        return value.isoformat()
    return "" if value is None else str(value)


def _mapping(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def _sequence(value: Any) -> list:
    return value if isinstance(value, list) else []


def _num(value: Any, default: float) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def edits_from(data: dict) -> ScenarioEdits:
    """The editable fields of a scenario mapping (missing fields take schema defaults)."""
    env = _mapping(data.get("environment"))
    wind = _mapping(env.get("wind"))
    turb = _mapping(env.get("turbulence"))
    groups = []
    for g in _sequence(data.get("groups")):
        if not isinstance(g, dict):
            continue
        link = str(g.get("link", "sil"))
        groups.append(
            GroupEdit(
                name=str(g.get("name", "?")),
                camp=str(g.get("camp", "?")),
                model=str(g.get("model", "")),
                count=int(_num(g.get("count", 1), 1)),
                link=HIL_UNAVAILABLE if link == "hil" else link,
            )
        )
    return ScenarioEdits(
        wind_speed_mps=_num(wind.get("speed_mps", 0.0), 0.0),
        wind_from_deg=_num(wind.get("from_deg", 0.0), 0.0),
        turbulence_type=str(turb.get("type", "none")),
        turbulence_severity=str(turb.get("severity", "light")),
        start_time=_time_text(data.get("start_time", "2025-06-01T10:00:00+00:00")),
        groups=groups,
    )


def apply_edits(data: dict, edits: ScenarioEdits) -> dict:
    """A copy of ``data`` with ``edits`` written in (validation happens later).

    Sections of the wrong shape are left as they are, for the validator to name.
    """
    out = copy.deepcopy(data)
    env = out.setdefault("environment", {})
    if env is None:
        env = out["environment"] = {}
    if not isinstance(env, dict):
        return out
    env["wind"] = {**_mapping(env.get("wind")), "speed_mps": edits.wind_speed_mps, "from_deg": edits.wind_from_deg}
    env["turbulence"] = {
        **_mapping(env.get("turbulence")),
        "type": edits.turbulence_type,
        "severity": edits.turbulence_severity,
    }
    if edits.start_time.strip():
        out["start_time"] = edits.start_time.strip()
    by_name = {g.name: g for g in edits.groups}
    for g in _sequence(out.get("groups")):
        e = by_name.get(str(g.get("name"))) if isinstance(g, dict) else None
        if e is None:
            continue
        g["model"] = e.model
        if e.count != g.get("count", 1) and g.get("positions") is not None:
            g.pop("positions")  # explicit positions cannot follow a new count; use the layout
        g["count"] = e.count
        g["link"] = "hil" if e.link == HIL_UNAVAILABLE else e.link
    return out
