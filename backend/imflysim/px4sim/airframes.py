"""PX4 airframes as data: how PX4's output channels drive a JSBSim model's actuators.

``airframes.yaml`` is the one table (PX4's ``PWM_MAIN_FUNCn`` order and ranges per
airframe, with where each fact comes from); :func:`load_airframes` reads and checks it,
and :meth:`Px4Airframe.mapping_for` binds an airframe to a model's actuators, refusing
a model whose actuators the airframe does not drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import yaml

from imflysim.errors import ModelError
from imflysim.physics.models import ModelSpec

AIRFRAMES_FILE = Path(__file__).with_name("airframes.yaml")
HIL_CONTROL_CHANNELS = 16
"""HIL_ACTUATOR_CONTROLS carries 16 controls."""


@dataclass(frozen=True)
class Px4Airframe:
    """One PX4 airframe (``SYS_AUTOSTART``) and its output map."""

    airframe_id: int
    name: str
    """PX4's airframe name: the ``PX4_SIM_MODEL`` that selects it (``<id>_<name>`` in PX4's ROMFS)."""
    vehicle_type: str
    model: str
    """The JSBSim model that matches it best (the default of a group's ``model``)."""
    actuators: dict[str, dict[int, float]]
    """Actuator name → {PX4 output channel: gain}."""
    offsets: dict[str, float]
    refused: str | None = None
    """Why a known PX4 airframe cannot be flown here (``refused:`` in the table); None for a supported one."""

    def mapping_for(self, model: ModelSpec, where: str) -> ActuatorMapping:
        """The matrix form of this airframe for ``model`` (``where`` names the group in errors)."""
        if model.type != self.vehicle_type:
            raise ModelError(
                f"{where}: PX4 airframe {self.airframe_id} ({self.name}) is a {self.vehicle_type}, "
                f"but model {model.name!r} is a {model.type}"
            )
        names = [a.name for a in model.actuators]
        missing = [n for n in self.actuators if n not in names]
        if missing:
            raise ModelError(
                f"{where}: PX4 airframe {self.airframe_id} ({self.name}) drives actuators {missing}, "
                f"which model {model.name!r} does not have (it has {names})"
            )
        gains = np.zeros((len(names), HIL_CONTROL_CHANNELS))
        offsets = np.zeros(len(names))
        for row, name in enumerate(names):
            for channel, gain in self.actuators.get(name, {}).items():
                gains[row, channel] = gain
            offsets[row] = self.offsets.get(name, 0.0)
        return ActuatorMapping(
            self.airframe_id, gains, offsets, tuple(sorted({c for m in self.actuators.values() for c in m}))
        )


@dataclass(frozen=True)
class ActuatorMapping:
    """``actuators = gains @ controls + offsets`` for one model (rows: the model's actuators)."""

    airframe_id: int
    gains: np.ndarray
    offsets: np.ndarray
    used_channels: tuple[int, ...]

    def actuators(self, controls: np.ndarray) -> np.ndarray:
        return self.gains @ controls + self.offsets


def _parse(raw: object, source: Path) -> dict[int, Px4Airframe]:
    if not isinstance(raw, dict):
        raise ValueError(f"{source}: expected a mapping of airframe id → airframe")
    out: dict[int, Px4Airframe] = {}
    for key, entry in raw.items():
        where = f"{source}: airframe {key}"
        if not isinstance(key, int) or not isinstance(entry, dict):
            raise ValueError(f"{where}: ids are integers and entries mappings")
        if "refused" in entry:  # a known airframe PX4 cannot fly through simulator_mavlink: why, for the error
            if "name" not in entry or not str(entry["refused"]).strip():
                raise ValueError(f"{where}: a refused airframe needs a 'name' and a non-empty 'refused' reason")
            out[key] = Px4Airframe(key, str(entry["name"]), "", "", {}, {}, refused=str(entry["refused"]).strip())
            continue
        for field in ("name", "vehicle_type", "model", "actuators"):
            if field not in entry:
                raise ValueError(f"{where}: missing {field!r}")
        actuators: dict[str, dict[int, float]] = {}
        offsets: dict[str, float] = {}
        for name, spec in entry["actuators"].items():
            channels = spec.get("channels", {})
            bad = [c for c in channels if not isinstance(c, int) or not 0 <= c < HIL_CONTROL_CHANNELS]
            if bad or not channels:
                raise ValueError(
                    f"{where}: actuator {name!r} needs channels 0..{HIL_CONTROL_CHANNELS - 1}, got {list(channels)}"
                )
            actuators[name] = {int(c): float(g) for c, g in channels.items()}
            offsets[name] = float(spec.get("offset", 0.0))
        out[key] = Px4Airframe(
            key, str(entry["name"]), str(entry["vehicle_type"]), str(entry["model"]), actuators, offsets
        )
    return out


@cache
def load_airframes(path: Path = AIRFRAMES_FILE) -> dict[int, Px4Airframe]:
    """The airframe table (ValueError naming the entry when the file is malformed)."""
    return _parse(yaml.safe_load(path.read_text()), path)


def airframe(airframe_id: int, where: str) -> Px4Airframe:
    """One airframe of the table; ModelError listing the supported ones when it is not there."""
    table = load_airframes()
    found = table.get(airframe_id)
    if found is None or found.refused is not None:
        known = ", ".join(f"{k} ({a.name})" for k, a in sorted(table.items()) if a.refused is None)
        why = f" ({found.name}): {found.refused}" if found is not None else ""
        raise ModelError(f"{where}: PX4 airframe {airframe_id}{why} is not supported; supported: {known}")
    return found
