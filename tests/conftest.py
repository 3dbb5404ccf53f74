"""Shared fixtures. The API fixtures fly real JSBSim physics on a tiny scenario."""

from __future__ import annotations

import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

TINY_YAML = textwrap.dedent(
    """\
    name: tiny
    description: two Cessnas and a quadcopter
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    camps:
      - {name: blue, color: "#3070ff"}
      - {name: red, color: "#ff3030"}
    groups:
      - {name: fw, count: 2, model: c172x, camp: blue, altitude_m: 300}
      - {name: quad, model: F450, camp: red, altitude_m: 50, layout: {center: {north_m: -200}}}
    """
)
PAIR_YAML = textwrap.dedent(
    """\
    name: pair
    origin: {lat_deg: 47.1, lon_deg: 8.1, alt_m: 500}
    camps: [{name: blue}]
    groups:
      - {name: lead, model: c172x, camp: blue, altitude_m: 400}
      - {name: hover, model: F450, camp: blue, altitude_m: 30, layout: {center: {east_m: 100}}}
    """
)


BROWSER_RERUNS = 1
"""How many times a failed test in a real browser runs again (Playwright's own runner retries on CI too)."""


def pytest_collection_modifyitems(config, items):
    """A test in a real headless Chromium gets one more run if it fails: software WebGL on a loaded machine
    has shown one-off failures (a frame that had not yet arrived). A rerun is reported in the summary ("R",
    "1 rerun"), and a test that fails twice fails the suite; every other test runs once."""
    if not config.pluginmanager.hasplugin("rerunfailures"):
        return
    for item in items:
        if item.get_closest_marker("browser") is not None and item.get_closest_marker("flaky") is None:
            item.add_marker(pytest.mark.flaky(reruns=BROWSER_RERUNS, reruns_delay=2))


@pytest.fixture
def api_settings(tmp_path: Path):
    """Settings whose scenarios directory holds tiny.yaml, pair.yaml and a broken file."""
    from imflysim.settings import Settings

    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    (scenarios / "tiny.yaml").write_text(TINY_YAML)
    (scenarios / "pair.yaml").write_text(PAIR_YAML)
    (scenarios / "broken.yaml").write_text("name: broken\ngroups: 3\n")
    return Settings(scenario=scenarios / "tiny.yaml", scenarios_dir=scenarios, referee_port=0, autostart=False)


@pytest.fixture
def api_runtime(api_settings) -> Iterator:
    """A runtime on tiny.yaml at speed "max" (as fast as possible); closed afterwards."""
    from imflysim.runtime import Runtime

    runtime = Runtime(api_settings, speed=None)
    yield runtime
    runtime.close()


@pytest.fixture
def api_client(api_settings, api_runtime) -> Iterator:
    """A TestClient (lifespan running) on an app around ``api_runtime``."""
    from fastapi.testclient import TestClient

    from imflysim.api import create_app

    with TestClient(create_app(api_settings, api_runtime)) as client:
        yield client
