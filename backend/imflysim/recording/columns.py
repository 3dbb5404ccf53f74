"""Snapshots as tables: a generic, lossless mapping between snapshots and columnar rows.

A :class:`~imflysim.sim.snapshot.Snapshot` is a tree of per-node columns: the state
rows, the status and the crash reasons on the snapshot itself, and tables other
subsystems attach as fields (the autopilot's status table, later sensor samples and
estimates). The recorder does not know these fields: :func:`describe` walks the first
snapshot of a run and derives a :class:`TableLayout` per table, and the same layout
turns a batch of snapshots into Arrow columns (:func:`encode`) and rows back into the
objects they came from (:func:`decode`), so a field another branch adds is recorded and
replayed without new code.

What a field becomes, by what it holds:

- the snapshot's own per-node fields (``states``, ``status``, ``crash_reasons``) → the
  **truth** table; the state rows' columns are named :data:`STATE_FIELDS`;
- a dataclass of per-node arrays (``autopilot``: an ``AutopilotTable``) → a table named
  after the field; nested dataclasses become dotted column names (``gps.lat_deg``);
- a tuple of ``(node indices, dataclass)`` pairs (per-group tables, such as sensor
  frames) → one table per group, ``<field>.<k>``, with those nodes' rows;
- a tuple of dataclass records (what happened at that snapshot, such as the
  autopilots' events) → a **records** table: one row per record, ``seq`` its place in
  the tuple, the record's fields as columns;
- leaves: a numpy array with one row per table row (``(m,)`` is one column, ``(m, k)``
  are columns ``name.0`` … ``name.k-1``), a dict ``row → text`` (a nullable string
  column: only the rows it names have a value), a plain number, string or enum member
  (repeated per row in a per-node table; the member's value, rebuilt as the member),
  ``None`` (nothing stored; ``None`` again on decode);
- ``frame``, ``time_s``, ``nodes`` and ``origin`` are the run's index and manifest, not
  columns. Anything else is listed in :attr:`Layouts.unrecorded` (with its type) and
  left out, never guessed at. A field that is ``None`` or empty at the run's first
  snapshot is :attr:`Layouts.pending`: :func:`describe_field` describes it when it first
  carries something (the recorder adds its table then; frames before have no rows).

Every table row carries ``frame`` and ``time_s``; per-node tables ``node`` (the node
index), records tables ``seq``; so a table is a plain long-format dataset too. Rows are
in ``(frame, node)`` or ``(frame, seq)`` order. Table names ``snapshots`` and ``events`` are
the run's own (``run.py``): a snapshot field of either name makes ``snapshot.<name>``.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from imflysim.physics.fdm import STATE_FIELDS

TRUTH = "truth"
"""The table of the snapshot's own per-node fields."""
INDEX_COLUMNS = ("frame", "time_s", "node")
RECORD_INDEX_COLUMNS = ("frame", "time_s", "seq")
RESERVED_TABLES = frozenset({"snapshots", "events"})
"""The run's own tables (``run.SNAPSHOTS``, ``run.EVENTS``): a snapshot field of such a name is ``snapshot.<name>``."""
SNAPSHOT_META_FIELDS = frozenset({"frame", "time_s", "nodes", "origin"})
"""Snapshot fields that are the run's index and manifest, not table columns."""
EVENT_FIELDS = frozenset({"swarm_events"})
"""Snapshot fields of mixed event records the recorder writes to the run's ``events`` table (``engagement`` and
``swarm`` kinds, ``recorder._swarm_events``), not as tables of their own; a replayed snapshot has them empty."""
DERIVED_FIELDS = frozenset({"ground_link"})
"""Snapshot fields that are a subsystem's working state, not a record of the run: the ground links' state, which
the MAVLink gates decide datagrams by (docs/datalink.md); not recorded, a replayed snapshot has none."""
NAMED_COLUMNS: dict[str, tuple[str, ...]] = {"states": STATE_FIELDS}
"""Per-column names of the truth table's 2-D arrays (others get ``name.k``)."""


class LeafKind(str, enum.Enum):
    ARRAY = "array"
    """A numpy array, one row per table row; ``shape`` is the per-row trailing shape."""
    ROW_TEXT = "row_text"
    """A dict ``row → str``: a nullable string column."""
    SCALAR = "scalar"
    """A plain ``int``, ``float``, ``bool`` or ``str`` shared by every row."""
    NONE = "none"


@dataclass(frozen=True)
class Leaf:
    """One value in a table's object tree and the columns that hold it."""

    path: tuple[str, ...]
    """Attribute names from the table's root object to this value."""
    kind: LeafKind
    columns: tuple[str, ...]
    dtype: str = ""
    """numpy dtype (arrays) or Python type name (scalars)."""
    shape: tuple[int, ...] = ()


@dataclass(frozen=True)
class Node:
    """A dataclass in the tree: its type (``module:QualName``) and its fields, in order."""

    path: tuple[str, ...]
    type_name: str
    fields: tuple[str, ...]


@dataclass(frozen=True)
class TableLayout:
    """How one table's objects map to columns (see module docstring)."""

    name: str
    field: str
    """The snapshot field the table comes from (the truth table: ``""``, the snapshot itself)."""
    group: int | None
    """For per-group tables: the position in the field's tuple of ``(indices, object)``."""
    rows: tuple[int, ...] | None
    """Node indices of a per-group table's rows (``None``: every node, in order)."""
    leaves: tuple[Leaf, ...]
    nodes: tuple[Node, ...]
    """The dataclasses of the tree, the root first (the truth table's root is the snapshot: not rebuilt here)."""
    rows_dtype: str = "<i8"
    """numpy dtype of a per-group table's index array (rebuilt as it was)."""
    records: bool = False
    """A records table: a row per element of the field's tuple (``seq``), the root node the element's type."""

    def row_indices(self) -> np.ndarray | None:
        """A per-group table's node indices as the snapshot held them (``None``: every node)."""
        return None if self.rows is None else np.asarray(self.rows, dtype=np.dtype(self.rows_dtype))

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(c for leaf in self.leaves for c in leaf.columns)

    @property
    def complete(self) -> bool:
        """Whether every field of every dataclass in the tree is recorded (else decoding gives ``None``)."""
        have = {leaf.path for leaf in self.leaves} | {n.path for n in self.nodes}
        return all(n.path + (f,) in have for n in self.nodes for f in n.fields)

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "field": self.field,
            "group": self.group,
            "rows": None if self.rows is None else list(self.rows),
            "leaves": [
                {
                    "path": list(leaf.path),
                    "kind": leaf.kind.value,
                    "columns": list(leaf.columns),
                    "dtype": leaf.dtype,
                    "shape": list(leaf.shape),
                }
                for leaf in self.leaves
            ],
            "nodes": [{"path": list(n.path), "type": n.type_name, "fields": list(n.fields)} for n in self.nodes],
            "rows_dtype": self.rows_dtype,
            "records": self.records,
        }

    @staticmethod
    def from_json(data: dict) -> TableLayout:
        return TableLayout(
            name=data["name"],
            field=data["field"],
            group=data["group"],
            rows=None if data["rows"] is None else tuple(data["rows"]),
            leaves=tuple(
                Leaf(tuple(d["path"]), LeafKind(d["kind"]), tuple(d["columns"]), d["dtype"], tuple(d["shape"]))
                for d in data["leaves"]
            ),
            nodes=tuple(Node(tuple(n["path"]), n["type"], tuple(n["fields"])) for n in data["nodes"]),
            rows_dtype=data.get("rows_dtype", "<i8"),
            records=bool(data.get("records", False)),
        )


@dataclass(frozen=True)
class Layouts:
    """Every table of a run, the snapshot fields that are not recorded (name → type), and those that carried
    nothing yet (``None`` or empty at the run's first snapshot)."""

    tables: tuple[TableLayout, ...]
    unrecorded: dict[str, str]
    pending: tuple[str, ...] = ()

    def table(self, name: str) -> TableLayout:
        for t in self.tables:
            if t.name == name:
                return t
        raise KeyError(name)


class LayoutError(ValueError):
    """A snapshot does not have the structure its run's layout was derived from."""


# -- describing --------------------------------------------------------------------------------------
def _type_name(obj) -> str:
    cls = type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


def _leaf(
    path: tuple[str, ...], value, rows: int, column_base: str, names: tuple[str, ...] | None = None
) -> Leaf | None:
    if value is None:
        return Leaf(path, LeafKind.NONE, ())
    if isinstance(value, np.ndarray):
        if value.ndim == 0 or value.shape[0] != rows or value.dtype.kind not in "biuf":
            return None
        shape = tuple(int(d) for d in value.shape[1:])
        width = int(np.prod(shape)) if shape else 1
        if not shape:
            columns = (column_base,)
        elif names is not None and len(names) == width:
            columns = names
        else:
            columns = tuple(f"{column_base}.{k}" for k in range(width))
        return Leaf(path, LeafKind.ARRAY, columns, value.dtype.str, shape)
    if (
        isinstance(value, dict)
        and all(isinstance(k, (int, np.integer)) for k in value)
        and all(isinstance(v, str) for v in value.values())
    ):
        return Leaf(path, LeafKind.ROW_TEXT, (column_base,))
    if isinstance(value, enum.Enum):
        if isinstance(value.value, (bool, int, float, str)):
            return Leaf(path, LeafKind.SCALAR, (column_base,), "enum:" + _type_name(value))
        return None
    if isinstance(value, (bool, int, float, str)):
        return Leaf(path, LeafKind.SCALAR, (column_base,), type(value).__name__)
    return None


def _walk(
    obj, rows: int, path: tuple[str, ...], prefix: str, leaves: list, nodes: list, unrecorded: dict, where: str
) -> None:
    """Leaves and dataclass nodes of ``obj`` (a dataclass), depth first."""
    fields = [f.name for f in dataclasses.fields(obj) if f.init]
    nodes.append(Node(path, _type_name(obj), tuple(fields)))
    for name in fields:
        value = getattr(obj, name)
        sub = path + (name,)
        column = f"{prefix}{name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _walk(value, rows, sub, column + ".", leaves, nodes, unrecorded, f"{where}.{name}")
            continue
        leaf = _leaf(sub, value, rows, column)
        if leaf is None:  # its other fields are still recorded; the object is not rebuilt (TableLayout.complete)
            unrecorded[f"{where}.{name}"] = type(value).__name__
        else:
            leaves.append(leaf)


def _is_groups(value) -> bool:
    return (
        isinstance(value, tuple)
        and len(value) > 0
        and all(
            isinstance(g, tuple) and len(g) == 2 and isinstance(g[0], np.ndarray) and dataclasses.is_dataclass(g[1])
            for g in value
        )
    )


def _is_records(value) -> bool:
    return (
        isinstance(value, tuple)
        and len(value) > 0
        and all(dataclasses.is_dataclass(r) and not isinstance(r, type) and type(r) is type(value[0]) for r in value)
    )


def table_name(field: str) -> str:
    return f"snapshot.{field}" if field in RESERVED_TABLES else field


def describe_field(name: str, value, n: int, unrecorded: dict[str, str]) -> list[TableLayout]:
    """The tables snapshot field ``name`` makes, holding ``value`` (of a snapshot of ``n`` nodes); ``[]`` for a
    value with no columnar form (named in ``unrecorded``) or one the truth table holds."""
    base = table_name(name)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        leaves: list[Leaf] = []
        nodes: list[Node] = []
        _walk(value, n, (), "", leaves, nodes, unrecorded, name)
        if any(leaf.kind is not LeafKind.NONE for leaf in leaves):  # else: nothing to record (listed above)
            return [TableLayout(base, name, None, None, tuple(leaves), tuple(nodes))]
        return []
    if _is_groups(value):
        out = []
        for k, (indices, obj) in enumerate(value):
            leaves, nodes = [], []
            _walk(obj, len(indices), (), "", leaves, nodes, unrecorded, f"{name}[{k}]")
            out.append(
                TableLayout(
                    f"{base}.{k}",
                    name,
                    k,
                    tuple(int(i) for i in indices),
                    tuple(leaves),
                    tuple(nodes),
                    np.asarray(indices).dtype.str,
                )
            )
        return out
    if _is_records(value):
        leaves, nodes = [], []
        _walk_record(value[0], (), "", leaves, nodes, unrecorded, name)
        return [TableLayout(base, name, None, None, tuple(leaves), tuple(nodes), records=True)]
    unrecorded[name] = type(value).__name__
    return []


def _walk_record(
    obj, path: tuple[str, ...], prefix: str, leaves: list, nodes: list, unrecorded: dict, where: str
) -> None:
    """A record's leaves: scalars, enum members and nested dataclasses (one value per record)."""
    fields = [f.name for f in dataclasses.fields(obj) if f.init]
    nodes.append(Node(path, _type_name(obj), tuple(fields)))
    for name in fields:
        value = getattr(obj, name)
        sub, column = path + (name,), f"{prefix}{name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _walk_record(value, sub, column + ".", leaves, nodes, unrecorded, f"{where}.{name}")
            continue
        leaf = _leaf(sub, value, 1, column) if not isinstance(value, np.ndarray) else None
        if leaf is None or leaf.kind is not LeafKind.SCALAR:
            unrecorded[f"{where}.{name}"] = type(value).__name__
        else:
            leaves.append(leaf)


def describe(snapshot) -> Layouts:
    """The tables ``snapshot``'s fields make (see module docstring)."""
    n = len(snapshot.nodes)
    tables: list[TableLayout] = []
    unrecorded: dict[str, str] = {}
    pending: list[str] = []
    truth_leaves: list[Leaf] = []
    for f in dataclasses.fields(snapshot):
        name = f.name
        if name in SNAPSHOT_META_FIELDS or name in EVENT_FIELDS or name in DERIVED_FIELDS:
            continue
        value = getattr(snapshot, name)
        if value is None or (isinstance(value, tuple) and not value):
            pending.append(name)  # nothing yet (no such subsystem, or nothing happened): described when it comes
            continue
        if (dataclasses.is_dataclass(value) and not isinstance(value, type)) or isinstance(value, tuple):
            tables.extend(describe_field(name, value, n, unrecorded))
        else:
            leaf = _leaf((name,), value, n, name, NAMED_COLUMNS.get(name))
            if leaf is None or leaf.kind is LeafKind.NONE:
                unrecorded[name] = type(value).__name__
            else:
                truth_leaves.append(leaf)
    tables.insert(0, TableLayout(TRUTH, "", None, None, tuple(truth_leaves), ()))
    return Layouts(tuple(tables), unrecorded, tuple(pending))


# -- encoding ------------------------------------------------------------------------------------------
def _root(snapshot, layout: TableLayout):
    if not layout.field:
        return snapshot
    value = getattr(snapshot, layout.field)
    if layout.group is None:
        return value
    indices, obj = value[layout.group]
    if len(indices) != len(layout.rows) or (np.asarray(indices) != np.asarray(layout.rows)).any():
        raise LayoutError(f"{layout.name}: the group's nodes changed within the run")
    return obj


def _get(obj, path: tuple[str, ...]):
    for name in path:
        obj = getattr(obj, name)
    return obj


def _scalar_value(value, leaf: Leaf):
    if leaf.dtype.startswith("enum:"):
        return None if value is None else value.value
    return value


def encode_records(snapshots: Sequence, layout: TableLayout) -> pa.Table:
    """A records table's rows for ``snapshots``: one per element of the field's tuple."""
    frames, times, seqs = [], [], []
    values: dict[str, list] = {leaf.columns[0]: [] for leaf in layout.leaves}
    root_type = layout.nodes[0].type_name
    for s in snapshots:
        items = getattr(s, layout.field) or ()
        for k, item in enumerate(items):
            if _type_name(item) != root_type:
                raise LayoutError(f"{layout.name}: a {_type_name(item)} among the {root_type} records")
            frames.append(s.frame)
            times.append(s.time_s)
            seqs.append(k)
            for leaf in layout.leaves:
                values[leaf.columns[0]].append(_scalar_value(_get(item, leaf.path), leaf))
    columns: dict[str, pa.Array] = {
        "frame": pa.array(frames, pa.int64()),
        "time_s": pa.array(times, pa.float64()),
        "seq": pa.array(seqs, pa.int32()),
    }
    for leaf in layout.leaves:  # typed even when empty (an enum's values give their own type)
        arrow = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}.get(leaf.dtype)
        columns[leaf.columns[0]] = pa.array(values[leaf.columns[0]], arrow)
    return pa.table(columns)


def encode(snapshots: Sequence, layout: TableLayout) -> pa.Table:
    """The rows of ``layout``'s table for ``snapshots`` (one run's, in order), as an Arrow table."""
    if layout.records:
        return encode_records(snapshots, layout)
    count = len(snapshots)
    rows = np.arange(len(snapshots[0].nodes)) if layout.rows is None else np.asarray(layout.rows)
    m = len(rows)
    roots = [_root(s, layout) for s in snapshots]
    columns: dict[str, pa.Array] = {
        "frame": pa.array(np.repeat(np.fromiter((s.frame for s in snapshots), np.int64, count), m)),
        "time_s": pa.array(np.repeat(np.fromiter((s.time_s for s in snapshots), np.float64, count), m)),
        "node": pa.array(np.tile(rows.astype(np.int32), count)),
    }
    for leaf in layout.leaves:
        if leaf.kind is LeafKind.NONE:
            continue
        values = [_get(r, leaf.path) for r in roots]
        if leaf.kind is LeafKind.ARRAY:
            for v in values:
                if v is None or v.shape[0] != m or v.dtype.str != leaf.dtype or tuple(v.shape[1:]) != leaf.shape:
                    raise LayoutError(f"{layout.name}: {'.'.join(leaf.path)} changed shape or type within the run")
            block = np.concatenate(values).reshape(count * m, -1)
            for k, column in enumerate(leaf.columns):
                columns[column] = pa.array(block[:, k])
        elif leaf.kind is LeafKind.ROW_TEXT:
            texts: list[str | None] = [None] * (count * m)
            for j, d in enumerate(values):
                for row, text in d.items():
                    texts[j * m + int(row)] = text
            columns[leaf.columns[0]] = pa.array(texts, pa.string())
        else:  # SCALAR
            columns[leaf.columns[0]] = pa.array(np.repeat(np.asarray([_scalar_value(v, leaf) for v in values]), m))
    return pa.table(columns)


# -- decoding ------------------------------------------------------------------------------------------
def _import(type_name: str):
    module, _, qualname = type_name.partition(":")
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def column_values(table: pa.Table, leaf: Leaf, count: int, m: int):
    """A leaf's values for ``count`` snapshots of ``m`` rows: an array ``(count, m, *shape)`` (arrays),
    a list of dicts (row texts) or a list of values (scalars)."""
    if leaf.kind is LeafKind.ARRAY:
        dtype = np.dtype(leaf.dtype)
        block = np.empty((count * m, len(leaf.columns)), dtype)
        for k, column in enumerate(leaf.columns):
            block[:, k] = table.column(column).to_numpy(zero_copy_only=False)
        return block.reshape((count, m) + leaf.shape)
    if leaf.kind is LeafKind.ROW_TEXT:
        texts = table.column(leaf.columns[0]).to_pylist()
        return [{r: t for r, t in enumerate(texts[j * m : (j + 1) * m]) if t is not None} for j in range(count)]
    if leaf.kind is LeafKind.SCALAR:
        values = table.column(leaf.columns[0]).to_pylist()
        cast = _scalar_cast(leaf)
        return [cast(values[j * m]) for j in range(count)]
    return [None] * count


def _scalar_cast(leaf: Leaf):
    if leaf.dtype.startswith("enum:"):
        return _import(leaf.dtype.removeprefix("enum:"))
    return {"bool": bool, "int": int, "float": float, "str": str}[leaf.dtype]


def decode_records(table: pa.Table, layout: TableLayout) -> dict[int, tuple]:
    """A records table's rows (in ``(frame, seq)`` order) → frame → the tuple of records it held (``{}`` when a
    field of the record could not be recorded: :attr:`TableLayout.complete`)."""
    if not layout.complete:
        return {}
    frames = table.column("frame").to_pylist()
    columns = {leaf.path: (table.column(leaf.columns[0]).to_pylist(), _scalar_cast(leaf)) for leaf in layout.leaves}
    out: dict[int, list] = {}
    plan = build_plan(layout)
    for j, frame in enumerate(frames):

        def value_of(path: tuple[str, ...], j: int = j):
            got, cast = columns[path]
            return None if got[j] is None else cast(got[j])

        out.setdefault(frame, []).append(_build(plan, value_of))
    return {frame: tuple(items) for frame, items in out.items()}


def decode(table: pa.Table, layout: TableLayout, count: int) -> list:
    """``count`` snapshots' worth of ``layout``'s rows (in order) → the table's objects, one per snapshot.

    For the truth table each object is a dict of the snapshot's own fields (``states``, ``status``,
    ``crash_reasons``); for the others the dataclass the field held, rebuilt with the same types (``None``
    when a field of it could not be recorded: :attr:`TableLayout.complete`)."""
    m = len(table) // count if count else 0
    if count and m * count != len(table):
        raise LayoutError(f"{layout.name}: {len(table)} rows are not {count} snapshots of whole rows")
    values = {leaf.path: column_values(table, leaf, count, m) for leaf in layout.leaves}
    complete = layout.complete
    plan = build_plan(layout) if layout.nodes and complete else None
    out = []
    for j in range(count):

        def value_of(path: tuple[str, ...], j: int = j):
            got = values[path]
            item = got[j]
            return np.array(item) if isinstance(got, np.ndarray) else item

        if not layout.nodes:  # the truth table: the snapshot's own fields
            out.append({leaf.path[0]: value_of(leaf.path) for leaf in layout.leaves})
        elif plan is not None:
            out.append(_build(plan, value_of))
        else:
            out.append(None)
    return out


@dataclass(frozen=True)
class _BuildPlan:
    """How to rebuild one dataclass of a layout: its type, and per field a nested plan or the leaf's path.

    Made once per decoded table (:func:`build_plan`), not per row: looking the layout's nodes up and importing
    their types for every snapshot was about half of a replay block's decode."""

    make: Callable[..., object]
    fields: tuple[tuple[str, _BuildPlan | tuple[str, ...]], ...]


def build_plan(layout: TableLayout, path: tuple[str, ...] = ()) -> _BuildPlan:
    """The :class:`_BuildPlan` of ``layout``'s dataclass at ``path`` (the root: the field's own object)."""
    by_path = {node.path: node for node in layout.nodes}

    def plan(at: tuple[str, ...]) -> _BuildPlan:
        node = by_path[at]
        return _BuildPlan(
            _import(node.type_name),
            tuple((name, plan(at + (name,)) if at + (name,) in by_path else at + (name,)) for name in node.fields),
        )

    return plan(path)


def _build(plan: _BuildPlan, value_of):
    return plan.make(
        **{name: _build(sub, value_of) if isinstance(sub, _BuildPlan) else value_of(sub) for name, sub in plan.fields}
    )
