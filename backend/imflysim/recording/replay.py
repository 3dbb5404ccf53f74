"""Replay: a recorded run read back as the snapshots it recorded, and a runner that plays them as if live.

:class:`RecordedRun` opens a run folder (complete, or killed while recording) and gives
its snapshots by position or by simulated time, rebuilt from the tables with the
layouts in the manifest (``columns.py``): the same ``Snapshot`` objects, field for field
and bit for bit, as the live run handed to the recorder. It reads blocks of
:data:`BLOCK_SNAPSHOTS` snapshots at a time (Parquet row-group statistics on ``frame``
skip the rest) and keeps a few, so a long run is not loaded whole. It is also a
snapshot source for the referee's timeline (``span_s``, ``at``, ``between``).

:class:`ReplayRunner` stands where a :class:`~imflysim.sim.runner.SimRunner` stands in
the runtime: it is a :class:`~imflysim.sim.runner.Runner` (``latest``, ``state``,
``speed``, ``start``/``pause``/``resume``/``set_speed``, listeners, the paced thread), with
its own ``reset`` — so the REST API, the WebSocket stream and the referee serve a recording
exactly as they serve a live run — plus :meth:`ReplayRunner.seek`. A thread publishes
the next recorded snapshot when its simulated time is due at the chosen speed (or as
fast as possible); at the end of the recording it pauses. A replay changes nothing:
loading a scenario is refused.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.dataset as ds
import yaml

from imflysim.autopilot.commands import no_autopilot_answer
from imflysim.errors import IMFlySimError, SimStateError
from imflysim.recording import columns, run, segments
from imflysim.schema.scenario import Scenario
from imflysim.sim.runner import Runner, RunState
from imflysim.sim.snapshot import Snapshot
from imflysim.sim.snapshot_size import snapshot_bytes

log = logging.getLogger(__name__)

BLOCK_SNAPSHOTS = 300
"""Snapshots read from disk at a time (10 s at 30 Hz)."""
CACHED_BLOCKS = 5
"""Blocks kept in memory: a trail window's (30 s at 30 Hz touches up to four; the moment shown is in the newest)
and the next one, read ahead while playing. Least recently used goes first: the block a playing window has left."""
CACHE_BUDGET_BYTES = 512 * 2**20
"""Memory the kept blocks may hold (:func:`~imflysim.sim.snapshot_size.snapshot_bytes` of their snapshots): with
many nodes fewer than :data:`CACHED_BLOCKS` are kept (a 1,000-node block with sensors holds about 250 MB), but never
fewer than :data:`MIN_CACHED_BLOCKS`."""
MIN_CACHED_BLOCKS = 2
"""Blocks kept whatever they hold: the moment shown and the next one, read ahead while playing."""
LOADING_POLL_S = 0.01
"""How often a playing replay that reached a block still being read looks again (its lock free meanwhile)."""


class RecordedRun:
    """A run folder's snapshots (see module docstring). Thread-safe."""

    def __init__(self, run_dir: str | Path, cache_budget_bytes: int = CACHE_BUDGET_BYTES):
        if not cache_budget_bytes > 0:
            raise ValueError(f"replay cache_budget_bytes must be positive, got {cache_budget_bytes!r}")
        self.cache_budget_bytes = int(cache_budget_bytes)
        """Memory the kept blocks may hold (at least :data:`MIN_CACHED_BLOCKS` are kept whatever they hold)."""
        self.path = Path(run_dir)
        self.manifest = run.read_manifest(self.path)
        self.scenario = load_run_scenario(self.path)
        self.nodes = self.manifest.nodes
        """One tuple for every snapshot (readers tell node sets apart by identity)."""
        self.origin = tuple(self.manifest.origin)
        index = segments.read_table(self.path, run.SNAPSHOTS)
        if index is None or index.num_rows == 0:
            raise run.RunFormatError(f"{self.path}: the run has no snapshots on disk")
        frames = index.column("frame").to_numpy()
        order = np.argsort(frames, kind="stable")
        self.frames = frames[order]
        self.times_s = index.column("time_s").to_numpy()[order]
        self.wall_unix_s = index.column("wall_unix_s").to_numpy()[order]
        self._time_list = self.times_s.tolist()
        self._layouts = [t for t in self.manifest.layouts.tables]
        self._datasets: dict[str, ds.Dataset] = {}
        for layout in self._layouts:
            files = segments.table_files(self.path, layout.name)
            if files:
                self._datasets[layout.name] = ds.dataset([str(f) for f in files], format="parquet")
        if columns.TRUTH not in self._datasets:
            raise run.RunFormatError(f"{self.path}: the run has no truth table")
        self._group_rows = {(t.field, t.group): t.row_indices() for t in self._layouts if t.rows is not None}
        """Per-group tables' node indices, one array per group for the whole run (as the simulation holds them)."""
        self._fields = {f.name for f in dataclasses.fields(Snapshot)}
        self._lock = threading.Lock()
        self._cache: collections.OrderedDict[int, list[Snapshot]] = collections.OrderedDict()
        self._cache_bytes: dict[int, int] = {}
        """Per kept block: what its snapshots hold (counted once, when it is read)."""
        self._reading: set[int] = set()
        """Blocks being read now (by any thread): a second reader waits for the first instead of reading again."""
        self._read_done = threading.Condition(self._lock)
        self._wanted: collections.deque[int] = collections.deque()
        """Blocks asked for by :meth:`prefetch`, in order, for the loader thread."""
        self._loader: threading.Thread | None = None
        """The loader thread while it has blocks to read (it ends when none is left)."""
        self.blocks_read = 0
        """Blocks read from disk so far (a bench's and a test's count)."""

    pending = False
    """As a ``SnapshotSource`` (referee/timeline.py): :meth:`between` reads what it needs on the caller's thread,
    so nothing is ever left pending (:class:`PrefetchedPast` is the view that does not wait)."""

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def snapshot_period_s(self) -> float:
        return 1.0 / self.manifest.snapshot_hz

    # -- by position and by time ---------------------------------------------------------
    def snapshot(self, k: int) -> Snapshot:
        """The ``k``-th recorded snapshot (its block is read on this thread if it is not in memory)."""
        if not 0 <= k < len(self.frames):
            raise IndexError(f"snapshot {k} of {len(self.frames)}")
        block = k // BLOCK_SNAPSHOTS
        return self._block(block)[k - block * BLOCK_SNAPSHOTS]

    def cached(self, k: int) -> Snapshot | None:
        """The ``k``-th snapshot if its block is in memory, else ``None`` (never reads the disk)."""
        if not 0 <= k < len(self.frames):
            raise IndexError(f"snapshot {k} of {len(self.frames)}")
        block = k // BLOCK_SNAPSHOTS
        with self._lock:
            got = self._cache.get(block)
            if got is None:
                return None
            self._cache.move_to_end(block)
            return got[k - block * BLOCK_SNAPSHOTS]

    @property
    def block_count(self) -> int:
        return -(-len(self.frames) // BLOCK_SNAPSHOTS)

    def prefetch(self, blocks) -> None:
        """Read ``blocks`` (block numbers, in the order given) on the loader thread, those not in memory, being
        read or asked for already; returns at once. Blocks outside the run are ignored."""
        with self._lock:
            for block in blocks:
                if (
                    0 <= block < self.block_count
                    and block not in self._cache
                    and block not in self._reading
                    and block not in self._wanted
                ):
                    self._wanted.append(block)
            if self._wanted and self._loader is None:
                self._loader = threading.Thread(target=self._load_wanted, name="imflysim-replay-loader", daemon=True)
                self._loader.start()

    def loading(self, block: int) -> bool:
        """Whether block ``block`` is being read or waits for the loader thread (it is not in memory yet)."""
        with self._lock:
            return block in self._reading or block in self._wanted

    def _load_wanted(self) -> None:
        while True:
            with self._lock:
                if not self._wanted:
                    self._loader = None
                    return
                block = self._wanted.popleft()
            try:
                self._block(block)
            except Exception:  # a damaged file: whoever reads the block itself meets the error
                log.exception("replay prefetch of block %d failed", block)

    def _block(self, block: int) -> list[Snapshot]:
        """Block ``block``'s snapshots: from memory, or read (once, whichever thread asks first)."""
        with self._lock:
            while (got := self._cache.get(block)) is None and block in self._reading:
                self._read_done.wait()
            if got is not None:
                self._cache.move_to_end(block)
                return got
            self._reading.add(block)
        try:
            snaps = self._load(block)
        except BaseException:
            with self._lock:
                self._reading.discard(block)
                self._read_done.notify_all()
            raise
        with self._lock:
            self._reading.discard(block)
            self.blocks_read += 1
            self._cache[block] = snaps
            self._cache_bytes[block] = len(snaps) * snapshot_bytes(snaps[0]) if snaps else 0
            while len(self._cache) > CACHED_BLOCKS or (
                len(self._cache) > MIN_CACHED_BLOCKS and self.cached_bytes() > self.cache_budget_bytes
            ):
                dropped, _ = self._cache.popitem(last=False)
                del self._cache_bytes[dropped]
            self._read_done.notify_all()
        return snaps

    def cached_bytes(self) -> int:
        """What the kept blocks hold, about (each block: its snapshot count × the first one's size)."""
        return sum(self._cache_bytes.values())

    def cached_blocks(self) -> list[int]:
        """The blocks in memory, least recently used first."""
        with self._lock:
            return list(self._cache)

    def index_at(self, time_s: float) -> int:
        """The last snapshot at or before ``time_s`` (the first one when ``time_s`` is earlier)."""
        return max(0, bisect.bisect_right(self._time_list, time_s + 1e-9) - 1)

    def span_s(self) -> tuple[float, float]:
        """(first, last) simulated time recorded (a run folder holds at least one snapshot)."""
        return float(self.times_s[0]), float(self.times_s[-1])

    def at(self, time_s: float) -> Snapshot | None:
        return self.snapshot(self.index_at(time_s))

    def between(self, start_s: float, end_s: float, step_s: float) -> list[Snapshot]:
        """The snapshots from ``start_s`` to ``end_s``, one every ``step_s`` at most (their blocks read here)."""
        return [self.snapshot(k) for k in self.indices_between(start_s, end_s, step_s)]

    def indices_between(self, start_s: float, end_s: float, step_s: float) -> list[int]:
        """The positions :meth:`between` gives the snapshots of."""
        if end_s < start_s:
            return []
        out: list[int] = []
        next_t = -math.inf
        k = max(0, bisect.bisect_left(self._time_list, start_s - 1e-9))
        while k < len(self._time_list) and self._time_list[k] <= end_s + 1e-9:
            if self._time_list[k] >= next_t - 1e-9:
                out.append(k)
                next_t = self._time_list[k] + step_s
            k += 1
        return out

    def __iter__(self):
        for k in range(len(self.frames)):
            yield self.snapshot(k)

    # -- reading -----------------------------------------------------------------------------
    def _load(self, block: int) -> list[Snapshot]:
        lo = block * BLOCK_SNAPSHOTS
        frames = self.frames[lo : lo + BLOCK_SNAPSHOTS]
        f0, f1 = int(frames[0]), int(frames[-1])
        wanted = (pc.field("frame") >= f0) & (pc.field("frame") <= f1)
        per_table: dict[str, dict[int, object]] = {}
        for layout in self._layouts:
            dataset = self._datasets.get(layout.name)
            if dataset is None:
                continue
            order = "seq" if layout.records else "node"
            table = dataset.to_table(filter=wanted).sort_by([("frame", "ascending"), (order, "ascending")])
            if table.num_rows == 0:
                continue
            if layout.records:
                per_table[layout.name] = columns.decode_records(table, layout)
                continue
            got_frames = table.column("frame").to_numpy()
            unique, counts = np.unique(got_frames, return_counts=True)
            m = len(self.nodes) if layout.rows is None else len(layout.rows)
            if (counts != m).any():
                raise run.RunFormatError(
                    f"{self.path}: table {layout.name} has a snapshot with {int(counts[counts != m][0])} rows, not {m}"
                )
            objects = columns.decode(table, layout, len(unique))
            per_table[layout.name] = dict(zip(unique.tolist(), objects))
        truth = per_table.get(columns.TRUTH, {})
        out = []
        for frame, time_s in zip(frames.tolist(), self.times_s[lo : lo + BLOCK_SNAPSHOTS].tolist()):
            own = truth.get(frame)
            if own is None:
                raise run.RunFormatError(
                    f"{self.path}: frame {frame} is in the snapshot index but not in the truth table"
                )
            kwargs = {"frame": frame, "time_s": time_s, "nodes": self.nodes, "origin": self.origin, **own}
            groups: dict[str, list] = {}
            for layout in self._layouts:
                if layout.name == columns.TRUTH:
                    continue
                obj = per_table.get(layout.name, {}).get(frame)
                if layout.records:
                    kwargs[layout.field] = obj if obj is not None else ()  # a snapshot where nothing happened
                elif layout.group is None:
                    kwargs[layout.field] = obj
                else:
                    groups.setdefault(layout.field, []).append((layout.group, obj))
            for name, parts in groups.items():
                if all(obj is not None for _, obj in parts):
                    ordered = sorted(parts, key=lambda part: part[0])
                    kwargs[name] = tuple((self._group_rows[(name, k)], obj) for k, obj in ordered)
            out.append(Snapshot(**{k: v for k, v in kwargs.items() if k in self._fields}))
        return out


def load_run_scenario(run_dir: Path) -> Scenario:
    """The run's scenario (validated by the schema; its access section was never written)."""
    path = Path(run_dir) / run.SCENARIO_FILE
    try:
        data = yaml.safe_load(path.read_text())
        return Scenario.model_validate(data)
    except OSError as exc:
        raise run.RunFormatError(f"{path}: cannot read the run's scenario ({exc.strerror or exc})") from None
    except (yaml.YAMLError, ValueError) as exc:
        raise run.RunFormatError(f"{path}: not a valid scenario ({exc})") from None


class PrefetchedPast:
    """A recording as the referee's past (a ``SnapshotSource``, referee/timeline.py) that never reads the disk on
    the caller's thread for :meth:`between`: it gives the snapshots whose blocks are in memory and asks the
    recording's loader thread for the others, newest first (a trail grows back from the moment shown). While
    blocks it asked for are still coming, :attr:`pending` is true; :attr:`version` counts the reads that ended."""

    def __init__(self, recorded: RecordedRun):
        self.recorded = recorded
        self.path = recorded.path
        self._asked: set[int] = set()
        """Blocks :meth:`between` found missing and asked for (until they are in memory)."""

    def span_s(self) -> tuple[float, float]:
        return self.recorded.span_s()

    def at(self, time_s: float) -> Snapshot | None:
        """The snapshot at ``time_s`` (one block at most, read on this thread if it is not in memory)."""
        return self.recorded.at(time_s)

    def between(self, start_s: float, end_s: float, step_s: float) -> list[Snapshot]:
        recorded = self.recorded
        out: list[Snapshot] = []
        missing: list[int] = []
        for k in recorded.indices_between(start_s, end_s, step_s):
            snapshot = recorded.cached(k)
            if snapshot is None:
                if not missing or missing[-1] != k // BLOCK_SNAPSHOTS:
                    missing.append(k // BLOCK_SNAPSHOTS)
            else:
                out.append(snapshot)
        self._asked = set(missing)
        if missing:
            recorded.prefetch(reversed(missing))
        return out

    @property
    def pending(self) -> bool:
        """Whether blocks the last :meth:`between` asked for are not in memory yet."""
        return any(self.recorded.cached(block * BLOCK_SNAPSHOTS) is None for block in self._asked)

    @property
    def version(self) -> int:
        return self.recorded.blocks_read


class RecordedSimulation:
    """What a runner's ``simulation`` is to its readers, for a recording: the node set and no autopilots
    (a recorded run has none to talk to)."""

    def __init__(self, recorded: RecordedRun):
        self.nodes = recorded.nodes
        self.snapshot_period_s = recorded.snapshot_period_s

    def submit(self, node_index: int, command, on_reply: Callable | None = None) -> int:
        """A recording has no autopilot to command: a command gets, at once, what a node without one answers
        (the referee's mission-item queries: none)."""
        if on_reply is not None:
            on_reply(no_autopilot_answer(command))
        return 0


class ReplayRunner(Runner):
    """Plays a :class:`RecordedRun` as a runner plays a simulation (see module docstring): the control surface
    and the paced thread are :class:`~imflysim.sim.runner.Runner`'s, the turn of work is publishing the next
    recorded snapshot."""

    subject = "the replay"

    def __init__(self, recorded: RecordedRun, speed: float | None = 1.0):
        self.recorded = recorded
        self.scenario = recorded.scenario
        self.simulation = RecordedSimulation(recorded)
        super().__init__(recorded.snapshot(0), speed, thread_name="imflysim-replay")
        self._cursor = 0
        self.at_end = len(recorded) == 1
        self._launch()

    # -- what only a replay has -------------------------------------------------------------
    def reset(self, scenario: Scenario | None = None) -> None:
        """Back to the recording's first snapshot, ready (a replay cannot load another scenario)."""
        if scenario is not None:
            raise SimStateError("a replay plays a recorded run; load scenarios in a live server (imflysim serve)")
        with self._lock:
            self._state = RunState.READY
            self._rtf_window.clear()
            self._move(0)

    def seek(self, time_s: float) -> Snapshot:
        """Show the snapshot at simulated ``time_s`` (the last one at or before it); playing goes on from there."""
        first, last = self.recorded.span_s()
        if not math.isfinite(time_s) or not first - 1e-9 <= time_s <= last + 1e-9:
            raise IMFlySimError(f"seek time {time_s} s is outside the recording ({first:.3f}..{last:.3f} s)")
        with self._lock:
            self._move(self.recorded.index_at(time_s))
            self._anchor = None
            snapshot = self.latest
        self._kick.set()
        return snapshot

    def _check_resumable(self) -> None:
        if self.at_end:
            raise SimStateError("cannot resume: the replay is at the end of the recording (seek or reset)")

    # -- playing ---------------------------------------------------------------------------
    def _set_running(self) -> None:
        if self.at_end:
            self._move(0)
        super()._set_running()

    def _move(self, k: int) -> None:
        self._cursor = k
        self.at_end = k >= len(self.recorded) - 1
        self._publish(self.recorded.snapshot(k))
        self.recorded.prefetch([k // BLOCK_SNAPSHOTS + 1])  # playing on, the next block is read before it is due

    def _work(self) -> float | None:
        """Publish the next recorded snapshot when it is due (lock held); pause at the end of the recording."""
        if self._state is not RunState.RUNNING:
            return None
        if self.at_end:
            self._state = RunState.PAUSED
            return None
        nxt = self._cursor + 1
        wait_s = self._due_in_s(float(self.recorded.times_s[self._cursor]), float(self.recorded.times_s[nxt]))
        if wait_s > 0.0:
            return wait_s
        if self.recorded.cached(nxt) is None:  # its block is not in memory: the loader reads it, not this thread
            block = nxt // BLOCK_SNAPSHOTS
            self.recorded.prefetch([block])
            if self.recorded.loading(block):
                return LOADING_POLL_S  # outside the lock meanwhile: pause, seek and speed do not wait for the disk
        try:
            self._move(nxt)
        except Exception as exc:  # a damaged file: report it, keep serving what was shown
            log.exception("replay read failed")
            self.step_error = f"{type(exc).__name__}: {exc}"
            self._state = RunState.PAUSED
            return None
        self._rtf_window.append((time.perf_counter(), self.latest.time_s))
        return 0.0
