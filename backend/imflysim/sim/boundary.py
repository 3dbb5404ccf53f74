"""The shard boundary: commands in, results and events out, as plain picklable data.

Nothing outside a shard holds an object inside it (ARCHITECTURE.md, "The shard
boundary"). A caller — the MAVLink endpoint, REST, the referee, a scenario's missions,
a script — sends a node a command (``autopilot/commands.py``, or :class:`SetActuators` and
:class:`SetRcChannels` here) with :meth:`CommandQueue.submit`; the command waits in the queue until the next
snapshot boundary, where the shard applies it (before the physics frames of the next
period, or at once while the simulation is not stepping) and answers with a
:class:`Reply`; the queue hands each result to the caller's callback. Everything a
caller reads travels the other way in the snapshot: the status table
(``autopilot/status.py``) and the events of the boundary (:class:`NodeEvent`).

What crosses the boundary is plain data: :class:`Request` (request id, node index,
command) in, :class:`Reply` (request id, node index, the frame it was applied at, the
result) and :class:`NodeEvent` out — frozen dataclasses of numbers, strings, enums and
tuples, so the same path serves a shard in this process, in a worker process and in a
Ray actor. The callbacks never cross: they stay with the :class:`CommandQueue` of the
process that submitted.

Determinism: a command is applied at a frame count, the requests of one boundary in
the order they were submitted, so the same scenario, seed and command schedule (which
command at which frame) give the same run bit for bit; :attr:`CommandQueue.log` keeps
the schedule of a run when asked to.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from imflysim.autopilot.commands import AUTOPILOT_COMMANDS, UNACKNOWLEDGED
from imflysim.autopilot.interface import Event
from imflysim.datalink.messages import MessageKind
from imflysim.sim.onboard import ONBOARD_BOUNDARY_COMMANDS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SetActuators:
    """Command a node's actuators directly (PX4 output order, normalised); its autopilot stops
    driving them from then on. Result: ``None``."""

    values: tuple[float, ...]


@dataclass(frozen=True)
class SetRcChannels:
    """Move the RC transmitter of a node flown by PX4 (``px4.rc``): the pulse widths (µs, channel 1 first) its
    simulator link sends PX4 as RC_CHANNELS from the next frame on. Result: a ``CommandResult`` (FAILED for a
    node without PX4 or without a transmitter, or another channel count)."""

    channels: tuple[int, ...]

    def __post_init__(self):
        from imflysim.schema.px4 import RC_CHANNELS_MAX, RC_PULSE_MAX_US, RC_PULSE_MIN_US

        if not 1 <= len(self.channels) <= RC_CHANNELS_MAX:
            raise ValueError(f"RC channels: 1..{RC_CHANNELS_MAX} of them, got {len(self.channels)}")
        bad = [
            f"channel {k + 1}: {us!r}"
            for k, us in enumerate(self.channels)
            if not isinstance(us, int) or isinstance(us, bool) or not RC_PULSE_MIN_US <= us <= RC_PULSE_MAX_US
        ]
        if bad:
            raise ValueError(f"RC pulse widths are integers {RC_PULSE_MIN_US}..{RC_PULSE_MAX_US} µs; {', '.join(bad)}")


@dataclass(frozen=True)
class Freeze:
    """Freeze a node where it is (no longer stepped; status ``OUT``): an engagement's ``on_hit: remove``.
    Result: ``None``."""

    reason: str


@dataclass(frozen=True)
class SendMessage:
    """Make the node send a data-link message at the boundary (as its onboard algorithm would):
    it goes out with the shard's outbox and reaches its addressees through the data link
    (``sim/datalink.py``). Result: ``None``. ``destination``: a node id (unicast), a camp or a
    group name (multicast), ``None`` (broadcast); ``size_bytes`` on the air (``None``: the payload's)."""

    payload: bytes
    kind: MessageKind = MessageKind.BROADCAST
    destination: str | None = None
    size_bytes: int | None = None


NODE_COMMANDS = (SetActuators, SetRcChannels, SendMessage, Freeze, *ONBOARD_BOUNDARY_COMMANDS)
"""Commands to the node itself (its actuators, its radio; its onboard computer: ``sim/onboard.py``)."""
COMMANDS = AUTOPILOT_COMMANDS + NODE_COMMANDS
"""Every command type a shard applies."""


@dataclass(frozen=True)
class Request:
    request_id: int
    node_index: int
    command: Any


@dataclass(frozen=True)
class Reply:
    request_id: int
    node_index: int
    frame: int
    """The frame count at which the command was applied."""
    result: Any


@dataclass(frozen=True)
class NodeEvent:
    """Something a node's autopilot reported during a boundary (MISSION_ITEM_REACHED, …)."""

    node_index: int
    event: Event


ReplyCallback = Callable[[Any], None]
"""Called with the command's result, on the thread that steps the simulation: keep it short."""


class CommandQueue:
    """Commands waiting for the next snapshot boundary, and who waits for their results.

    Thread-safe: any thread submits; the thread that steps the simulation takes the
    requests (:meth:`take`) and settles the replies (:meth:`settle`), which calls the
    callbacks. ``on_submit`` (set by the runner) is told of every submission, so a
    simulation that is not stepping can apply them at once.
    """

    def __init__(self, node_count: int):
        self.node_count = node_count
        self._lock = threading.Lock()
        self._pending: list[Request] = []
        self._callbacks: dict[int, ReplyCallback] = {}
        self._next_id = 1
        self._answer_due = 0
        """Pending requests whose caller waits for a result."""
        self.on_submit: Callable[[], None] | None = None
        self.log: list[tuple[int, int, Any]] | None = None
        """When a list: every applied command as (frame, node index, command), in order."""

    def submit(self, node_index: int, command, on_reply: ReplyCallback | None = None) -> int:
        """Queue ``command`` for node ``node_index``; returns the request id. A bad node index or a
        command that is not one raises at once (``IndexError``, ``TypeError``) and queues nothing."""
        if not isinstance(command, COMMANDS):
            raise TypeError(f"{command!r} is not a node command (one of {', '.join(c.__name__ for c in COMMANDS)})")
        if not isinstance(node_index, int) or not 0 <= node_index < self.node_count:
            raise IndexError(f"node index {node_index!r} outside 0..{self.node_count - 1}")
        with self._lock:
            request_id = self._next_id
            self._next_id += 1
            self._pending.append(Request(request_id, node_index, command))
            if on_reply is not None:
                self._callbacks[request_id] = on_reply
            if not isinstance(command, UNACKNOWLEDGED):
                self._answer_due += 1
        hook = self.on_submit
        if hook is not None:
            hook()
        return request_id

    def __len__(self) -> int:
        return len(self._pending)

    @property
    def answer_due(self) -> bool:
        """Whether a pending command has a caller waiting for its result (a setpoint stream has not)."""
        return self._answer_due > 0

    def take(self) -> list[Request]:
        """The pending requests, in submission order (they are gone from the queue)."""
        with self._lock:
            taken, self._pending = self._pending, []
            self._answer_due = 0
        return taken

    def settle(self, replies) -> None:
        """Hand every reply's result to its callback (errors in a callback are logged, never raised)."""
        for reply in replies:
            with self._lock:
                callback = self._callbacks.pop(reply.request_id, None)
            if callback is None:
                continue
            try:
                callback(reply.result)
            except Exception:  # a caller's bug must never stop the simulation
                log.exception("reply callback for node %d failed", reply.node_index)

    def record(self, frame: int, requests: list[Request]) -> None:
        """Add ``requests``, applied at ``frame``, to :attr:`log` (when logging)."""
        if self.log is not None:
            self.log.extend((frame, r.node_index, r.command) for r in requests)
