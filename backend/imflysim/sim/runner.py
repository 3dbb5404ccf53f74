"""The runner: owns the simulation thread, pacing, pause/resume/reset and speed.

The simulation runs in its own thread, never on the asyncio event loop. Pacing is
real time (speed 1), ×k, or as fast as possible (speed ``None``); time advances in
whole snapshot periods, so pausing anywhere leaves the trajectory unchanged. Every
control action (REST, referee, CLI) goes through :class:`SimRunner`'s methods, which
are thread-safe. Readers take :attr:`SimRunner.latest` — the latest snapshot wins.

Commands to nodes (``Simulation.submit``) are applied by the simulation thread at a
snapshot boundary: with the next step, or — when one waits for an answer and the
thread is between steps (paused, ready, or waiting for the pacing clock) — at once, at
the current frame, so a command's answer never waits for the pacing clock (the extra
latency is measured in docs/architecture.md). :meth:`SimRunner.command` is the
synchronous form for other threads.

:class:`Runner` is the control surface every runner shares — the live one here and the
replay's (``recording/replay.py``): state and speed, start/pause/resume/set_speed/close,
snapshot listeners, the achieved real-time factor, and one thread that does a turn of
work (:meth:`Runner._work`) and waits, outside the lock, for the pacing clock or a kick.
"""

from __future__ import annotations

import collections
import enum
import logging
import threading
import time
from collections.abc import Callable

from imflysim.errors import IMFlySimError, SimStateError
from imflysim.schema.scenario import Scenario
from imflysim.sim.hosting import HostFault
from imflysim.sim.simulation import Simulation
from imflysim.sim.snapshot import Snapshot

log = logging.getLogger(__name__)

MAX_LAG_S = 0.5
"""In paced mode, a runner further behind than this drops the debt instead of racing."""
COMMAND_TIMEOUT_S = 5.0
IDLE_BATCH_S = 0.05
"""Not stepping, commands nobody waits for (offboard setpoints) are applied this often, in one go."""


class CommandTimeout(IMFlySimError):
    """A command's result did not come back in time (the simulation thread is stuck or gone)."""


class RunState(str, enum.Enum):
    READY = "ready"
    RUNNING = "running"
    PAUSED = "paused"


SimulationFactory = Callable[[Scenario], Simulation]


class Runner:
    """The control surface and the paced thread of a runner (see module docstring); thread-safe.

    A subclass sets what it runs, then calls :meth:`_launch`; its thread calls :meth:`_work` (lock held) in a
    loop. ``subject`` names what runs in the control errors ("cannot pause: simulation is ready").
    """

    subject = "simulation"

    def __init__(self, latest: Snapshot, speed: float | None, thread_name: str):
        self._lock = threading.RLock()
        self._kick = threading.Event()
        """Set when the runner's thread has something to look at (a control action, a command to answer);
        it waits on this outside the lock, so whoever sets it never waits for a step."""
        self._state = RunState.READY
        self._speed = self._check_speed(speed)
        self._stop = False
        self._anchor: tuple[float, float] | None = None  # (wall, sim) pacing anchor
        self._rtf_window: collections.deque[tuple[float, float]] = collections.deque(maxlen=64)
        self.latest: Snapshot = latest
        self.step_error: str | None = None
        self._listeners: list[Callable[[Snapshot], None]] = []
        self._thread = threading.Thread(target=self._loop, name=thread_name, daemon=True)

    def _launch(self) -> None:
        """Start the runner's thread (the subclass's state is all set)."""
        self._thread.start()

    # -- control (thread-safe) -------------------------------------------------
    @property
    def state(self) -> RunState:
        return self._state

    @property
    def speed(self) -> float | None:
        """Real-time multiplier; ``None`` is as fast as possible."""
        return self._speed

    @staticmethod
    def _check_speed(speed: float | None) -> float | None:
        if speed is not None and not (0.01 <= speed <= 1000.0):
            raise SimStateError(f"speed {speed} is outside 0.01..1000 (or null for as fast as possible)")
        return speed

    def start(self) -> None:
        with self._lock:
            if self._state is not RunState.READY:
                raise SimStateError(f"cannot start: {self.subject} is {self._state.value} (reset first)")
            self._set_running()

    def pause(self) -> None:
        with self._lock:
            if self._state is not RunState.RUNNING:
                raise SimStateError(f"cannot pause: {self.subject} is {self._state.value}")
            self._state = RunState.PAUSED
            self._rtf_window.clear()

    def resume(self) -> None:
        with self._lock:
            if self._state is not RunState.PAUSED:
                raise SimStateError(f"cannot resume: {self.subject} is {self._state.value}")
            self._check_resumable()
            self._set_running()

    def _check_resumable(self) -> None:
        """Raise :class:`SimStateError` when a paused runner cannot go on (lock held)."""

    def set_speed(self, speed: float | None) -> None:
        with self._lock:
            self._speed = self._check_speed(speed)
            self._anchor = None
            self._rtf_window.clear()
        self._kick.set()

    def close(self) -> None:
        with self._lock:
            self._stop = True
        self._kick.set()
        self._thread.join(timeout=5)

    def add_listener(self, fn: Callable[[Snapshot], None]) -> None:
        """Call ``fn(snapshot)`` from the runner's thread after each step (keep it cheap)."""
        self._listeners.append(fn)

    @property
    def achieved_rtf(self) -> float:
        """Simulated seconds per wall second over the last couple of seconds."""
        with self._lock:
            window = list(self._rtf_window)
        if self._state is not RunState.RUNNING or len(window) < 2:
            return 0.0
        (w0, s0), (w1, s1) = window[0], window[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0

    # -- the runner's thread ----------------------------------------------------------
    def _set_running(self) -> None:
        self._state = RunState.RUNNING
        self._anchor = None
        self._kick.set()

    def _publish(self, snapshot: Snapshot) -> None:
        self.latest = snapshot
        for fn in self._listeners:
            try:
                fn(snapshot)
            except Exception:  # a listener must never stop the simulation
                log.exception("snapshot listener failed")

    def _due_in_s(self, now_time_s: float, next_time_s: float) -> float:
        """Wall seconds until the snapshot at simulated ``next_time_s`` is due, the one shown being at
        ``now_time_s``, at the chosen speed (0: due now, or as fast as possible). A runner further behind than
        :data:`MAX_LAG_S` drops the debt: the pacing anchor moves to now."""
        speed = self._speed
        if speed is None:
            return 0.0
        now = time.perf_counter()
        if self._anchor is None or (now - self._anchor[0]) * speed - (now_time_s - self._anchor[1]) > MAX_LAG_S:
            self._anchor = (now, now_time_s)
        due = self._anchor[0] + (next_time_s - self._anchor[1]) / speed
        return due - now if due > now else 0.0

    def _loop(self) -> None:
        while True:
            self._kick.clear()  # before looking: a kick from now on is seen by the wait below
            with self._lock:
                if self._stop:
                    return
                wait_s = self._work()
            if wait_s != 0.0:
                self._kick.wait(wait_s)

    def _work(self) -> float | None:
        """One turn of the runner's thread (lock held): do what is due, or say how long to wait (``None``:
        until kicked; 0: go on at once)."""
        raise NotImplementedError


class SimRunner(Runner):
    """Drives a :class:`Simulation` in a background thread."""

    def __init__(self, scenario: Scenario, factory: SimulationFactory = Simulation, speed: float | None = 1.0):
        self._factory = factory
        self.scenario = scenario
        self.simulation = factory(scenario)
        super().__init__(self.simulation.latest, speed, thread_name="imflysim-sim")
        self.fault_listeners: list[Callable[[HostFault], None]] = []
        """Told of every shard-host fault (a worker died, missed the barrier, was restarted), on the thread
        that saw it; keep them short."""
        self._attach(self.simulation)
        self._launch()

    def reset(self, scenario: Scenario | None = None) -> None:
        """Rebuild every node from ``scenario`` (or the current one); state becomes ready.

        The new simulation is built before the old one is replaced, so a scenario that
        fails to build leaves the running simulation untouched.
        """
        scenario = scenario or self.scenario
        simulation = self._factory(scenario)
        with self._lock:
            old = self.simulation
            old.commands.on_submit = None
            old.on_fault = None
            self.scenario = scenario
            self.simulation = simulation
            self._attach(simulation)
            old.close()  # its PX4 links (the new simulation listens at its first step)
            self._state = RunState.READY
            self._rtf_window.clear()
            self.step_error = None
            self._publish(simulation.latest)
        self._kick.set()

    def close(self) -> None:
        super().close()
        self.simulation.close()

    def command(self, node_index: int, command, timeout_s: float = COMMAND_TIMEOUT_S):
        """Send node ``node_index`` ``command`` and wait for its result (any thread but the
        simulation's). Raises :class:`CommandTimeout` when no answer comes within ``timeout_s``."""
        done = threading.Event()
        box: list = []

        def reply(result) -> None:
            box.append(result)
            done.set()

        self.simulation.submit(node_index, command, reply)
        if not done.wait(timeout_s):
            raise CommandTimeout(f"node {node_index}: no answer to {type(command).__name__} within {timeout_s:g} s")
        return box[0]

    def _attach(self, simulation: Simulation) -> None:
        simulation.commands.on_submit = self._command_submitted
        simulation.on_fault = self._host_fault

    def _host_fault(self, fault: HostFault) -> None:
        """A shard host failed (a watcher thread, or the stepping one): wake the simulation thread, which
        publishes the lost nodes at once (paused too). Takes no lock."""
        self._kick.set()
        for fn in self.fault_listeners:
            try:
                fn(fault)
            except Exception:
                log.exception("fault listener failed")

    def restart_worker(self, host_id: int) -> Snapshot:
        """Rebuild a lost shard host (``Simulation.restart_host``) and publish the snapshot; thread-safe.
        ``IndexError`` for an unknown host id."""
        with self._lock:
            snapshot = self.simulation.restart_host(host_id)
            self._publish(snapshot)
        self._kick.set()
        return snapshot

    def _command_submitted(self) -> None:
        """A command was queued (any thread): one that waits for its answer wakes the simulation
        thread (which applies it at once if it is between steps). Takes no lock."""
        if self.simulation.answer_due:
            self._kick.set()

    # -- the sim thread -----------------------------------------------------------
    def _apply_commands(self, all_pending: bool = False) -> bool:
        """Between steps: apply the waiting commands at the current frame if one waits for its answer
        (or any, with ``all_pending``); True if they were applied."""
        sim = self.simulation
        if not (sim.answer_due or (all_pending and len(sim.commands))):
            return False
        try:
            snapshot = sim.apply_pending()
        except Exception as exc:  # keep the server alive; report through the API
            log.exception("applying commands failed")
            self.step_error = f"{type(exc).__name__}: {exc}"
            return False
        self._publish(snapshot)
        return True

    def _work(self) -> float | None:
        """One turn of the simulation thread (lock held): answer waiting commands, or step, or say how
        long to wait (``None``: until kicked; 0: go on at once)."""
        if self.simulation.fault_seen.is_set():  # a shard host was lost: show its nodes lost now
            self._publish(self.simulation.refresh())
        if self._apply_commands():
            return 0.0
        if self._state is not RunState.RUNNING:
            if len(self.simulation.commands):  # setpoints only (nobody waits): applied in batches
                self._apply_commands(all_pending=True)
                return IDLE_BATCH_S
            return None
        sim = self.simulation
        wait_s = self._due_in_s(sim.time_s, sim.time_s + sim.snapshot_period_s)
        if wait_s > 0.0:
            return wait_s  # the lock is released while waiting: controls and commands stay responsive
        try:
            snapshot = sim.step()
        except Exception as exc:  # keep the server alive; report through the API
            log.exception("simulation step failed")
            self.step_error = f"{type(exc).__name__}: {exc}"
            self._state = RunState.PAUSED
            return 0.0
        self._rtf_window.append((time.perf_counter(), snapshot.time_s))
        # published under the lock: once pause() returns, the latest snapshot is final
        self._publish(snapshot)
        return 0.0

    def run_until(self, time_s: float) -> Snapshot:
        """Step synchronously (caller's thread) until sim time ≥ ``time_s``; for headless use.

        Only valid while the runner thread is idle (ready or paused).
        """
        with self._lock:
            if self._state is RunState.RUNNING:
                raise SimStateError("run_until needs a paused or ready simulation")
            sim = self.simulation
            snapshot = sim.latest
            while sim.time_s < time_s - 1e-9:
                snapshot = sim.step()
            self._publish(snapshot)
        self._kick.set()  # commands that came while we held the lock
        return snapshot
