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

import collections
import concurrent.futures
import enum
import fnmatch
import json
import os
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
HDF5_CHUNK_ROWS = 64 * 1024
"""Rows per HDF5 chunk (512 KiB of doubles)."""
HDF5_DEFLATE_LEVEL = 1
"""gzip (deflate) level the HDF5 datasets declare, after the shuffle filter (both built into every HDF5 library):
what HDF5 itself compresses with (the variable-length text); the other chunks are ISA-L's (:data:`ISAL_LEVEL`)."""
ISAL_LEVEL = 1
"""ISA-L's deflate level (0–3) for the chunks the export compresses itself (:func:`shuffle_and_deflate`)."""
HDF5_FIXED_TEXT_MAX_BYTES = 256
"""A text column whose longest value fits this many UTF-8 bytes is stored fixed-length (NUL-padded; a
variable-length string costs HDF5 a heap object per row); longer ones stay variable-length."""
HDF5_MAX_WORKERS = 4
"""Threads compressing HDF5 chunks (at most the machine's cores)."""
HDF5_PENDING_CHUNKS = 8
"""Compressed chunks a column may have queued before the export waits for the oldest."""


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

    def text_widths(self, name: str) -> dict[str, int]:
        """Per text column of table ``name``: the longest exported value's UTF-8 bytes (at least 1)."""
        keep = self.tables[name][1]
        dataset, wanted = self._dataset(name)
        texts = [f.name for f in dataset.schema if f.name in keep and _is_text(f.type)]
        if not texts:
            return {}
        table = dataset.to_table(columns=texts, filter=wanted)
        return {c: max(1, pc.max(pc.binary_length(table.column(c))).as_py() or 0) for c in texts}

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


def _is_text(type_: pa.DataType) -> bool:
    return pa.types.is_string(type_) or pa.types.is_large_string(type_)


def fixed_width_text(array: pa.Array, width: int) -> np.ndarray:
    """Arrow text as numpy fixed-width UTF-8 bytes (``S<width>``, NUL-padded, null as ""), straight from the
    array's offsets and bytes (no per-row Python). ``width`` must hold the longest value's bytes."""
    array = pc.fill_null(array, "")
    n = len(array)
    offset_type = np.int64 if pa.types.is_large_string(array.type) else np.int32
    offsets = np.frombuffer(array.buffers()[1], offset_type)[array.offset : array.offset + n + 1].astype(np.int64)
    out = np.zeros((n, width), np.uint8)
    lengths = np.diff(offsets)
    if lengths.any():
        if lengths.max() > width:
            raise ValueError(f"a text value of {int(lengths.max())} bytes does not fit {width}")
        data = np.frombuffer(array.buffers()[2], np.uint8)[offsets[0] : offsets[-1]]
        rows = np.repeat(np.arange(n), lengths)
        starts = np.repeat(offsets[:-1] - offsets[0], lengths)
        out[rows, np.arange(len(data)) - starts] = data
    return out.view(f"S{width}").ravel()


def _hdf5_values(array: pa.Array, text, width: int | None) -> tuple[np.ndarray, object]:
    """A batch's column as what h5py writes (no per-row Python): numbers as they are, text as fixed-width UTF-8
    bytes when the column has a ``width`` (:meth:`Plan.text_widths`), else as UTF-8 objects."""
    if _is_text(array.type):
        if width is not None:
            return fixed_width_text(array, width), h5py_fixed_text(width)
        return pc.fill_null(array, "").to_numpy(zero_copy_only=False), text
    values = array.to_numpy(zero_copy_only=False)
    return values, values.dtype


def h5py_fixed_text(width: int):
    """HDF5's fixed-length UTF-8 string of ``width`` bytes, as h5py names it."""
    import h5py

    return h5py.string_dtype("utf-8", width)


def shuffle_and_deflate(chunk: np.ndarray) -> bytes:
    """A whole chunk as HDF5's filter pipeline "shuffle, then deflate" stores it: the elements' bytes regrouped
    by position (every element's first byte, then every second byte… — H5Z_FILTER_SHUFFLE), then a zlib stream
    (H5Z_FILTER_DEFLATE's: a zlib header, deflate, adler32), made by ISA-L's deflate at its level
    :data:`ISAL_LEVEL` (python-isal: ≈ 9× less CPU than zlib's level 1 for ≈ 4 % more bytes, docs/benchmarks.md
    §12; any inflate reads it). Runs on a worker thread: the regrouping is a numpy copy, the deflate releases the
    GIL."""
    from isal import isal_zlib

    size = chunk.dtype.itemsize
    raw = np.ascontiguousarray(chunk).view(np.uint8)
    shuffled = raw if size == 1 else np.ascontiguousarray(raw.reshape(-1, size).T)
    return isal_zlib.compress(shuffled, ISAL_LEVEL)


class ChunkedColumn:
    """One dataset's rows, gathered into whole chunks that :func:`shuffle_and_deflate` compresses on a thread
    pool and :meth:`drain` writes in order as raw chunks (``write_direct_chunk``, the filters marked applied).
    The dataset declares the same pipeline (shuffle + gzip), so any HDF5 reader inflates them as its own. The
    last chunk is padded with zeros to the chunk's length (HDF5 stores edge chunks whole; the fill value is 0)."""

    def __init__(self, dataset, dtype: np.dtype, chunk_rows: int, pool: concurrent.futures.Executor):
        self.dataset = dataset
        self.chunk_rows = chunk_rows
        self._pool = pool
        self._buffer = np.empty(chunk_rows, dtype=dtype)
        self._filled = 0
        self._next_row = 0
        """The first row of the chunk being gathered."""
        self._pending: collections.deque[tuple[int, concurrent.futures.Future]] = collections.deque()

    def add(self, values: np.ndarray) -> None:
        at = 0
        while at < len(values):
            if self._filled == 0 and len(values) - at >= self.chunk_rows:  # a whole chunk of the batch: no copy
                self._pending.append(
                    (self._next_row, self._pool.submit(shuffle_and_deflate, values[at:][: self.chunk_rows]))
                )
                self._next_row += self.chunk_rows
                at += self.chunk_rows
                continue
            take = min(self.chunk_rows - self._filled, len(values) - at)
            self._buffer[self._filled : self._filled + take] = values[at : at + take]
            self._filled += take
            at += take
            if self._filled == self.chunk_rows:
                self._submit()

    def _submit(self) -> None:
        chunk, self._buffer = self._buffer, np.empty(self.chunk_rows, dtype=self._buffer.dtype)
        if self._filled < self.chunk_rows:
            chunk[self._filled :] = 0
        self._pending.append((self._next_row, self._pool.submit(shuffle_and_deflate, chunk)))
        self._next_row += self.chunk_rows
        self._filled = 0

    def drain(self, keep: int = 0) -> None:
        """Write the compressed chunks that are ready, in order; wait for the oldest while more than ``keep``
        are pending (bounds the memory the pool's results hold)."""
        while self._pending and (len(self._pending) > keep or self._pending[0][1].done()):
            row, future = self._pending.popleft()
            self.dataset.id.write_direct_chunk((row,), future.result(), 0)

    def finish(self) -> None:
        if self._filled:
            self._submit()
        self.drain()


def _write_hdf5(plan: Plan, target: Path, bar) -> None:
    """One group per table, one dataset per column, each created at the table's full length (chunked, gzip-1 with
    shuffle) and filled a batch at a time. Numbers and fixed-length text are gathered into whole chunks that a
    thread pool compresses while the next batches are read (:class:`ChunkedColumn`); variable-length text goes
    through h5py's own write. ``node_id`` is fixed-length UTF-8, built from the run's few ids by index; other text
    is fixed-length UTF-8 at its column's longest value (a variable-length string costs HDF5 a heap object per
    row) unless that exceeds :data:`HDF5_FIXED_TEXT_MAX_BYTES`, then variable-length UTF-8."""
    import h5py

    tmp = target.with_name(target.name + ".tmp")
    text = h5py.string_dtype("utf-8")
    encoded = [n.node_id.encode() for n in plan.manifest.nodes]
    id_dtype = h5py.string_dtype("utf-8", max(1, max((len(e) for e in encoded), default=1)))
    ids = np.array(encoded, dtype=id_dtype)
    workers = max(1, min(HDF5_MAX_WORKERS, os.cpu_count() or 1))
    with (
        h5py.File(tmp, "w") as f,
        concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="imflysim-hdf5-deflate") as pool,
    ):
        f.attrs["imflysim_manifest"] = json.dumps(plan.manifest.to_json())
        scenario = plan.run_dir / run.SCENARIO_FILE
        if scenario.is_file():
            f.attrs["scenario_yaml"] = scenario.read_text()
        for name in plan.tables:
            group = f.create_group(name)
            total = plan.rows(name)
            chunk_rows = max(1, min(total, HDF5_CHUNK_ROWS))
            adds_ids = plan.adds_node_ids(name)
            widths = {c: w for c, w in plan.text_widths(name).items() if w <= HDF5_FIXED_TEXT_MAX_BYTES}
            datasets: dict[str, h5py.Dataset] = {}
            chunked: dict[str, ChunkedColumn] = {}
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
                        values, dtype = _hdf5_values(array, text, widths.get(column))
                    ds_ = datasets.get(column)
                    if ds_ is None:
                        ds_ = group.create_dataset(
                            column,
                            shape=(total,),
                            dtype=dtype,
                            chunks=(chunk_rows,),
                            compression="gzip",
                            compression_opts=HDF5_DEFLATE_LEVEL,
                            shuffle=True,
                        )
                        datasets[column] = ds_
                        if values.dtype.kind in "biufS" and size == 0:  # raw chunks: fixed-size elements only
                            chunked[column] = ChunkedColumn(ds_, values.dtype, chunk_rows, pool)
                    writer = chunked.get(column)
                    if writer is not None:
                        writer.add(values)
                        writer.drain(keep=HDF5_PENDING_CHUNKS)
                    else:
                        ds_[size : size + got] = values
                size += got
                _advance(bar, got)
            for writer in chunked.values():
                writer.finish()
            group.attrs["rows"] = size
    tmp.replace(target)
