"""Shard hosts: where a shard runs, behind one interface the coordinator steps concurrently.

The coordinator (:class:`~imflysim.sim.simulation.Simulation`) never holds a shard; it
holds a :class:`ShardHost` per shard and advances them with a *split* step, so shards in
other processes fly at the same time:

    for host in hosts: host.begin_step(frames, requests, **extra)   # every host starts
    samples = [host.end_step() for host in hosts]                    # the barrier

Everything that crosses is plain picklable data (the shard contract): a
:class:`ShardSetup` (the shard's :class:`~imflysim.sim.node.NodeSpec` list and what the
shard shares with its scenario) in, the step's arguments in (``frames``, the boundary's
:class:`~imflysim.sim.boundary.Request` list and any keyword a branch adds to
:meth:`Shard.step <imflysim.sim.shard.Shard.step>`, forwarded as they are), a
:class:`~imflysim.sim.shard.ShardSample` out.

Two kinds here, chosen by name from :data:`HOST_KINDS` (another module, e.g. a Ray
actor host, adds its own with :func:`register_host_kind`):

- ``in-process`` (:class:`InProcessHost`): the shard in this process; ``begin_step``
  keeps the arguments, ``end_step`` steps it (so it flies while the workers fly).
  Zero extra cost, the default.
- ``worker`` (:class:`WorkerHost`): the shard is built *inside* a worker process
  (multiprocessing, ``forkserver`` start method: never ``fork`` with threads alive)
  from its setup; typed frozen messages travel over a pipe (pickle protocol 5: numpy
  rows travel as arrays). Measured per-period overhead of the pipe round trip:
  ``bench/workers.py --overhead`` (docs/benchmarks.md §13).

Faults: a worker that dies (``kill -9``, a crash) is seen at once — the host's watcher
thread blocks on the process sentinel, and the barrier waits on the pipe and the
sentinel together — and the host answers from then on with its nodes
:attr:`~imflysim.sim.node.NodeStatus.LOST` (frozen at their last state) and the
commands sent to them ``FAILED``. A worker that does not answer the barrier within
``barrier_timeout_s`` is reported (:class:`HostFault` ``SLOW``), stopped and its nodes
marked lost the same way, so one stuck worker never holds the swarm. A lost shard comes
back with :meth:`ShardHost.restart` (its nodes rebuilt from their specs, joined at the
coordinator's frame, and put back where the last live sample had them by the restore records
the coordinator sends: ``sim/restore.py``) or with a reset of the whole simulation.
"""

from __future__ import annotations

import abc
import enum
import logging
import multiprocessing as mp
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

from imflysim.autopilot.interface import CommandResult, Result
from imflysim.errors import IMFlySimError
from imflysim.physics.terrain import Heightmap
from imflysim.sim.boundary import Reply, Request
from imflysim.sim.host_mavlink import EndpointPlace, HostMavlink, endpoint_place, open_endpoints, step_hosted
from imflysim.sim.node import NodeSpec, NodeStatus
from imflysim.sim.restore import NodeRestore, resume_shard
from imflysim.sim.sensing import SensorContext
from imflysim.sim.shard import Shard, ShardSample

log = logging.getLogger(__name__)

DEFAULT_BARRIER_TIMEOUT_S = 10.0
"""How long the barrier waits for one shard's step before reporting it slow and dropping it."""
WORKER_START_TIMEOUT_S = 300.0
"""How long a worker may take to start and build its shard (JSBSim loads every model)."""
START_METHOD = "forkserver"
"""A fresh server process forks the workers: never ``fork`` from a process with threads alive."""


class HostError(IMFlySimError):
    """A shard host could not be built or asked (a worker that failed to start, an unknown host kind)."""


class HostState(str, enum.Enum):
    ALIVE = "alive"
    LOST = "lost"
    """Died (killed, crashed) or dropped after missing the barrier; its nodes are lost until a restart."""
    CLOSED = "closed"


class FaultKind(str, enum.Enum):
    DIED = "died"
    SLOW = "slow"
    RESTARTED = "restarted"


@dataclass(frozen=True)
class HostFault:
    """Something that happened to a host (the simulation keeps them; REST and the log report them)."""

    host_id: int
    kind: FaultKind
    frame: int
    detail: str
    wall_time: float = field(default_factory=time.time)


@dataclass(frozen=True)
class ShardSetup:
    """Everything a shard is built from, as plain data (it travels to the worker that builds it)."""

    specs: tuple[NodeSpec, ...]
    dt_s: float
    origin: tuple[float, float, float] | None = None
    outer_period_s: float | None = None
    sensor_context: SensorContext | None = None
    terrain: Heightmap | None = None
    start_frame: int = 0
    """The frame the shard's clock starts at (a restarted shard joins the running coordinator there)."""
    restore: tuple[NodeRestore, ...] = ()
    """Where the nodes resume (a restarted shard: ``sim/restore.py``); empty: from their specs' start."""
    mavlink: HostMavlink | None = None
    """The host binds its nodes' MAVLink endpoints itself, where it runs (``sim/host_mavlink.py``); ``None``:
    the server process binds them."""

    @property
    def indices(self) -> np.ndarray:
        return np.array([s.info.index for s in self.specs], dtype=np.int32)

    def build(self) -> Shard:
        shard = Shard(list(self.specs), self.dt_s, self.origin, self.outer_period_s, self.sensor_context, self.terrain)
        if self.start_frame:
            shard.frame = self.start_frame
            shard.time_s = self.start_frame * self.dt_s
        if self.restore:
            resume_shard(shard, self.restore)
        return shard


@dataclass(frozen=True)
class HostInfo:
    """What ``GET /api/sim/workers`` shows of a host."""

    id: int
    kind: str
    pid: int
    host: str
    nodes: tuple[int, ...]
    state: HostState
    step_cost_s: float
    """The shard's own time for its last step (inside the worker: no pipe, no waiting)."""
    round_trip_s: float
    """The coordinator's time from ``begin_step`` to the sample in hand, last step."""
    lost_reason: str = ""
    mavlink_host: str = ""
    """Where its nodes' MAVLink endpoints answer when the host binds them (its machine's address); empty: in
    the server process."""

    @property
    def alive(self) -> bool:
        return self.state is HostState.ALIVE


def _hostname() -> str:
    return socket.gethostname()


def lost_sample(last: ShardSample, reason: str, requests: Sequence[Request] = (), frame: int = 0) -> ShardSample:
    """``last`` with every node :attr:`NodeStatus.LOST` (frozen there), ``requests`` answered FAILED."""
    index = [int(i) for i in last.indices]
    status = np.full(len(index), NodeStatus.LOST, dtype=np.int8)
    reasons = {**last.crash_reasons, **{i: reason for i in index}}
    failed = CommandResult(Result.FAILED, reason)
    replies = tuple(Reply(r.request_id, r.node_index, frame, failed) for r in requests)
    return replace(last, status=status, crash_reasons=reasons, replies=replies, events=(), sensors=None)


class ShardHost(abc.ABC):
    """One shard, wherever it runs. Not thread-safe: one thread (the stepping one) drives it."""

    kind = "abstract"
    inbox_follows = False
    """Whether a step can begin with ``inbox_follows=True`` and get its inbox from :meth:`send_inbox` while it
    flies (the coordinator routes the data link meanwhile)."""

    def __init__(self, host_id: int, setup: ShardSetup):
        self.id = host_id
        self.setup = setup
        self.indices = setup.indices
        self.state = HostState.ALIVE
        self.lost_reason = ""
        self.step_cost_s = 0.0
        self.step_cpu_s = 0.0
        """The CPU time of the last step (the shard's thread), where the host measures it."""
        self.message_cpu_s = 0.0
        """The host's CPU time for its messages of a step, on its side (a worker: unpickling, pickling)."""
        self.idle_s = 0.0
        """How long the host waited for the last step's call after sending the step before it (wall; a worker
        process measures it: the barrier's idle time on its side; 0 where the host does not)."""
        self.round_trip_s = 0.0
        self.applied_here: tuple[Request, ...] = ()
        """The commands the host's own MAVLink endpoints had applied in the last step, after the coordinator's
        (``sim/host_mavlink.py``: the coordinator logs and journals them)."""
        self.endpoints_at: EndpointPlace | None = None
        """Where the host's own MAVLink endpoints answer (``None``: the host binds none)."""
        self.last_live: ShardSample | None = None
        """The last sample the shard itself gave (not one made up for its lost nodes): what a restart resumes."""
        self.on_fault: Callable[[HostFault], None] | None = None
        """Told of every fault (from the thread that saw it: the stepping thread or a watcher)."""
        self.on_commands_waiting: Callable[[int], None] | None = None
        """Told (with the host's id, from the host's own thread) when the host's MAVLink endpoints hold a command
        that waits for its answer between steps: the coordinator then gives the host a boundary
        (``sim/host_mavlink.py``). Hosts that can tell: the Ray host."""

    @property
    def alive(self) -> bool:
        return self.state is HostState.ALIVE

    @abc.abstractmethod
    def begin_step(self, frames: int, requests: Sequence[Request] = (), **extra: Any) -> None:
        """Start advancing ``frames`` physics frames after applying ``requests``; returns at once
        where the shard runs elsewhere. ``extra`` goes to :meth:`Shard.step` as it is."""

    def send_inbox(self, inbox: Any) -> None:
        """The inbox of a step begun with ``inbox_follows=True`` (hosts with :attr:`inbox_follows` only)."""
        raise HostError(f"shard {self.id}: a {self.kind} host takes its inbox with begin_step")

    @abc.abstractmethod
    def end_step(self) -> ShardSample:
        """Wait for the step begun last (up to the barrier timeout) and give its sample."""

    @abc.abstractmethod
    def sample(self) -> ShardSample:
        """The shard's current sample (nothing stepped)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the shard (and its process); the host is not used again."""

    @abc.abstractmethod
    def restart(self, frame: int, restore: tuple[NodeRestore, ...] = ()) -> ShardSample:
        """Rebuild the shard from its specs, its clock at ``frame``, its nodes resumed at ``restore``
        (``sim/restore.py``; empty: from their start); the host is alive again."""

    @property
    def pid(self) -> int:
        return os.getpid()

    def start_tlogs(self, directory: str, node_ids: dict[int, str]) -> None:
        """Log the traffic of the host's own MAVLink endpoints to ``directory/<node id>.tlog`` (on the host's
        machine); a host that binds none, or cannot log them (the worker host), logs nothing."""
        return None

    def stop_tlogs(self) -> None:
        """Close the tlogs :meth:`start_tlogs` opened."""
        return None

    def info(self) -> HostInfo:
        return HostInfo(
            self.id,
            self.kind,
            self.pid,
            _hostname(),
            tuple(int(i) for i in self.indices),
            self.state,
            self.step_cost_s,
            self.round_trip_s,
            self.lost_reason,
            "" if self.endpoints_at is None else self.endpoints_at.address,
        )

    def step(self, frames: int, requests: Sequence[Request] = (), **extra: Any) -> ShardSample:
        """``begin_step`` and ``end_step`` together (one host alone)."""
        self.begin_step(frames, requests, **extra)
        return self.end_step()


class InProcessHost(ShardHost):
    """The shard in this process: the step runs in ``end_step`` (while the worker hosts fly)."""

    kind = "in-process"

    def __init__(self, host_id: int, setup: ShardSetup, barrier_timeout_s: float = DEFAULT_BARRIER_TIMEOUT_S):
        super().__init__(host_id, setup)
        self.shard = setup.build()
        self._call: tuple[int, Sequence[Request], dict[str, Any]] | None = None

    def begin_step(self, frames: int, requests: Sequence[Request] = (), **extra: Any) -> None:
        self._call = (frames, requests, extra)

    def end_step(self) -> ShardSample:
        call, self._call = self._call, None
        if call is None:
            raise HostError(f"shard {self.id}: end_step without begin_step")
        frames, requests, extra = call
        t0, c0 = time.perf_counter(), time.thread_time()
        sample = self.shard.step(frames, requests, **extra)
        self.step_cost_s = self.round_trip_s = time.perf_counter() - t0
        self.step_cpu_s = time.thread_time() - c0
        self.last_live = sample
        return sample

    def sample(self) -> ShardSample:
        self.last_live = self.shard.sample()
        return self.last_live

    def close(self) -> None:
        self.shard.close()
        self.state = HostState.CLOSED

    def restart(self, frame: int, restore: tuple[NodeRestore, ...] = ()) -> ShardSample:
        setup = replace(self.setup, start_frame=frame, restore=restore)
        shard = setup.build()  # (a record the shard cannot take raises here: the old shard is left as it was)
        self.shard.close()
        self.setup, self.shard = setup, shard
        self.state = HostState.ALIVE
        self.lost_reason = ""
        return self.sample()


# -- the worker process -----------------------------------------------------------------------
@dataclass(frozen=True)
class StepCall:
    frames: int
    requests: tuple[Request, ...]
    extra: dict[str, Any]


@dataclass(frozen=True)
class InboxCall:
    """The data-link inbox of a step begun with ``inbox_follows`` (its coordinator routed it while the worker's
    frames flew); the worker's shard takes it just before its onboard step."""

    inbox: Any


@dataclass(frozen=True)
class SampleCall:
    pass


@dataclass(frozen=True)
class CloseCall:
    pass


@dataclass(frozen=True)
class Ready:
    pid: int
    host: str
    sample: ShardSample
    endpoints_at: EndpointPlace | None = None
    """Where the worker's own MAVLink endpoints answer (``None``: it binds none)."""


@dataclass(frozen=True)
class StepDone:
    sample: ShardSample
    cost_s: float
    """The shard's own time for the step, in the worker (wall)."""
    cpu_s: float = 0.0
    """The CPU time the worker's thread spent on it (less than ``cost_s`` when the machine is loaded)."""
    message_cpu_s: float = 0.0
    """The worker's CPU time for the previous step's messages (the call read after it arrived, the sample
    pickled and sent): what the pipe costs the worker."""
    applied: tuple[Request, ...] = ()
    """What the worker's own MAVLink endpoints had applied with the step (``sim/host_mavlink.py``)."""
    idle_s: float = 0.0
    """How long the worker waited for this step's call after sending the previous step (wall, the call's
    unpickling included): the barrier's idle time on its side (the coordinator's work between the two, the
    other hosts' steps, the pipe and the wake-ups)."""


@dataclass(frozen=True)
class Failed:
    """The worker could not build its shard or carry out a call: what went wrong, and the traceback."""

    error: str
    """``Type: message`` of the exception."""
    traceback: str = ""


def _failed() -> Failed:
    import sys

    exc = sys.exc_info()[1]
    return Failed(f"{type(exc).__name__}: {exc}", traceback.format_exc())


def _send(conn: Connection, message: Any) -> None:
    import pickle

    conn.send_bytes(pickle.dumps(message, protocol=5))


def _recv(conn: Connection) -> Any:
    import pickle

    return pickle.loads(conn.recv_bytes())


class _FollowingInbox:
    """A step's ``inbox_source`` in a worker: the :class:`InboxCall` read from the pipe, once (and read after the
    step if the step never asked for it, so the next call is a call)."""

    def __init__(self, conn: Connection):
        self.conn = conn
        self.taken = False

    def __call__(self) -> Any:
        if self.taken:
            raise HostError("a step's inbox was asked for twice")
        self.taken = True
        call = _recv(self.conn)
        if not isinstance(call, InboxCall):
            raise HostError(f"expected the step's inbox, got {type(call).__name__}")
        return call.inbox


def worker_main(conn: Connection, setup: ShardSetup) -> None:
    """The worker process: build the shard from ``setup``, then answer calls until closed (or the pipe closes)."""
    try:
        shard = setup.build()
        try:
            endpoints = open_endpoints(setup.mavlink, shard, setup.indices)
        except BaseException:
            shard.close()
            raise
        _send(conn, Ready(os.getpid(), _hostname(), shard.sample(), endpoint_place(setup.mavlink)))
    except BaseException:
        _send(conn, _failed())
        return
    message_cpu_s = 0.0
    sent_at: float | None = None  # when the last step's sample was sent (the idle time runs from there)
    try:
        while True:
            try:
                call = _recv(conn)
            except EOFError:
                return
            c_in = time.thread_time()
            idle_s = 0.0 if sent_at is None else time.perf_counter() - sent_at
            sent_at = None
            try:
                match call:
                    case StepCall(frames=frames, requests=requests, extra=extra):
                        t0, c0 = time.perf_counter(), time.thread_time()
                        following = None
                        if extra.get("inbox_follows"):
                            following = _FollowingInbox(conn)
                            extra = {k: v for k, v in extra.items() if k != "inbox_follows"}
                            extra["inbox_source"] = following
                        try:
                            hosted = step_hosted(shard, endpoints, frames, requests, extra)
                        finally:
                            if following is not None and not following.taken:
                                following()
                        c1 = time.thread_time()
                        done = StepDone(
                            hosted.sample, time.perf_counter() - t0, c1 - c0, message_cpu_s, hosted.applied, idle_s
                        )
                        _send(conn, done)
                        sent_at = time.perf_counter()
                        message_cpu_s = (c0 - c_in) + (time.thread_time() - c1)
                    case SampleCall():
                        _send(conn, StepDone(shard.sample(), 0.0))
                    case CloseCall():
                        return
                    case _:
                        _send(conn, Failed(f"unknown call {call!r}"))
            except (BrokenPipeError, EOFError):
                return
            except Exception:
                _send(conn, _failed())
    finally:
        if endpoints is not None:
            endpoints.close()
        shard.close()


class RemoteHost(ShardHost):
    """A shard that runs elsewhere (a worker process, a Ray actor): its barrier timeout, its clock as the
    coordinator counts it, and how it is lost (once, told to ``on_fault``, from whichever thread saw it)."""

    def __init__(self, host_id: int, setup: ShardSetup, barrier_timeout_s: float = DEFAULT_BARRIER_TIMEOUT_S):
        super().__init__(host_id, setup)
        self.barrier_timeout_s = barrier_timeout_s
        self._lock = threading.Lock()
        self._frame = setup.start_frame
        """The frame the shard's last step ends at (as sent)."""

    def _lose(self, kind: FaultKind, reason: str) -> None:
        """Mark the host lost (once) and report it."""
        with self._lock:
            if self.state is not HostState.ALIVE:
                return
            self.state = HostState.LOST
            self.lost_reason = reason
        log.warning("shard %d lost: %s", self.id, reason)
        hook = self.on_fault
        if hook is not None:
            try:
                hook(HostFault(self.id, kind, self._frame, reason))
            except Exception:
                log.exception("fault hook failed")


class WorkerHost(RemoteHost):
    """The shard in a worker process of this machine, built there from its setup."""

    kind = "worker"
    inbox_follows = True

    def __init__(self, host_id: int, setup: ShardSetup, barrier_timeout_s: float = DEFAULT_BARRIER_TIMEOUT_S):
        super().__init__(host_id, setup, barrier_timeout_s)
        self._last: ShardSample | None = None
        self._pending: tuple[float, tuple[Request, ...], int] | None = None
        """The step in flight: (begin time, its requests, the frame it ends at)."""
        self._pid = 0
        self._host = _hostname()
        self._start()

    # -- the process ---------------------------------------------------------------------
    def _start(self) -> None:
        ctx = mp.get_context("forkserver")  # START_METHOD
        parent, child = ctx.Pipe(duplex=True)
        self._conn = parent
        self._process = ctx.Process(
            target=worker_main,
            args=(child, self.setup),
            name=f"imflysim-shard-{self.id}",
            # a worker that binds MAVLink endpoints starts their telemetry streamer: a daemon may have no child
            # (it still ends with the server: its pipe closes, and close() stops it)
            daemon=self.setup.mavlink is None,
        )
        self._process.start()
        child.close()
        self._ready = False
        self._watcher = threading.Thread(
            target=self._watch, args=(self._process,), name=f"imflysim-shard-{self.id}-watch", daemon=True
        )
        self._watcher.start()

    def _await_ready(self) -> None:
        if self._ready:
            return
        try:
            message = self._receive(WORKER_START_TIMEOUT_S, "starting")
        except _Gone as gone:
            self._stop_process()
            raise HostError(f"shard {self.id}: the worker did not start: {gone.reason}") from None
        if isinstance(message, Failed):
            self._process.join(timeout=5)
            log.debug("shard %d: the worker's traceback:\n%s", self.id, message.traceback)
            raise HostError(f"shard {self.id}: the worker could not build its shard: {message.error}")
        assert isinstance(message, Ready)
        self._pid, self._host, self._last = message.pid, message.host, message.sample
        self.endpoints_at = message.endpoints_at
        self.last_live = message.sample
        self._ready = True

    def _watch(self, process) -> None:
        """Block on the process sentinel (no polling): a death is reported the moment it happens."""
        wait([process.sentinel])
        with self._lock:
            current = process is self._process and self.state is HostState.ALIVE
        if current:
            self._lose(FaultKind.DIED, f"worker {self.id} (pid {process.pid}) died (exit code {process.exitcode})")

    def _receive(self, timeout_s: float, what: str) -> Any:
        """The worker's next message; raises :class:`_Gone` when it died or did not answer in time."""
        ready = wait([self._conn, self._process.sentinel], timeout_s)
        if self._conn in ready:
            try:
                return _recv(self._conn)
            except (EOFError, OSError):
                pass
        elif not ready:
            raise _Gone(FaultKind.SLOW, f"worker {self.id} gave no answer within {timeout_s:g} s ({what})")
        self._process.join(timeout=1)
        raise _Gone(
            FaultKind.DIED, f"worker {self.id} (pid {self._process.pid}) died (exit code {self._process.exitcode})"
        )

    # -- the interface ---------------------------------------------------------------------
    @property
    def pid(self) -> int:
        return self._pid or (self._process.pid or 0)

    def info(self) -> HostInfo:
        return replace(super().info(), host=self._host)

    def begin_step(self, frames: int, requests: Sequence[Request] = (), **extra: Any) -> None:
        self._await_ready()
        requests = tuple(requests)
        self._frame += frames
        self._pending = (time.perf_counter(), requests, self._frame)
        self.applied_here = ()
        if not self.alive:
            return
        try:
            _send(self._conn, StepCall(frames, requests, extra))
        except (BrokenPipeError, OSError):
            pass  # end_step sees the death

    def send_inbox(self, inbox: Any) -> None:
        """The inbox of the step begun with ``inbox_follows=True`` (before :meth:`end_step`)."""
        if not self.alive:
            return
        try:
            _send(self._conn, InboxCall(inbox))
        except (BrokenPipeError, OSError):
            pass  # end_step sees the death

    def end_step(self) -> ShardSample:
        pending, self._pending = self._pending, None
        if pending is None:
            raise HostError(f"shard {self.id}: end_step without begin_step")
        t0, requests, frame = pending
        return self._answer(requests, frame, t0, self.barrier_timeout_s, "a step")

    def _answer(self, requests: tuple[Request, ...], frame: int, t0: float, timeout_s: float, what: str) -> ShardSample:
        assert self._last is not None
        if self.alive:
            try:
                message = self._receive(timeout_s, what)
            except _Gone as gone:
                self._lose(gone.kind, gone.reason)
                self._stop_process()
            else:
                if isinstance(message, Failed):
                    log.error("shard %d: %s failed in the worker:\n%s", self.id, what, message.traceback)
                    raise HostError(f"shard {self.id}: {what} failed in the worker: {message.error}")
                assert isinstance(message, StepDone)
                self.round_trip_s = time.perf_counter() - t0
                if what == "a step":
                    self.step_cost_s, self.step_cpu_s = message.cost_s, message.cpu_s
                    self.message_cpu_s = message.message_cpu_s
                    self.idle_s = message.idle_s
                    self.applied_here = message.applied
                self._last = self.last_live = message.sample
                return message.sample
        self._last = lost_sample(self._last, self.lost_reason, requests, frame)
        return self._last

    def sample(self) -> ShardSample:
        self._await_ready()
        if self.alive:
            try:
                _send(self._conn, SampleCall())
            except (BrokenPipeError, OSError):
                pass
        return self._answer((), self._frame, time.perf_counter(), self.barrier_timeout_s, "a sample")

    def _stop_process(self) -> None:
        process = self._process
        if process.is_alive():
            process.kill()
        process.join(timeout=5)
        self._conn.close()

    def close(self) -> None:
        with self._lock:
            self.state = HostState.CLOSED
        if self._process.is_alive():
            try:
                _send(self._conn, CloseCall())
            except (BrokenPipeError, OSError):
                pass
            self._process.join(timeout=5)
        self._stop_process()

    def restart(self, frame: int, restore: tuple[NodeRestore, ...] = ()) -> ShardSample:
        with self._lock:
            self.state = HostState.CLOSED  # the old process's death is no fault now
        self._stop_process()
        self.setup = replace(self.setup, start_frame=frame, restore=restore)
        self._frame = frame
        self._start()
        with self._lock:
            self.state = HostState.ALIVE
            self.lost_reason = ""
        try:
            self._await_ready()
        except HostError as exc:  # its nodes stay lost, with why; the steps answer for them as for a dead worker
            with self._lock:
                self.state = HostState.LOST
                self.lost_reason = str(exc)
            self._ready = True
            if self._process.is_alive() or not self._conn.closed:
                self._stop_process()
            raise
        assert self._last is not None
        return self._last

    def kill(self) -> None:
        """Kill the worker process (SIGKILL), as a crash would (tests and drills)."""
        self._process.kill()


class _Gone(Exception):
    def __init__(self, kind: FaultKind, reason: str):
        super().__init__(reason)
        self.kind = kind
        self.reason = reason


HostFactory = Callable[[int, ShardSetup, float], ShardHost]
HOST_KINDS: dict[str, HostFactory] = {"in-process": InProcessHost, "worker": WorkerHost}
"""Host kinds by name (``--workers`` picks ``worker``; the Ray branch registers ``ray``)."""
HOST_KIND_MODULES: dict[str, str] = {"ray": "imflysim.sim.ray_host"}
"""Modules that register a host kind when imported (looked up on first use of the kind)."""


def register_host_kind(name: str, factory: HostFactory) -> None:
    HOST_KINDS[name] = factory


def host_factory(kind: str) -> HostFactory:
    """The factory of host kind ``kind``; a clear :class:`HostError` when it is unknown or cannot load."""
    if kind not in HOST_KINDS and kind in HOST_KIND_MODULES:
        import importlib

        try:
            importlib.import_module(HOST_KIND_MODULES[kind])
        except ImportError as exc:
            raise HostError(f"shard host kind {kind!r} needs {exc.name or 'a package'} ({exc})") from exc
    try:
        return HOST_KINDS[kind]
    except KeyError:
        raise HostError(f"unknown shard host kind {kind!r} (one of {', '.join(sorted(HOST_KINDS))})") from None


def place(specs: Sequence[NodeSpec], shards: int) -> list[list[NodeSpec]]:
    """Split ``specs`` over ``shards`` parts of near-equal size, keeping each group in one part where it can.

    Whole groups go, largest first, to the emptiest part they fit in (capacity: the node count
    over the parts, rounded up); a group that fits nowhere is split over the emptiest parts. Each
    part keeps node-index order; no part is empty while there are nodes enough."""
    shards = max(1, min(shards, len(specs))) if specs else 1
    capacity = -(-len(specs) // shards)
    groups: dict[str, list[NodeSpec]] = {}
    for s in specs:
        groups.setdefault(s.info.group, []).append(s)
    parts: list[list[NodeSpec]] = [[] for _ in range(shards)]
    for members in sorted(groups.values(), key=len, reverse=True):
        fits = [p for p in parts if len(p) + len(members) <= capacity]
        if fits:
            min(fits, key=len).extend(members)
            continue
        rest = list(members)
        while rest:
            part = min(parts, key=len)
            room = max(1, capacity - len(part))
            part.extend(rest[:room])
            rest = rest[room:]
    for p in parts:
        p.sort(key=lambda s: s.info.index)
    return [p for p in parts if p] or [[]]
