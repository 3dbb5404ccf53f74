"""Package imports point one way (ARCHITECTURE.md: leaves → subsystems → runtime → api)."""

import ast
from pathlib import Path

PKG = Path(__file__).parents[1] / "backend" / "imflysim"

LEAVES = {"frames", "errors", "settings", "ports"}
# package → packages it must not import (ARCHITECTURE.md's table, plus "nothing above")
FORBIDDEN = {
    "schema": {
        "fastapi",
        "imflysim.api",
        "imflysim.sim",
        "imflysim.physics",
        "imflysim.runtime",
        "imflysim.referee",
        "imflysim.console",
        "imflysim.mavlink",
        "imflysim.autopilot",
    },
    "physics": {
        "imflysim.mavlink",
        "imflysim.api",
        "imflysim.referee",
        "imflysim.sim",
        "imflysim.runtime",
        "imflysim.console",
        "imflysim.autopilot",
        "fastapi",
    },
    "sensors": {"imflysim.mavlink", "imflysim.api", "imflysim.runtime", "imflysim.referee", "imflysim.console"},
    "autopilot": {"imflysim.api", "imflysim.referee", "imflysim.runtime", "imflysim.console", "fastapi"},
    "mavlink": {"imflysim.api", "imflysim.referee", "imflysim.runtime", "imflysim.console", "fastapi"},
    "datalink": {"imflysim.api", "imflysim.referee", "imflysim.runtime", "imflysim.console", "fastapi"},
    "swarm": {"imflysim.api", "imflysim.runtime", "fastapi"},
    "sim": {"imflysim.api", "imflysim.referee", "imflysim.console", "imflysim.runtime", "fastapi"},
    "console": {"imflysim.referee", "imflysim.api", "imflysim.runtime", "fastapi", "imflysim.sim"},
    "referee": {"imflysim.console", "imflysim.api", "fastapi"},
    "runtime": {"imflysim.api", "fastapi"},
    "access": {
        "imflysim.api",
        "imflysim.runtime",
        "imflysim.referee",
        "imflysim.console",
        "imflysim.sim",
        "imflysim.mavlink",
        "imflysim.autopilot",
        "imflysim.physics",
        "fastapi",
        "starlette",
    },
    "camera": {
        "imflysim.api",
        "imflysim.mavlink",
        "imflysim.runtime",
        "imflysim.referee",
        "imflysim.console",
        "fastapi",
    },
    "px4sim": {
        "imflysim.api",
        "imflysim.referee",
        "imflysim.console",
        "imflysim.runtime",
        "imflysim.sim",
        "imflysim.autopilot",
        "fastapi",
    },
    "recording": {
        "imflysim.api",
        "imflysim.referee",
        "imflysim.runtime",
        "imflysim.console",
        "imflysim.mavlink",
        "fastapi",
    },
    "envs": {"imflysim.api", "imflysim.referee", "imflysim.console", "imflysim.runtime", "fastapi"},
    "validation": {
        "imflysim.api",
        "imflysim.referee",
        "imflysim.console",
        "imflysim.runtime",
        "imflysim.mavlink",
        "imflysim.sim",
        "fastapi",
    },
}
for leaf in LEAVES:
    FORBIDDEN[leaf] = {"imflysim." + p for p in FORBIDDEN} - {"imflysim." + x for x in LEAVES} | {"fastapi"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _owner(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0].removesuffix(".py")


def test_imports_point_one_way():
    violations = []
    for path in sorted(PKG.rglob("*.py")):
        owner = _owner(path)
        banned = FORBIDDEN.get(owner, set())
        for name in _imports(path):
            if any(name == b or name.startswith(b + ".") for b in banned):
                violations.append(f"{path.relative_to(PKG)} imports {name}")
    assert not violations, "imports against ARCHITECTURE.md:\n" + "\n".join(violations)


def test_the_checker_sees_real_imports():
    # guard against a walker that finds nothing: sim must be seen importing physics
    assert any("imflysim.physics" in n for n in _imports(PKG / "sim" / "node.py"))


def test_no_module_imports_another_packages_private_names():
    """A name with a leading underscore is its package's own: another package that needs it gets a public,
    documented name (validation/alfa_replay.py once imported autopilot.fixedwing._GAIN_PROPERTIES)."""
    violations = []
    for path in sorted(PKG.rglob("*.py")):
        owner = _owner(path)
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.level == 0
                and node.module.startswith("imflysim.")
            ):
                source = node.module.split(".")[1]
                private = [a.name for a in node.names if a.name.startswith("_")]
                if private and source != owner:
                    violations.append(f"{path.relative_to(PKG)} imports {', '.join(private)} from {node.module}")
    assert not violations, "\n".join(violations)
