"""The onboard runner: calls a node's algorithm in simulated time and contains what goes wrong in it.

:class:`OnboardRunner` owns one node's algorithm instance. The shard hands it the data
link's deliveries and the ground's commands as they come (:meth:`OnboardRunner.deliver`,
:meth:`OnboardRunner.command`) and, when :meth:`OnboardRunner.due` says a step is due
(every ``1/rate_hz`` of simulated time, from the first call), the node's estimate, sensor
samples and detections (:meth:`OnboardRunner.step`); it returns a :class:`RunnerOutput`:
the checked actions and the events of the step.

**Containment.** An exception in the algorithm (in its constructor or a step), an output
that is not :class:`~imflysim.swarm.actions.Actions`, or a step that overruns its budget
faults the runner: the output of that step is thrown away, the node is put in its safe
mode (``SetMode(HOLD)`` or ``SetMode(RTL)``, once) and an :class:`OnboardFault` event
carries the kind, the message, the traceback and the step's measured time. A faulted
runner no longer calls the algorithm until :meth:`OnboardRunner.restart` (phase B: a
REST call) builds a fresh instance.

**Timeouts (docs/swarm.md, "Timeouts", has the measurements).** Python code cannot be
stopped from outside without a thread, and a thread left running a stuck algorithm
would hold the GIL against the simulation for ever. So every step is measured when it
returns (:attr:`Watchdog.BUDGET`, the default): its thread's CPU time
(``time.thread_time``) against ``timeout_s``, and the time it was **blocked** — off the
CPU by its own doing: sleeps, I/O, locks — against ``wall_timeout_s`` (default
``max(1 s, 10 × timeout_s)``). Neither counts the time the thread waited, ready to run,
for a core another process had: a load spike stretches a step's wall clock, not what
the algorithm did (a 58 ms wall-clock step of the formation follower was seen with 8
test suites on 2 cores; its CPU time is ≈ 0.1 ms; a wall-clock limit tripped under such
spikes). Blocked time is the wall time less the CPU time less that run-queue wait, which
Linux reports per thread (``swarm/thread_clock.py``; it is read once at the start of a
step and, only when the step was off the CPU longer than the limit, at its end). Waiting
for the GIL held by another thread of the process counts as blocked.
That contains a slow algorithm but cannot end an endless loop; :attr:`Watchdog.TRACE`
also installs a ``sys.settrace`` tracer for the step that raises :class:`OnboardTimeout`
inside the algorithm once a budget has passed (and at every line after, so an
``except Exception`` cannot swallow it: it is a ``BaseException``); it reads the cheap
wall clock at every line and the CPU and run-queue clocks only once the wall clock is past the budget.
It slows the algorithm's Python code several-fold (docs/swarm.md has the figures), so
it is for algorithms under development. Neither can cut a long C call short (a big
numpy operation, ``time.sleep``): the budgets catch those when they return. An
algorithm well inside its budget runs the same, bit for bit, on every machine; one near
it may fault on a slower machine and not on another.

**The garbage collector is off during a step** (and back on after it): an automatic collection
runs when allocations pass a threshold, whoever made them, and in a process that holds a large
heap (a long test session, a big swarm) one collection costs hundreds of milliseconds of CPU,
which would be charged to whichever algorithm's step happened to allocate next (a trivial
step of a test was seen faulting at 657 ms of CPU against its 50 ms budget). An algorithm that
makes cyclic garbage has it collected after its step.
"""

from __future__ import annotations

import enum
import gc
import math
import sys
import time
import traceback
from collections import deque
from dataclasses import dataclass

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import Deliveries, Delivery, ReceivedMessages
from imflysim.schema.swarm import SafeMode, Watchdog
from imflysim.sensors.suite import SensorFrame
from imflysim.swarm.actions import COMMANDS, NO_ACTIONS, SETPOINTS, Actions, Notice, Send, SetMode
from imflysim.swarm.algorithm import OnboardAlgorithm, OnboardContext
from imflysim.swarm.observation import ONBOARD_COMMANDS, Detection, Observation, OnboardCommand, OwnState
from imflysim.swarm.thread_clock import run_queue_stamp, run_queue_wait_since_s

_EPS_S = 1e-9
INBOX_LIMIT = 4096
"""Deliveries kept for a step; older ones beyond it are dropped (counted in :attr:`RunnerStats.inbox_dropped`)."""


WALL_FACTOR = 10.0
WALL_FLOOR_S = 1.0
"""The default wall-clock limit of a step: ``max(WALL_FLOOR_S, WALL_FACTOR × timeout_s)`` (see the docstring)."""

SAFE_FLIGHT_MODE = {SafeMode.HOLD: FlightMode.HOLD, SafeMode.RTL: FlightMode.RTL}
"""The autopilot mode each safe mode asks for."""


class FaultKind(enum.StrEnum):
    START = "start"
    """The constructor raised."""
    EXCEPTION = "exception"
    """A step raised."""
    TIMEOUT = "timeout"
    """A step overran its CPU budget ``timeout_s`` or its blocked-time limit (or was interrupted at one)."""
    BAD_OUTPUT = "bad_output"
    """A step returned something that is not valid :class:`~imflysim.swarm.actions.Actions`."""


class RunnerState(enum.StrEnum):
    RUNNING = "running"
    FAULTED = "faulted"


class OnboardTimeout(BaseException):
    """Raised inside an algorithm at its deadline by the :attr:`Watchdog.TRACE` tracer."""


@dataclass(frozen=True)
class OnboardFault:
    """Event: the node's algorithm failed and the node went to its safe mode."""

    node_id: str
    time_s: float
    kind: FaultKind
    message: str
    traceback: str
    """The formatted traceback ('' for a bad output or a budget overrun)."""
    cpu_s: float
    """CPU time of the failing call (its thread's)."""
    wall_s: float
    """Wall-clock time of the failing call."""
    safe_mode: SafeMode


@dataclass(frozen=True)
class OnboardNotice:
    """Event: the algorithm reported something (a :class:`~imflysim.swarm.actions.Notice` or a subclass)."""

    node_id: str
    time_s: float
    notice: Notice


@dataclass(frozen=True)
class OnboardRestarted:
    node_id: str
    time_s: float


OnboardEvent = OnboardFault | OnboardNotice | OnboardRestarted


@dataclass(frozen=True)
class RunnerOutput:
    actions: Actions
    events: tuple[OnboardEvent, ...] = ()


@dataclass(frozen=True)
class RunnerStats:
    state: RunnerState
    steps: int
    total_cpu_s: float
    """CPU time spent in the algorithm (its steps and constructors)."""
    max_cpu_s: float
    last_cpu_s: float
    inbox_dropped: int
    faults: int


def check_actions(out) -> tuple[Actions | None, str]:
    """``out`` as :class:`Actions` (``None`` → no actions) or why it is not valid."""
    if out is None:
        return NO_ACTIONS, ""
    if not isinstance(out, Actions):
        return None, f"step returned {type(out).__name__}, not Actions"
    if out.setpoint is not None and not isinstance(out.setpoint, SETPOINTS):
        kinds = ", ".join(c.__name__ for c in SETPOINTS)
        return None, f"setpoint is a {type(out.setpoint).__name__}, not one of {kinds}"
    for name, items, kinds in (
        ("commands", out.commands, COMMANDS),
        ("messages", out.messages, (Send,)),
        ("notices", out.notices, (Notice,)),
    ):
        if not isinstance(items, tuple):
            return None, f"{name} must be a tuple, not {type(items).__name__}"
        for k, item in enumerate(items):
            if not isinstance(item, kinds):
                allowed = ", ".join(c.__name__ for c in kinds)
                return None, f"{name}[{k}] is a {type(item).__name__}, not one of {allowed}"
    return out, ""


class OnboardRunner:
    """Runs one node's onboard algorithm (see the module docstring)."""

    def __init__(
        self,
        algorithm: type[OnboardAlgorithm],
        context: OnboardContext,
        timeout_s: float = 0.05,
        watchdog: Watchdog = Watchdog.BUDGET,
        safe_mode: SafeMode = SafeMode.HOLD,
        start_time_s: float = 0.0,
        wall_timeout_s: float | None = None,
    ):
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s must be positive, not {timeout_s}")
        wall_timeout_s = max(WALL_FLOOR_S, WALL_FACTOR * timeout_s) if wall_timeout_s is None else wall_timeout_s
        if not (wall_timeout_s >= timeout_s and math.isfinite(wall_timeout_s)):
            raise ValueError(f"wall_timeout_s must be at least timeout_s ({timeout_s}), not {wall_timeout_s}")
        if not (context.rate_hz > 0 and math.isfinite(context.rate_hz)):
            raise ValueError(f"rate_hz must be positive, not {context.rate_hz}")
        self.algorithm_class = algorithm
        self.context = context
        self.node_id = context.node_id
        self.period_s = 1.0 / context.rate_hz
        self.timeout_s = float(timeout_s)
        self.wall_timeout_s = float(wall_timeout_s)
        self.watchdog = Watchdog(watchdog)
        self.safe_mode = SafeMode(safe_mode)
        self.state = RunnerState.RUNNING
        self.instance: OnboardAlgorithm | None = None
        self.last_fault: OnboardFault | None = None
        self._next_step_s = -math.inf
        self._first_step_s: float | None = None
        self._inbox: deque[Deliveries | tuple[Delivery, ...]] = deque()
        """What was delivered since the last step, in order: columnar tables as the shard hands them over
        (``Deliveries``), or tuples of ``Delivery`` (any other caller)."""
        self._inbox_count = 0
        """Deliveries in :attr:`_inbox` (at most :data:`INBOX_LIMIT`)."""
        self._inbox_has_objects = False
        """Whether any part of :attr:`_inbox` is a tuple of ``Delivery`` (then the step gets a tuple)."""
        self._commands: list[OnboardCommand] = []
        self._events: list[OnboardEvent] = []
        self._fallback_due = False
        self._steps = 0
        self._total_cpu_s = 0.0
        self._max_cpu_s = 0.0
        self._last_cpu_s = 0.0
        self._inbox_dropped = 0
        self._faults = 0
        self._start(start_time_s)

    # -- inputs between steps
    def deliver(self, deliveries) -> int:
        """Queue data-link deliveries for the next step (any iterable of ``Delivery``; a columnar
        ``Deliveries`` is kept as it is, its objects made only when the algorithm reads them). Beyond
        :data:`INBOX_LIMIT` the oldest go; returns how many went."""
        part = deliveries if isinstance(deliveries, Deliveries) else tuple(deliveries)
        if not len(part):
            return 0
        self._inbox_has_objects |= isinstance(part, tuple)
        self._inbox.append(part)
        self._inbox_count += len(part)
        dropped = 0
        while self._inbox_count > INBOX_LIMIT:
            excess = self._inbox_count - INBOX_LIMIT
            first = self._inbox[0]
            if len(first) <= excess:
                self._inbox.popleft()
                gone = len(first)
            else:
                self._inbox[0] = first.select(slice(excess, None)) if isinstance(first, Deliveries) else first[excess:]
                gone = excess
            self._inbox_count -= gone
            dropped += gone
        self._inbox_dropped += dropped
        return dropped

    def command(self, command: OnboardCommand) -> None:
        """Queue a ground command for the next step (``TypeError`` for anything else)."""
        if not isinstance(command, ONBOARD_COMMANDS):
            allowed = ", ".join(c.__name__ for c in ONBOARD_COMMANDS)
            raise TypeError(f"{command!r} is not an onboard command ({allowed})")
        self._commands.append(command)

    # -- stepping
    def due(self, time_s: float) -> bool:
        """Whether a step is due at ``time_s`` (at the first call, then on the multiples of the period after it)."""
        return time_s >= self._next_step_s - _EPS_S

    def step(
        self,
        time_s: float,
        own: OwnState,
        detections: tuple[Detection, ...] = (),
        sensors: SensorFrame | None = None,
        sensor_row: int = 0,
    ) -> RunnerOutput:
        """Run one step at ``time_s`` (call when :meth:`due`); returns the actions and the events."""
        if self._first_step_s is None:
            self._first_step_s = time_s
        periods = math.floor((time_s - self._first_step_s) / self.period_s + 1e-6) + 1
        self._next_step_s = self._first_step_s + periods * self.period_s
        messages = self._take_inbox()
        commands = tuple(self._commands)
        self._commands.clear()
        if self.state is RunnerState.FAULTED:
            return self._output(NO_ACTIONS)
        obs = Observation(time_s, self.node_id, own, messages, tuple(detections), sensors, sensor_row, commands)
        out, cpu_s, wall_s, error = self._call(self.instance.step, obs)
        self._steps += 1
        if error is None:
            actions, problem = check_actions(out)
            if actions is None:
                self._fault(time_s, FaultKind.BAD_OUTPUT, problem, "", cpu_s, wall_s)
                return self._output(NO_ACTIONS)
            self._events += [OnboardNotice(self.node_id, time_s, n) for n in actions.notices]
            return self._output(actions)
        self._fault(time_s, *error, cpu_s, wall_s)
        return self._output(NO_ACTIONS)

    def restart(self, time_s: float) -> None:
        """A fresh instance of the algorithm (after a fault, or to start over); the next step is due at once."""
        self.state = RunnerState.RUNNING
        self._fallback_due = False
        self._next_step_s = -math.inf
        self._first_step_s = None
        self._events.append(OnboardRestarted(self.node_id, time_s))
        self._start(time_s)

    def stats(self) -> RunnerStats:
        return RunnerStats(
            self.state,
            self._steps,
            self._total_cpu_s,
            self._max_cpu_s,
            self._last_cpu_s,
            self._inbox_dropped,
            self._faults,
        )

    # -- inside
    def _take_inbox(self) -> ReceivedMessages | tuple[Delivery, ...]:
        """The deliveries since the last step, in arrival order, and an empty inbox: the shard's columnar
        tables as one :class:`ReceivedMessages` (a sequence of ``Delivery`` made as they are read), or a
        tuple when any came as objects."""
        parts = tuple(self._inbox)
        objects = self._inbox_has_objects
        self._inbox.clear()
        self._inbox_count = 0
        self._inbox_has_objects = False
        if not parts:
            return ()
        if not objects:
            return ReceivedMessages(parts)  # type: ignore[arg-type]
        return tuple(d for p in parts for d in p)

    def _start(self, time_s: float) -> None:
        self.instance = None
        out, cpu_s, wall_s, error = self._call(self.algorithm_class, self.context)
        if error is None:
            self.instance = out
        else:
            self._fault(time_s, FaultKind.START, error[1], error[2], cpu_s, wall_s)

    def _output(self, actions: Actions) -> RunnerOutput:
        if self._fallback_due:
            self._fallback_due = False
            actions = Actions(commands=(SetMode(SAFE_FLIGHT_MODE[self.safe_mode]),))
        events, self._events = tuple(self._events), []
        return RunnerOutput(actions, events)

    def _fault(self, time_s: float, kind: FaultKind, message: str, trace: str, cpu_s: float, wall_s: float) -> None:
        self.state = RunnerState.FAULTED
        self.instance = None
        self._fallback_due = True
        self._faults += 1
        self.last_fault = OnboardFault(self.node_id, time_s, kind, message, trace, cpu_s, wall_s, self.safe_mode)
        self._events.append(self.last_fault)

    def _call(self, fn, arg):
        """``(result, cpu_s, wall_s, None)`` or ``(None, cpu_s, wall_s, (kind, message, traceback))``; the
        garbage collector off during the call (module docstring)."""
        collecting = gc.isenabled()
        gc.disable()
        try:
            return self._timed_call(fn, arg)
        finally:
            if collecting:
                gc.enable()

    def _timed_call(self, fn, arg):
        tracing = self.watchdog is Watchdog.TRACE
        previous = sys.gettrace()
        q0 = run_queue_stamp()
        w0 = time.perf_counter()
        c0 = time.thread_time()
        if tracing:
            check_after = w0 + self.timeout_s

            def tracer(frame, event, _arg):
                # the wall clock is cheap to read: only past the budget in wall time are the CPU and queue times read
                if time.perf_counter() > check_after:
                    cpu = time.thread_time() - c0
                    if cpu > self.timeout_s or (
                        time.perf_counter() - w0 - cpu > self.wall_timeout_s
                        and self._blocked_s(time.perf_counter() - w0, cpu, q0) > self.wall_timeout_s
                    ):
                        raise OnboardTimeout(f"interrupted at its {self.timeout_s * 1e3:.0f} ms budget")
                return tracer

        try:
            if tracing:
                sys.settrace(tracer)
            try:
                result = fn(arg)
            finally:
                if tracing:
                    sys.settrace(previous)
        except OnboardTimeout as exc:
            cpu, wall = self._timed(c0, w0)
            return None, cpu, wall, (FaultKind.TIMEOUT, f"step {exc}", traceback.format_exc())
        except (Exception, SystemExit) as exc:  # the algorithm's bug must never stop the simulation
            cpu, wall = self._timed(c0, w0)
            return None, cpu, wall, (FaultKind.EXCEPTION, f"{type(exc).__name__}: {exc}", traceback.format_exc())
        cpu, wall = self._timed(c0, w0)
        if cpu > self.timeout_s:
            return (
                None,
                cpu,
                wall,
                (
                    FaultKind.TIMEOUT,
                    f"step used {cpu * 1e3:.1f} ms of CPU, over its {self.timeout_s * 1e3:.0f} ms budget",
                    "",
                ),
            )
        # the run-queue wait is read only when the step was off the CPU longer than the limit (rarely)
        if wall - cpu > self.wall_timeout_s and (blocked := self._blocked_s(wall, cpu, q0)) > self.wall_timeout_s:
            return (
                None,
                cpu,
                wall,
                (
                    FaultKind.TIMEOUT,
                    f"step blocked for {blocked * 1e3:.0f} ms, over its "
                    f"{self.wall_timeout_s * 1e3:.0f} ms wall-clock limit",
                    "",
                ),
            )
        return result, cpu, wall, None

    @staticmethod
    def _blocked_s(wall_s: float, cpu_s: float, queue_stamp_at_start: bytes) -> float:
        """The time a call was off the CPU by its own doing: its wall time less its CPU time and the time it
        waited for a core (``swarm/thread_clock.py``)."""
        return wall_s - cpu_s - run_queue_wait_since_s(queue_stamp_at_start)

    def _timed(self, c0: float, w0: float) -> tuple[float, float]:
        cpu = time.thread_time() - c0
        wall = time.perf_counter() - w0
        self._total_cpu_s += cpu
        self._max_cpu_s = max(self._max_cpu_s, cpu)
        self._last_cpu_s = cpu
        return cpu, wall
