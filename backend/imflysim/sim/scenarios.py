"""Reading scenarios: YAML text or files → a validated :class:`Scenario`.

Every problem is reported as ``(field path, message)`` in a :class:`ScenarioError`
that names the source, so a user sees file, field and problem; nothing is changed
when a scenario is refused. Model names are checked against the aircraft registry.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from imflysim.errors import ModelError, ScenarioError
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.physics.terrain import load_heightmap
from imflysim.px4sim.airframes import airframe
from imflysim.px4sim.launcher import px4_executable
from imflysim.schema.px4 import AutopilotKind, Px4Spec
from imflysim.schema.scenario import Scenario
from imflysim.sim.missions import DEFAULT_SCENARIOS_DIR, check_missions


def _loc_to_path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _px4_problems(i: int, group, model) -> list[tuple[str, str]]:
    """A PX4 group's airframe must drive its model, and a named build must hold PX4's executable."""
    spec = group.px4 or Px4Spec()
    problems = []
    try:
        airframe(spec.airframe, f"group {group.name!r}").mapping_for(model, f"group {group.name!r}")
    except ModelError as exc:
        problems.append((f"groups[{i}].px4.airframe", str(exc)))
    if spec.build_dir is not None:
        try:
            px4_executable(spec.build_dir)
        except FileNotFoundError as exc:
            problems.append((f"groups[{i}].px4.build_dir", str(exc)))
    return problems


def validate_scenario(
    data: Any, source: str = "<request>", aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR, base_dir: Path | None = None
) -> Scenario:
    """Validate already-parsed data (a dict) into a :class:`Scenario`.

    Mission files are resolved against ``base_dir`` (default: the directory of ``source``
    when it is a file, else the shipped ``scenarios/``), loaded and checked.
    """
    if not isinstance(data, dict):
        raise ScenarioError(source, [("", f"a scenario must be a mapping, not {type(data).__name__}")])
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors(include_url=False):
            msg = err["msg"]
            if err["type"] == "extra_forbidden":
                msg = "unknown field"
            problems.append((_loc_to_path(err["loc"]), msg))
        raise ScenarioError(source, problems) from None
    problems = []
    for i, group in enumerate(scenario.groups):
        try:
            model = resolve_model(group.model, aircraft_dir)
        except ModelError as exc:
            problems.append((f"groups[{i}].model", str(exc)))
            continue
        if group.autopilot is AutopilotKind.PX4:
            problems.extend(_px4_problems(i, group, model))
    if problems:
        raise ScenarioError(source, problems)
    if base_dir is None and Path(source).is_file():
        base_dir = Path(source).resolve().parent
    terrain = scenario.environment.terrain
    if terrain is not None:
        if terrain.file is not None and not Path(terrain.file).is_absolute():
            terrain = terrain.model_copy(update={"file": str((base_dir or DEFAULT_SCENARIOS_DIR) / terrain.file)})
            scenario = scenario.model_copy(
                update={"environment": scenario.environment.model_copy(update={"terrain": terrain})}
            )
        o = scenario.origin
        origin = (o.lat_deg, o.lon_deg, o.alt_m)
        load_heightmap(terrain, scenario.terrain_elevation_m, None, source, origin)  # a bad file is refused here
    if any(g.mission is not None for g in scenario.groups):
        scenario, problems = check_missions(scenario, base_dir)
        if problems:
            raise ScenarioError(source, problems)
    return scenario


def parse_scenario(text: str, source: str = "<request>", aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR) -> Scenario:
    """Parse YAML (or JSON) text into a validated :class:`Scenario`."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(source, [(where, f"YAML syntax error: {problem}")]) from None
    return validate_scenario(data, source, aircraft_dir)


def load_scenario(path: str | Path, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(str(path), [("", f"cannot read file: {exc.strerror or exc}")]) from None
    return parse_scenario(text, str(path), aircraft_dir)
