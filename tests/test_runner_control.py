"""The live runner and the replay runner answer the same control calls the same way (issue 17): one base.

Both are driven through one sequence — the wrong-state errors, speed checks, start, pause (the shown
snapshot then holds), resume, set_speed, reset, listeners, the achieved real-time factor — against a real
simulation (one JSBSim quadrotor) and a real recording of one.
"""

from __future__ import annotations

import threading

import pytest

from imflysim.errors import SimStateError
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun, ReplayRunner
from imflysim.sim.runner import Runner, RunState, SimRunner
from imflysim.sim.scenarios import parse_scenario
from recording_helpers import fly

ONE_QUAD = """\
name: one-quad
seed: 3
origin: {lat_deg: 32.5, lon_deg: 116.8, alt_m: 25}
camps:
  - {name: blue, color: "#3070ff"}
groups:
  - {name: quad, count: 1, model: imfly_quad, camp: blue, altitude_m: 20}
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 4 s flight of one quadrotor, recorded."""
    recorder = Recorder(tmp_path_factory.mktemp("control"))
    fly(parse_scenario(ONE_QUAD), 4.0, recorder)
    (path,) = recorder.close()
    assert recorder.error is None
    return path


@pytest.fixture(params=["live", "replay"])
def runner(request, recording):
    made: Runner = (
        SimRunner(parse_scenario(ONE_QUAD), speed=1.0)
        if request.param == "live"
        else ReplayRunner(RecordedRun(recording), speed=1.0)
    )
    yield made
    made.close()


def wait_for_snapshots(runner: Runner, count: int) -> list:
    """The next ``count`` snapshots the runner publishes (through a listener), waiting for them."""
    seen: list = []
    enough = threading.Event()

    def listen(snapshot) -> None:
        seen.append(snapshot)
        if len(seen) >= count:
            enough.set()

    runner.add_listener(listen)
    assert enough.wait(30), f"{type(runner).__name__} published {len(seen)} of {count} snapshots"
    runner._listeners.remove(listen)
    return seen


def test_the_live_and_the_replay_runner_answer_the_same_control_calls(runner):
    name = runner.subject
    first = runner.latest
    assert isinstance(runner, Runner) and runner.state is RunState.READY and runner.speed == 1.0
    assert first.time_s == 0.0 and runner.achieved_rtf == 0.0
    for call, verb in ((runner.pause, "pause"), (runner.resume, "resume")):
        with pytest.raises(SimStateError, match=f"cannot {verb}: {name} is ready"):
            call()
    for bad in (0.0, 5000.0):
        with pytest.raises(SimStateError, match=f"speed {bad:g}.* is outside 0.01..1000"):
            runner.set_speed(bad)
    assert runner.speed == 1.0 and runner.state is RunState.READY and runner.latest is first  # nothing changed

    runner.set_speed(4.0)
    runner.start()
    assert runner.state is RunState.RUNNING and runner.speed == 4.0
    with pytest.raises(SimStateError, match=f"cannot start: {name} is running \\(reset first\\)"):
        runner.start()
    seen = wait_for_snapshots(runner, 10)
    times = [s.time_s for s in seen]
    assert times == sorted(times) and times[0] > 0.0  # published in order, after the first
    assert runner.achieved_rtf > 0.0

    runner.pause()
    assert runner.state is RunState.PAUSED and runner.achieved_rtf == 0.0
    held = runner.latest
    with pytest.raises(SimStateError, match=f"cannot pause: {name} is paused"):
        runner.pause()
    runner._thread.join(timeout=0.3)  # a paused runner publishes nothing: the snapshot shown holds
    assert runner.latest is held

    runner.resume()
    assert runner.state is RunState.RUNNING
    later = wait_for_snapshots(runner, 3)
    assert later[0].time_s > held.time_s

    runner.set_speed(None)
    assert runner.speed is None
    runner.reset()
    assert runner.state is RunState.READY and runner.latest.time_s == 0.0
    with pytest.raises(SimStateError, match=f"cannot resume: {name} is ready"):
        runner.resume()
