"""Ray actors as shard hosts: each shard of a simulation lives in one Ray actor, on any machine of a Ray cluster.

The host kind ``ray`` (``--ray ADDRESS|auto``) of ``sim/hosting.py``. The coordinator
(:class:`~imflysim.sim.simulation.Simulation`) stays in the server process; a shard is built inside its
actor, on the actor's machine, from its :class:`~imflysim.sim.hosting.ShardSetup` (the shard's
:class:`~imflysim.sim.node.NodeSpec` list: plain, picklable data that Ray pickles to the actor). The step
is split so that every shard flies at once: :meth:`RayHost.begin_step` sends the step (its arguments pickled
as the worker host pickles them, to :meth:`ShardActor.step_call`) and returns; :meth:`RayHost.end_step` waits
for the pickled :class:`~imflysim.sim.shard.ShardSample` up to the barrier timeout. The same
:class:`~imflysim.sim.shard.Shard` code runs in the actor as in this process, with the same requests at the
same frames, so a run on Ray is bit-identical to the run in-process.

Placement: an actor asks for :data:`ACTOR_CPUS` CPU and never spans machines, so a shard — which holds
whole scenario groups where it can (``hosting.place``) — is on one machine. The shards of a group too
large for one shard follow the group's first shard to its machine (soft node affinity that spills to
another machine when that one has no CPU free); a shard of other groups goes where Ray's ``SPREAD``
strategy puts it, so shards spread over the cluster's machines. A cluster with fewer CPUs than shards
is a clear :class:`~imflysim.sim.hosting.HostError` at build time (Ray would keep the actor pending).

Between steps the actor's own MAVLink endpoints (``sim/host_mavlink.py``) still answer: a command that waits for its
answer makes the host's thread (:meth:`ShardActor.commands_waiting`, a concurrency group of its own) ask the
coordinator for a boundary of no frames; the recorder's tlogs and TUNNEL are served there too.

Faults, as the worker host's: the actor runs a *watch* call in a concurrency group of its own that
returns only when the shard is closed, and a thread here waits on it, so an actor whose process dies
(``kill -9``, its machine leaving the cluster) is reported at once (``FaultKind.DIED``), also while
paused; a step that misses the barrier timeout is reported ``SLOW`` and its actor killed. Either way
the host answers from then on with its nodes LOST and their commands FAILED (``hosting.lost_sample``),
the other shards fly on, and :meth:`RayHost.restart` builds a new actor.

The per-period step goes through a Ray compiled graph per actor (``ray.dag``, ``experimental_compile``:
shared-memory channels), which the host tears down with its actor; plain actor calls where Ray refuses to
compile it (said in the log) or with :data:`COMPILED_ENV` ``0``. Either way a step crosses as two pickles (its
call, its :class:`ActorStep`: :meth:`ShardActor.step_call`). Measured (docs/benchmarks.md §15): under 1 ms of
overhead per shard and period on a quiet machine up to 14 vehicles before the pickles (1.4 ms at 150), which cut
0.6 ms a period more, where plain calls take more than the worker host; its polling channels cost more CPU, which
loses on a machine with no core to spare. Both ends poll: the coordinator reading a step's answer (it sleeps
through most of the step it expects first: :data:`SLEEP_SHARE`) and the actor waiting for its next call (Ray's
loop: between steps an actor keeps its core busy).

Ray is optional (``pip install imflysim[ray]``): ``sim/hosting.py`` imports this module the first time
the ``ray`` kind is asked for. :func:`connect` starts a local Ray instance (``auto``) or joins a cluster
(an address), once per process; the first host connects to ``--ray``'s address (:data:`ADDRESS_ENV`) if
nobody did.
"""

from __future__ import annotations

import logging
import os
import pickle
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import ray
from ray.exceptions import GetTimeoutError, RayActorError, RayChannelError, RayChannelTimeoutError
from ray.experimental.compiled_dag_ref import CompiledDAGRef
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from imflysim.sim.boundary import Request
from imflysim.sim.host_mavlink import ANY_ADDRESS, EndpointPlace, endpoint_place, open_endpoints, step_hosted
from imflysim.sim.hosting import (
    DEFAULT_BARRIER_TIMEOUT_S,
    WORKER_START_TIMEOUT_S,
    FaultKind,
    HostError,
    HostState,
    RemoteHost,
    ShardSetup,
    lost_sample,
    register_host_kind,
)
from imflysim.sim.restore import NodeRestore
from imflysim.sim.shard import ShardSample

log = logging.getLogger(__name__)

LOCAL = "auto"
"""The ``--ray`` value that starts a local Ray instance in this process (Ray's own ``address="local"``)."""
ADDRESS_ENV = "IMFLYSIM_RAY_ADDRESS"
"""Where ``--ray ADDRESS`` leaves the address for the first host (``cli.py``)."""
DEFAULT_ADDRESS = LOCAL
"""What the first Ray host connects to when :func:`connect` was not called and :data:`ADDRESS_ENV` is unset."""
WAIT_CPUS_ENV = "IMFLYSIM_RAY_WAIT_S"
"""Seconds a simulation's build waits for the cluster to offer a CPU per shard (machines still joining; default 0)."""
ACTOR_CPUS = 1.0
"""The CPUs a shard's actor asks Ray for (one core steps one shard)."""
KIND = "ray"
PICKLE_PROTOCOL = 5
"""A step's messages are pickled as the worker host's are (``hosting._send``): protocol 5, numpy rows as arrays."""
COMPILED_ENV = "IMFLYSIM_RAY_COMPILED"
"""``0``: step the actors with plain actor calls instead of a Ray compiled graph each (the default: it cuts Ray's
per-period overhead under 1 ms on a quiet machine, at a higher CPU cost: docs/benchmarks.md §15)."""


SLEEP_SHARE = 0.85
"""A compiled graph's read waits by polling its channel: the coordinator's thread burns CPU for as long as it waits
for a step (measured: 15.9 ms of CPU per call of an actor method taking 15 ms, docs/benchmarks.md §15), so it first
sleeps through this share of the step it expects (:func:`sleep_before_read`; 2.1 ms of CPU per call then)."""
RECENT_COSTS = 3
"""How many of a host's last step costs (per frame count) the expected step is the shortest of."""
MIN_SLEEP_S = 0.002
"""No sleep shorter than this: a short wait costs little polling, and a wake-up on a loaded machine can come late."""
COMMANDS_WAIT_S = 5.0
"""How long one :meth:`ShardActor.commands_waiting` call waits before the host's thread asks again (it ends
at once with its actor: a restart's new actor gets a thread of its own)."""
CONTROL_TIMEOUT_S = 30.0
"""How long a tlog call to an actor may take before it is given up (logged)."""


def sleep_before_read(begun_s: float, now_s: float, recent_costs_s: Sequence[float]) -> float:
    """How long to sleep before reading a compiled graph's answer to a step begun at ``begun_s`` (``now_s``:
    the clock now): until :data:`SLEEP_SHARE` of the shortest recent cost of such a step has passed, or 0
    (no history yet, or that time is past). The shortest, so a step that got faster is oversleeping by little."""
    if not recent_costs_s:
        return 0.0
    pause = begun_s + SLEEP_SHARE * min(recent_costs_s) - now_s
    return pause if pause >= MIN_SLEEP_S else 0.0


@dataclass(frozen=True)
class _StepInFlight:
    """A step :meth:`RayHost.begin_step` sent and :meth:`RayHost.end_step` has not read yet."""

    begun_s: float
    requests: tuple[Request, ...]
    end_frame: int
    """The shard's frame once the step is done."""
    answer: Any
    """An ``ObjectRef``, or a compiled graph's ``CompiledDAGRef``."""
    frames: int


@dataclass(frozen=True)
class ActorPlace:
    """Where a shard's actor runs."""

    hostname: str
    ip: str
    pid: int
    ray_node_id: str
    endpoints_at: EndpointPlace | None = None
    """Where the actor's own MAVLink endpoints answer (``None``: it binds none: ``sim/host_mavlink.py``)."""


@dataclass(frozen=True)
class ActorStep:
    """An actor's answer to a step: the sample and the shard's own time for it (no transfer, no waiting)."""

    sample: ShardSample
    cost_s: float
    cpu_s: float
    """The CPU time the actor's thread spent on it (less than ``cost_s`` when its machine is loaded)."""
    message_cpu_s: float = 0.0
    """The actor process's CPU time between its previous step and this one (Ray's side of the messages: the
    previous sample serialised and sent, this call received, Ray's own threads), a step late as the worker's."""
    applied: tuple[Request, ...] = ()
    """What the actor's own MAVLink endpoints had applied with the step (``sim/host_mavlink.py``)."""


@ray.remote(concurrency_groups={"watch": 1, "endpoints": 1, "control": 1})  # type: ignore[call-overload]
class ShardActor:
    """The body of a shard's Ray actor: a :class:`Shard` built here from its setup, stepped on request.

    Calls in the default concurrency group run one at a time, in the order sent (a compiled graph's loop holds
    it for the graph's life); :meth:`watch` runs in a thread of its own and returns only when the shard is
    closed; :meth:`commands_waiting` (its endpoints asking for a boundary between steps) and the tlog calls
    have a thread each, so they are answered while the actor is idle or stepping. None of them touches the
    shard: they wait on, or post to, the actor's MAVLink endpoints (``sim/host_mavlink.py``)."""

    def __init__(self, setup: ShardSetup):
        self._shard = setup.build()
        mavlink = setup.mavlink
        if mavlink is not None and mavlink.bind_host in (ANY_ADDRESS, ""):
            # on the Ray node's address: what GET /api/nodes names, and where the answers then come from
            mavlink = replace(mavlink, bind_host=ray.util.get_node_ip_address())
        self._setup_mavlink = mavlink
        try:
            self._endpoints = open_endpoints(mavlink, self._shard, setup.indices)
        except BaseException:
            self._shard.close()
            raise
        self._closed = threading.Event()
        self._process_cpu_after_step: float | None = None
        """The process's CPU time when the previous step's shard work ended (``None`` before the first step)."""

    def step_call(self, call: bytes) -> bytes:
        """One step: its arguments ``(frames, requests, extra)`` and its :class:`ActorStep` as pickles (protocol 5,
        the worker host's messages), the one remote method a step goes through (a compiled graph's node, or a
        plain actor call). Ray moves one buffer each way instead of serialising a sample's ~35 arrays one by one,
        and the coordinator's unpickled arrays are its own (a channel's are read in place, in a buffer the next
        step overwrites)."""
        frames, requests, extra = pickle.loads(call)
        return pickle.dumps(self._step(frames, requests, extra), protocol=PICKLE_PROTOCOL)

    def _step(self, frames: int, requests: Sequence[Request], extra: dict[str, Any]) -> ActorStep:
        p0 = time.process_time()
        previous, message_cpu_s = self._process_cpu_after_step, 0.0
        if previous is not None:
            message_cpu_s = p0 - previous
        t0, c0 = time.perf_counter(), time.thread_time()
        hosted = step_hosted(self._shard, self._endpoints, frames, requests, extra)
        c1 = time.thread_time()
        self._process_cpu_after_step = time.process_time()
        return ActorStep(hosted.sample, time.perf_counter() - t0, c1 - c0, message_cpu_s, hosted.applied)

    def sample(self) -> ShardSample:
        return self._shard.sample()

    def place(self) -> ActorPlace:
        node_id = ray.get_runtime_context().get_node_id()
        ip = ray.util.get_node_ip_address()
        return ActorPlace(socket.gethostname(), ip, os.getpid(), node_id, endpoint_place(self._setup_mavlink))

    def close(self) -> None:
        if self._endpoints is not None:
            self._endpoints.close()
        self._shard.close()
        self._closed.set()

    @ray.method(concurrency_group="watch")
    def watch(self) -> None:
        """Return when the shard is closed: a caller waiting on it learns of the actor's death at once."""
        self._closed.wait()

    @ray.method(concurrency_group="endpoints")
    def commands_waiting(self, timeout_s: float) -> bool:
        """Whether the actor's endpoints got a command that waits for its answer, within ``timeout_s``
        (``ShardEndpoints.wait_commands``: the host then asks the coordinator for a boundary)."""
        if self._endpoints is None:
            self._closed.wait(timeout_s)
            return False
        return self._endpoints.wait_commands(timeout_s)

    @ray.method(concurrency_group="control")
    def start_tlogs(self, directory: str, node_ids: dict[int, str]) -> None:
        if self._endpoints is not None:
            self._endpoints.start_tlogs(directory, node_ids)

    @ray.method(concurrency_group="control")
    def stop_tlogs(self) -> None:
        if self._endpoints is not None:
            self._endpoints.stop_tlogs()


def _compile_step(actor, host_id: int):
    """The actor's per-period step as a Ray compiled graph (``ray.dag``: one input, the step's arguments; the
    call and its answer travel over channels, in shared memory between the coordinator and an actor of the
    same machine, instead of a task submission and an object-store round trip each period); ``None`` (plain
    actor calls) where :data:`COMPILED_ENV` is ``0`` or Ray refuses to compile it (said in the log)."""
    if os.environ.get(COMPILED_ENV, "1") == "0":
        return None
    try:
        from ray.dag import InputNode

        with InputNode() as call:
            node = actor.step_call.bind(call)
        return node.experimental_compile()
    except Exception as exc:  # Ray's compiled graphs are beta: any refusal falls back to plain calls
        log.warning(
            "shard %d: Ray refused a compiled graph (%s: %s); plain actor calls", host_id, type(exc).__name__, exc
        )
        return None


def connect(address: str | None = None) -> None:
    """Start a local Ray instance (``auto``) or join the cluster at ``address`` (``host:port`` of its head,
    ``ray://host:10001`` for Ray Client), unless this process is connected to Ray already (then that
    connection stays, whatever ``address``); ``None``: :data:`ADDRESS_ENV`, else :data:`DEFAULT_ADDRESS`.
    Raises :class:`HostError` when Ray cannot be reached."""
    if ray.is_initialized():
        return
    if address is None:
        address = os.environ.get(ADDRESS_ENV) or DEFAULT_ADDRESS
    try:
        if address == LOCAL:
            ray.init(address="local", include_dashboard=False, log_to_driver=False, configure_logging=False)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise HostError(f"--ray {address}: cannot connect to Ray: {exc}") from exc


class Placement:
    """Where this process's Ray shards go: the CPUs their actors hold, and the Ray node each scenario
    group's first shard went to (the soft affinity of the group's other shards)."""

    def __init__(self) -> None:
        self._node_of: dict[str, str] = {}
        self.reserved_cpus = 0.0
        """The CPUs this process's live shard actors ask for."""
        self._lock = threading.Lock()

    def reserve(self, host_id: int, setup: ShardSetup) -> NodeAffinitySchedulingStrategy | str:
        """Room for one more actor (a clear :class:`HostError` when the cluster has too few CPUs, after
        waiting up to :data:`WAIT_CPUS_ENV` seconds for machines to join: Ray would otherwise keep the actor
        pending for ever), and the scheduling strategy it goes with."""
        deadline = time.monotonic() + float(os.environ.get(WAIT_CPUS_ENV) or 0.0)
        total = ray.cluster_resources().get("CPU", 0.0)
        while self.reserved_cpus + ACTOR_CPUS > total and time.monotonic() < deadline:
            time.sleep(1.0)  # machines joining the cluster (a compose profile starting)
            total = ray.cluster_resources().get("CPU", 0.0)
        with self._lock:
            if self.reserved_cpus + ACTOR_CPUS > total:
                shards = int(self.reserved_cpus / ACTOR_CPUS) + 1
                raise HostError(
                    f"shard {host_id}: the Ray cluster has {total:g} CPUs and {shards} shards need "
                    f"{shards * ACTOR_CPUS:g} ({ACTOR_CPUS:g} each): add machines to it, or ask for fewer --workers"
                )
            self.reserved_cpus += ACTOR_CPUS
            for spec in setup.specs:
                node = self._node_of.get(spec.info.group)
                if node is not None:
                    # soft and spilling: another machine when that one is gone or has no CPU free (soft alone
                    # would wait there for ever while the machine exists)
                    return NodeAffinitySchedulingStrategy(node, soft=True, _spill_on_unavailable=True)
        return "SPREAD"

    def placed(self, setup: ShardSetup, place: ActorPlace) -> None:
        with self._lock:
            for spec in setup.specs:
                self._node_of.setdefault(spec.info.group, place.ray_node_id)

    def release(self) -> None:
        with self._lock:
            self.reserved_cpus = max(0.0, self.reserved_cpus - ACTOR_CPUS)

    def forget_groups(self) -> None:
        with self._lock:
            self._node_of.clear()


PLACEMENT = Placement()
"""This process's Ray shards; the groups' machines are forgotten when a simulation builds its first host (id 0)."""


class RayHost(RemoteHost):
    """One shard in one Ray actor, on whichever machine of the cluster Ray places it."""

    kind = KIND

    def __init__(self, host_id: int, setup: ShardSetup, barrier_timeout_s: float = DEFAULT_BARRIER_TIMEOUT_S):
        super().__init__(host_id, setup, barrier_timeout_s)
        self._actor: Any = None
        self._place: ActorPlace | None = None
        self._last: ShardSample | None = None
        self._pending: _StepInFlight | None = None
        """The step in flight."""
        self._recent_costs_s: dict[int, list[float]] = {}
        """The shard's own time for its last :data:`RECENT_COSTS` steps, by frame count (:func:`sleep_before_read`)."""
        self.read_sleep = True
        """Whether :meth:`end_step` sleeps before reading a compiled graph's answer (``False``: it polls the whole
        wait, as Ray's read does: ``bench/ray_hosts.py``'s ``ray-compiled-polled``, the comparison)."""
        self._graph: Any = None
        """The actor's compiled graph for the step (``None``: plain actor calls, where Ray refused to compile)."""
        self._watcher: threading.Thread | None = None
        self._asker: threading.Thread | None = None
        """Waits on the actor's endpoints between steps (``_ask_for_boundaries``)."""
        self._tlogs: tuple[str, dict[int, str]] | None = None
        """Where the actor's endpoints log their traffic (``start_tlogs``; sent again to a restarted actor)."""
        if host_id == 0:
            PLACEMENT.forget_groups()
        self._start()

    # -- the actor -------------------------------------------------------------------------
    def _start(self) -> None:
        connect()
        strategy = PLACEMENT.reserve(self.id, self.setup)
        actor = ShardActor.options(  # type: ignore[attr-defined]
            num_cpus=ACTOR_CPUS, max_restarts=0, scheduling_strategy=strategy
        ).remote(self.setup)
        try:
            place = ray.get(actor.place.remote(), timeout=WORKER_START_TIMEOUT_S)
            sample = ray.get(actor.sample.remote(), timeout=WORKER_START_TIMEOUT_S)
        except (GetTimeoutError, RayActorError) as exc:
            ray.kill(actor)
            PLACEMENT.release()
            raise HostError(f"shard {self.id}: its Ray actor did not start: {exc}") from exc
        PLACEMENT.placed(self.setup, place)
        self._actor, self._place, self._last = actor, place, sample
        self.endpoints_at = place.endpoints_at
        self.last_live = sample
        self._graph = _compile_step(actor, self.id)
        self._watcher = threading.Thread(
            target=self._watch, args=(actor, actor.watch.remote()), name=f"imflysim-ray-shard-{self.id}", daemon=True
        )
        self._watcher.start()
        if self.setup.mavlink is not None:
            self._asker = threading.Thread(
                target=self._ask_for_boundaries, args=(actor,), name=f"imflysim-ray-shard-{self.id}-asks", daemon=True
            )
            self._asker.start()
            if self._tlogs is not None:
                self._control(actor.start_tlogs, *self._tlogs)

    def _ask_for_boundaries(self, actor) -> None:
        """While ``actor`` is this host's: whenever its endpoints hold a command that waits for its answer, tell
        the coordinator (:attr:`on_commands_waiting`), which gives the host a boundary of no frames."""
        while actor is self._actor:
            try:
                due = ray.get(actor.commands_waiting.remote(COMMANDS_WAIT_S))
            except Exception as exc:  # the actor died or was closed (the watcher reports a death), Ray shut down
                log.debug("shard %d boundary asker: %r", self.id, exc)
                return
            hook = self.on_commands_waiting
            if due and hook is not None and actor is self._actor and self.alive:
                try:
                    hook(self.id)
                except Exception:  # the coordinator's bug must not end the asking
                    log.exception("shard %d: the boundary hook failed", self.id)

    def _control(self, method, *args) -> None:
        """Call an actor's control method and wait for it (a failure is logged: the tlogs are not the flight)."""
        try:
            ray.get(method.remote(*args), timeout=CONTROL_TIMEOUT_S)
        except Exception as exc:
            log.warning("shard %d: %s failed: %s: %s", self.id, method, type(exc).__name__, exc)

    def _watch(self, actor, watch_ref) -> None:
        """Wait on the actor's watch call (no polling): its death is reported the moment Ray sees it."""
        try:
            ray.get(watch_ref)
            return  # the shard was closed
        except RayActorError as exc:
            reason = f"Ray actor of shard {self.id} died ({type(exc).__name__})"
        except Exception as exc:  # Ray shutting down under us
            log.debug("shard %d watcher: %r", self.id, exc)
            return
        with self._lock:
            current = actor is self._actor and self.state is HostState.ALIVE
        if current:
            self._lose(FaultKind.DIED, reason)

    def _teardown_graph(self, actor_dead: bool = False) -> None:
        """Tear the compiled graph down (``actor_dead``: its actor is killed already, so Ray's cancelling of the
        actor's loop fails at once, which it logs as an error: kept out of the log)."""
        graph, self._graph = self._graph, None
        if graph is None:
            return
        ray_log = logging.getLogger("ray.dag.compiled_dag_node")
        level = ray_log.level
        if actor_dead:
            ray_log.setLevel(logging.CRITICAL)
        try:
            graph.teardown()
        except Exception as exc:  # the actor died: the graph shut itself down
            log.debug("shard %d: compiled graph teardown: %r", self.id, exc)
        finally:
            ray_log.setLevel(level)

    def _kill_actor(self) -> None:
        """Kill the actor, then tear its graph down (a graph's teardown waits up to 30 s for a live but stuck
        actor's loop: a stopped process never answers)."""
        actor, self._actor = self._actor, None
        if actor is not None:
            PLACEMENT.release()
            try:
                ray.kill(actor)
            except Exception as exc:  # already gone, or Ray shut down
                log.debug("shard %d: ray.kill: %r", self.id, exc)
        self._teardown_graph(actor_dead=True)

    # -- the interface ---------------------------------------------------------------------
    @property
    def pid(self) -> int:
        return 0 if self._place is None else self._place.pid

    @property
    def compiled(self) -> bool:
        """Whether the steps go through the actor's compiled graph (else plain actor calls)."""
        return self._graph is not None

    @property
    def place(self) -> ActorPlace | None:
        """Where the actor runs (``None`` before it started)."""
        return self._place

    def info(self):
        return replace(super().info(), host="" if self._place is None else self._place.hostname)

    def start_tlogs(self, directory: str, node_ids: dict[int, str]) -> None:
        """The actor's endpoints log their nodes' traffic to ``directory/<node id>.tlog`` on the actor's machine."""
        self._tlogs = (directory, dict(node_ids))
        actor = self._actor
        if actor is not None and self.setup.mavlink is not None and self.alive:
            self._control(actor.start_tlogs, directory, self._tlogs[1])

    def stop_tlogs(self) -> None:
        self._tlogs = None
        actor = self._actor
        if actor is not None and self.setup.mavlink is not None and self.alive:
            self._control(actor.stop_tlogs)

    def begin_step(self, frames: int, requests: Sequence[Request] = (), **extra: Any) -> None:
        requests = tuple(requests)
        self._frame += frames
        self.applied_here = ()
        ref = None
        if self.alive and self._actor is not None:
            call = pickle.dumps((frames, requests, extra), protocol=PICKLE_PROTOCOL)
            if self._graph is not None:
                try:
                    ref = self._graph.execute(call)
                except RayChannelError as exc:  # the graph shut down: its actor died
                    self._lose(FaultKind.DIED, f"Ray actor of shard {self.id} died ({type(exc).__name__})")
                    self._kill_actor()
            else:
                ref = self._actor.step_call.remote(call)
        self._pending = _StepInFlight(time.perf_counter(), requests, self._frame, ref, frames)

    def end_step(self) -> ShardSample:
        pending, self._pending = self._pending, None
        if pending is None:
            raise HostError(f"shard {self.id}: end_step without begin_step")
        recent = self._recent_costs_s.setdefault(pending.frames, [])
        if self.read_sleep and isinstance(pending.answer, CompiledDAGRef):
            pause = sleep_before_read(pending.begun_s, time.perf_counter(), recent)
            if pause > 0.0:
                time.sleep(pause)
        answer = self._answer(pending.answer, pending.requests, pending.end_frame, "a step")
        if isinstance(answer, bytes):
            answer = pickle.loads(answer)
        if isinstance(answer, ActorStep):
            self.round_trip_s = time.perf_counter() - pending.begun_s
            self.step_cost_s, self.step_cpu_s = answer.cost_s, answer.cpu_s
            recent.append(answer.cost_s)
            del recent[:-RECENT_COSTS]
            self.message_cpu_s = answer.message_cpu_s
            self.applied_here = answer.applied
            self._last = self.last_live = answer.sample
        return self._last_or_lost(pending.requests, pending.end_frame)

    def sample(self) -> ShardSample:
        ref = self._actor.sample.remote() if self.alive and self._actor is not None else None
        answer = self._answer(ref, (), self._frame, "a sample")
        if isinstance(answer, ShardSample):
            self._last = self.last_live = answer
        return self._last_or_lost((), self._frame)

    def _answer(self, ref, requests: tuple[Request, ...], frame: int, what: str) -> bytes | ShardSample | None:
        """The actor's answer to ``ref`` (a step's: its pickle), or ``None`` once the actor is lost (now or before)."""
        if ref is None or not self.alive:
            return None
        try:
            if isinstance(ref, CompiledDAGRef):
                return ref.get(timeout=self.barrier_timeout_s)
            return ray.get(ref, timeout=self.barrier_timeout_s)
        except (GetTimeoutError, RayChannelTimeoutError):
            self._lose(FaultKind.SLOW, f"shard {self.id} gave no answer within {self.barrier_timeout_s:g} s ({what})")
            self._kill_actor()
        except (RayActorError, RayChannelError) as exc:
            self._lose(FaultKind.DIED, f"Ray actor of shard {self.id} died ({type(exc).__name__})")
            self._kill_actor()
        return None

    def _last_or_lost(self, requests: tuple[Request, ...], frame: int) -> ShardSample:
        assert self._last is not None
        if self.alive:
            return self._last
        self._last = lost_sample(self._last, self.lost_reason, requests, frame)
        return self._last

    def close(self) -> None:
        with self._lock:
            self.state = HostState.CLOSED
        actor = self._actor
        if actor is not None:
            try:
                ray.get(actor.close.remote(), timeout=self.barrier_timeout_s)
            except (GetTimeoutError, RayActorError):
                pass
        self._kill_actor()

    def restart(self, frame: int, restore: tuple[NodeRestore, ...] = ()) -> ShardSample:
        with self._lock:
            self.state = HostState.CLOSED  # the old actor's death is no fault now
        self._kill_actor()
        self.setup = replace(self.setup, start_frame=frame, restore=restore)
        self._frame = frame
        self._recent_costs_s.clear()  # a new actor: its own costs
        self._start()
        with self._lock:
            self.state = HostState.ALIVE
            self.lost_reason = ""
        assert self._last is not None
        return self._last

    def kill(self) -> None:
        """Kill the actor's process (SIGKILL), as a crash would (tests and drills); this process must be on
        the actor's machine."""
        if self._place is not None:
            os.kill(self._place.pid, 9)


register_host_kind(KIND, RayHost)
