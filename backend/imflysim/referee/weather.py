"""The referee's weather panel: change the running simulation's wind, gusts and turbulence.

A **Weather** folder in the panel holds a preset (calm … storm, or custom), the mean wind (speed,
the direction it blows from), the "1 − cos" gusts (amplitude, duration, interval) and JSBSim's
turbulence (model, severity). Choosing a preset fills the fields with what it sets; **Apply
weather** sends the form to :meth:`Runtime.set_weather` — the same validation, the same
recorded event and the same :meth:`Simulation.set_weather` as ``PUT /api/sim/weather`` (the
referee is the admin's: the proxy lets only the admin in, as that route does). A preset goes
with the fields as overrides (the wind's profile stays the preset's); custom keeps the running
wind's profile. A refusal is shown in the panel with the field it names, and nothing changes.
The form follows the running weather when it changes elsewhere (REST, a new scenario).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import viser

from imflysim.errors import IMFlySimError
from imflysim.schema.scenario import WEATHER_PRESETS, EnvironmentSpec
from imflysim.sim.simulation import Simulation

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

log = logging.getLogger(__name__)

CUSTOM = "custom"
PRESETS = (CUSTOM, *WEATHER_PRESETS)
TURBULENCE_TYPES = ("none", "standard", "culp", "milspec", "tustin")
TURBULENCE_SEVERITIES = ("none", "light", "moderate", "severe")


def _show(handle, value) -> None:
    """Put ``value`` in a form field (viser's handles take it; their type stubs call ``value`` read-only)."""
    handle.value = value


class WeatherPanel:
    """The Weather folder of the referee panel (see module docstring)."""

    def __init__(self, gui: viser.GuiApi, runtime: Runtime, order: float = 1.5):
        self._runtime = runtime
        self._shown: EnvironmentSpec | None = None
        """The running weather the form was last filled from."""
        self._filling = False
        with gui.add_folder("Weather", order=order, expand_by_default=False):
            self.preset = gui.add_dropdown("Preset", PRESETS, initial_value=CUSTOM)
            self.wind_speed = gui.add_number("Wind (m/s)", 0.0, min=0.0, max=40.0, step=0.5)
            self.wind_from = gui.add_number("Wind from (°)", 0.0, min=0.0, max=359.9, step=1.0)
            self.gust_amplitude = gui.add_number("Gusts (m/s)", 0.0, min=0.0, max=40.0, step=0.5)
            self.gust_duration = gui.add_number("Gust duration (s)", 3.0, min=0.1, max=600.0, step=0.5)
            self.gust_interval = gui.add_number("Gust interval (s)", 20.0, min=0.1, max=3600.0, step=1.0)
            self.turbulence = gui.add_dropdown("Turbulence", TURBULENCE_TYPES, initial_value="none")
            self.severity = gui.add_dropdown("Severity", TURBULENCE_SEVERITIES, initial_value="light")
            self.apply_button = gui.add_button("Apply weather", color="blue", hint="Takes effect at the next snapshot")
            self.message = gui.add_markdown("")
        self.preset.on_update(lambda _: self._preset_chosen())
        self.apply_button.on_click(self._apply_clicked)
        self.refresh()

    def _apply_clicked(self, _event) -> None:
        self.apply()

    def _running(self) -> EnvironmentSpec:
        simulation = self._runtime.runner.simulation
        if isinstance(simulation, Simulation):  # live: its scenario carries the weather set while running
            return simulation.scenario.environment
        return self._runtime.scenario.environment

    def _fill(self, env: EnvironmentSpec, preset: str | None) -> None:
        self._filling = True
        try:
            _show(self.preset, preset or CUSTOM)
            _show(self.wind_speed, env.wind.speed_mps)
            _show(self.wind_from, env.wind.from_deg)
            _show(self.gust_amplitude, env.wind.gusts.amplitude_mps)
            _show(self.gust_duration, env.wind.gusts.duration_s)
            _show(self.gust_interval, env.wind.gusts.interval_s)
            _show(self.turbulence, env.turbulence.type)
            _show(self.severity, env.turbulence.severity)
        finally:
            self._filling = False

    def refresh(self) -> None:
        """Show the running weather if it changed since the form was filled."""
        env = self._running()
        if env is not self._shown:
            self._shown = env
            self._fill(env, env.weather)

    def _preset_chosen(self) -> None:
        if self._filling or self.preset.value == CUSTOM:
            return
        self._fill(EnvironmentSpec.model_validate({"weather": self.preset.value}), self.preset.value)

    def form(self) -> dict:
        """The form as a ``PUT /api/sim/weather`` body."""
        wind: dict = {
            "speed_mps": float(self.wind_speed.value),
            "from_deg": float(self.wind_from.value),
            "gusts": {
                "amplitude_mps": float(self.gust_amplitude.value),
                "duration_s": float(self.gust_duration.value),
                "interval_s": float(self.gust_interval.value),
            },
        }
        body: dict = {"turbulence": {"type": self.turbulence.value, "severity": self.severity.value}}
        if self.preset.value == CUSTOM:
            wind["profile"] = self._running().wind.profile.model_dump()
        else:
            body["weather"] = self.preset.value
        body["wind"] = wind
        return body

    def apply(self) -> bool:
        """Send the form to the running simulation; the refusal, if any, is shown and changes nothing."""
        try:
            weather = self._runtime.set_weather(self.form(), source="referee")
        except IMFlySimError as exc:
            self.message.content = f"<span style='color:#c00'>⚠ {exc}</span>"
            return False
        except Exception as exc:  # never let a click kill the panel
            log.exception("referee weather change failed")
            self.message.content = f"<span style='color:#c00'>⚠ {type(exc).__name__}: {exc}</span>"
            return False
        wind = weather["wind"]
        self.message.content = (
            f"✓ weather: {weather['weather'] or CUSTOM}, wind {wind['speed_mps']:g} m/s from {wind['from_deg']:g}°"
        )
        self.refresh()
        return True
