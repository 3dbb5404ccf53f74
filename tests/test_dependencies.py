"""The dependencies whose internals we read are pinned to the versions the contract tests ran on."""

from __future__ import annotations

import tomllib
from importlib.metadata import version
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def _requirement(name: str) -> Requirement:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    found = [Requirement(r) for r in project["dependencies"] if Requirement(r).name == name]
    assert len(found) == 1, f"pyproject.toml lists {name} {len(found)} times"
    return found[0]


def test_pymavlink_is_pinned_to_the_version_installed():
    # mavlink/decode.py reads pymavlink's unpacker internals (``unpacker``, ``orders``, ``_header``): the
    # byte-equality tests are the contract, and they hold for the version they ran on, not for a range.
    req = _requirement("pymavlink")
    specs = list(req.specifier)
    assert len(specs) == 1 and specs[0].operator == "==", f"pymavlink must be pinned exactly, not {req.specifier}"
    assert specs[0].version == version("pymavlink")


def test_the_lock_pins_what_pyproject_pins():
    lock = (ROOT / "requirements.lock").read_text().splitlines()
    pinned = {
        line.split("==")[0].lower(): line.split("==")[1] for line in lock if "==" in line and not line[0].isspace()
    }
    assert pinned["pymavlink"] == next(iter(_requirement("pymavlink").specifier)).version
