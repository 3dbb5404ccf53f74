"""Parquet streams that survive a ``kill -9``: one file per flushed segment, compacted, merged on close.

A Parquet file is readable only once its footer is written, so a file kept open for a
whole run is lost entire when the process is killed. A :class:`SegmentWriter` writes
each flush (at most :data:`~imflysim.recording.recorder.FLUSH_S` of rows) as a complete
file of its own under ``<run>/<table>/``: written to ``*.tmp`` and renamed, so every
``seg-*.parquet`` there is whole whatever moment the process dies at. To keep the file
count bounded, every :data:`COMPACT_SEGMENTS` segments are rewritten as one
``chunk-<first>-<last>.parquet`` (renamed into place, then the segments it covers are
deleted; a reader ignores segments a chunk covers, so a kill between the two steps
double-counts nothing). Compaction rewrites a minute of rows, seconds of work on a
loaded machine, so it runs on a :class:`Compactor` thread of its own: the next
segments keep coming every flush meanwhile. On close the chunks and segments become one
``<run>/<table>.parquet`` (row groups of :data:`ROW_GROUP_ROWS`), and the directory
goes.

:func:`table_files` lists what a reader should read, in order, for either shape, and
:func:`read_table` reads it; both accept a run that was killed while recording.
"""

from __future__ import annotations

import logging
import os
import queue
import re
import threading
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

log = logging.getLogger(__name__)

COMPRESSION = "zstd"
COMPACT_SEGMENTS = 120
"""Segments per chunk (a minute at the recorder's 0.5 s flushes)."""
ROW_GROUP_ROWS = 256 * 1024
"""Row groups of compacted and merged files (segments hold one flush each)."""
_SEGMENT = re.compile(r"^seg-(\d{8})\.parquet$")
_CHUNK = re.compile(r"^chunk-(\d{8})-(\d{8})\.parquet$")


def _write_atomic(table: pa.Table, path: Path, row_group_rows: int | None = None) -> None:
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp, compression=COMPRESSION, row_group_size=row_group_rows)
    os.replace(tmp, path)


def table_files(run_dir: Path, name: str) -> list[Path]:
    """The files holding table ``name`` of the run at ``run_dir``, in row order (none: ``[]``)."""
    merged = run_dir / f"{name}.parquet"
    if merged.is_file():
        return [merged]
    folder = run_dir / name
    if not folder.is_dir():
        return []
    chunks: list[tuple[int, int, Path]] = []
    segments: list[tuple[int, Path]] = []
    for path in folder.iterdir():
        if m := _CHUNK.match(path.name):
            chunks.append((int(m[1]), int(m[2]), path))
        elif m := _SEGMENT.match(path.name):
            segments.append((int(m[1]), path))
    covered = [(a, b) for a, b, _ in chunks]
    parts = [(a, p) for a, _, p in chunks]
    parts += [(k, p) for k, p in segments if not any(a <= k <= b for a, b in covered)]
    return [p for _, p in sorted(parts)]


def read_table(run_dir: Path, name: str, columns: list[str] | None = None) -> pa.Table | None:
    """Table ``name`` of a run, whole (``None`` when the run has no rows of it). A run being recorded is read as
    it stands: a segment compacted away between the listing and the read makes it list again."""
    for attempt in range(3):
        files = table_files(run_dir, name)
        if not files:
            return None
        try:
            parts = [pq.read_table(p, columns=columns) for p in files]
        except FileNotFoundError:
            if attempt == 2:
                raise
            continue
        return pa.concat_tables(parts) if len(parts) > 1 else parts[0]
    return None


def compact(folder: Path, numbers: list[int]) -> None:
    """Rewrite segments ``numbers`` of ``folder`` as one chunk (renamed into place), then delete them."""
    first, last = numbers[0], numbers[-1]
    paths = [folder / f"seg-{k:08d}.parquet" for k in numbers]
    parts = [pq.read_table(p) for p in paths]
    schema = parts[0].schema
    table = pa.concat_tables([p if p.schema.equals(schema) else p.cast(schema) for p in parts])
    _write_atomic(table, folder / f"chunk-{first:08d}-{last:08d}.parquet", ROW_GROUP_ROWS)
    for p in paths:
        p.unlink(missing_ok=True)


class Compactor:
    """A thread that rewrites files in the background, one job at a time, in order (see module docstring):
    compactions, and the recorder's merge of a finished run."""

    def __init__(self):
        self._jobs: queue.Queue = queue.Queue()
        self.error: str | None = None
        self._thread = threading.Thread(target=self._loop, name="imflysim-compactor", daemon=True)
        self._thread.start()

    def submit(self, job) -> None:
        """Run ``job()`` after the jobs submitted before it."""
        self._jobs.put(job)

    def wait(self) -> None:
        """Until every job submitted so far is done."""
        self._jobs.join()

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join()

    def _loop(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                job()
            except Exception as exc:  # the segments stay: readable, only more files
                log.exception("background rewrite failed")
                self.error = f"{type(exc).__name__}: {exc}"
            finally:
                self._jobs.task_done()


class SegmentWriter:
    """One table's stream of segments (see module docstring). Used by one thread; compaction goes to
    ``compactor`` when given (else it runs inline)."""

    def __init__(self, run_dir: Path, name: str, compactor: Compactor | None = None):
        self.run_dir = run_dir
        self.name = name
        self.folder = run_dir / name
        self.folder.mkdir(parents=True, exist_ok=True)
        self.compactor = compactor
        self._next = 1
        self._pending: list[int] = []
        """Segment numbers not yet handed to compaction."""
        self.rows = 0
        self.schema: pa.Schema | None = None

    def write(self, table: pa.Table) -> None:
        """Write ``table`` as the next segment (a complete Parquet file), compacting when due."""
        if table.num_rows == 0:
            return
        if self.schema is None:
            self.schema = table.schema
        elif not table.schema.equals(self.schema):
            table = table.cast(self.schema)  # e.g. a text column that was all nulls in the first segment
        k = self._next
        self._next += 1
        _write_atomic(table, self.folder / f"seg-{k:08d}.parquet")
        self._pending.append(k)
        self.rows += table.num_rows
        if len(self._pending) >= COMPACT_SEGMENTS:
            self.compact()

    def compact(self) -> None:
        """Rewrite the pending segments as one chunk, then delete them (on the compactor, when there is one)."""
        if len(self._pending) < 2:
            return
        numbers, self._pending = self._pending, []
        if self.compactor is not None:
            folder = self.folder
            self.compactor.submit(lambda: compact(folder, numbers))
        else:
            compact(self.folder, numbers)

    def close(self) -> Path | None:
        """Merge everything into ``<run>/<table>.parquet`` and remove the segment folder; the merged path
        (``None``: no rows). Waits for the compactor's jobs first."""
        if self.compactor is not None:
            self.compactor.wait()
        return merge(self.run_dir, self.name)


def merge(run_dir: Path, name: str) -> Path | None:
    """Turn table ``name``'s segments and chunks into one file (also for a run that was killed)."""
    files = table_files(run_dir, name)
    folder = run_dir / name
    merged = run_dir / f"{name}.parquet"
    if files and files != [merged]:
        schema = pq.read_schema(files[0])
        tmp = merged.with_name(merged.name + ".tmp")
        with pq.ParquetWriter(tmp, schema, compression=COMPRESSION) as writer:
            for path in files:
                part = pq.read_table(path)
                writer.write_table(part if part.schema.equals(schema) else part.cast(schema), ROW_GROUP_ROWS)
        os.replace(tmp, merged)
    if folder.is_dir():
        for path in folder.iterdir():
            path.unlink(missing_ok=True)
        folder.rmdir()
    return merged if merged.is_file() else None
