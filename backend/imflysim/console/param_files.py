"""Parameter files: QGC/PX4 ``.params``, ArduPilot ``.parm`` / ``.param``, ``NAME=value`` lines, and YAML.

- ``params`` (QGroundControl's "Save to file", PX4's format): ``#`` comments, then
  one parameter per line, tab separated: vehicle id, component id, name, value,
  MAV_PARAM_TYPE. Lines for another component than the autopilot's are kept (the
  component is not checked), as QGC does. A ``.params`` file written as
  ``NAME,VALUE`` lines (ArduPilot ships some so) is read as ``parm``.
- ``parm``: ArduPilot's files — MAVProxy's ``.parm`` (``NAME VALUE``, spaces or tabs)
  and Mission Planner's ``.param`` (``NAME,VALUE``); ``#`` starts a comment anywhere on
  a line; hexadecimal values (``0x…``) as MAVProxy reads them. They carry no types.
- ``txt``: ``NAME=value`` per line, ``#`` comments.
- ``yaml``: a mapping ``NAME: value``.

Parsers return ``(values, types)``: ``types`` maps a name to its MAV_PARAM_TYPE code
(:data:`PARAM_TYPES`) where the file says it, and the code is carried unchanged to the
writers and to a push (whole-valued REAL32 values stay REAL32, UINT8 stays UINT8).
They raise :class:`~imflysim.errors.FileFormatError` naming the line and field; a file
that does not parse whole is refused whole.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import yaml
from pymavlink.dialects.v20 import common as mav

from imflysim.errors import FileFormatError

NAME = re.compile(r"^[A-Za-z0-9_]{1,16}$")


@dataclass(frozen=True)
class ParamType:
    """A MAV_PARAM_TYPE a parameter file can carry: its name and the values it holds."""

    name: str
    integer: bool
    lo: float
    hi: float


_REAL32_MAX = 3.4028234663852886e38
PARAM_TYPES: dict[int, ParamType] = {
    mav.MAV_PARAM_TYPE_UINT8: ParamType("UINT8", True, 0, 2**8 - 1),
    mav.MAV_PARAM_TYPE_INT8: ParamType("INT8", True, -(2**7), 2**7 - 1),
    mav.MAV_PARAM_TYPE_UINT16: ParamType("UINT16", True, 0, 2**16 - 1),
    mav.MAV_PARAM_TYPE_INT16: ParamType("INT16", True, -(2**15), 2**15 - 1),
    mav.MAV_PARAM_TYPE_UINT32: ParamType("UINT32", True, 0, 2**32 - 1),
    mav.MAV_PARAM_TYPE_INT32: ParamType("INT32", True, -(2**31), 2**31 - 1),
    mav.MAV_PARAM_TYPE_REAL32: ParamType("REAL32", False, -_REAL32_MAX, _REAL32_MAX),
}
"""MAV_PARAM_TYPE code → type. The 64-bit types are left out: a PARAM_VALUE's float cannot carry them."""
INT32, REAL32 = mav.MAV_PARAM_TYPE_INT32, mav.MAV_PARAM_TYPE_REAL32
INT_TYPES = frozenset(code for code, t in PARAM_TYPES.items() if t.integer)
EXTENSIONS = {"params": "params", "parm": "parm", "txt": "txt", "yaml": "yaml"}
_KNOWN = ", ".join(f"{code} {t.name}" for code, t in PARAM_TYPES.items())


def type_label(code: int) -> str:
    """``REAL32 (9)``."""
    t = PARAM_TYPES.get(code)
    return f"{t.name} ({code})" if t else f"type {code}"


def default_type(value: float) -> int:
    """The type written for a value whose type nobody said: INT32 when whole, else REAL32."""
    return INT32 if value == int(value) else REAL32


def _name(text: str, source: str, where: str) -> str:
    if not NAME.match(text):
        raise FileFormatError(
            source, [(f"{where}, field name", f"{text!r} is not a parameter name (A-Z, 0-9, _; ≤ 16)")]
        )
    return text


def _value(text, source: str, where: str) -> float:
    if isinstance(text, bool):
        raise FileFormatError(source, [(f"{where}, field value", f"{text!r} is not a number")])
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise FileFormatError(source, [(f"{where}, field value", f"{text!r} is not a number")]) from None
    if not math.isfinite(v):
        raise FileFormatError(source, [(f"{where}, field value", f"{text!r} is not a finite number")])
    return v


def check_typed(value: float, code: int, source: str, where: str, text: str | None = None) -> None:
    """Refuse a value its MAV_PARAM_TYPE cannot hold (not whole, out of range)."""
    t = PARAM_TYPES.get(code)
    if t is None:
        raise FileFormatError(
            source, [(f"{where}, field type", f"{code} is not a MAV_PARAM_TYPE a file can carry ({_KNOWN})")]
        )
    shown = text if text is not None else f"{value:g}"
    if t.integer and value != int(value):
        raise FileFormatError(source, [(f"{where}, field value", f"{shown} is not whole, but the type is {t.name}")])
    if not t.lo <= value <= t.hi:
        raise FileFormatError(
            source, [(f"{where}, field value", f"{shown} is outside {t.name}'s range {t.lo:g}..{t.hi:g}")]
        )


def parse(fmt: str, content: str, source: str | None = None) -> tuple[dict[str, float], dict[str, int]]:
    source = source or f"<{fmt} file>"
    types: dict[str, int] = {}
    if fmt == "params":
        values, types = parse_params(content, source)
    elif fmt == "parm":
        values = parse_parm(content, source)
    elif fmt == "txt":
        values = parse_txt(content, source)
    elif fmt == "yaml":
        values = parse_yaml(content, source)
    else:
        raise FileFormatError(source, [("format", f"unknown parameter format {fmt!r} (params, parm, txt or yaml)")])
    if not values:
        raise FileFormatError(source, [("", "no parameters in the file")])
    return values, types


def _data_lines(content: str):
    for lineno, line in enumerate(content.splitlines(), start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            yield lineno, line


def parse_params(content: str, source: str = "<params file>") -> tuple[dict[str, float], dict[str, int]]:
    first = next(_data_lines(content), None)
    if first is not None and len(_split(first[1])) != 5 and len(_parm_fields(first[1])) == 2:
        return parse_parm(content, source), {}  # NAME,VALUE lines in a .params file (ArduPilot writes these too)
    values: dict[str, float] = {}
    types: dict[str, int] = {}
    for lineno, line in _data_lines(content):
        where = f"line {lineno}"
        fields = _split(line)
        if len(fields) != 5:
            raise FileFormatError(
                source,
                [
                    (
                        where,
                        f"expected 5 tab-separated fields (vehicle id, component id, name, "
                        f"value, type), found {len(fields)}",
                    )
                ],
            )
        for k, field in ((0, "vehicle id"), (1, "component id"), (4, "type")):
            if not fields[k].isdigit():
                raise FileFormatError(source, [(f"{where}, field {field}", f"{fields[k]!r} is not a whole number")])
        code = int(fields[4])
        if code not in PARAM_TYPES:
            raise FileFormatError(
                source, [(f"{where}, field type", f"{code} is not a MAV_PARAM_TYPE a node can take ({_KNOWN})")]
            )
        name = _name(fields[2], source, where)
        value = _value(fields[3], source, where)
        check_typed(value, code, source, where, fields[3])
        if name in values:
            raise FileFormatError(source, [(f"{where}, field name", f"{name} appears twice")])
        values[name] = value
        types[name] = code
    return values, types


def _split(line: str) -> list[str]:
    return [f.strip() for f in (line.split("\t") if "\t" in line else line.split())]


def _parm_fields(line: str) -> list[str]:
    """``NAME VALUE`` / ``NAME,VALUE`` / tabs, a trailing ``# comment`` cut (MAVProxy's reading)."""
    return line.split("#", 1)[0].replace(",", " ").split()


def parse_parm(content: str, source: str = "<parm file>") -> dict[str, float]:
    values: dict[str, float] = {}
    for lineno, raw in enumerate(content.splitlines(), start=1):
        fields = _parm_fields(raw)
        if not fields:
            continue
        where = f"line {lineno}"
        if len(fields) != 2:
            raise FileFormatError(source, [(where, f"expected NAME VALUE or NAME,VALUE, found {raw.strip()!r}")])
        name = _name(fields[0], source, where)
        text = fields[1]
        if text.lower().startswith(("0x", "-0x")):
            try:
                value = float(int(text, 16))
            except ValueError:
                raise FileFormatError(source, [(f"{where}, field value", f"{text!r} is not a number")]) from None
        else:
            value = _value(text, source, where)
        if name in values:
            raise FileFormatError(source, [(f"{where}, field name", f"{name} appears twice")])
        values[name] = value
    return values


def parse_txt(content: str, source: str = "<txt file>") -> dict[str, float]:
    values: dict[str, float] = {}
    for lineno, raw in enumerate(content.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"line {lineno}"
        if "=" not in line:
            raise FileFormatError(source, [(where, f"expected NAME=value, found {line!r}")])
        name, value = (p.strip() for p in line.split("=", 1))
        name = _name(name, source, where)
        if name in values:
            raise FileFormatError(source, [(f"{where}, field name", f"{name} appears twice")])
        values[name] = _value(value, source, where)
    return values


def parse_yaml(content: str, source: str = "<yaml file>") -> dict[str, float]:
    try:
        node = yaml.compose(content, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise FileFormatError(source, [(where, f"YAML syntax error: {getattr(exc, 'problem', exc)}")]) from None
    if node is None:
        return {}
    if not isinstance(node, yaml.MappingNode):
        raise FileFormatError(source, [(f"line {node.start_mark.line + 1}", "expected a mapping NAME: value")])
    values: dict[str, float] = {}
    for key, val in node.value:
        where = f"line {key.start_mark.line + 1}"
        if not isinstance(key, yaml.ScalarNode) or not isinstance(val, yaml.ScalarNode):
            raise FileFormatError(source, [(where, "expected NAME: value")])
        name = _name(str(key.value), source, where)
        if name in values:
            raise FileFormatError(source, [(f"{where}, field name", f"{name} appears twice")])
        loaded = yaml.safe_load(yaml.serialize(val))
        values[name] = _value(loaded, source, where)
    return values


# -- writers --------------------------------------------------------------------------
def _fmt(value: float, code: int) -> str:
    if code in INT_TYPES:
        return str(int(value))
    return repr(float(value))  # the shortest text that reads back as the same number


def write(
    fmt: str, values: dict[str, tuple[float, int]], system_id: int = 1, component_id: int = 1, title: str = ""
) -> str:
    """``values``: name → (value, MAV_PARAM_TYPE code), written as given."""
    names = sorted(values)
    for n in names:
        check_typed(values[n][0], values[n][1], "<export>", n)
    if fmt == "params":
        head = [
            "# Onboard parameters for Vehicle " + str(system_id) + (f" ({title})" if title else ""),
            "#",
            "# Stack: PX4 Pro",
            "# Vehicle-Id Component-Id Name Value Type",
        ]
        lines = [f"{system_id}\t{component_id}\t{n}\t{_fmt(*values[n])}\t{values[n][1]}" for n in names]
        return "\n".join(head + lines) + "\n"
    if fmt == "parm":
        head = [f"# {title}"] if title else []
        return "\n".join(head + [f"{n:<16} {_fmt(*values[n])}" for n in names]) + "\n"
    if fmt == "txt":
        head = [f"# {title}"] if title else []
        return "\n".join(head + [f"{n}={_fmt(*values[n])}" for n in names]) + "\n"
    if fmt == "yaml":
        head = [f"# {title}"] if title else []
        return "\n".join(head + [f"{n}: {_fmt(*values[n])}" for n in names]) + "\n"
    raise FileFormatError("<export>", [("format", f"unknown parameter format {fmt!r} (params, parm, txt or yaml)")])
