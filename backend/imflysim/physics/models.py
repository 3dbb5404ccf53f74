"""Aircraft models: where each one lives and how the simulator drives it.

A model is a JSBSim aircraft directory. Ours live under ``aircraft/`` with an
``imflysim.yaml`` beside the XML that says, as data, what kind of vehicle it is,
which JSBSim properties its actuators are (in PX4 output order) and which properties
report control positions. Stock JSBSim models can be named too; the few the
simulator knows how to drive carry the same description here.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import jsbsim
import yaml

from imflysim.errors import ModelError
from imflysim.frames import FT_TO_M

VehicleType = Literal["fixed_wing", "multicopter"]

DEFAULT_AIRCRAFT_DIR = Path(__file__).resolve().parents[3] / "aircraft"
STOCK_ROOT = Path(jsbsim.get_default_root_dir())


@dataclass(frozen=True)
class Actuator:
    """One actuator channel: a normalized command property and its range."""

    name: str
    property: str
    min: float = -1.0
    max: float = 1.0


@dataclass(frozen=True)
class ModelSpec:
    """Everything the simulator needs to know about an aircraft model."""

    name: str
    type: VehicleType
    aircraft_path: Path
    """Directory that contains the model's directory (JSBSim's aircraft path)."""
    engine_path: Path
    systems_path: Path
    description: str = ""
    actuators: tuple[Actuator, ...] = ()
    positions: dict[str, str] = field(default_factory=dict)
    mass_kg: float | None = None
    cruise_airspeed_mps: float | None = None
    stall_airspeed_mps: float | None = None
    hover_throttle: float | None = None
    max_descent_mps: float = 3.0
    stock: bool = False
    diagonal_m: float | None = None
    """Multicopters: motor-to-motor distance across the frame (``imflysim.yaml``; JSBSim has no such metric)."""
    electric_power_max_w: float | None = None
    """Electrical power the propulsion draws at full command (``imflysim.yaml``; the battery model's scale).
    ``None``: the battery model's default for the vehicle type."""

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(self.positions)


_FIXED_WING_STOCK = dict(
    actuators=(
        Actuator("aileron", "fcs/aileron-cmd-norm"),
        Actuator("elevator", "fcs/elevator-cmd-norm"),
        Actuator("rudder", "fcs/rudder-cmd-norm"),
        Actuator("throttle", "fcs/throttle-cmd-norm[0]", 0.0, 1.0),
    ),
    positions={
        "aileron": "fcs/left-aileron-pos-norm",
        "elevator": "fcs/elevator-pos-norm",
        "rudder": "fcs/rudder-pos-norm",
        "throttle": "fcs/throttle-pos-norm[0]",
    },
)

STOCK_MODELS: dict[str, dict] = {
    "c172x": dict(
        type="fixed_wing",
        description="JSBSim Cessna 172 (stock)",
        mass_kg=1100.0,
        cruise_airspeed_mps=55.0,
        stall_airspeed_mps=25.0,
        max_descent_mps=4.0,
        **_FIXED_WING_STOCK,
    ),
    "J3Cub": dict(
        type="fixed_wing",
        description="JSBSim Piper J-3 Cub (stock)",
        mass_kg=550.0,
        cruise_airspeed_mps=33.0,
        stall_airspeed_mps=17.0,
        max_descent_mps=3.0,
        **_FIXED_WING_STOCK,
    ),
    "F450": dict(
        type="multicopter",
        description="JSBSim DJI F450 quadcopter (stock); driven through its own FCS mixer",
        mass_kg=1.4,
        max_descent_mps=3.0,
        # The stock model mixes collective/roll/pitch/yaw itself, so its "actuators" are
        # its FCS inputs, not motors; hover measured at 0.42 collective (ISA sea level).
        hover_throttle=0.42,
        actuators=(
            Actuator("collective", "fcs/throttle-cmd-norm", 0.0, 1.0),
            Actuator("roll", "fcs/aileron-cmd-norm"),
            Actuator("pitch", "fcs/elevator-cmd-norm"),
            Actuator("yaw", "fcs/rudder-cmd-norm"),
        ),
        positions={f"motor{i + 1}": f"fcs/throttle-pos-norm[{i}]" for i in range(4)},
        diagonal_m=0.45,  # DJI Flame Wheel F450: 450 mm motor to motor
    ),
}


def _positive_or_none(meta: dict, key: str, meta_file: Path) -> float | None:
    """``meta[key]`` as a positive float, ``None`` if absent; anything else is a :class:`ModelError` naming both."""
    value = meta.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ModelError(f"{meta_file}: {key} must be a positive number, got {value!r}")
    return float(value)


def _load_own(name: str, model_dir: Path) -> ModelSpec:
    meta_file = model_dir / "imflysim.yaml"
    try:
        meta = yaml.safe_load(meta_file.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ModelError(f"{meta_file}: cannot read model description: {exc}") from exc
    try:
        actuators = tuple(Actuator(**a) for a in meta.get("actuators", ()))
        engines = model_dir / "Engines"
        return ModelSpec(
            name=name,
            type=meta["type"],
            aircraft_path=model_dir.parent,
            engine_path=engines if engines.is_dir() else STOCK_ROOT / "engine",
            systems_path=model_dir / "Systems" if (model_dir / "Systems").is_dir() else STOCK_ROOT / "systems",
            description=meta.get("description", ""),
            actuators=actuators,
            positions=dict(meta.get("positions", {})),
            mass_kg=meta.get("mass_kg"),
            cruise_airspeed_mps=meta.get("cruise_airspeed_mps"),
            stall_airspeed_mps=meta.get("stall_airspeed_mps"),
            hover_throttle=meta.get("hover_throttle"),
            max_descent_mps=float(meta.get("max_descent_mps", 3.0)),
            diagonal_m=meta.get("diagonal_m"),
            electric_power_max_w=_positive_or_none(meta, "electric_power_max_w", meta_file),
        )
    except (KeyError, TypeError) as exc:
        raise ModelError(f"{meta_file}: malformed model description: {exc!r}") from exc


@functools.cache
def resolve_model(name: str, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR) -> ModelSpec:
    """The :class:`ModelSpec` for ``name``: ours under ``aircraft_dir`` first, then stock.

    Raises :class:`ModelError` naming the models that do exist.
    """
    own = aircraft_dir / name
    if (own / f"{name}.xml").is_file() and (own / "imflysim.yaml").is_file():
        return _load_own(name, own)
    if name in STOCK_MODELS and (STOCK_ROOT / "aircraft" / name / f"{name}.xml").is_file():
        return ModelSpec(
            name=name,
            aircraft_path=STOCK_ROOT / "aircraft",
            engine_path=STOCK_ROOT / "engine",
            systems_path=STOCK_ROOT / "systems",
            stock=True,
            **STOCK_MODELS[name],
        )
    raise ModelError(f"unknown aircraft model {name!r}; known: {', '.join(available_models(aircraft_dir))}")


EngineKind = Literal["electric", "piston", "turbine", "rocket", "none"]
_ENGINE_KINDS: dict[str, EngineKind] = {
    "electric_engine": "electric",
    "brushless_dc_motor": "electric",
    "piston_engine": "piston",
    "turbine_engine": "turbine",
    "rocket_engine": "rocket",
}
"""JSBSim engine file root elements."""
_FT_PER_UNIT = {"FT": 1.0, "M": 1.0 / 0.3048, "IN": 1.0 / 12.0}


@dataclass(frozen=True)
class Airframe:
    """Size and power plant of a model, as its JSBSim files say (what a camera draws and heats)."""

    span_m: float
    """Fixed wing: the wingspan (JSBSim ``metrics/wingspan``); multicopter: the motor-to-motor diagonal."""
    engine: EngineKind
    """The first engine's JSBSim type (``electric_engine``, ``piston_engine``, ``turbine_engine``, …)."""
    engine_count: int


def _included(element: ET.Element | None, model_dir: Path) -> ET.Element | None:
    """``element``, or the file it names (``<metrics file="Metrics"/>``: JSBSim adds ``.xml`` when missing)."""
    if element is None or not element.get("file"):
        return element
    name = element.get("file")
    return _xml(model_dir / (name if name.endswith(".xml") else f"{name}.xml"))


def _xml(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"{path}: cannot read: {exc}") from exc


def airframe(spec: ModelSpec) -> Airframe:
    """The :class:`Airframe` of ``spec``, read from its JSBSim XML (and included files)."""
    return _airframe(spec.name, spec.type, spec.aircraft_path, spec.engine_path, spec.diagonal_m)


@functools.cache
def _airframe(
    name: str, kind: VehicleType, aircraft_path: Path, engine_path: Path, diagonal_m: float | None
) -> Airframe:
    model_dir = aircraft_path / name
    root = _xml(model_dir / f"{name}.xml")
    metrics = _included(root.find("metrics"), model_dir)
    span = metrics.find("wingspan") if metrics is not None else None
    if kind == "multicopter" and diagonal_m is not None:
        span_m = float(diagonal_m)
    elif span is not None and span.text:
        unit = span.get("unit", "FT").upper()
        if unit not in _FT_PER_UNIT:
            raise ModelError(f"{model_dir}: wingspan in unknown unit {unit!r}")
        span_m = float(span.text) * _FT_PER_UNIT[unit] * FT_TO_M
    else:
        raise ModelError(f"{model_dir}: no wingspan in the metrics (and no diagonal_m in imflysim.yaml)")
    propulsion = _included(root.find("propulsion"), model_dir)
    engines = [] if propulsion is None else propulsion.findall("engine")
    engine: EngineKind = "none"
    if engines:  # where JSBSim looks for an engine file: the engine path, the model's Engines/, the model
        name = f"{engines[0].get('file')}.xml"
        found = [p for p in (engine_path / name, model_dir / "Engines" / name, model_dir / name) if p.is_file()]
        if not found:
            raise ModelError(f"{model_dir}: engine file {name!r} not found")
        engine = _ENGINE_KINDS.get(_xml(found[0]).tag, "none")
    elif kind == "multicopter":  # rotors as JSBSim systems (ours): brushless motors, one per rotor
        return Airframe(span_m=span_m, engine="electric", engine_count=4)
    return Airframe(span_m=span_m, engine=engine, engine_count=len(engines))


def available_models(aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR) -> list[str]:
    """Names that :func:`resolve_model` accepts."""
    own = (
        sorted(p.name for p in aircraft_dir.glob("*") if (p / "imflysim.yaml").is_file())
        if aircraft_dir.is_dir()
        else []
    )
    return own + sorted(STOCK_MODELS)
