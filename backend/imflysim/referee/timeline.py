"""The referee's timeline: which moment the view shows — live, or a moment of the recent past.

A :class:`SnapshotSource` is where past snapshots come from. Today that is
:class:`RecentPast`, a ring buffer of the live run's snapshots as the referee saw
them (references to the immutable snapshots, no copies), bounded by a time window
and a memory budget: with many nodes it keeps every k-th snapshot so the window
still fits the budget. A recorded run's replay source (the data-server work) will
implement the same protocol, and the :class:`Timeline` drives either.

The :class:`Timeline` is a small state machine (:class:`Playback`): **live** shows
the newest snapshot; **paused** holds a moment; **playing** moves through the past
at a speed (0.25×–8×) and returns to live when it catches up. ``scrub(t)`` pauses at
``t`` (clamped to what the source holds). The referee calls :meth:`Timeline.current`
once per frame and draws what it returns.

In a replay (``imflysim replay RUN_DIR``) the moment shown is the replay runner's:
:class:`ReplayTimeline` has the same face, spans the whole recording (the recorded run is
its source, so the trails come from it too) and turns scrub, play, hold and speed into the
runtime's ``seek``/``start``/``resume``/``pause``/``set_speed`` — the calls the REST routes
make — so the referee, REST and the stream always show the same moment.
"""

from __future__ import annotations

import bisect
import collections
import enum
import math
import threading
import time
from typing import TYPE_CHECKING, Protocol

from imflysim.recording.replay import PrefetchedPast
from imflysim.sim.node import NodeInfo
from imflysim.sim.runner import RunState
from imflysim.sim.snapshot import Snapshot
from imflysim.sim.snapshot_size import snapshot_bytes

if TYPE_CHECKING:
    from imflysim.recording.replay import ReplayRunner
    from imflysim.runtime import Runtime

DEFAULT_WINDOW_S = 120.0
DEFAULT_BUDGET_BYTES = 128 * 1024 * 1024
PLAYBACK_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


class Playback(enum.Enum):
    LIVE = "live"
    PAUSED = "paused"
    PLAYING = "playing"


class SnapshotSource(Protocol):
    """Past snapshots by simulated time (the live ring buffer; later a recording)."""

    def span_s(self) -> tuple[float, float] | None:
        """(first, last) simulated time held, or None when empty."""

    def at(self, time_s: float) -> Snapshot | None:
        """The last snapshot at or before ``time_s`` (the first one if ``time_s`` is earlier)."""

    def between(self, start_s: float, end_s: float, step_s: float) -> list[Snapshot]:
        """Snapshots from ``start_s`` to ``end_s``, about ``step_s`` apart, in time order."""

    @property
    def pending(self) -> bool:
        """Whether snapshots the last :meth:`between` left out are still being read (a replay's past reads off
        the caller's thread); a later call gives them."""


class RecentPast:
    """Ring buffer of the live run's snapshots (see module docstring); thread-safe."""

    pending = False
    """In memory: :meth:`between` gives everything at once."""

    def __init__(self, window_s: float = DEFAULT_WINDOW_S, budget_bytes: int = DEFAULT_BUDGET_BYTES):
        if not window_s > 0:
            raise ValueError(f"timeline window_s must be positive, got {window_s}")
        if not budget_bytes > 0:
            raise ValueError(f"timeline budget_bytes must be positive, got {budget_bytes}")
        self.window_s = float(window_s)
        self.budget_bytes = int(budget_bytes)
        self._lock = threading.Lock()
        self._snapshots: collections.deque[Snapshot] = collections.deque()
        self._times: collections.deque[float] = collections.deque()
        self._nodes: tuple[NodeInfo, ...] | None = None
        self.sample_period_s = 0.0
        """Simulated seconds between kept snapshots (0: every one the referee saw)."""
        self.snapshot_bytes = 0
        """What one kept snapshot of the current node set holds (:func:`snapshot_bytes` of the first)."""
        self.generation = 0
        """Bumped when the buffer starts over (new node set, reset to an earlier time)."""

    def record(self, snapshot: Snapshot) -> bool:
        """Keep ``snapshot`` if it is new and due; returns whether it was kept."""
        with self._lock:
            if snapshot.nodes is not self._nodes or (self._times and snapshot.time_s < self._times[-1] - 1e-9):
                self._snapshots.clear()
                self._times.clear()
                self._nodes = snapshot.nodes
                per = self.snapshot_bytes = snapshot_bytes(snapshot)
                capacity = max(2, self.budget_bytes // per)
                self.sample_period_s = 0.0 if capacity * 0.05 >= self.window_s else self.window_s / capacity
                self.generation += 1
            if self._times and (
                snapshot.time_s <= self._times[-1] + 1e-9
                or snapshot.time_s < self._times[-1] + self.sample_period_s - 1e-9
            ):
                return False
            self._snapshots.append(snapshot)
            self._times.append(snapshot.time_s)
            while self._times and self._times[0] < snapshot.time_s - self.window_s - 1e-9:
                self._snapshots.popleft()
                self._times.popleft()
            return True

    def __len__(self) -> int:
        return len(self._snapshots)

    def held_bytes(self) -> int:
        """Memory the kept snapshots hold, about (their count × :attr:`snapshot_bytes`); at most the budget."""
        return len(self._snapshots) * self.snapshot_bytes

    def span_s(self) -> tuple[float, float] | None:
        with self._lock:
            return (self._times[0], self._times[-1]) if self._times else None

    def at(self, time_s: float) -> Snapshot | None:
        with self._lock:
            if not self._times:
                return None
            k = bisect.bisect_right(self._times, time_s + 1e-9) - 1
            return self._snapshots[max(0, k)]

    def between(self, start_s: float, end_s: float, step_s: float) -> list[Snapshot]:
        with self._lock:
            if not self._times or end_s < start_s:
                return []
            out: list[Snapshot] = []
            times = self._times
            k = max(0, bisect.bisect_left(times, start_s - 1e-9))
            next_t = -math.inf
            while k < len(times) and times[k] <= end_s + 1e-9:
                if times[k] >= next_t - 1e-9:
                    out.append(self._snapshots[k])
                    next_t = times[k] + step_s
                k += 1
            return out


class Timeline:
    """Which snapshot the view shows (see module docstring); thread-safe."""

    live_available = True

    def __init__(self, source: SnapshotSource, clock=time.monotonic):
        self.source = source
        self._clock = clock
        self._lock = threading.Lock()
        self.state = Playback.LIVE
        self.cursor_s = 0.0
        """The moment shown when not live (simulated seconds)."""
        self.speed = 1.0
        self._last_tick: float | None = None

    def scrub(self, time_s: float) -> None:
        """Pause at ``time_s`` (clamped to what the source holds)."""
        if not math.isfinite(time_s):
            raise ValueError(f"timeline scrub time must be finite, got {time_s}")
        span = self.source.span_s()
        with self._lock:
            self.cursor_s = float(time_s) if span is None else min(max(float(time_s), span[0]), span[1])
            self.state = Playback.PAUSED
            self._last_tick = None

    def play(self) -> None:
        with self._lock:
            if self.state is Playback.LIVE:
                return
            self.state = Playback.PLAYING
            self._last_tick = self._clock()

    def pause(self, latest: Snapshot | None = None) -> None:
        with self._lock:
            if self.state is Playback.LIVE:
                self.cursor_s = latest.time_s if latest is not None else self.cursor_s
            self.state = Playback.PAUSED
            self._last_tick = None

    def go_live(self) -> None:
        with self._lock:
            self.state = Playback.LIVE
            self._last_tick = None

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"timeline speed must be a positive number, got {speed}")
        with self._lock:
            self.speed = float(speed)

    def current(self, latest: Snapshot) -> Snapshot:
        """The snapshot to draw this frame (``latest`` when live)."""
        with self._lock:
            state = self.state
            if state is Playback.PLAYING:
                now = self._clock()
                if self._last_tick is not None:
                    self.cursor_s += (now - self._last_tick) * self.speed
                self._last_tick = now
                if self.cursor_s >= latest.time_s:
                    self.state = Playback.LIVE
                    return latest
            elif state is Playback.LIVE:
                return latest
            cursor = self.cursor_s
        past = self.source.at(cursor)
        if past is None or past.nodes is not latest.nodes:
            with self._lock:  # the past is gone (a new scenario or a restart): back to live
                self.state = Playback.LIVE
            return latest
        return past

    def behind_live_s(self, latest: Snapshot) -> float:
        """How far the shown moment lags the live run (0 when live)."""
        with self._lock:
            return 0.0 if self.state is Playback.LIVE else max(0.0, latest.time_s - self.cursor_s)

    def shown_time_s(self, latest: Snapshot) -> float:
        """The simulated time of the moment shown (the slider's position)."""
        with self._lock:
            return latest.time_s if self.state is Playback.LIVE else self.cursor_s

    def status_text(self, latest: Snapshot) -> str:
        """The panel's line about the moment shown (markdown)."""
        span = self.source.span_s()
        state = self.state
        if state is Playback.LIVE:
            text = f"**LIVE** · t = {latest.time_s:.1f} s"
        else:
            speed = f" at {self.speed:g}×" if state is Playback.PLAYING else ""
            behind = self.behind_live_s(latest)
            text = f"**{state.value.upper()}**{speed} · t = {self.cursor_s:.1f} s · {behind:.1f} s behind live"
        if span is not None:
            text += f"  \nrecent past: {span[0]:.1f}–{span[1]:.1f} s"
        return text


class ReplayTimeline:
    """The timeline of a replay: the replay runner's moment, driven through the runtime (see module docstring).

    Same face as :class:`Timeline`; never live (a recording has no live end). ``scrub``
    seeks and holds there, ``play`` starts or resumes (from the first snapshot when at the
    end), ``pause`` holds, ``set_speed`` sets the replay's speed. Errors are the runtime's
    (:class:`~imflysim.errors.IMFlySimError`), raised to the caller; nothing changes then.
    """

    live_available = False

    def __init__(self, runtime: Runtime, runner: ReplayRunner):
        self.runtime = runtime
        """The command path (the REST routes' too): every control goes through it."""
        self.runner = runner
        """The runtime's replay runner: what is shown, and its state (read only here)."""
        self.source = PrefetchedPast(runner.recorded)
        """The whole recording: the slider's span and the trails' past, its blocks read off the referee thread."""

    @property
    def state(self) -> Playback:
        return Playback.PLAYING if self.runner.state is RunState.RUNNING else Playback.PAUSED

    @property
    def cursor_s(self) -> float:
        return self.runner.latest.time_s

    @property
    def speed(self) -> float | None:
        return self.runner.speed

    def scrub(self, time_s: float) -> None:
        """Seek the replay to ``time_s`` (clamped to the recording) and hold it there."""
        if not math.isfinite(time_s):
            raise ValueError(f"timeline scrub time must be finite, got {time_s}")
        first, last = self.source.span_s()
        if self.runner.state is RunState.RUNNING:
            self.runtime.pause()
        self.runtime.seek(min(max(float(time_s), first), last))

    def play(self) -> None:
        state = self.runner.state
        if state is RunState.RUNNING:
            return
        if state is RunState.READY:
            self.runtime.start()
            return
        if self.runner.at_end:
            self.runtime.seek(self.source.span_s()[0])
        self.runtime.resume()

    def pause(self, latest: Snapshot | None = None) -> None:
        if self.runner.state is RunState.RUNNING:
            self.runtime.pause()

    def go_live(self) -> None:
        """A recording has no live end: nothing to go back to."""

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"timeline speed must be a positive number, got {speed}")
        self.runtime.set_speed(float(speed))

    def current(self, latest: Snapshot) -> Snapshot:
        """The replay runner publishes the moment shown: ``latest`` is it."""
        return latest

    def behind_live_s(self, latest: Snapshot) -> float:
        return 0.0

    def shown_time_s(self, latest: Snapshot) -> float:
        return latest.time_s

    def status_text(self, latest: Snapshot) -> str:
        first, last = self.source.span_s()
        speed = self.speed
        rate = "max" if speed is None else f"{speed:g}×"
        state = "PLAYING" if self.runner.state is RunState.RUNNING else self.runner.state.value.upper()
        return (
            f"**REPLAY · {state}** at {rate} · t = {latest.time_s:.1f} s  \n"
            f"recording {self.source.path.name}: {first:.1f}–{last:.1f} s"
        )
