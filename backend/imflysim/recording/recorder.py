"""The recorder: every snapshot and event of a run into its run folder, written off the simulation thread.

The simulation thread's only work is :meth:`Recorder.offer`: one ``deque.append`` of
a reference to the (immutable) snapshot, the scenario it belongs to and the wall
time. Events (:meth:`Recorder.record`, from any thread: REST handlers, the MAVLink
I/O thread) go into the same queue, so each lands in the run that was open when it
happened. A writer thread wakes every :data:`FLUSH_S`, turns what queued into
columns (``columns.py``: every table the snapshots carry, found by walking them) and
writes one Parquet segment per table (``segments.py``; compaction of old segments runs
on a thread of its own). A ``kill -9`` therefore loses at most the last flush period
plus the time a flush takes, and every file on disk stays readable.

Runs: a snapshot of a new node set (a reset, a new scenario) or an earlier frame
ends the open run (its segments are merged, the manifest says ``complete``) and is
held as the next run's first snapshot; the next run's folder is made when the
simulation steps past it, so a reset that is never started leaves no folder. The
hooks :attr:`Recorder.on_run_open` and :attr:`Recorder.on_run_close` (called on the
writer thread) let the runtime start and stop the per-node tlogs with the run.

The writer thread competes with the simulation for the GIL only while it runs Python:
the columns are built with a few numpy calls per table per flush, and pyarrow writes
and compresses without the GIL. docs/benchmarks.md §10 measures what it costs.
"""

from __future__ import annotations

import collections
import datetime as dt
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from imflysim.recording import columns, events, run, segments
from imflysim.recording.events import Event, EventKind
from imflysim.schema.scenario import Scenario
from imflysim.sim.node import NodeInfo

log = logging.getLogger(__name__)

FLUSH_S = 0.5
"""How often queued snapshots become segments on disk (the most a ``kill -9`` loses, plus one flush's time)."""
MAX_QUEUED = 20_000
"""Snapshots waiting for the writer beyond this are dropped (counted, logged): a stuck disk must not eat memory."""
RunHook = Callable[[Path, tuple[NodeInfo, ...]], None]


@dataclass(frozen=True)
class _Snap:
    wall_unix_s: float
    snapshot: object
    scenario: Scenario


@dataclass(frozen=True)
class _Ev:
    event: Event
    nodes: object
    """The node set (``Snapshot.nodes``) current when the event was recorded: which run it belongs to."""


@dataclass(frozen=True)
class _Sync:
    done: threading.Event


@dataclass
class _OpenRun:
    path: Path
    manifest: run.Manifest
    nodes: tuple
    writers: dict[str, segments.SegmentWriter]
    snapshots_writer: segments.SegmentWriter
    events_writer: segments.SegmentWriter
    last_frame: int
    batch: list[_Snap] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    crashed: set[int] = field(default_factory=set)


@dataclass
class _PendingRun:
    first: _Snap
    events: list[Event] = field(default_factory=list)


class Recorder:
    """Writes runs under ``root`` (see module docstring). :meth:`close` it to finish the open run."""

    def __init__(self, root: str | Path, flush_s: float = FLUSH_S, tlog: bool = False):
        self.root = Path(root)
        self.flush_s = float(flush_s)
        self.tlog = tlog
        """Whether the runs get per-node tlogs (the runtime's MAVLink service writes them)."""
        self.on_run_open: list[RunHook] = []
        self.on_run_close: list[Callable[[Path], None]] = []
        self._queue: collections.deque = collections.deque()
        self._newest = None
        """The newest snapshot offered (events are stamped with its frame and time)."""
        self._wake = threading.Event()
        self._stop = False
        self._open: _OpenRun | None = None
        self._pending: _PendingRun | None = None
        self._early: list[Event] = []
        self._active: Path | None = None
        self.closed_runs: list[Path] = []
        self.dropped_snapshots = 0
        self.error: str | None = None
        """The last write error (the writer goes on; the simulation is never stopped by recording)."""
        self.write_s = 0.0
        """Wall seconds the writer thread spent writing (for benchmarks)."""
        self.flush_s_recent: collections.deque[float] = collections.deque(maxlen=1000)
        """Wall seconds of the recent flushes that wrote something (a kill loses at most FLUSH_S plus one of these)."""
        self.writer_cpu_s = 0.0
        """CPU seconds of the writer thread (``time.thread_time``)."""
        self.root.mkdir(parents=True, exist_ok=True)
        self._compactor = segments.Compactor()
        self._finishing: set[Path] = set()
        self._finishing_lock = threading.Lock()
        """Rewrites a minute of segments as one chunk off the writer thread, so flushes keep their pace."""
        self._thread = threading.Thread(target=self._loop, name="imflysim-recorder", daemon=True)
        self._thread.start()

    # -- producers (any thread) ---------------------------------------------------------
    def offer(self, snapshot, scenario: Scenario) -> None:
        """Queue ``snapshot`` (of ``scenario``'s run). The simulation thread calls this per snapshot: O(1)."""
        if len(self._queue) > MAX_QUEUED:
            self.dropped_snapshots += 1
            return
        self._newest = snapshot
        self._queue.append(_Snap(time.time(), snapshot, scenario))

    def listener(self, runner) -> Callable:
        """A snapshot listener for ``runner`` (``SimRunner.add_listener``): offers each snapshot with its scenario."""
        return lambda snapshot: self.offer(snapshot, runner.scenario)

    def record(
        self,
        kind: EventKind,
        name: str,
        *,
        node: int = -1,
        node_id: str = "",
        source: str = "",
        detail: dict | None = None,
    ) -> None:
        """Queue an event of the current run (thread-safe, O(1))."""
        snap = self._newest
        frame, time_s, nodes = (snap.frame, snap.time_s, snap.nodes) if snap is not None else (-1, float("nan"), None)
        self._queue.append(_Ev(Event(kind, name, time.time(), frame, time_s, node, node_id, source, detail), nodes))

    def sync(self, timeout_s: float = 30.0) -> bool:
        """Wait until everything queued before this call is on disk (and runs that ended before it are merged)."""
        done = threading.Event()
        self._queue.append(_Sync(done))
        self._wake.set()
        if not done.wait(timeout_s):
            return False
        self._compactor.wait()
        return True

    @property
    def queued(self) -> int:
        """Snapshots and events waiting for the writer thread (a fast producer paces itself on this)."""
        return len(self._queue)

    @property
    def active_run(self) -> Path | None:
        """The run folder being written now (``None``: none open)."""
        return self._active

    @property
    def active_runs(self) -> set[Path]:
        """Run folders this recorder still writes: the open one, and finished ones whose files are being merged."""
        with self._finishing_lock:
            busy = set(self._finishing)
        active = self._active
        return busy | ({active} if active is not None else set())

    # -- lifecycle ------------------------------------------------------------------------
    def close(self) -> list[Path]:
        """Write what is queued, finish the open run (merged files, manifest ``complete``); the closed runs."""
        if not self._stop:
            self._stop = True
            self._wake.set()
            self._thread.join()
            self._compactor.close()
        return list(self.closed_runs)

    # -- the writer thread ------------------------------------------------------------------
    def _loop(self) -> None:
        t_cpu0 = time.thread_time()
        while True:
            self._wake.wait(self.flush_s)
            self._wake.clear()
            stop = self._stop  # once: a close() that lands mid-turn is seen by the next turn, which closes the run
            t0 = time.perf_counter()
            wrote = bool(self._queue)
            try:
                self._drain()
                if stop:
                    self._drain()
                    self._close_run()
            except Exception as exc:  # never let recording stop anything else
                log.exception("recording failed")
                self.error = f"{type(exc).__name__}: {exc}"
            spent = time.perf_counter() - t0
            self.write_s += spent
            if wrote and not stop:
                self.flush_s_recent.append(spent)
            self.writer_cpu_s = time.thread_time() - t_cpu0
            if stop:
                return

    def _drain(self) -> None:
        syncs: list[threading.Event] = []
        while self._queue:
            item = self._queue.popleft()
            if isinstance(item, _Snap):
                self._take(item)
            elif isinstance(item, _Ev):
                self._take_event(item)
            else:
                syncs.append(item.done)
        if self._open is not None:
            self._flush(self._open)
        for done in syncs:
            done.set()

    def _take(self, item: _Snap) -> None:
        snap = item.snapshot
        current = self._open
        pending = self._pending
        if current is not None and snap.nodes is current.nodes:
            if snap.frame > current.last_frame:
                current.batch.append(item)
                current.last_frame = snap.frame
                return
            if snap.frame == current.last_frame:
                return  # the same moment published again (a runner's run_until that stepped nothing)
        if (
            current is None
            and pending is not None
            and snap.nodes is pending.first.snapshot.nodes
            and snap.frame == pending.first.snapshot.frame
        ):
            return
        if (
            current is None
            and pending is not None
            and snap.nodes is pending.first.snapshot.nodes
            and snap.frame > pending.first.snapshot.frame
        ):
            opened = self._open_run(pending, item.wall_unix_s)
            opened.batch.append(item)
            opened.last_frame = snap.frame
            return
        # a new node set, or time went back: the open run is over; this snapshot may start the next one
        self._close_run()
        held = pending.events if pending is not None else []
        self._pending = _PendingRun(item, self._early + held)
        self._early = []

    def _take_event(self, item: _Ev) -> None:
        if self._open is not None and (item.nodes is None or item.nodes is self._open.nodes):
            self._open.events.append(item.event)
        elif self._pending is not None:
            self._pending.events.append(item.event)
        elif self._open is not None:
            self._open.events.append(item.event)
        else:  # before the first snapshot: it belongs to the run that comes
            self._early.append(item.event)

    def _open_run(self, pending: _PendingRun, started_unix_s: float) -> _OpenRun:
        """The run folder for ``pending``, which the simulation stepped past at ``started_unix_s`` (it is named and
        dated by then, not by the reset that built it: a server may wait long for its start)."""
        first = pending.first
        snap, scenario = first.snapshot, first.scenario
        started = dt.datetime.fromtimestamp(started_unix_s)
        path = run.create_run_dir(self.root, scenario.name, started)
        layouts = columns.describe(snap)
        manifest = run.Manifest(
            name=path.name,
            scenario=scenario.name,
            seed=scenario.seed,
            physics_rate_hz=scenario.physics.rate_hz,
            snapshot_hz=scenario.physics.snapshot_hz,
            origin=tuple(snap.origin),
            nodes=tuple(snap.nodes),
            layouts=layouts,
            started_unix_s=started_unix_s,
            tlog=self.tlog,
        )
        (path / run.SCENARIO_FILE).write_text(run.scenario_text(scenario))
        run.write_manifest(path, manifest)
        opened = _OpenRun(
            path=path,
            manifest=manifest,
            nodes=snap.nodes,
            writers={t.name: segments.SegmentWriter(path, t.name, self._compactor) for t in layouts.tables},
            snapshots_writer=segments.SegmentWriter(path, run.SNAPSHOTS, self._compactor),
            events_writer=segments.SegmentWriter(path, run.EVENTS, self._compactor),
            last_frame=snap.frame,
            batch=[first],
            events=list(pending.events),
        )
        if layouts.unrecorded:
            log.warning(
                "recording %s: not recorded (no columnar form): %s",
                path.name,
                ", ".join(f"{k} ({v})" for k, v in layouts.unrecorded.items()),
            )
        self._open, self._pending, self._active = opened, None, path.resolve()
        for hook in self.on_run_open:
            try:
                hook(path, tuple(snap.nodes))
            except Exception:
                log.exception("run-open hook failed")
        log.info("recording into %s", path)
        return opened

    def _discover(self, current: _OpenRun, snaps: list) -> None:
        """Tables for fields that carried nothing at the run's start and carry something now (``columns.describe``)."""
        layouts = current.manifest.layouts
        found: list[columns.TableLayout] = []
        still: list[str] = []
        unrecorded = dict(layouts.unrecorded)
        for name in layouts.pending:
            carrier = next((s for s in snaps if getattr(s, name, None) not in (None, ())), None)
            if carrier is None:
                still.append(name)
                continue
            found.extend(columns.describe_field(name, getattr(carrier, name), len(carrier.nodes), unrecorded))
        if len(still) == len(layouts.pending):
            return
        for t in found:
            current.writers[t.name] = segments.SegmentWriter(current.path, t.name, self._compactor)
        current.manifest.layouts = columns.Layouts(layouts.tables + tuple(found), unrecorded, tuple(still))
        run.write_manifest(current.path, current.manifest)
        log.info(
            "recording %s: from frame %d also %s",
            current.path.name,
            snaps[0].frame,
            ", ".join(t.name for t in found) or "nothing recordable",
        )

    def _flush(self, current: _OpenRun) -> None:
        batch, current.batch = current.batch, []
        if batch:
            snaps = [b.snapshot for b in batch]
            if current.manifest.layouts.pending:
                self._discover(current, snaps)
            for layout in current.manifest.layouts.tables:
                writer = current.writers.get(layout.name)
                if writer is None:
                    continue
                try:
                    table = columns.encode(snaps, layout)
                except (columns.LayoutError, AttributeError, TypeError, ValueError) as exc:
                    why = f"{type(exc).__name__}: {exc}"
                    log.warning("recording %s: table %s no longer recorded: %s", current.path.name, layout.name, why)
                    current.manifest.dropped_tables[layout.name] = f"from frame {snaps[0].frame}: {why}"
                    del current.writers[layout.name]
                    continue
                writer.write(table)
            current.snapshots_writer.write(
                pa.table(
                    {
                        "frame": pa.array(np.fromiter((s.frame for s in snaps), np.int64, len(snaps))),
                        "time_s": pa.array(np.fromiter((s.time_s for s in snaps), np.float64, len(snaps))),
                        "wall_unix_s": pa.array(np.fromiter((b.wall_unix_s for b in batch), np.float64, len(batch))),
                    }
                )
            )
            self._crash_events(current, batch)
            self._swarm_events(current, batch)
            m = current.manifest
            if m.first_frame is None:
                m.first_frame, m.first_time_s = snaps[0].frame, snaps[0].time_s
            m.last_frame, m.last_time_s = snaps[-1].frame, snaps[-1].time_s
            m.snapshots += len(snaps)
        if current.events:
            evs, current.events = current.events, []
            current.events_writer.write(events.encode(evs))

    @staticmethod
    def _crash_events(current: _OpenRun, batch: list[_Snap]) -> None:
        for b in batch:
            reasons = b.snapshot.crash_reasons
            if not reasons or reasons.keys() <= current.crashed:
                continue
            for index, reason in reasons.items():
                if index not in current.crashed:
                    current.crashed.add(index)
                    info = current.nodes[index]
                    current.events.append(
                        Event(
                            EventKind.CRASH,
                            "crash",
                            b.wall_unix_s,
                            b.snapshot.frame,
                            b.snapshot.time_s,
                            index,
                            info.node_id,
                            "simulation",
                            {"reason": reason},
                        )
                    )

    @staticmethod
    def _swarm_events(current: _OpenRun, batch: list[_Snap]) -> None:
        """The swarm layer's events (``Snapshot.swarm_events``): shots, nodes out and the engagement's end as
        :attr:`EventKind.ENGAGEMENT`; onboard faults, notices, formation changes and samples as ``SWARM``."""
        from imflysim.sim.swarm import ENGAGEMENT_EVENTS, event_json

        ids = {info.node_id: info.index for info in current.nodes}
        for b in batch:
            for ev in getattr(b.snapshot, "swarm_events", ()):
                detail = event_json(ev)
                name = detail.pop("type")
                node_id = detail.get("node_id") or detail.get("node") or detail.get("shooter") or ""
                kind = EventKind.ENGAGEMENT if isinstance(ev, ENGAGEMENT_EVENTS) else EventKind.SWARM
                current.events.append(
                    Event(
                        kind,
                        name,
                        b.wall_unix_s,
                        b.snapshot.frame,
                        b.snapshot.time_s,
                        ids.get(node_id, -1),
                        node_id if isinstance(node_id, str) else "",
                        "simulation",
                        detail,
                    )
                )

    def _close_run(self) -> None:
        """Write the run's last rows now; merge its files on the compactor thread (seconds for a long run), so the
        next run's flushes keep their pace."""
        current = self._open
        if current is None:
            return
        self._flush(current)
        for hook in self.on_run_close:
            try:
                hook(current.path)
            except Exception:
                log.exception("run-close hook failed")
        current.manifest.ended_unix_s = time.time()
        path = current.path.resolve()
        with self._finishing_lock:
            self._finishing.add(path)
        self._open, self._active = None, None
        self._compactor.submit(lambda: self._finish(current, path))

    def _finish(self, current: _OpenRun, path: Path) -> None:
        try:
            tables = [*current.writers, run.SNAPSHOTS, run.EVENTS]
            for name in tables:
                segments.merge(current.path, name)
            m = current.manifest
            m.state = run.RecordingState.COMPLETE
            run.write_manifest(current.path, m)
            self.closed_runs.append(current.path)
            log.info(
                "recorded %s: %d snapshots, %.1f simulated s",
                current.path.name,
                m.snapshots,
                (m.last_time_s or 0.0) - (m.first_time_s or 0.0),
            )
        finally:
            with self._finishing_lock:
                self._finishing.discard(path)
