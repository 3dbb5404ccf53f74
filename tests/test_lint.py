"""The code habits `make lint` checks, as tests: ruff's rules and format, mypy over backend/, and test modules
that share helpers through helper modules rather than through each other."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
BIN = Path(sys.executable).parent


def _tool(name: str) -> str:
    path = BIN / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed (it is pinned in pyproject.toml's test extra)")
    return found


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_finds_nothing():
    out = _run(_tool("ruff"), "check", "backend", "tests", "bench")
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_code_is_formatted_as_ruff_formats_it():
    out = _run(_tool("ruff"), "format", "--check", "backend", "tests", "bench")
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.slow
def test_mypy_passes_over_backend():
    out = _run(_tool("mypy"))
    assert out.returncode == 0, out.stdout + out.stderr


def test_no_test_module_imports_another():
    """Shared helpers live in helper modules (mavlink_client.py, console_helpers.py, …), so a test module can
    be read, run and changed on its own."""
    offenders = []
    for path in sorted(TESTS.glob("test_*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            offenders += [
                f"{path.name}:{node.lineno} imports {n}" for n in names if n.split(".")[0].startswith("test_")
            ]
    assert not offenders, "\n".join(offenders)
