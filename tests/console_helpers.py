"""The console tests' scenario and the runtime's MAVLink endpoints on a free port block."""

from __future__ import annotations

from console_stub import MavlinkService

CONSOLE_YAML = """\
name: console
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
camps: [{name: blue}, {name: red}]
groups:
  - {name: fw, count: 2, model: imfly_fw, camp: blue, altitude_m: 120, estimator: truth}
  - {name: quad, model: imfly_quad, camp: red, altitude_m: 0, layout: {center: {north_m: -100}}, estimator: truth}
"""


FRONTEND_PAGES = ("index.html", "pip.html")
"""The pages frontend/dist holds: the console, the referee's picture-in-picture (frontend/vite.config.ts)."""


def ensure_frontend_built() -> None:
    """frontend/dist, built when a page is missing (npm ci first when there are no node modules)."""
    import shutil
    import subprocess

    import pytest

    from imflysim.settings import PROJECT_ROOT

    frontend = PROJECT_ROOT / "frontend"
    if all((frontend / "dist" / page).is_file() for page in FRONTEND_PAGES):
        return
    npm = shutil.which("npm")
    if npm is None:
        pytest.fail("frontend/dist is missing and npm is not installed (make frontend builds it)")
    if not (frontend / "node_modules").is_dir():
        subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=frontend, check=True)
    subprocess.run([npm, "run", "build"], cwd=frontend, check=True)


def start_endpoints(runtime):
    """The runtime's MAVLink endpoints (``runtime.mavlink``), on a free port block (tests run side by side).

    The settings of these tests turn the runtime's own endpoints off: two services on the
    same autopilots would race for each autopilot's events (STATUSTEXT, mission progress)."""
    assert runtime.mavlink is None, "turn the runtime's own endpoints off (Settings(mavlink=False))"
    import random

    from imflysim.mavlink.service import MavlinkPortError

    for offset in random.Random().sample(range(3000, 9000, 300), 12):
        try:
            runtime.mavlink = MavlinkService.for_runner(runtime.runner, port_offset=offset)
        except MavlinkPortError:
            continue
        runtime.add_service(runtime.mavlink)
        return
    raise RuntimeError("no free MAVLink port block")
