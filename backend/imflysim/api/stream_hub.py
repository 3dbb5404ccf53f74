"""The stream hub: one ticker per frame rate encodes each snapshot once per camp view and offers it to every client.

``WS /api/stream`` clients (:class:`Subscriber`) join the hub with their rate and their
caller. For each rate in use one ticker task runs on the event loop: at every tick it
takes the runner's latest snapshot and, when the snapshot or the run state changed,
encodes the frame **once per view** (every node, or one camp's) and offers it to each
subscriber of that rate. A subscriber holds at most one frame — a newer one replaces an
unsent older one (**latest value wins**; :attr:`Subscriber.dropped` counts them) — and
its own sender task (the route's) sends it when the client has taken the previous one.
So a client that reads nothing costs one frame reference and the transport's bounded
buffer, never a queue, and never slows the ticker or the other clients.

The node table (JSON text, per view and rate) goes before the first frame and again when
the node set changes; frames carry its ``table_id``. The data link's events (a node's
ground link lost or regained, a jammer switched: ``sim/datalink.py``) go to each subscriber
of the view they concern as a JSON text message before its next frame; unlike frames they
are not replaced by newer ones (at most :data:`MAX_PENDING_EVENTS` wait; older ones are
dropped and counted). The swarm layer's events (``sim/swarm.py``: shots, nodes out, the engagement's
end, onboard faults, formation changes) go the same way, as their own JSON message, to the camps they
concern and the all-camps views. When the access policy changes (a
scenario with other tokens), every subscriber's token is resolved again: one that no
longer reaches the stream is ended (closed 1008), one whose camp changed gets its new
view and a new table. A ticker with no subscribers left ends. Event loop only, no locks;
nothing here touches JSBSim.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from imflysim.api.auth import AccessControl, Caller, Need
from imflysim.api.limits import ClientSlots
from imflysim.api.stream import Columns, columns, encode_frame, node_table
from imflysim.datalink.ground import LinkEvent
from imflysim.errors import Forbidden, IMFlySimError, NotAuthenticated
from imflysim.sim.datalink import event_row
from imflysim.sim.snapshot import Snapshot
from imflysim.sim.swarm import SwarmCoordinator, event_camps, event_json, streamed

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

log = logging.getLogger(__name__)

MAX_PENDING_EVENTS = 256
"""Data-link events waiting for a subscriber that does not read; beyond, the oldest go."""

View = str | None
"""A camp name, or ``None`` for every node."""


def next_tick(previous_due: float, period: float, now: float) -> float:
    """The next tick after ``previous_due``; ticks already missed are skipped, not caught up."""
    due = previous_due + period
    if due <= now:
        due += ((now - due) // period + 1) * period
    return due


@dataclass(frozen=True)
class Outgoing:
    """What a subscriber sends next: the frame, and the table it belongs to (sent first when new)."""

    table_id: int
    table: str
    frame: bytes


class Subscriber:
    """One stream connection in the hub: rate, caller, and a one-frame mailbox."""

    def __init__(self, hz: float, caller: Caller, credential: str | None, client: str, policy_version: int = 0):
        self.hz = hz
        self.caller = caller
        self.credential = credential
        """The token the client came with, resolved again when the access policy changes."""
        self.policy_version = policy_version
        """The access policy :attr:`caller` was resolved under."""
        self.client = client
        self.pending: Outgoing | None = None
        self.ended: IMFlySimError | None = None
        """Why the hub ended this stream (its token no longer reaches it), else ``None``."""
        self.failed: BaseException | None = None
        """A failure encoding for this subscriber (logged; the route closes with 1011)."""
        self.table_sent = -1
        self.offered = 0
        self.sent = 0
        self.dropped = 0
        self.events: list[dict] = []
        """Data-link events waiting to be sent (before the next frame)."""
        self.events_dropped = 0
        self.swarm_events: list[dict] = []
        """Swarm events waiting to be sent (before the next frame; ``sim/swarm.py``)."""
        self._wake = asyncio.Event()

    @property
    def view(self) -> View:
        return self.caller.camp

    def offer(self, outgoing: Outgoing) -> None:
        if self.pending is not None:
            self.dropped += 1  # the client has not taken the last one: the newer wins
        self.pending = outgoing
        self.offered += 1
        self._wake.set()

    def add_events(self, events: list[dict]) -> None:
        self.events.extend(events)
        if len(self.events) > MAX_PENDING_EVENTS:
            self.events_dropped += len(self.events) - MAX_PENDING_EVENTS
            del self.events[: len(self.events) - MAX_PENDING_EVENTS]

    def take_events(self) -> list[dict]:
        events, self.events = self.events, []
        return events

    def add_swarm_events(self, events: list[dict]) -> None:
        self.swarm_events.extend(events)
        if len(self.swarm_events) > MAX_PENDING_EVENTS:
            self.events_dropped += len(self.swarm_events) - MAX_PENDING_EVENTS
            del self.swarm_events[: len(self.swarm_events) - MAX_PENDING_EVENTS]

    def take_swarm_events(self) -> list[dict]:
        events, self.swarm_events = self.swarm_events, []
        return events

    def end(self, reason: IMFlySimError | None = None, failure: BaseException | None = None) -> None:
        self.ended = reason
        self.failed = failure
        self._wake.set()

    @property
    def over(self) -> bool:
        return self.ended is not None or self.failed is not None

    async def next(self) -> Outgoing | None:
        """The next frame to send; ``None`` once the hub ended the stream."""
        while self.pending is None and not self.over:
            self._wake.clear()
            await self._wake.wait()
        if self.over:
            return None
        outgoing, self.pending = self.pending, None
        return outgoing


def _no_runtime() -> Runtime:
    raise RuntimeError("this stream hub serves frames it is given (no runtime to subscribe to)")


class StreamHub:
    """Shared state of every stream connection of one app (event loop only).

    The node table id increases whenever the node set (or the local origin) changes; frames
    and tables are cached for the current snapshot, per view, so subscribers share them."""

    def __init__(
        self,
        runtime_of: Callable[[], Runtime] | None = None,
        access: AccessControl | None = None,
        max_streams_per_client: int = 16,
    ):
        self.table_id = 0
        self._table_key: tuple | None = None
        self._frames_key: tuple | None = None
        self._columns: Columns | None = None
        self._frames: dict[View, bytes] = {}
        self._tables: dict[tuple[int, View, float], str] = {}
        self._rows_key: tuple | None = None
        self._rows: dict[View, np.ndarray] = {}
        self._runtime_of = runtime_of or _no_runtime
        self._access = access
        self._subscribers: dict[float, set[Subscriber]] = {}
        self._tickers: dict[float, asyncio.Task] = {}
        self.slots = ClientSlots(max_streams_per_client, "/api/stream")
        self.encodes = 0
        """Frames encoded so far (one per new snapshot or run state, per view in use)."""
        self._events_from: tuple[object, int] | None = None
        self._swarm_from: tuple[SwarmCoordinator, int] | None = None
        """(the swarm coordinator, how many of its events were handed out)."""
        """(the data link, the last event number handed out)."""

    # -- caches ------------------------------------------------------------------------------
    def current_table_id(self, snapshot: Snapshot) -> int:
        """The id of the node table ``snapshot`` belongs to (a new id when the node set changed)."""
        key = (snapshot.nodes, snapshot.origin)
        old = self._table_key
        if old is None or (key[0] is not old[0] and key != old):
            self.table_id = self.table_id % 0xFFFF + 1
            self._tables.clear()
        self._table_key = key  # equal content: keep the new tuple so the next check is by identity
        return self.table_id

    def rows(self, snapshot: Snapshot, view: View) -> np.ndarray | None:
        """The node rows of ``view`` (``None``: every node)."""
        if view is None:
            return None
        if self._rows_key is not snapshot.nodes:
            self._rows_key = snapshot.nodes
            self._rows.clear()
        rows = self._rows.get(view)
        if rows is None:
            rows = self._rows[view] = np.array([i.index for i in snapshot.nodes if i.camp == view], dtype=np.intp)
        return rows

    def frame(self, snapshot: Snapshot, state: str, view: View = None) -> bytes:
        """The encoded frame of ``snapshot`` in run state ``state`` for ``view`` (cached for the current one)."""
        table_id = self.current_table_id(snapshot)
        key = (snapshot, state, table_id)
        old = self._frames_key
        if old is None or old[0] is not snapshot or old[1:] != key[1:]:
            self._frames_key = key
            self._frames.clear()
            self._columns = None
        frame = self._frames.get(view)
        if frame is None:
            if self._columns is None:
                self._columns = columns(snapshot)
            frame = self._frames[view] = encode_frame(
                snapshot, state, table_id, self.rows(snapshot, view), self._columns
            )
            self.encodes += 1
        return frame

    def table(self, snapshot: Snapshot, scenario, view: View, hz: float) -> tuple[int, str]:
        table_id = self.current_table_id(snapshot)
        key = (table_id, view, hz)
        text = self._tables.get(key)
        if text is None:
            text = self._tables[key] = node_table(snapshot, scenario, table_id, hz, view).model_dump_json()
        return table_id, text

    # -- subscribers -------------------------------------------------------------------------------
    def join(self, hz: float, caller: Caller, credential: str | None, client: str) -> Subscriber:
        """A new subscriber (its first frame offered at once); :class:`~imflysim.errors.TooMany` past the
        per-client limit. Call :meth:`leave` when the connection ends."""
        self.slots.take(client)
        runtime = self._runtime_of()
        version = self._access.version if self._access is not None else 0
        sub = Subscriber(hz, caller, credential, client, version)
        self._subscribers.setdefault(hz, set()).add(sub)
        self._offer(sub, runtime.runner.latest, runtime.runner.state.value, runtime.scenario)
        if hz not in self._tickers:
            self._tickers[hz] = asyncio.get_running_loop().create_task(self._tick(hz), name=f"stream-ticker-{hz:g}")
        return sub

    def leave(self, sub: Subscriber) -> None:
        group = self._subscribers.get(sub.hz)
        if group is not None and sub in group:
            group.discard(sub)
            self.slots.give_back(sub.client)
            if not group:
                del self._subscribers[sub.hz]
                ticker = self._tickers.pop(sub.hz, None)
                if ticker is not None:
                    ticker.cancel()

    @property
    def subscriber_count(self) -> int:
        return sum(len(g) for g in self._subscribers.values())

    @property
    def ticker_count(self) -> int:
        return len(self._tickers)

    def subscribers(self) -> list[Subscriber]:
        return [s for group in self._subscribers.values() for s in group]

    def _offer(self, sub: Subscriber, snapshot: Snapshot, state: str, scenario) -> None:
        try:
            table_id, table = self.table(snapshot, scenario, sub.view, sub.hz)
            sub.offer(Outgoing(table_id, table, self.frame(snapshot, state, sub.view)))
        except Exception as exc:  # noqa: BLE001 - one subscriber's failure must not stop the others
            sub.end(failure=exc)

    def _recheck_callers(self, runtime: Runtime, subscribers: list[Subscriber]) -> None:
        """After a policy change: each subscriber's token again (ended, or given its new view)."""
        assert self._access is not None
        policy = self._access.policy(runtime)
        version = self._access.version
        for sub in subscribers:
            if sub.policy_version == version:
                continue
            sub.policy_version = version
            caller = policy.resolve(sub.credential)
            if caller is None:
                sub.end(NotAuthenticated("the access tokens changed and this stream's token is no longer valid"))
            elif not caller.reaches(Need.OBSERVE):
                sub.end(Forbidden("the access tokens changed: this token no longer reaches the stream"))
            elif caller != sub.caller:
                sub.caller = caller
                sub.table_sent = -1

    async def _tick(self, hz: float) -> None:
        period = 1.0 / hz
        due = time.monotonic()
        last: tuple | None = None
        while group := self._subscribers.get(hz):
            subscribers = list(group)
            try:
                runtime = self._runtime_of()
                if self._access is not None:
                    self._recheck_callers(runtime, subscribers)
                snapshot, state = runtime.runner.latest, runtime.runner.state.value
                if last is None or last[0] is not snapshot or last[1] != state:
                    scenario = runtime.scenario
                    self._hand_out_events(runtime, snapshot, subscribers)
                    self._hand_out_swarm_events(runtime, snapshot, subscribers)
                    for sub in subscribers:
                        if not sub.over:
                            self._offer(sub, snapshot, state, scenario)
                    last = (snapshot, state)
            except Exception as exc:  # noqa: BLE001 - the ticker's subscribers are told, not left waiting
                log.exception("stream ticker at %g Hz failed", hz)
                for sub in subscribers:
                    sub.end(failure=exc)
            due = next_tick(due, period, time.monotonic())
            await asyncio.sleep(max(0.0, due - time.monotonic()))

    def _hand_out_events(self, runtime: Runtime, snapshot: Snapshot, subscribers: list[Subscriber]) -> None:
        """The data link's new events to the subscribers whose view they concern (a link event: its
        node's camp and the all-camps views; a jammer switch: the all-camps views)."""
        link = runtime.datalink
        if link is None:
            return
        if self._events_from is None or self._events_from[0] is not link:
            self._events_from = (link, 0)
        seq, events = link.events_after(self._events_from[1])
        self._events_from = (link, seq)
        if not events:
            return
        camp_of = {info.node_id: info.camp for info in snapshot.nodes}
        rows = [(event_row(e), camp_of.get(e.node_id) if isinstance(e, LinkEvent) else None) for e in events]
        for sub in subscribers:
            mine = [row for row, camp in rows if sub.view is None or (camp is not None and camp == sub.view)]
            if mine:
                sub.add_events(mine)

    def _hand_out_swarm_events(self, runtime: Runtime, snapshot: Snapshot, subscribers: list[Subscriber]) -> None:
        """The swarm layer's new events (shots, nodes out, onboard faults, formation changes; not the metrics
        samples, which REST has) to the subscribers of the camps they concern and the all-camps views."""
        swarm = getattr(getattr(runtime.runner, "simulation", None), "swarm", None)
        if swarm is None:
            return
        if self._swarm_from is None or self._swarm_from[0] is not swarm:
            self._swarm_from = (swarm, 0)
        seq, events = swarm.events_after(self._swarm_from[1])
        self._swarm_from = (swarm, seq)
        if not events:
            return
        camp_of = {info.node_id: info.camp for info in snapshot.nodes}
        groups = {g.name: g.camp for g in runtime.scenario.groups}
        rows = [(event_json(e), event_camps(e, camp_of, groups)) for e in events if streamed(e)]
        for sub in subscribers:
            mine = [row for row, camps in rows if sub.view is None or camps is None or sub.view in camps]
            if mine:
                sub.add_swarm_events(mine)

    async def close(self) -> None:
        """Stop every ticker (the app is shutting down)."""
        tickers, self._tickers = list(self._tickers.values()), {}
        for ticker in tickers:
            ticker.cancel()
        for ticker in tickers:
            with contextlib.suppress(asyncio.CancelledError):
                await ticker
