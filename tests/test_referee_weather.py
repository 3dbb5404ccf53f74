"""Weather from the referee panel: the running wind, gusts and turbulence, as PUT /api/sim/weather changes them.

A quadrotor stands on its gear in still air; the panel's wind reaches it (JSBSim's airspeed of
a vehicle at rest is the wind) at the next snapshots. Presets fill the form; a bad form (a gust
longer than its interval) is refused in the panel with the field named, and changes nothing.
The last test does it in a real headless Chromium through the API server's /referee/ proxy.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from imflysim.physics.fdm import FIELD_INDEX
from imflysim.referee.service import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, chromium_page, free_port, serving

SCENARIO = {
    "name": "weather",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": "#ff0000"}],
    "groups": [{"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0, "estimator": "truth"}],
}
AIRSPEED = FIELD_INDEX["airspeed_mps"]


def _felt_wind_mps(runtime: Runtime, seconds: float) -> float:
    """The airspeed of the vehicle at rest, averaged over the last ``seconds`` stepped."""
    sim = runtime.runner.simulation
    end = sim.time_s + seconds
    samples = []
    while sim.time_s < end:
        samples.append(float(sim.step().states[0, AIRSPEED]))
    return float(np.mean(samples[len(samples) // 2 :]))


def test_the_panel_changes_the_wind_the_vehicles_feel_and_refuses_a_bad_form(tmp_path):
    runtime = Runtime(Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        runtime.runner.run_until(2.0)
        weather = referee.weather
        assert _felt_wind_mps(runtime, 1.0) < 0.2
        weather.wind_speed.value = 12.0
        weather.wind_from.value = 270.0
        assert weather.apply(), weather.message.content
        env = runtime.runner.simulation.scenario.environment
        assert env.wind.speed_mps == 12.0 and env.wind.from_deg == 270.0 and env.weather is None
        assert _felt_wind_mps(runtime, 3.0) == pytest.approx(12.0, abs=0.3)  # uniform profile: at the gear too
        assert "12 m/s from 270°" in weather.message.content
        # a preset fills the form; applied, its profile and turbulence come with it, the direction stays the form's
        weather.preset.value = "windy"
        assert weather.wind_speed.value == 9.0 and weather.turbulence.value == "milspec"
        weather.wind_from.value = 90.0
        assert weather.apply()
        env = runtime.runner.simulation.scenario.environment
        assert env.weather == "windy" and env.wind.from_deg == 90.0 and env.wind.profile.type == "power_law"
        assert env.turbulence.severity == "moderate"
        # a bad form: refused, said, nothing changed
        weather.gust_amplitude.value = 4.0
        weather.gust_duration.value = 30.0
        weather.gust_interval.value = 10.0
        assert not weather.apply()
        assert "⚠" in weather.message.content and "wind.gusts" in weather.message.content
        assert "duration_s" in weather.message.content
        assert runtime.runner.simulation.scenario.environment is env
    finally:
        referee.close()
        runtime.close()


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_the_weather_panel_in_the_browser_sets_the_wind_and_shows_a_refusal(tmp_path):
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    try:
        with serving(settings, runtime) as base:
            with chromium_page({"width": 1280, "height": 800}, CHROMIUM_ARGS) as (page, _):
                page.set_default_timeout(180_000)
                page.goto(f"{base}/referee/")
                page.get_by_text("IMFlySim referee").first.wait_for()
                page.get_by_role("button", name="Start", exact=True).click()
                page.get_by_text("Weather", exact=True).first.click()  # expand the folder

                def field(label: str):
                    return page.get_by_label(label, exact=True).last  # the Weather folder's (the Scenario one: first)

                field("Wind (m/s)").fill("8")
                field("Wind from (°)").fill("180")
                time.sleep(0.5)  # let the values reach the server
                page.get_by_role("button", name="Apply weather", exact=True).click()
                page.get_by_text("✓ weather: custom, wind 8 m/s from 180°").first.wait_for()
                env = runtime.runner.simulation.scenario.environment
                assert env.wind.speed_mps == 8.0 and env.wind.from_deg == 180.0
                deadline = time.monotonic() + 120.0  # the run goes on in real time: patience, not a threshold
                felt = 0.0
                while time.monotonic() < deadline:
                    felt = float(runtime.runner.latest.states[0, AIRSPEED])  # the running snapshot's air data
                    if abs(felt - 8.0) < 0.3:
                        break
                    time.sleep(0.5)
                assert felt == pytest.approx(8.0, abs=0.3)
                field("Gust duration (s)").fill("40")
                time.sleep(0.5)
                page.get_by_role("button", name="Apply weather", exact=True).click()
                page.get_by_text("duration_s (40.0) must not exceed interval_s").first.wait_for()
                assert runtime.runner.simulation.scenario.environment is env
    finally:
        runtime.close()
