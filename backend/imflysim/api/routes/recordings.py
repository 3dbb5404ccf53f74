"""``/api/recordings``: the server's run folders, listed, and each downloadable as a zip.

The listing reads each folder's manifest (``recording/run.py``): a run being written
now is ``recording``, one whose writer stopped without closing it ``interrupted``
(its files are readable all the same). The zip holds the folder as it is on disk at
the moment of the request — for a run still recording, its segments so far — and is
built while it is sent (nothing is staged): Parquet files are stored as they are
(already compressed), everything else deflated. Who may: any token lists (names,
scenarios, sizes: no camp's data); a recording holds every camp's truth, so only the
referee/admin downloads one.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterator
from pathlib import Path

from fastapi import APIRouter
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse

from imflysim.api.auth import Admin, GuardedRoute, Observer
from imflysim.api.deps import RuntimeDep
from imflysim.api.errors import responses
from imflysim.errors import NotFoundError
from imflysim.recording import run
from imflysim.schema.api import RecordingList, RecordingSummary

router = APIRouter(prefix="/recordings", tags=["recordings"], route_class=GuardedRoute)

RUN_NAME = PathParam(
    max_length=128,
    pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$",
    description="A run folder's name from `GET /api/recordings`",
)
ZIP_CHUNK_BYTES = 1 << 20


def _summary(s: run.RunSummary) -> RecordingSummary:
    return RecordingSummary(
        name=s.name,
        scenario=s.scenario,
        seed=s.seed,
        state=s.state.value,
        started_unix_s=s.started_unix_s,
        ended_unix_s=s.ended_unix_s,
        duration_s=s.duration_s,
        node_count=s.node_count,
        size_bytes=s.size_bytes,
        tlog=s.tlog,
    )


def _active(runtime) -> set[Path]:
    return runtime.recorder.active_runs if runtime.recorder is not None else set()


@router.get("", summary="The server's recorded runs, newest first", response_model=RecordingList)
def list_recordings(caller: Observer, runtime: RuntimeDep) -> RecordingList:
    root = runtime.recordings_root
    runs = [] if root is None else run.list_runs(Path(root), _active(runtime))
    return RecordingList(recording=runtime.recorder is not None, runs=[_summary(r) for r in runs])


class _Pipe:
    """A write-only file object whose bytes the zip writer hands over in chunks (``zipfile`` streams to
    unseekable files with data descriptors)."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.size = 0

    def write(self, data) -> int:
        self.parts.append(bytes(data))
        self.size += len(data)
        return len(data)

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data, self.parts, self.size = b"".join(self.parts), [], 0
        return data


def zip_stream(folder: Path) -> Iterator[bytes]:
    """The zip of ``folder`` (its name as the top directory), chunk by chunk."""
    pipe = _Pipe()
    with zipfile.ZipFile(pipe, "w", allowZip64=True) as archive:
        for dirpath, dirs, files in os.walk(folder):
            dirs.sort()
            for name in sorted(files):
                if name.endswith(".tmp"):
                    continue  # a file being written right now (it is renamed into place when whole)
                path = Path(dirpath) / name
                arcname = f"{folder.name}/{path.relative_to(folder).as_posix()}"
                kind = zipfile.ZIP_STORED if name.endswith(".parquet") else zipfile.ZIP_DEFLATED
                try:
                    source = open(path, "rb")  # noqa: SIM115
                except FileNotFoundError:  # compacted away since the listing: its rows are in a chunk now
                    continue
                with source, archive.open(_info(path, arcname, kind), "w", force_zip64=True) as out:
                    while chunk := source.read(ZIP_CHUNK_BYTES):
                        out.write(chunk)
                        if pipe.size >= ZIP_CHUNK_BYTES:
                            yield pipe.take()
    yield pipe.take()


def _info(path: Path, arcname: str, kind: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo.from_file(path, arcname)
    info.compress_type = kind
    return info


@router.get(
    "/{name}/zip",
    summary="Download a recorded run as a zip (admin)",
    responses={
        **responses(NotFoundError),
        200: {
            "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
            "description": "The run folder, zipped",
        },
    },
    response_class=StreamingResponse,
)
def download_recording(caller: Admin, runtime: RuntimeDep, name: str = RUN_NAME) -> StreamingResponse:
    root = runtime.recordings_root
    if root is None:
        raise NotFoundError("this server records nothing (start it with imflysim serve --record)")
    folder = run.find_run(Path(root), name)
    return StreamingResponse(
        zip_stream(folder),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{name}.zip"'},
    )
