"""The data server (issue 17): the snapshot codec, segmented Parquet, the recorder, replay, export.

Real simulations throughout (JSBSim, the autopilot's status table); the codec is also
held to structures the snapshot does not carry yet (nested dataclasses, per-group
tables, 2-D columns, row texts), so fields other subsystems add are recorded without
new code. The kill -9, tlog and REST tests are in test_recording_server.py.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import json
import textwrap
import zlib

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from imflysim.cli import main
from imflysim.recording import columns, run, segments
from imflysim.recording.events import EventKind
from imflysim.recording.export import ExportError, export_run
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun, ReplayRunner
from imflysim.sim.runner import RunState
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from imflysim.sim.snapshot import STATE_FIELDS
from recording_helpers import FLEET_YAML, fly


def assert_same(a, b, where: str = "snapshot") -> None:
    """Field for field, bit for bit (NaN equals NaN), dtypes included."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), where
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, float) and a != a:
        assert b != b, where
    else:
        assert a == b and type(a) is type(b), (where, a, b)


@pytest.fixture(scope="module")
def fleet():
    return parse_scenario(FLEET_YAML)


@pytest.fixture(scope="module")
def recorded(fleet, tmp_path_factory):
    """A 12 s run of the fleet, recorded (and the live snapshots, kept by the test)."""
    root = tmp_path_factory.mktemp("recordings")
    recorder = Recorder(root)
    recorder.record(EventKind.RUN, "start", source="test")
    recorder.record(
        EventKind.CONSOLE,
        "command",
        node=0,
        node_id="quad-1",
        source="api:operator:blue",
        detail={"request": {"command": "arm"}},
    )
    live = fly(fleet, 12.0, recorder)
    (path,) = recorder.close()
    assert recorder.error is None
    return path, live


# -- the codec -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Fix:
    lat_deg: np.ndarray
    vel_ned_mps: np.ndarray
    """(m, 3)"""
    time_s: float


@dataclasses.dataclass(frozen=True)
class Frame:
    gps: Fix
    baro: Fix | None
    quality: np.ndarray


@dataclasses.dataclass(frozen=True)
class Table:
    mode: np.ndarray
    home: np.ndarray
    """(n, 3)"""
    reasons: dict
    counts: np.ndarray


@dataclasses.dataclass(frozen=True)
class Unrecordable:
    names: list


class Kind(str, enum.Enum):
    REACHED = "mission_item_reached"
    TEXT = "statustext"


@dataclasses.dataclass(frozen=True)
class Happening:
    kind: Kind
    seq: int = -1
    text: str = ""


@dataclasses.dataclass(frozen=True)
class NodeHappening:
    node_index: int
    what: Happening


@dataclasses.dataclass(frozen=True)
class FutureSnapshot:
    """A snapshot with the kinds of fields later subsystems add (recorded by the same code)."""

    frame: int
    time_s: float
    nodes: tuple
    origin: tuple
    states: np.ndarray
    status: np.ndarray
    crash_reasons: dict
    table: Table | None = None
    sensors: tuple = ()
    extra: Unrecordable | None = None
    later: Table | None = None
    events: tuple = ()


def _future(k: int, n: int = 4) -> FutureSnapshot:
    rng = np.random.default_rng(k)
    groups = (
        (
            np.array([0, 2], np.int32),
            Frame(
                Fix(rng.normal(size=2), rng.normal(size=(2, 3)), 0.5 * k), None, rng.integers(0, 9, 2).astype(np.uint8)
            ),
        ),
        (
            np.array([1, 3], np.int32),
            Frame(
                Fix(rng.normal(size=2), rng.normal(size=(2, 3)), 0.5 * k),
                Fix(rng.normal(size=2), np.full((2, 3), np.nan), 0.1 * k),
                rng.integers(0, 9, 2).astype(np.uint8),
            ),
        ),
    )
    table = Table(
        np.arange(n, dtype=np.int8) - 1,
        rng.normal(size=(n, 3)),
        {1: f"reason {k}"} if k % 2 else {},
        np.arange(n, dtype=np.int64) * k,
    )
    happened = (
        tuple(
            NodeHappening(j % n, Happening(Kind.TEXT if j % 2 else Kind.REACHED, j, f"t{k}.{j}")) for j in range(k - 2)
        )
        if k > 2
        else ()
    )  # nothing at first; then more each snapshot
    return FutureSnapshot(
        k * 4,
        k / 30,
        ("a", "b", "c", "d"),
        (1.0, 2.0, 3.0),
        rng.normal(size=(n, len(STATE_FIELDS))),
        np.zeros(n, np.int8),
        {2: "hit the ground"} if k > 3 else {},
        table,
        groups,
        Unrecordable(["x"]),
        events=happened,
    )


def test_codec_records_fields_it_was_never_told_about_and_rebuilds_them():
    snaps = [_future(k) for k in range(6)]
    layouts = columns.describe(snaps[0])
    assert [t.name for t in layouts.tables] == ["truth", "table", "sensors.0", "sensors.1"]
    assert layouts.unrecorded == {"extra.names": "list"}  # said, not guessed at
    assert layouts.pending == ("later", "events")  # None or empty: described when they carry something
    truth = layouts.table("truth")
    assert truth.columns[: len(STATE_FIELDS)] == STATE_FIELDS and truth.columns[-2:] == ("status", "crash_reasons")
    assert layouts.table("table").columns == ("mode", "home.0", "home.1", "home.2", "reasons", "counts")
    assert layouts.table("sensors.1").columns == (
        "gps.lat_deg",
        "gps.vel_ned_mps.0",
        "gps.vel_ned_mps.1",
        "gps.vel_ned_mps.2",
        "gps.time_s",
        "baro.lat_deg",
        "baro.vel_ned_mps.0",
        "baro.vel_ned_mps.1",
        "baro.vel_ned_mps.2",
        "baro.time_s",
        "quality",
    )
    # through the manifest's JSON and back, as a replay reads it
    layouts = run.Manifest.from_json(
        json.loads(json.dumps(run.Manifest("x", "s", 0, 120.0, 30.0, (1.0, 2.0, 3.0), (), layouts, 0.0).to_json())),
        "run.json",
    ).layouts
    for layout in layouts.tables:
        table = columns.encode(snaps, layout)
        assert table.column_names[:3] == ["frame", "time_s", "node"]
        rows = 4 if layout.rows is None else 2
        assert table.num_rows == rows * len(snaps)
        back = columns.decode(table, layout, len(snaps))
        for snap, got in zip(snaps, back):
            if layout.name == "truth":
                assert_same({"states": snap.states, "status": snap.status, "crash_reasons": snap.crash_reasons}, got)
            elif layout.group is None:
                assert_same(getattr(snap, layout.field), got)
            else:
                indices, frame = snap.sensors[layout.group]
                assert_same(frame, got)
                assert_same(indices, layout.row_indices())


def test_records_that_appear_later_become_a_table_of_their_own():
    """A tuple of dataclass records per snapshot (the autopilots' events travel so), empty at the run's start."""
    snaps = [_future(k) for k in range(7)]
    layouts = columns.describe(snaps[0])
    assert layouts.pending == ("later", "events")  # nothing in them at the first snapshot
    unrecorded: dict = {}
    (layout,) = columns.describe_field("events", snaps[5].events, 4, unrecorded)
    assert not unrecorded and layout.records and layout.name == "snapshot.events"  # `events` is the run's own table
    assert layout.columns == ("node_index", "what.kind", "what.seq", "what.text")
    table = columns.encode(snaps, layout)
    assert table.column_names == ["frame", "time_s", "seq", "node_index", "what.kind", "what.seq", "what.text"]
    assert table.num_rows == sum(len(s.events) for s in snaps) == 10
    assert set(table.column("what.kind").to_pylist()) == {"mission_item_reached", "statustext"}
    back = columns.decode_records(
        table,
        run.Manifest.from_json(
            json.loads(
                json.dumps(
                    run.Manifest(
                        "x", "s", 0, 120.0, 30.0, (1.0, 2.0, 3.0), (), columns.Layouts((layout,), {}), 0.0
                    ).to_json()
                )
            ),
            "run.json",
        ).layouts.tables[0],
    )
    for snap in snaps:
        assert_same(snap.events, back.get(snap.frame, ()))
    assert type(back[snaps[-1].frame][0].what.kind) is Kind


def test_the_recorder_adds_a_table_when_a_field_first_carries_something(fleet, tmp_path):
    from imflysim.sim.node import NodeInfo

    infos = tuple(NodeInfo(i, f"n{i}", "g", "blue", "#3070ff", "F450", "multicopter", "sil", ()) for i in range(4))
    snaps = [dataclasses.replace(_future(k), nodes=infos) for k in range(40)]
    recorder = Recorder(tmp_path, flush_s=0.05)
    for snap in snaps[:3]:  # the first flushes: no events yet
        recorder.offer(snap, fleet)
    assert recorder.sync()
    path = recorder.active_run
    assert run.read_manifest(path).layouts.pending == ("later", "events")
    for snap in snaps[3:]:
        recorder.offer(snap, fleet)
    recorder.close()
    manifest = run.read_manifest(path)
    assert manifest.layouts.pending == ("later",) and "snapshot.events" in [t.name for t in manifest.layouts.tables]
    layout = manifest.layouts.table("snapshot.events")
    back = columns.decode_records(segments.read_table(path, "snapshot.events"), layout)
    for snap in snaps:
        assert_same(snap.events, back.get(snap.frame, ()))


def test_a_structure_change_within_a_run_is_refused_not_misrecorded():
    snaps = [_future(k) for k in range(3)]
    layout = columns.describe(snaps[0]).table("table")
    changed = dataclasses.replace(snaps[2], table=dataclasses.replace(snaps[2].table, home=np.zeros((4, 2))))
    with pytest.raises(columns.LayoutError, match="home changed shape"):
        columns.encode([*snaps[:2], changed], layout)


# -- segments ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("background", [False, True], ids=["inline", "compactor thread"])
def test_segments_compact_merge_and_a_kill_between_steps_counts_nothing_twice(tmp_path, monkeypatch, background):
    import pyarrow as pa

    monkeypatch.setattr(segments, "COMPACT_SEGMENTS", 3)
    compactor = segments.Compactor() if background else None
    writer = segments.SegmentWriter(tmp_path, "t", compactor)
    for k in range(7):
        writer.write(
            pa.table(
                {
                    "frame": pa.array([k, k], pa.int64()),
                    "text": pa.array([None, None], pa.string()) if k == 0 else pa.array(["a", None]),
                }
            )
        )
    if compactor is not None:
        compactor.wait()
        compactor.close()
        assert compactor.error is None
    names = sorted(p.name for p in (tmp_path / "t").iterdir())
    assert names == ["chunk-00000001-00000003.parquet", "chunk-00000004-00000006.parquet", "seg-00000007.parquet"]
    # a kill right after a chunk was renamed into place, before its segments were deleted
    pq.write_table(
        pa.table({"frame": pa.array([4, 4], pa.int64()), "text": pa.array(["a", None])}),
        tmp_path / "t" / "seg-00000004.parquet",
    )
    frames = segments.read_table(tmp_path, "t").column("frame").to_pylist()
    assert frames == [k for k in range(7) for _ in range(2)]
    merged = writer.close()
    assert merged == tmp_path / "t.parquet" and not (tmp_path / "t").exists()
    assert pq.read_table(merged).column("frame").to_pylist() == frames
    assert segments.table_files(tmp_path, "t") == [merged]


# -- recorder and replay --------------------------------------------------------------------------------
def test_replay_gives_the_live_runs_snapshots_bit_for_bit(recorded):
    path, live = recorded
    manifest = run.read_manifest(path)
    assert manifest.state is run.RecordingState.COMPLETE and manifest.snapshots == len(live) == 361
    assert (manifest.scenario, manifest.seed, manifest.nodes) == ("fleet", 7, live[0].nodes)
    # the snapshot's tables as they come (truth, the autopilot table, a sensor table per sensor group, the
    # estimates); the streamer's ready-made sensor_table is None in the simulation's snapshots: pending
    groups = [f"sensors.{k}" for k in range(len(live[0].sensors))]
    assert len(groups) >= 2 and live[0].estimates is not None
    assert [t.name for t in manifest.layouts.tables] == ["truth", "autopilot", *groups, "estimates"]
    # (and the snapshot's autopilot events, when none has happened yet)
    assert not manifest.layouts.unrecorded and set(manifest.layouts.pending) <= {"sensor_table", "events"}
    assert "sensor_table" in manifest.layouts.pending
    assert sorted(p.name for p in path.iterdir()) == sorted(
        [
            "autopilot.parquet",
            "estimates.parquet",
            "events.parquet",
            "run.json",
            "scenario.yaml",
            "snapshots.parquet",
            "truth.parquet",
            *(f"{g}.parquet" for g in groups),
        ]
    )
    replayed = RecordedRun(path)
    assert len(replayed) == len(live) and replayed.span_s() == (0.0, pytest.approx(12.0))
    for k in [*range(len(live))][::-1]:  # backwards: blocks are read out of order too
        assert_same(live[k], replayed.snapshot(k), f"snapshot {k}")
    assert replayed.snapshot(5).nodes is replayed.snapshot(300).nodes  # one node set for the whole run
    assert replayed.at(6.01).frame == 720 and replayed.at(-3).frame == 0
    assert [s.frame for s in replayed.between(1.0, 2.0, 0.5)] == [120, 180, 240]
    assert replayed.scenario.name == "fleet" and replayed.scenario.access is None
    # the autopilot really flew: its status table changed within the run and was recorded as it was
    assert live[-1].autopilot is not None and replayed.snapshot(360).autopilot.battery[0, 2] < 1.0


def test_replay_runner_plays_the_recording_as_the_simulation_ran(recorded):
    path, live = recorded
    runner = ReplayRunner(RecordedRun(path), speed=None)
    seen = []
    runner.add_listener(seen.append)
    try:
        assert runner.state is RunState.READY and runner.latest.frame == 0
        runner.start()
        runner._thread.join(timeout=0.01)
        for _ in range(2000):
            if runner.state is RunState.PAUSED:
                break
            runner._thread.join(timeout=0.01)
        assert runner.state is RunState.PAUSED and runner.at_end
        assert [s.frame for s in seen] == [s.frame for s in live[1:]]
        for k in (1, 100, 359):
            assert_same(live[k + 1], seen[k])
        runner.seek(3.0)
        assert runner.latest.frame == 360 and seen[-1] is runner.latest
        with pytest.raises(Exception, match="outside the recording"):
            runner.seek(99.0)
        with pytest.raises(Exception, match="a replay plays a recorded run"):
            runner.reset(parse_scenario(FLEET_YAML))
        runner.reset()
        assert runner.state is RunState.READY and runner.latest.frame == 0
    finally:
        runner.close()


def test_a_reset_starts_a_new_run_and_events_land_in_their_own_run(fleet, tmp_path):
    recorder = Recorder(tmp_path)
    sim = Simulation(fleet)
    recorder.offer(sim.latest, fleet)
    recorder.record(EventKind.RUN, "start", source="api:admin")
    for _ in range(30):
        recorder.offer(sim.step(), fleet)
    recorder.offer(sim.latest, fleet)  # the same moment published again (run_until with nothing to step)
    recorder.record(EventKind.CONSOLE, "command", source="api:operator:blue", detail={"nodes": ["quad-1"]})
    recorder.record(EventKind.RUN, "reset", source="api:admin")
    other = parse_scenario(FLEET_YAML.replace("name: fleet", "name: second"))
    sim2 = Simulation(other)
    recorder.offer(sim2.latest, other)  # a reset publishes the new simulation's first snapshot
    recorder.record(EventKind.RUN, "start", source="api:admin")
    for _ in range(15):
        recorder.offer(sim2.step(), other)
    recorder.offer(Simulation(fleet).latest, fleet)  # a reset never started: no folder
    runs = recorder.close()
    assert [run.read_manifest(p).scenario for p in runs] == ["fleet", "second"]
    assert [run.read_manifest(p).snapshots for p in runs] == [31, 16]
    assert len(list(tmp_path.iterdir())) == 2
    first = pq.read_table(runs[0] / "events.parquet").to_pylist()
    assert [(e["kind"], e["name"], e["source"]) for e in first] == [
        ("run", "start", "api:admin"),
        ("console", "command", "api:operator:blue"),
        ("run", "reset", "api:admin"),
    ]
    assert json.loads(first[1]["detail"]) == {"nodes": ["quad-1"]} and first[1]["frame"] == 120
    second = pq.read_table(runs[1] / "events.parquet").to_pylist()
    assert [(e["kind"], e["name"]) for e in second] == [("run", "start")] and second[0]["frame"] == 0


def test_a_crash_is_an_event(tmp_path):
    scenario = parse_scenario(
        textwrap.dedent(
            """\
        name: drop
        origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
        camps: [{name: blue}]
        groups:
          - {name: brick, model: c172x, camp: blue, altitude_m: 40, airspeed_mps: 5, trim: false}
        """
        )
    )
    recorder = Recorder(tmp_path)
    live = fly(scenario, 10.0, recorder)
    (path,) = recorder.close()
    assert live[-1].crash_reasons, "the test needs a crash"
    crashes = [e for e in pq.read_table(path / "events.parquet").to_pylist() if e["kind"] == "crash"]
    reasons = [(e["node_id"], json.loads(e["detail"])["reason"]) for e in crashes]
    assert reasons == [("brick", live[-1].crash_reasons[0])]
    first = next(s for s in live if s.crash_reasons)
    assert crashes[0]["frame"] == first.frame


def test_a_close_that_lands_mid_turn_of_the_writer_still_closes_the_run(fleet, tmp_path):
    """close() sets the stop flag and wakes the writer. Landing mid-turn — after the writer looked at the flag to
    decide whether to close the run, before it looked again to decide whether to return — it used to make the
    writer return without closing the run: no run listed, the manifest left ``recording`` (recording fixtures found
    no run twice on a loaded machine; this is one way to get there). The landing is made exact here: the turn's
    bookkeeping sets the flag."""
    live = fly(fleet, 0.2)  # a run opens at its second snapshot
    recorder = Recorder(tmp_path)
    landed: list[bool] = []

    class CloseLandsHere(collections.deque):
        def append(self, value) -> None:
            super().append(value)
            if not landed:
                landed.append(True)
                recorder._stop = True  # what close() does first; then it wakes the writer
                recorder._wake.set()

    recorder.flush_s_recent = CloseLandsHere(recorder.flush_s_recent, maxlen=recorder.flush_s_recent.maxlen)
    for snapshot in live:
        recorder.offer(snapshot, fleet)
    recorder._thread.join(30)
    assert landed and not recorder._thread.is_alive()
    recorder._compactor.wait()  # the run's merge
    (path,) = recorder.closed_runs or [None]
    assert path is not None, "the writer returned without closing the run"
    assert run.read_manifest(path).state is run.RecordingState.COMPLETE and recorder.error is None


def test_an_unclosed_run_reads_back_and_is_listed_interrupted(fleet, tmp_path):
    """What a kill leaves (the disk between two flushes): segments, a manifest saying `recording`."""
    import shutil

    recorder = Recorder(tmp_path / "live", flush_s=0.05)
    live = fly(fleet, 2.0, recorder)
    assert recorder.sync()
    killed = tmp_path / "killed"
    shutil.copytree(recorder.active_run, killed / recorder.active_run.name)  # the folder as a kill now would leave it
    recorder.close()
    path = killed / recorder.closed_runs[0].name
    assert (path / "truth").is_dir() and not (path / "truth.parquet").exists()
    (summary,) = run.list_runs(killed)
    assert summary.state is run.RecordingState.INTERRUPTED and summary.duration_s == pytest.approx(2.0)
    replayed = RecordedRun(path)
    assert len(replayed) == len(live)
    assert_same(live[-1], replayed.snapshot(len(live) - 1))
    out = export_run(path, tmp_path / "out", "parquet")
    assert pq.read_table(out[0]).num_rows == len(live) * 3


# -- export -----------------------------------------------------------------------------------------------
def test_export_round_trips_in_every_format_with_nodes_and_fields(recorded, tmp_path):
    path, live = recorded
    n = len(live)
    expected = {
        ("truth", "lat_deg"): np.stack([s.col("lat_deg")[[0, 1]] for s in live]).ravel(),
        ("autopilot", "battery.2"): np.stack([s.autopilot.battery[[0, 1], 2] for s in live]).ravel(),
    }
    ids = ["quad-1", "quad-2"] * n
    for fmt in ("parquet", "csv", "hdf5"):
        out = export_run(path, tmp_path / fmt, fmt, nodes=["quad-*"], fields=["lat_deg", "battery.2"])
        for (table, field), values in expected.items():
            if fmt in ("parquet", "csv"):
                got = (
                    pq.read_table(tmp_path / fmt / f"{table}.parquet")
                    if fmt == "parquet"
                    else pacsv.read_csv(tmp_path / fmt / f"{table}.csv")
                )
                columns_ = got.column_names
                cols = {c: got.column(c).to_numpy(zero_copy_only=False) for c in columns_}
            else:
                with h5py.File(out[0]) as f:
                    columns_ = list(f[table])
                    cols = {c: f[table][c][()] for c in columns_}
                    cols["node_id"] = np.array([v.decode() for v in cols["node_id"]], dtype=object)
                    assert json.loads(f.attrs["imflysim_manifest"])["name"] == path.name
            assert set(columns_) == {"frame", "time_s", "node", "node_id", field}, (fmt, table)
            assert np.array_equal(cols[field], values), (fmt, table)  # CSV prints doubles round-trip exact
            assert list(cols["node_id"]) == ids and np.array_equal(cols["frame"], np.repeat([s.frame for s in live], 2))
    with pytest.raises(ExportError, match=r"no node matches 'ghost-\*'.*quad-1, quad-2, wing"):
        export_run(path, tmp_path / "bad", "csv", nodes=["ghost-*"])
    with pytest.raises(ExportError, match="no column 'lat'.*truth: lat_deg"):
        export_run(path, tmp_path / "bad", "csv", fields=["lat"])
    with pytest.raises(ExportError, match="exists already"):
        export_run(path, tmp_path / "parquet", "parquet", nodes=["quad-*"], fields=["lat_deg"])
    assert not (tmp_path / "bad").exists()


def test_csv_and_hdf5_exports_hold_exactly_what_the_parquet_export_holds(recorded, tmp_path):
    """Every table, every column, every row: CSV read back with the Parquet export's types, and HDF5's datasets,
    equal the Parquet export (doubles bit for bit, NaN as NaN, nulls as nulls, text with commas and quotes)."""
    path, _ = recorded
    tables = [p.stem for p in export_run(path, tmp_path / "parquet", "parquet")]
    export_run(path, tmp_path / "csv", "csv")
    (h5,) = export_run(path, tmp_path / "hdf5", "hdf5")
    assert {"truth", "autopilot", "events", "snapshots"} <= set(tables)
    with h5py.File(h5) as f:
        assert sorted(f) == sorted(tables)
        for table in tables:
            want = pq.read_table(tmp_path / "parquet" / f"{table}.parquet")
            options = pacsv.ConvertOptions(
                column_types=want.schema, null_values=[""], strings_can_be_null=True, quoted_strings_can_be_null=False
            )
            from_csv = pacsv.read_csv(tmp_path / "csv" / f"{table}.csv", convert_options=options)
            assert from_csv.column_names == want.column_names and sorted(f[table]) == sorted(want.column_names), table
            assert f[table].attrs["rows"] == want.num_rows == from_csv.num_rows, table
            for column in want.column_names:
                expected = want.column(column)
                read = from_csv.column(column)
                if pa.types.is_floating(expected.type):  # NaN is not equal to itself: compare NaN-aware, nulls apart
                    assert read.null_count == expected.null_count == 0, (table, column)
                    a, b = read.to_numpy(), expected.to_numpy()
                    assert np.array_equal(a, b, equal_nan=True) and (np.signbit(a) == np.signbit(b)).all()
                else:
                    assert read.equals(expected), (table, column)
                got = f[table][column][()]
                if pa.types.is_string(expected.type):
                    text = [v if v is not None else "" for v in expected.to_pylist()]
                    assert [v.decode() for v in got] == text, (table, column)
                else:
                    values = expected.to_numpy(zero_copy_only=False)
                    assert got.dtype == values.dtype and np.array_equal(got, values, equal_nan=True), (table, column)
        truth = pq.read_table(tmp_path / "parquet" / "truth.parquet")
        assert truth.column("lat_deg").to_numpy().std() > 0  # a flight, not a constant
        events = pq.read_table(tmp_path / "parquet" / "events.parquet").column("detail").to_pylist()
        assert any(d and '"' in d for d in events)  # JSON text: its quotes went through the CSV quoting


def test_fixed_width_text_keeps_every_value_byte_for_byte():
    """Text to HDF5's fixed-length UTF-8 from the arrow buffers: multi-byte characters, empty values, nulls (as ""),
    a sliced array (an offset into its buffers), large_string; a value longer than the width is refused."""
    from imflysim.recording.export import fixed_width_text

    values = ["", None, "crash: ground", "Zürich → 北京", 'a,"b"', None, "x"]
    for type_ in (pa.string(), pa.large_string()):
        array = pa.array(["ignored", *values], type_).slice(1)
        width = max(len(v.encode()) for v in values if v)
        got = fixed_width_text(array, width)
        assert got.dtype == np.dtype(f"S{width}")
        assert [v.decode() for v in got] == [v or "" for v in values]
    with pytest.raises(ValueError, match="does not fit 3"):
        fixed_width_text(pa.array(["abcd"]), 3)


def test_hdf5_chunks_compressed_on_the_pool_read_back_as_h5pys_own_in_any_chunking(recorded, tmp_path, monkeypatch):
    """The export gathers numbers and node ids into whole chunks and compresses them on a thread pool (shuffle,
    then deflate, written as raw chunks). With chunks of 7 rows — many chunks, a partial one at every table's end,
    batches that straddle chunks — every dataset reads back equal to the export in whole-table chunks (which the
    test above holds to the Parquet export), the stored chunks are zlib streams of the shuffled bytes, and the
    datasets declare the standard filters (shuffle, gzip), which every HDF5 library has built in."""
    from imflysim.recording import export as export_module

    path = recorded[0]
    (whole,) = export_run(path, tmp_path / "whole", "hdf5")
    with h5py.File(whole) as f:
        tables = {t: {c: f[t][c][()] for c in f[t]} for t in f}
    monkeypatch.setattr(export_module, "HDF5_CHUNK_ROWS", 7)
    monkeypatch.setattr(export_module, "BATCH_ROWS", 10)
    (h5,) = export_run(path, tmp_path / "small", "hdf5")
    raw_chunks = 0
    with h5py.File(h5) as f:
        assert sorted(f) == sorted(tables)
        for table, cols in tables.items():
            assert sorted(f[table]) == sorted(cols), table
            for column, want in cols.items():
                got = f[table][column]
                assert got.chunks == (min(7, len(want)),) and got.compression == "gzip" and got.shuffle
                assert got.compression_opts == export_module.HDF5_DEFLATE_LEVEL
                assert got.dtype == want.dtype and np.array_equal(got[()], want, equal_nan=want.dtype.kind == "f")
                if want.dtype.kind != "O":  # a raw chunk is what HDF5's deflate inflates: zlib of the shuffled bytes
                    filter_mask, chunk = got.id.read_direct_chunk((0,))
                    size = got.dtype.itemsize
                    raw = np.frombuffer(zlib.decompress(chunk), np.uint8).reshape(size, -1).T.copy()
                    stored = raw.view(got.dtype).ravel()[: len(want)]
                    assert filter_mask == 0 and np.array_equal(stored, want[:7], equal_nan=want.dtype.kind == "f")
                    raw_chunks += 1
    assert raw_chunks > 10


def test_ulog_export_is_read_by_pyulog_with_px4s_topics_and_the_recorded_values(recorded, tmp_path):
    from pyulog import ULog

    from imflysim import frames

    path, live = recorded
    out = export_run(path, tmp_path, "ulog", nodes=["quad-1", "wing"])
    assert [p.name for p in out] == ["quad-1.ulg", "wing.ulg"]
    log = ULog(str(out[0]))
    assert log.msg_info_dict["sys_name"] == "IMFlySim" and log.initial_parameters["MAV_SYS_ID"] == 1
    assert {d.name for d in log.data_list} == {
        "vehicle_attitude",
        "vehicle_global_position",
        "vehicle_local_position",
        "vehicle_attitude_groundtruth",
        "vehicle_global_position_groundtruth",
        "vehicle_local_position_groundtruth",
        "vehicle_status",
        "battery_status",
    }
    t_us = np.round(np.array([s.time_s for s in live]) * 1e6).astype(np.uint64)
    truth = log.get_dataset("vehicle_global_position_groundtruth").data
    assert np.array_equal(truth["timestamp"], t_us)
    assert np.array_equal(truth["lat"], [s.col("lat_deg")[0] for s in live])  # doubles, exactly
    q = log.get_dataset("vehicle_attitude_groundtruth").data
    assert np.allclose(np.stack([q[f"q[{k}]"] for k in range(4)], axis=1), [s.quat_wxyz[0] for s in live], atol=1e-6)
    first, last = live[0], live[-1]
    ref = (first.col("lat_deg")[0], first.col("lon_deg")[0], first.col("alt_amsl_m")[0])
    true_local = log.get_dataset("vehicle_local_position_groundtruth").data
    n, e, d = frames.geodetic_to_ned(last.col("lat_deg")[0], last.col("lon_deg")[0], last.col("alt_amsl_m")[0], *ref)
    assert (true_local["x"][-1], true_local["y"][-1], true_local["z"][-1]) == pytest.approx((n, e, d), abs=1e-3)
    assert true_local["ref_lat"][0] == ref[0] and true_local["x"][0] == 0.0
    local = log.get_dataset("vehicle_local_position").data  # what the autopilot flew on: the EKF's estimate
    est = last.estimates
    assert est.kind[0] == 1
    n, e, d = frames.geodetic_to_ned(est.lat_deg[0], est.lon_deg[0], est.alt_amsl_m[0], *ref)
    assert (local["x"][-1], local["y"][-1], local["z"][-1]) == pytest.approx((n, e, d), abs=1e-3)
    assert local["vz"][-1] == pytest.approx(est.vel_ned_mps[0, 2], abs=1e-5) and local["ref_lat"][0] == ref[0]
    assert local["z"][-1] != true_local["z"][-1]  # an estimate, not the truth again
    est_global = log.get_dataset("vehicle_global_position").data
    assert np.array_equal(est_global["lat"], [s.estimates.lat_deg[0] for s in live])  # doubles, exactly
    status = log.get_dataset("vehicle_status").data
    assert np.array_equal(status["arming_state"], [2 if s.autopilot.armed[0] else 1 for s in live])
    modes = {s.autopilot.node(0)["mode"] for s in live}
    from imflysim.autopilot.interface import FlightMode
    from imflysim.recording.ulog import NAV_STATE

    assert set(status["nav_state"].tolist()) == {NAV_STATE[FlightMode(m)] for m in modes}
    remaining = log.get_dataset("battery_status").data["remaining"]
    assert remaining == pytest.approx([s.autopilot.battery[0, 2] for s in live], rel=1e-6)
    assert [m.message for m in log.logged_messages] == [
        'console command by api:operator:blue: {"request": {"command": "arm"}}'
    ]
    assert not ULog(str(out[1])).logged_messages
    with pytest.raises(ExportError, match="exists already"):
        export_run(path, tmp_path, "ulog", nodes=["wing"])


def test_export_cli_with_a_progress_bar(recorded, tmp_path, capsys):
    path, live = recorded
    assert main(["export", str(path), "--format", "csv", "--out", str(tmp_path / "csv"), "--nodes", "wing"]) == 0
    captured = capsys.readouterr()
    assert "100%" in captured.err and "rows" in captured.err
    truth = pacsv.read_csv(tmp_path / "csv" / "truth.csv")
    assert truth.num_rows == len(live) and set(truth.column("node_id").to_pylist()) == {"wing"}
    events = pacsv.read_csv(tmp_path / "csv" / "events.csv").to_pylist()
    assert [(e["kind"], e["name"], e["source"]) for e in events] == [("run", "start", "test")]  # not quad-1's
    assert main(["export", str(tmp_path / "nowhere")]) == 2
    assert "no such run folder" in capsys.readouterr().err
