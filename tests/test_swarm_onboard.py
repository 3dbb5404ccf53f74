"""The onboard-algorithm slot: loading a class, its config, the runner's schedule, and containment of bad algorithms.

The misbehaving algorithms are in ``swarm_algorithms.py``. No test here depends on how
fast the machine is: a slow step burns a set amount of CPU time far above its budget (or
blocks far above its wall-clock limit), and a well-behaved one is far below.
"""

from __future__ import annotations

import gc
import json
import math
import os
import pathlib
import pickle
import subprocess
import sys

import pytest

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import Delivery, MessageKind
from imflysim.schema.swarm import SafeMode, Watchdog
from imflysim.swarm import Actions, OnboardContext, OnboardLoadError, OwnState, PositionSetpoint, Send, VehicleKind
from imflysim.swarm.actions import AttitudeSetpoint, GuidanceSetpoint, SetMode
from imflysim.swarm.algorithm import load_algorithm, validate_config
from imflysim.swarm.runner import FaultKind, OnboardFault, OnboardRestarted, OnboardRunner, RunnerState
from imflysim.swarm.thread_clock import AVAILABLE as RUN_QUEUE_KNOWN

OWN = OwnState(0.0, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mode=FlightMode.OFFBOARD)


def runner(name: str, config=None, **kw) -> OnboardRunner:
    cls = load_algorithm(f"swarm_algorithms:{name}")
    ctx = OnboardContext(
        "n-1",
        "g",
        "red",
        VehicleKind.MULTIROTOR,
        ("n-1", "n-2"),
        kw.pop("rate_hz", 10.0),
        7,
        validate_config(cls, config),
    )
    kw.setdefault("timeout_s", 1.0)
    return OnboardRunner(cls, ctx, **kw)


def fly(r: OnboardRunner, duration_s: float, dt: float = 0.01):
    outputs = []
    for k in range(round(duration_s / dt) + 1):
        t = k * dt
        if r.due(t):
            outputs.append((t, r.step(t, OWN)))
    return outputs


def faults(outputs) -> list[OnboardFault]:
    return [e for _, o in outputs for e in o.events if isinstance(e, OnboardFault)]


# -- loading and config
def test_a_class_is_loaded_by_its_path_and_refused_with_the_reason():
    assert load_algorithm("swarm_algorithms:Echo").__name__ == "Echo"
    for path, reason in [
        ("swarm_algorithms.Echo", "is not 'package.module:ClassName'"),
        ("no_such_module:X", "module 'no_such_module' not found"),
        ("swarm_algorithms:Missing", "has no 'Missing'"),
        ("swarm_algorithms:NotAnAlgorithm", "is not a subclass of imflysim.swarm.OnboardAlgorithm"),
        ("swarm_algorithms:Incomplete", "does not implement step"),
    ]:
        with pytest.raises(OnboardLoadError, match=reason) as err:
            load_algorithm(path)
        assert err.value.problems[0][0] == "class"


def test_config_is_validated_against_the_class_config_model_with_field_paths():
    cls = load_algorithm("swarm_algorithms:Echo")
    assert validate_config(cls, {"greeting": "hello"}).greeting == "hello"
    with pytest.raises(OnboardLoadError) as err:
        validate_config(cls, {"greeting": "", "colour": "red"})
    assert {p for p, _ in err.value.problems} == {"config.greeting", "config.colour"}
    # a class without a Config model gets the mapping as it is
    assert validate_config(load_algorithm("swarm_algorithms:RaisesAt"), {"x": 1}) == {"x": 1}


# -- schedule and data
def test_steps_come_at_the_rate_in_simulated_time_with_the_messages_delivered_since_the_last():
    r = runner("Echo", {"greeting": "hi"})
    r.deliver([Delivery("n-2", "n-1", b"a", 0.01, 0.02, -70.0, 20.0)])
    out = fly(r, 1.0, dt=1 / 30)  # a 30 Hz caller, a 10 Hz algorithm
    times = [t for t, _ in out]
    assert len(times) == 11 and times[0] == 0.0
    assert all(abs(b - a - 0.1) < 1 / 30 for a, b in zip(times, times[1:]))
    assert r.instance.received == [b"a"]
    first = out[0][1].actions
    assert first.setpoint == PositionSetpoint((0.0, 0.0, -30.0)) and first.messages == (Send(b"hi 1"),)
    assert out[1][1].actions.messages == (Send(b"hi 0"),)
    assert r.stats().steps == 11 and r.stats().state is RunnerState.RUNNING


def test_a_runner_mid_flight_pickles_and_carries_on_identically():
    r = runner("Echo", {"greeting": "hi"})
    fly(r, 0.5)
    copy = pickle.loads(pickle.dumps(r))
    a = [o.actions for _, o in fly(r, 0.5)]
    b = [o.actions for _, o in fly(copy, 0.5)]
    assert a == b and copy.instance.steps == r.instance.steps


# -- containment
@pytest.mark.parametrize("safe_mode", [SafeMode.HOLD, SafeMode.RTL])
def test_a_raising_algorithm_is_contained_the_node_goes_to_its_safe_mode_and_the_traceback_is_reported(safe_mode):
    r = runner("RaisesAt", safe_mode=safe_mode)
    out = fly(r, 2.0)
    [fault] = faults(out)
    assert fault.kind is FaultKind.EXCEPTION and fault.time_s == pytest.approx(0.2)
    assert fault.message == "ZeroDivisionError: division by zero" and fault.safe_mode is safe_mode
    assert "in _divide" in fault.traceback and "return x / 0" in fault.traceback
    # the faulty step's output is dropped and replaced, once, by the safe mode
    want = FlightMode.HOLD if safe_mode is SafeMode.HOLD else FlightMode.RTL
    fault_step = [o for t, o in out if abs(t - 0.2) < 1e-9][0]
    assert fault_step.actions == Actions(commands=(SetMode(want),))
    later = [o.actions for t, o in out if t > 0.25]
    assert later and all(a == Actions() for a in later)  # and nothing after: the algorithm is no longer called
    assert r.state is RunnerState.FAULTED and r.instance is None and r.stats().faults == 1
    assert pickle.loads(pickle.dumps(fault)) == fault


def test_a_constructor_that_raises_faults_at_start_and_a_restart_tries_again():
    r = runner("RaisesInInit")
    assert r.state is RunnerState.FAULTED and r.last_fault.kind is FaultKind.START
    assert "no calibration file" in r.last_fault.message and "RuntimeError" in r.last_fault.traceback
    out = fly(r, 0.2)
    assert out[0][1].actions == Actions(commands=(SetMode(FlightMode.HOLD),))
    assert isinstance(out[0][1].events[0], OnboardFault)
    r.restart(5.0)
    assert r.state is RunnerState.FAULTED  # it raises again
    fine = runner("RaisesAt")
    fly(fine, 0.5)
    fine.restart(1.0)
    assert fine.state is RunnerState.RUNNING and fine.instance.count == 0
    assert isinstance(fine.step(1.0, OWN).events[0], OnboardRestarted)


def test_a_step_over_its_cpu_budget_faults_as_a_timeout():
    r = runner("BurnsCpu", {"cpu_s": 0.25}, timeout_s=0.05)
    out = fly(r, 0.5)
    [fault] = faults(out)
    assert fault.kind is FaultKind.TIMEOUT and fault.time_s == pytest.approx(0.1)
    assert fault.cpu_s >= 0.25 and "of CPU, over its 50 ms budget" in fault.message
    assert r.state is RunnerState.FAULTED


def test_no_garbage_collection_runs_inside_a_step():
    # A collection is charged to whichever step allocates when the thresholds pass; in a long-lived process one
    # costs hundreds of ms. The runner turns the collector off for the step and back on after it.
    r = runner("Allocates", {"containers": 20_000})
    try:
        fly(r, 0.3)
        assert r.state is RunnerState.RUNNING
        assert r.instance.collections_in_step == 0
        assert gc.isenabled()  # back on after every step
        r.instance.in_step = True  # and collections still run outside steps
        [[k] for k in range(20_000)]
        r.instance.in_step = False
        assert r.instance.collections_in_step > 0
    finally:
        gc.callbacks.remove(r.instance._collected)


def test_a_step_that_blocks_past_its_wall_clock_limit_faults():
    r = runner("Sleeps", {"sleep_s": 0.3}, timeout_s=0.05, wall_timeout_s=0.1)
    [fault] = faults(fly(r, 0.2))
    assert fault.kind is FaultKind.TIMEOUT and fault.wall_s >= 0.3 and fault.cpu_s < 0.05
    assert "over its 100 ms wall-clock limit" in fault.message


@pytest.mark.skipif(not RUN_QUEUE_KNOWN, reason="the kernel reports no run-queue wait (/proc/thread-self/schedstat)")
def test_a_load_spike_is_not_charged_to_a_step_while_a_sleep_still_is():
    # onboard_load_probe.py runs the steps at nice 19 on one CPU beside four busy loops: a step waits for the
    # CPU many times its 10 ms limits. 4 ms of work must not fault in either watchdog (on the wall-clock limit it
    # did); a 100 ms sleep is still charged to the blocked-time limit. (The runaway loop and the CPU budget:
    # the tests above and below, whose steps are charged the same CPU time with or without load.)
    tests = pathlib.Path(__file__).parent
    probe = subprocess.run(
        [sys.executable, str(tests / "onboard_load_probe.py"), str(min(os.sched_getaffinity(0)))],
        capture_output=True,
        text=True,
        cwd=tests,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])},
        timeout=600,  # a guard against a hung probe, not a measure
    )
    assert probe.returncode == 0, probe.stderr
    result = json.loads(probe.stdout.splitlines()[-1])
    limit_s = 0.01
    for name in ("computes_budget", "computes_trace"):
        worst = result[name]["worst_step"]
        assert worst["queue_wait_s"] > 3 * limit_s, (name, worst)  # the spike happened: a wall-clock limit trips
        assert result[name]["fault"] is None, (name, result[name])
    sleeps = result["sleeps"]["fault"]
    assert sleeps["kind"] == "timeout" and "wall-clock limit" in sleeps["message"] and sleeps["wall_s"] >= 0.1
    assert sleeps["cpu_s"] < limit_s


def test_an_endless_loop_is_interrupted_by_the_trace_watchdog():
    before = sys.gettrace()
    r = runner("Spins", timeout_s=0.05, watchdog=Watchdog.TRACE)
    out = fly(r, 0.3)
    assert sys.gettrace() is before  # the caller's tracer (a debugger, coverage) is restored
    [fault] = faults(out)
    assert fault.kind is FaultKind.TIMEOUT and "interrupted" in fault.message and "in step" in fault.traceback
    assert fault.cpu_s >= 0.05
    assert out[0][1].actions == Actions(commands=(SetMode(FlightMode.HOLD),))
    r2 = runner("Echo", {"greeting": "x"}, watchdog=Watchdog.TRACE)
    assert fly(r2, 0.3) and r2.state is RunnerState.RUNNING


def test_a_bad_output_faults_with_what_was_wrong():
    r = runner("ReturnsJunk")
    [fault] = faults(fly(r, 0.1))
    assert fault.kind is FaultKind.BAD_OUTPUT and fault.message == "step returned dict, not Actions"


def test_actions_refuse_bad_values_when_made():
    with pytest.raises(ValueError, match="position_ned_m must be finite"):
        PositionSetpoint((0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="unit quaternion"):
        AttitudeSetpoint((1.0, 1.0, 0.0, 0.0), 0.5)
    with pytest.raises(ValueError, match="airspeed_mps must be positive"):
        GuidanceSetpoint(0.0, 0.0, -100.0)
    with pytest.raises(ValueError, match="needs a destination"):
        Send(b"x", MessageKind.UNICAST)
    with pytest.raises(ValueError, match="payload must be bytes"):
        Send("text")
    with pytest.raises(TypeError, match="not an onboard command"):
        runner("Echo").command("rejoin")


def test_the_minimal_algorithm_of_docs_swarm_md_runs():
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "swarm.md").read_text()
    code = text.split("## The onboard algorithm", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "docs/swarm.md", "exec"), namespace)  # noqa: S102 - our own documentation
    cls = namespace["Drift"]
    ctx = OnboardContext("n-1", "g", "red", VehicleKind.MULTIROTOR, ("n-1",), 10.0, 1, validate_config(cls, {}))
    r = OnboardRunner(cls, ctx)
    out = r.step(0.0, OWN)
    assert r.state is RunnerState.RUNNING
    assert out.actions.setpoint.velocity_ned_mps == (0.0, 2.0, 0.0) and out.actions.messages == (Send(b"hello"),)
