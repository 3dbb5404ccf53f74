"""Datasets from a run folder: Parquet, CSV or HDF5, with a choice of nodes and fields.

Every table of the run (truth, autopilot status, whatever else the snapshots carried,
the snapshot index and the events) is written in long format — one row per node per
snapshot, with ``frame``, ``time_s``, ``node`` (index) and ``node_id`` first — as

- ``parquet``: ``<out>/<table>.parquet`` (zstd; the run's manifest in the file metadata);
- ``csv``: ``<out>/<table>.csv`` (a header line, then rows; empty cells for nulls);
- ``hdf5``: ``<out>/<run>.h5``, one group per table, one compressed dataset per column
  (text as UTF-8 strings), the manifest and the scenario as attributes of the root.

``nodes`` selects node ids (shell patterns: ``blue-*``), ``fields`` columns (the index
columns always come along; a table without any of the chosen fields is left out).
Names that match nothing are an :class:`ExportError` naming them and what exists,
before anything is written. Tables are read in batches (row-group by row-group), so
memory stays bounded and ``progress`` (a tqdm bar on stderr) advances by rows.
``ulog`` (``recording/ulog.py``) writes a PX4 ULog per node instead.
"""

from __future__ import annotations

import enum
import fnmatch
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from imflysim.errors import IMFlySimError
from imflysim.recording import run, segments

BATCH_ROWS = 256 * 1024
INDEX_COLUMNS = ("frame", "time_s", "node", "node_id")


class ExportFormat(str, enum.Enum):
    PARQUET = "parquet"
    CSV = "csv"
    HDF5 = "hdf5"
    ULOG = "ulog"


class ExportError(IMFlySimError):
    """Nothing was exported: an unknown node or field, or an output that would overwrite something."""


def run_tables(run_dir: Path, manifest: run.Manifest) -> list[str]:
    """The run's tables on disk, in a fixed order: the snapshot tables, then the index and the events."""
    names = [t.name for t in manifest.layouts.tables] + [run.SNAPSHOTS, run.EVENTS]
    return [n for n in names if segments.table_files(run_dir, n)]


def select_nodes(manifest: run.Manifest, patterns: Sequence[str] | None) -> list[int]:
    """Node indices whose ids match ``patterns`` (all nodes for ``None``)."""
    if not patterns:
        return [n.index for n in manifest.nodes]
    ids = [n.node_id for n in manifest.nodes]
    chosen: set[int] = set()
    unknown = []
    for pattern in patterns:
        hits = [k for k, node_id in enumerate(ids) if fnmatch.fnmatchcase(node_id, pattern)]
        if not hits:
            unknown.append(pattern)
        chosen.update(hits)
    if unknown:
        raise ExportError(
            f"--nodes: no node matches {', '.join(map(repr, unknown))}; the run's nodes: {', '.join(ids)}"
        )
    return sorted(manifest.nodes[k].index for k in chosen)


class Plan:
    """What an export reads: per table, its files and the columns to keep."""

    def __init__(self, run_dir: Path, fields: Sequence[str] | None, nodes: Sequence[str] | None):
        self.run_dir = Path(run_dir)
        self.manifest = run.read_manifest(self.run_dir)
        self.node_indices = select_nodes(self.manifest, nodes)
        self.node_ids = pa.array([n.node_id for n in self.manifest.nodes], pa.string())
        self.tables: dict[str, tuple[list[Path], list[str]]] = {}
        available: dict[str, list[str]] = {}
        for name in run_tables(self.run_dir, self.manifest):
            files = segments.table_files(self.run_dir, name)
            available[name] = pq.read_schema(files[0]).names
        wanted = set(fields or ())
        known = {c for cols in available.values() for c in cols}
        unknown = sorted(wanted - known - set(INDEX_COLUMNS))
        if unknown:
            listing = "; ".join(
                f"{t}: {', '.join(c for c in cols if c not in INDEX_COLUMNS)}" for t, cols in available.items()
            )
            raise ExportError(
                f"--fields: no column {', '.join(map(repr, unknown))} in the run; columns by table: {listing}"
            )
        for name, cols in available.items():
            keep = [c for c in cols if c in INDEX_COLUMNS or not wanted or c in wanted]
            if wanted and not any(c in wanted for c in keep):
                continue
            self.tables[name] = (segments.table_files(self.run_dir, name), keep)

    def _dataset(self, name: str) -> tuple[ds.Dataset, object]:
        """Table ``name`` as a dataset, and the filter that keeps the selected nodes' rows (``None``: all)."""
        dataset = ds.dataset([str(f) for f in self.tables[name][0]], format="parquet")
        if "node" not in dataset.schema.names or len(self.node_indices) == len(self.manifest.nodes):
            return dataset, None
        selected = pc.field("node").isin(pa.array(self.node_indices, pa.int32()))
        # the events table's rows without a node (-1: run control, console actions) always stay
        return dataset, (selected | (pc.field("node") == -1)) if name == run.EVENTS else selected

    def rows(self, name: str) -> int:
        """Rows of table ``name`` the export writes (the progress bar's total)."""
        dataset, wanted = self._dataset(name)
        return dataset.count_rows(filter=wanted)

    def adds_node_ids(self, name: str) -> bool:
        """Whether the export adds ``node_id`` to table ``name`` (from ``node``; the events carry their own)."""
        names = pq.read_schema(self.tables[name][0][0]).names
        return "node" in names and "node_id" not in names

    def batches(self, name: str, with_ids: bool = True):
        """Record batches of table ``name``: the selected nodes' rows and the kept columns, ``node_id`` added
        (``with_ids=False``: left out, for a writer that makes it itself)."""
        keep = self.tables[name][1]
        dataset, wanted_filter = self._dataset(name)
        has_node = "node" in dataset.schema.names
        columns = [c for c in keep if c != "node_id"]
        scanner = dataset.scanner(columns=columns, filter=wanted_filter, batch_size=BATCH_ROWS)
        add_ids = with_ids and has_node and "node_id" not in dataset.schema.names
        for batch in scanner.to_batches():
            if batch.num_rows == 0:
                continue
            if add_ids:  # node_id right after node
                at = batch.schema.names.index("node") + 1
                arrays, names = list(batch.columns), list(batch.schema.names)
                arrays.insert(at, pc.take(self.node_ids, batch.column("node")))
                names.insert(at, "node_id")
                batch = pa.RecordBatch.from_arrays(arrays, names=names)
            yield batch, batch.num_rows


def _check_out(targets: list[Path], overwrite: bool) -> None:
    existing = [p for p in targets if p.exists()]
    if existing and not overwrite:
        raise ExportError(f"{existing[0]} exists already (pass --overwrite to replace it)")


def export_run(
    run_dir: str | Path,
    out: str | Path,
    fmt: ExportFormat | str = ExportFormat.PARQUET,
    nodes: Sequence[str] | None = None,
    fields: Sequence[str] | None = None,
    progress: bool = False,
    overwrite: bool = False,
) -> list[Path]:
    """Write the dataset (see module docstring); the files written."""
    fmt = ExportFormat(fmt)
    run_dir, out = Path(run_dir), Path(out)
    if fmt is ExportFormat.ULOG:
        from imflysim.recording.ulog import export_ulogs

        return export_ulogs(run_dir, out, nodes, progress=progress, overwrite=overwrite)
    plan = Plan(run_dir, fields, nodes)
    if fmt is ExportFormat.HDF5:
        targets = [out / f"{plan.manifest.name}.h5"]
    else:
        targets = [out / f"{name}.{'parquet' if fmt is ExportFormat.PARQUET else 'csv'}" for name in plan.tables]
    _check_out(targets, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=sum(plan.rows(n) for n in plan.tables),
            unit=" rows",
            unit_scale=True,
            file=sys.stderr,
            desc=f"export {fmt.value}",
        )
    try:
        if fmt is ExportFormat.HDF5:
            _write_hdf5(plan, targets[0], bar)
        else:
            for name, target in zip(plan.tables, targets):
                _write_table(plan, name, target, fmt, bar)
    finally:
        if bar is not None:
            bar.close()
    return targets


def _advance(bar, got: int) -> None:
    if bar is not None:
        bar.update(got)


def _write_table(plan: Plan, name: str, target: Path, fmt: ExportFormat, bar) -> None:
    if fmt is ExportFormat.CSV:
        _write_csv(plan, name, target, bar)
        return
    tmp = target.with_name(target.name + ".tmp")
    writer = None
    meta = {b"imflysim": json.dumps(plan.manifest.to_json()).encode()}
    try:
        for batch, got in plan.batches(name):
            if writer is None:
                writer = pq.ParquetWriter(tmp, batch.schema.with_metadata(meta), compression=segments.COMPRESSION)
            writer.write_batch(batch.replace_schema_metadata(meta))
            _advance(bar, got)
    finally:
        if writer is not None:
            writer.close()
    if writer is None:  # no rows for these nodes: an empty file with the schema still says what the table holds
        pq.write_table(_empty(plan, name).replace_schema_metadata(meta), tmp)
    tmp.replace(target)
    if bar is not None:
        bar.set_postfix_str(target.name)


def _empty(plan: Plan, name: str) -> pa.Table:
    files, keep = plan.tables[name]
    schema = pq.read_schema(files[0])
    return schema.empty_table().select([c for c in keep if c in schema.names])


def _polars(data: pa.RecordBatch | pa.Table):
    """``data`` as a polars DataFrame (the columns' buffers are shared, not copied)."""
    import polars as pl

    frame = pl.from_arrow(data)
    if not isinstance(frame, pl.DataFrame):  # a single column comes back as a Series
        frame = frame.to_frame()
    return frame


def _write_csv(plan: Plan, name: str, target: Path, bar) -> None:
    """Table ``name`` as CSV, a batch at a time, through polars' writer (doubles in their shortest text that reads
    back exactly, at less than half the CPU of pyarrow's writer: docs/benchmarks.md §12). Quoting where
    needed (RFC 4180); a null is an empty cell; a double always has a point or an exponent (``0.0``), so a reader
    takes the column as doubles."""
    tmp = target.with_name(target.name + ".tmp")
    header = True
    with open(tmp, "wb") as out:
        for batch, got in plan.batches(name):
            _polars(batch).write_csv(out, include_header=header, quote_style="necessary")
            header = False
            _advance(bar, got)
        if header:  # no rows for these nodes: the header still says what the table holds
            _polars(_empty(plan, name)).write_csv(out, include_header=True, quote_style="necessary")
    tmp.replace(target)
    if bar is not None:
        bar.set_postfix_str(target.name)


def _hdf5_values(array: pa.Array, text) -> tuple[np.ndarray, object]:
    """A batch's column as what h5py writes (no per-row Python): numbers as they are, text as UTF-8 objects."""
    if pa.types.is_string(array.type) or pa.types.is_large_string(array.type):
        return pc.fill_null(array, "").to_numpy(zero_copy_only=False), text
    values = array.to_numpy(zero_copy_only=False)
    return values, values.dtype


def _write_hdf5(plan: Plan, target: Path, bar) -> None:
    """One group per table, one dataset per column, each created at the table's full length (chunked, gzip-1 with
    shuffle) and filled a batch at a time. ``node_id`` is fixed-length UTF-8, built from the run's few ids by index
    (a variable-length string per row costs HDF5 a heap object each); other text is variable-length UTF-8."""
    import h5py

    tmp = target.with_name(target.name + ".tmp")
    text = h5py.string_dtype("utf-8")
    encoded = [n.node_id.encode() for n in plan.manifest.nodes]
    id_dtype = h5py.string_dtype("utf-8", max(1, max((len(e) for e in encoded), default=1)))
    ids = np.array(encoded, dtype=id_dtype)
    with h5py.File(tmp, "w") as f:
        f.attrs["imflysim_manifest"] = json.dumps(plan.manifest.to_json())
        scenario = plan.run_dir / run.SCENARIO_FILE
        if scenario.is_file():
            f.attrs["scenario_yaml"] = scenario.read_text()
        for name in plan.tables:
            group = f.create_group(name)
            total = plan.rows(name)
            adds_ids = plan.adds_node_ids(name)
            datasets: dict[str, h5py.Dataset] = {}
            size = 0
            for batch, got in plan.batches(name, with_ids=False):
                names, arrays = list(batch.schema.names), list(batch.columns)
                if adds_ids:  # node_id right after node, as the other formats have it
                    at = names.index("node") + 1
                    names.insert(at, "node_id")
                    arrays.insert(at, None)
                for column, array in zip(names, arrays):
                    if array is None:
                        values, dtype = ids[batch.column("node").to_numpy()], id_dtype
                    else:
                        values, dtype = _hdf5_values(array, text)
                    ds_ = datasets.get(column)
                    if ds_ is None:
                        ds_ = group.create_dataset(
                            column,
                            shape=(total,),
                            dtype=dtype,
                            chunks=(max(1, min(total, 64 * 1024)),),
                            compression="gzip",
                            compression_opts=1,
                            shuffle=True,
                        )
                        datasets[column] = ds_
                    ds_[size : size + got] = values
                size += got
                _advance(bar, got)
            group.attrs["rows"] = size
    tmp.replace(target)
