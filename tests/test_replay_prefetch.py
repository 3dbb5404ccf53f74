"""A replay's blocks read off the thread that asks (issue 17): the referee's trails past never waits for the disk,
a block is read once whoever asks for it, and the referee redraws the trails when the rest has arrived.

Blocks are made small (20 snapshots) so a short real recording spans several of them; the reading is the real one.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from imflysim.recording import replay
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import PrefetchedPast, RecordedRun
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import parse_scenario
from live_server import free_port
from recording_helpers import fly

SMALL_BLOCK = 20
TWO_QUADS = """\
name: two-quads
seed: 5
origin: {lat_deg: 32.5, lon_deg: 116.8, alt_m: 25}
camps:
  - {name: blue, color: "#3070ff"}
groups:
  - {name: quad, count: 2, model: imfly_quad, camp: blue, altitude_m: 20}
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 4 s run of two quadrotors, 121 snapshots (blocks 0..6 of 20)."""
    recorder = Recorder(tmp_path_factory.mktemp("prefetch"))
    live = fly(parse_scenario(TWO_QUADS), 4.0, recorder)
    (path,) = recorder.close()
    assert recorder.error is None
    return path, live


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(replay, "BLOCK_SNAPSHOTS", SMALL_BLOCK)
    monkeypatch.setattr(replay, "CACHED_BLOCKS", 20)  # the whole recording fits: nothing evicted mid-test


def reads_by_thread(recorded: RecordedRun) -> list[tuple[str, int]]:
    """Make ``recorded`` note, for each block it reads from disk, the thread that read it."""
    reads: list[tuple[str, int]] = []
    load = recorded._load

    def noting(block: int):
        reads.append((threading.current_thread().name, block))
        return load(block)

    recorded._load = noting  # type: ignore[method-assign]
    return reads


def wait_until(condition, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def test_the_trails_past_of_a_replay_reads_its_blocks_on_the_loader_thread_not_the_callers(recording, small_blocks):
    path, live = recording
    recorded = RecordedRun(path)
    reads = reads_by_thread(recorded)
    past = PrefetchedPast(recorded)
    blocking = RecordedRun(path)
    want = [s.frame for s in blocking.between(1.0, 3.5, 0.25)]  # what the blocking read gives
    want_blocks = sorted({k // SMALL_BLOCK for k in blocking.indices_between(1.0, 3.5, 0.25)})
    assert want_blocks == list(range(1, 6)) and len(want) > 8  # snapshots 30..105
    first = past.between(1.0, 3.5, 0.25)
    assert first == [] and past.pending  # nothing in memory yet: nothing waited for, all of it asked for
    wait_until(lambda: not past.pending, "the loader thread to read the window's blocks")
    got = past.between(1.0, 3.5, 0.25)
    assert [s.frame for s in got] == want and not past.pending
    for snapshot in got:  # the very snapshots the recording gives
        assert snapshot is recorded.snapshot(int(np.searchsorted(recorded.frames, snapshot.frame)))
    assert sorted(block for _, block in reads) == want_blocks  # each read once
    assert {name for name, _ in reads} == {"imflysim-replay-loader"}
    assert recorded.blocks_read == len(want_blocks) and past.version == len(want_blocks)
    assert reads[0][1] == want_blocks[-1]  # the newest block first: a trail grows back from the moment shown


def test_a_block_asked_for_by_several_threads_at_once_is_read_once(recording, small_blocks):
    path, live = recording
    recorded = RecordedRun(path)
    reads = reads_by_thread(recorded)
    start = threading.Barrier(4)
    got: list = []

    def ask() -> None:
        start.wait()
        got.append(recorded.snapshot(45))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert len(got) == 4 and all(s is got[0] for s in got) and got[0].frame == live[45].frame
    assert [block for _, block in reads] == [2] and recorded.blocks_read == 1


def test_the_referee_redraws_a_replays_trails_when_their_blocks_have_arrived(recording, small_blocks, tmp_path):
    from imflysim.referee import RefereeService

    path, live = recording
    settings = Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False)
    runtime = Runtime(settings, speed=None, replay=RecordedRun(path))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    trails = referee.layers["trails"]
    try:
        past = referee.timeline.source
        assert isinstance(past, PrefetchedPast) and past.recorded is runtime.replay
        reads = reads_by_thread(runtime.replay)
        runtime.seek(3.5)  # block 5, read by the seeking thread (this one); the trail window is 0..3.5 s
        referee.frame()
        partial, _ = trails.segments()
        nodes = len(live[0].nodes)
        assert len(partial) == nodes * 1  # in memory: the 0 s sample (block 0) and the moment shown; asked: the rest
        assert {name for name, block in reads if block != 5} <= {"imflysim-replay-loader"}
        wait_until(lambda: not past.pending, "the trail window's blocks")
        assert trails.stale(referee._context())
        referee.frame()  # the same moment: the trails are drawn again, whole
        whole, _ = trails.segments()
        assert not trails.stale(referee._context())
        assert len(whole) == nodes * 4 > len(partial)  # samples 0, 1, 2, 3 s and the moment shown: 4 segments a node
        expected, _ = trails.compute(runtime.replay, runtime.runner.latest)  # the blocking read of the same run
        assert np.array_equal(whole, expected)
    finally:
        referee.close()
        runtime.close()


def test_the_block_cache_keeps_what_its_byte_budget_holds_and_never_fewer_than_two_blocks(recording, small_blocks):
    path, live = recording
    one_block = RecordedRun(path)
    one_block.snapshot(0)
    block_bytes = one_block.cached_bytes()
    assert block_bytes > 0
    # room for two and a half blocks: reading all seven keeps the last two and the one-snapshot seventh,
    # least recently used gone first
    three = RecordedRun(path, cache_budget_bytes=int(2.5 * block_bytes))
    for k in range(0, len(three), SMALL_BLOCK):
        three.snapshot(k)
    assert three.cached_blocks() == [4, 5, 6] and three.cached_bytes() <= three.cache_budget_bytes
    three.snapshot(5 * SMALL_BLOCK)  # block 5 used again: block 4 is the next to go
    three.snapshot(0)
    assert three.cached_blocks() == [6, 5, 0]
    # a budget below one block still keeps the moment shown and the next one
    tiny = RecordedRun(path, cache_budget_bytes=1)
    for k in range(0, len(tiny), SMALL_BLOCK):
        tiny.snapshot(k)
    assert tiny.cached_blocks() == [5, 6] and tiny.blocks_read == 7
    assert tiny.snapshot(6 * SMALL_BLOCK).frame == live[6 * SMALL_BLOCK].frame and tiny.blocks_read == 7  # kept
    with pytest.raises(ValueError, match="cache_budget_bytes must be positive"):
        RecordedRun(path, cache_budget_bytes=0)


def test_a_playing_replay_waits_for_a_block_being_read_with_its_controls_free(recording, small_blocks):
    """Playing into a block the loader thread is still reading, the replay runner used to wait for the read with
    its lock held: pause, seek, speed and the status all waited for the disk (a block takes seconds at 1,000
    nodes, docs/benchmarks.md §18). Now it looks again outside its lock until the block is in memory; the stream
    holds the moment shown meanwhile and goes on from there, no snapshot skipped. The loader's read of block 1 is
    held here until the test lets it go."""
    from imflysim.recording.replay import ReplayRunner
    from imflysim.sim.runner import RunState

    path, live = recording
    recorded = RecordedRun(path)
    read = recorded._load
    reading, release = threading.Event(), threading.Event()

    def held(block: int):
        if block == 1:
            reading.set()
            release.wait(120)
        return read(block)

    recorded._load = held  # type: ignore[method-assign]
    runner = ReplayRunner(recorded, speed=None)  # as fast as possible: it reaches the block boundary at once
    published: list[int] = []
    runner.add_listener(lambda snapshot: published.append(snapshot.frame))
    try:
        runner.start()
        assert reading.wait(60), "the loader did not start reading block 1"
        wait_until(lambda: published and published[-1] == live[SMALL_BLOCK - 1].frame, "the end of block 0")
        paused = threading.Event()
        pauser = threading.Thread(target=lambda: (runner.pause(), paused.set()), daemon=True)
        pauser.start()
        assert paused.wait(60), "pause waited for the block being read"
        assert not release.is_set() and runner.state is RunState.PAUSED
        assert runner.latest.frame == live[SMALL_BLOCK - 1].frame  # the moment shown, held
        release.set()
        runner.resume()
        wait_until(lambda: runner.state is RunState.PAUSED and runner.at_end, "the end of the replay")
        assert published == [s.frame for s in live[1:]]  # every snapshot after the first, in order, none skipped
    finally:
        release.set()
        runner.close()
