"""A run folder: one simulation run on disk (from a reset to the next, or a headless run).

::

    <root>/<YYYYmmdd-HHMMSS>-<scenario>[-k]/
        run.json          the manifest (below); rewritten atomically
        scenario.yaml     the scenario as it was loaded (its access tokens are never written)
        snapshots.parquet one row per snapshot: frame, time_s, wall_unix_s (when it was handed over)
        truth.parquet     the snapshot's state rows, status, crash reasons (recording/columns.py)
        autopilot.parquet … one file per snapshot table; more as the snapshot carries more
        events.parquet    commands, console actions, crashes, run control (recording/events.py)
        tlog/<node>.tlog  each node's MAVLink traffic, sent and received (recording/tlog.py)

While a run records, each ``*.parquet`` is a folder of segments instead
(``recording/segments.py``); a run killed then is read the same way. The manifest
(``run.json``) holds the format version, the scenario's name and seed, the physics
rates, the origin, the nodes (:class:`~imflysim.sim.node.NodeInfo` fields), every
table's layout, the fields left out, when the run started and ended, and its
:class:`RecordingState`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

import imflysim
from imflysim.errors import IMFlySimError, NotFoundError
from imflysim.recording import segments
from imflysim.recording.columns import Layouts, TableLayout
from imflysim.schema.px4 import AutopilotKind
from imflysim.schema.scenario import Scenario
from imflysim.sim.node import NodeInfo

FORMAT = "imflysim-run"
FORMAT_VERSION = 1
MANIFEST = "run.json"
SCENARIO_FILE = "scenario.yaml"
SNAPSHOTS = "snapshots"
EVENTS = "events"
TLOG_DIR = "tlog"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


class RecordingState(str, enum.Enum):
    RECORDING = "recording"
    """Being written (or the writer was killed: nothing closed it — :func:`list_runs` tells them apart)."""
    COMPLETE = "complete"
    INTERRUPTED = "interrupted"
    """Found ``recording`` with no writer: killed or crashed; every file is still readable."""


class RunFormatError(IMFlySimError):
    """A folder is not a run folder, or its manifest is damaged; the message says which file and what."""


def run_name(scenario: str, started: dt.datetime) -> str:
    return f"{started.strftime('%Y%m%d-%H%M%S')}-{scenario}"


def _node_json(info: NodeInfo) -> dict:
    return dataclasses.asdict(info)


def _node_from_json(data: dict) -> NodeInfo:
    kwargs = {}
    for f in dataclasses.fields(NodeInfo):
        if f.name not in data and f.default is not dataclasses.MISSING:
            continue  # a run recorded before the field existed: its default
        value = data[f.name]
        kwargs[f.name] = tuple(value) if isinstance(value, list) else value
    if "autopilot" in kwargs:
        kwargs["autopilot"] = AutopilotKind(kwargs["autopilot"])
    return NodeInfo(**kwargs)


def scenario_text(scenario: Scenario) -> str:
    """The scenario as YAML (``access`` is excluded by the schema: tokens are never written)."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False, allow_unicode=True)


@dataclass
class Manifest:
    """``run.json``."""

    name: str
    scenario: str
    seed: int
    physics_rate_hz: float
    snapshot_hz: float
    origin: tuple[float, float, float]
    nodes: tuple[NodeInfo, ...]
    layouts: Layouts
    started_unix_s: float
    state: RecordingState = RecordingState.RECORDING
    ended_unix_s: float | None = None
    first_frame: int | None = None
    last_frame: int | None = None
    first_time_s: float | None = None
    last_time_s: float | None = None
    snapshots: int = 0
    dropped_tables: dict[str, str] = dataclasses.field(default_factory=dict)
    """Tables that stopped being recorded within the run, and why."""
    tlog: bool = False
    imflysim_version: str = imflysim.__version__

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "imflysim": self.imflysim_version,
            "name": self.name,
            "scenario": self.scenario,
            "seed": self.seed,
            "state": self.state.value,
            "physics_rate_hz": self.physics_rate_hz,
            "snapshot_hz": self.snapshot_hz,
            "origin": list(self.origin),
            "started_unix_s": self.started_unix_s,
            "ended_unix_s": self.ended_unix_s,
            "first_frame": self.first_frame,
            "last_frame": self.last_frame,
            "first_time_s": self.first_time_s,
            "last_time_s": self.last_time_s,
            "snapshots": self.snapshots,
            "tlog": self.tlog,
            "nodes": [_node_json(n) for n in self.nodes],
            "tables": [t.to_json() for t in self.layouts.tables],
            "unrecorded": dict(self.layouts.unrecorded),
            "pending": list(self.layouts.pending),
            "dropped_tables": dict(self.dropped_tables),
        }

    @staticmethod
    def from_json(data: dict, where: str) -> Manifest:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise RunFormatError(f'{where}: not an IMFlySim run manifest (no "format": "{FORMAT}")')
        if data.get("version") != FORMAT_VERSION:
            raise RunFormatError(
                f"{where}: run format version {data.get('version')!r}; this IMFlySim reads version {FORMAT_VERSION}"
            )
        try:
            return Manifest(
                name=data["name"],
                scenario=data["scenario"],
                seed=int(data["seed"]),
                physics_rate_hz=float(data["physics_rate_hz"]),
                snapshot_hz=float(data["snapshot_hz"]),
                origin=tuple(float(v) for v in data["origin"]),
                nodes=tuple(_node_from_json(n) for n in data["nodes"]),
                layouts=Layouts(
                    tuple(TableLayout.from_json(t) for t in data["tables"]),
                    dict(data["unrecorded"]),
                    tuple(data.get("pending", ())),
                ),
                started_unix_s=float(data["started_unix_s"]),
                state=RecordingState(data["state"]),
                ended_unix_s=data["ended_unix_s"],
                first_frame=data["first_frame"],
                last_frame=data["last_frame"],
                first_time_s=data["first_time_s"],
                last_time_s=data["last_time_s"],
                snapshots=int(data["snapshots"]),
                dropped_tables=dict(data.get("dropped_tables", {})),
                tlog=bool(data.get("tlog", False)),
                imflysim_version=str(data.get("imflysim", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise RunFormatError(f"{where}: damaged manifest ({type(exc).__name__}: {exc})") from None


def write_manifest(run_dir: Path, manifest: Manifest) -> None:
    tmp = run_dir / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest.to_json(), indent=1))
    os.replace(tmp, run_dir / MANIFEST)


def read_manifest(run_dir: Path) -> Manifest:
    path = Path(run_dir) / MANIFEST
    if not Path(run_dir).is_dir():
        raise NotFoundError(f"{run_dir}: no such run folder")
    try:
        text = path.read_text()
    except OSError as exc:
        raise RunFormatError(
            f"{path}: cannot read the run manifest ({exc.strerror or exc}); is {run_dir} a run folder?"
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RunFormatError(f"{path}: line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    return Manifest.from_json(data, str(path))


def create_run_dir(root: Path, scenario: str, started: dt.datetime) -> Path:
    """A new, empty run folder under ``root`` (``-2``, ``-3``… when the name is taken)."""
    root.mkdir(parents=True, exist_ok=True)
    base = run_name(scenario, started)
    for k in range(1, 1000):
        path = root / (base if k == 1 else f"{base}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise IMFlySimError(f"{root}: cannot find a free run folder name for {base}")


@dataclass(frozen=True)
class RunSummary:
    """One run folder, as ``GET /api/recordings`` and ``imflysim replay`` list it."""

    name: str
    path: Path
    scenario: str
    seed: int
    state: RecordingState
    started_unix_s: float
    ended_unix_s: float | None
    duration_s: float
    """Simulated seconds recorded (as of the manifest, or of the snapshots on disk for a run not closed)."""
    node_count: int
    size_bytes: int
    tlog: bool


def folder_size(path: Path) -> int:
    total = 0
    for dirpath, _dirs, files in os.walk(path):
        for f in files:
            try:
                total += os.path.getsize(os.path.join(dirpath, f))
            except OSError:
                pass
    return total


def recorded_span_s(run_dir: Path, manifest: Manifest) -> tuple[float, float] | None:
    """(first, last) simulated time of the snapshots on disk."""
    if manifest.state is RecordingState.COMPLETE and manifest.first_time_s is not None:
        return manifest.first_time_s, manifest.last_time_s
    table = segments.read_table(run_dir, SNAPSHOTS, columns=["time_s"])
    if table is None or table.num_rows == 0:
        return None
    times = table.column("time_s").to_numpy()
    return float(times.min()), float(times.max())


def summarize(run_dir: Path, active: set[Path] | frozenset = frozenset()) -> RunSummary:
    m = read_manifest(run_dir)
    state = m.state
    if state is RecordingState.RECORDING and Path(run_dir).resolve() not in active:
        state = RecordingState.INTERRUPTED
    span = recorded_span_s(run_dir, m)
    return RunSummary(
        m.name,
        Path(run_dir),
        m.scenario,
        m.seed,
        state,
        m.started_unix_s,
        m.ended_unix_s,
        0.0 if span is None else span[1] - span[0],
        len(m.nodes),
        folder_size(run_dir),
        m.tlog,
    )


def list_runs(root: Path, active: set[Path] | frozenset = frozenset()) -> list[RunSummary]:
    """Every run folder directly under ``root``, newest first (folders that are not runs are skipped)."""
    if not root.is_dir():
        return []
    out = []
    for path in root.iterdir():
        if path.is_dir() and (path / MANIFEST).is_file():
            try:
                out.append(summarize(path, active))
            except (RunFormatError, OSError):
                continue
    return sorted(out, key=lambda r: (r.started_unix_s, r.name), reverse=True)


def find_run(root: Path, name: str) -> Path:
    """The run folder ``name`` under ``root``; :class:`NotFoundError` unless it is one (no path tricks)."""
    if not _NAME.match(name) or name in (".", ".."):
        raise NotFoundError(f"no recording {name!r} (GET /api/recordings lists them)")
    path = root / name
    if not (path / MANIFEST).is_file():
        raise NotFoundError(f"no recording {name!r} (GET /api/recordings lists them)")
    return path
