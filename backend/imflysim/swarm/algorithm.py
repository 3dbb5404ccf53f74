"""The onboard-algorithm interface: the base class a user's swarm algorithm subclasses.

A node's companion computer (the paper's "NX" board) runs one algorithm, named in the
scenario as ``groups[i].onboard: {class: "package.module:Name", rate_hz, config}``.
The class subclasses :class:`OnboardAlgorithm`, takes an :class:`OnboardContext` (who
and where it is, its validated config), and implements :meth:`OnboardAlgorithm.step`:
an :class:`~imflysim.swarm.observation.Observation` in, :class:`~imflysim.swarm.actions.
Actions` out, called in simulated time at ``rate_hz`` by the node's
:class:`~imflysim.swarm.runner.OnboardRunner`, which contains its exceptions and
overruns. A class that takes settings declares them as a pydantic model in
:attr:`OnboardAlgorithm.Config`: the scenario's ``config`` is validated against it
before anything flies, and a bad value is refused with its field path. Two examples
ship in ``swarm/examples/``: a formation follower and a pursuit. docs/swarm.md has the
whole contract and a minimal algorithm.
"""

from __future__ import annotations

import abc
import enum
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pydantic import BaseModel, ValidationError

from imflysim.schema.swarm import CLASS_PATH


class VehicleKind(enum.StrEnum):
    MULTIROTOR = "multirotor"
    FIXED_WING = "fixed_wing"


@dataclass(frozen=True)
class OnboardContext:
    """Who the algorithm flies and with what settings (fixed for its lifetime)."""

    node_id: str
    group: str
    camp: str
    vehicle: VehicleKind
    group_node_ids: tuple[str, ...]
    """Every node of the node's group, in scenario order (the node itself included)."""
    rate_hz: float
    seed: int
    """The node's seed (``crc32(f"{scenario seed}:{node id}")``, as JSBSim's): for the algorithm's own draws."""
    config: Any = None
    """The validated :attr:`OnboardAlgorithm.Config` instance, or the scenario's mapping if the class has none."""
    formation: Any = None
    """The group's formation block (``schema.swarm.FormationSpec``), ``None`` if it flies none."""
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(lat_deg, lon_deg, alt_m) of the common frame (the scenario origin)."""
    camp_node_ids: tuple[str, ...] = field(default=())
    """Every node of the node's camp."""

    @property
    def index_in_group(self) -> int:
        return self.group_node_ids.index(self.node_id)


class OnboardAlgorithm(abc.ABC):
    """Base of every onboard algorithm. Subclass it, set :attr:`Config` if it takes settings, implement
    :meth:`step`. Keep state in the instance (declare it in ``__init__``); never block or sleep: a step
    is simulated time, and a step that overruns its budget or raises puts the node in its safe mode."""

    Config: ClassVar[type[BaseModel] | None] = None
    """A pydantic model of the scenario's ``config`` (``None``: the raw mapping is passed)."""

    def __init__(self, context: OnboardContext):
        self.context = context

    @property
    def config(self) -> Any:
        return self.context.config

    @abc.abstractmethod
    def step(self, observation):
        """One step at ``observation.time_s``: return :class:`~imflysim.swarm.actions.Actions` (``None``: nothing)."""


class OnboardLoadError(ValueError):
    """An onboard class cannot be found, is not an :class:`OnboardAlgorithm`, or its config is invalid.

    ``problems`` is a list of ``(field path under the onboard block, message)``."""

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{p}: {m}" if p else m for p, m in problems))


def load_algorithm(class_path: str) -> type[OnboardAlgorithm]:
    """The class named ``package.module:Name`` (imported), or :class:`OnboardLoadError` saying why not."""
    if not isinstance(class_path, str) or not CLASS_PATH.match(class_path):
        raise OnboardLoadError([("class", f"{class_path!r} is not 'package.module:ClassName'")])
    module_name, _, name = class_path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise OnboardLoadError([("class", f"module {module_name!r} not found ({exc.name} is missing)")]) from None
    except Exception as exc:  # a user module that fails on import
        raise OnboardLoadError([("class", f"importing {module_name!r} failed: {type(exc).__name__}: {exc}")]) from None
    cls = getattr(module, name, None)
    if cls is None:
        raise OnboardLoadError([("class", f"module {module_name!r} has no {name!r}")])
    if not (isinstance(cls, type) and issubclass(cls, OnboardAlgorithm)):
        raise OnboardLoadError([("class", f"{class_path} is not a subclass of imflysim.swarm.OnboardAlgorithm")])
    if getattr(cls, "__abstractmethods__", None):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise OnboardLoadError([("class", f"{class_path} does not implement {missing}")])
    return cls


def validate_config(cls: type[OnboardAlgorithm], config: Mapping[str, Any] | None) -> Any:
    """``config`` validated against ``cls.Config`` (the mapping itself when the class declares none)."""
    config = {} if config is None else config
    if cls.Config is None:
        return dict(config)
    try:
        return cls.Config.model_validate(dict(config))
    except ValidationError as exc:
        problems = [(".".join(["config", *(str(p) for p in e["loc"])]), e["msg"]) for e in exc.errors()]
        raise OnboardLoadError(problems) from None
