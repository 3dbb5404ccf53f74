"""The recording tests' fleet and a headless flight that offers every snapshot to a recorder."""

from __future__ import annotations

import textwrap

from imflysim.recording.recorder import Recorder
from imflysim.sim.simulation import Simulation

FLEET_YAML = textwrap.dedent(
    """\
    name: fleet
    seed: 7
    origin: {lat_deg: 32.5, lon_deg: 116.8, alt_m: 25}
    camps:
      - {name: blue, color: "#3070ff"}
      - {name: red, color: "#ff3030"}
    groups:
      - {name: quad, count: 2, model: imfly_quad, camp: blue, altitude_m: 20}
      - {name: wing, model: imfly_fw, camp: red, altitude_m: 150, layout: {center: {north_m: -300}}}
    """
)


def fly(scenario, seconds: float, recorder: Recorder | None = None) -> list:
    sim = Simulation(scenario)
    live = [sim.latest]
    if recorder is not None:
        recorder.offer(sim.latest, scenario)
    while sim.time_s < seconds - 1e-9:
        snap = sim.step()
        live.append(snap)
        if recorder is not None:
            recorder.offer(snap, scenario)
    return live
