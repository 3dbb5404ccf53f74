"""``/api/nodes/{node_id}/camera``: a node's camera frame as PNG, and its labels as JSON beside it.

Rendered on request from the latest snapshot (``Runtime.camera_frame``; one render per
camera period, however many clients ask; in the camera process, never in this one).
The PNG's headers say which frame it is
(``X-IMFlySim-Frame``, ``X-IMFlySim-Camera-Frame``, ``X-IMFlySim-Time-S``); ``/labels``
answers for the same frame while its camera period lasts, and with ``camera_frame=N``
refuses (409) once that frame is gone, so an image and its labels always belong
together. Handlers are plain ``def``: a render runs in the thread pool, never on the
event loop.

``WS /api/nodes/{node_id}/camera/stream?kind=eo|ir&hz=…&image=…&encoding=png|jpeg`` streams the node's
frames: for each new camera frame (never the same one twice; at most ``hz`` a second, at most the camera's own
rate) a JSON text message (``"type": "frame"``, the labels body, ``image``, ``encoding``, ``bytes``) and then the
image as one binary message. The checks are the REST route's, at the handshake (404, 403, 400, before the
socket is accepted); the caller's token is resolved again before every frame, so a stream of a camp the token no
longer reaches is closed (1008). Rendering runs in the thread pool, the drawing in the camera process.
See docs/camera.md.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from typing import Annotated

import anyio
from fastapi import APIRouter, Query, WebSocket
from fastapi.responses import Response

from imflysim.api.auth import CREDENTIAL_KEY, GuardedRoute, Observer, policy_of
from imflysim.api.deps import RuntimeDep, visible_node_index
from imflysim.api.errors import responses
from imflysim.api.websocket_session import run_until_either_ends, watch_client
from imflysim.camera.capture import ImageEncoding, ImageKind
from imflysim.camera.service import CachedFrame, camera_of
from imflysim.errors import (
    CameraUnavailable,
    Forbidden,
    IMFlySimError,
    NotAuthenticated,
    NotFoundError,
    SimStateError,
)
from imflysim.schema.camera import CameraFrameLabels, CameraKind

router = APIRouter(prefix="/nodes", tags=["camera"], route_class=GuardedRoute)
log = logging.getLogger(__name__)

STREAM_HZ_DEFAULT = 5.0
"""A camera stream's default rate (frames per second of wall time)."""
STREAM_HZ_MAX = 30.0
"""The most a camera stream sends per second (and never more than the camera's own frame rate)."""
"""What a send to a client that went away can raise (Starlette, uvicorn, websockets)."""

KindQuery = Annotated[CameraKind, Query(description="Which of the node's cameras: `eo` (visible) or `ir` (thermal)")]


def _check_camp(caller, runtime, node_id: str) -> None:
    """A camp's caller sees its camp's cameras only (an unknown node is the camera service's 404)."""
    snap = runtime.runner.latest
    try:
        camp = snap.nodes[snap.index_of(node_id)].camp
    except KeyError:
        return
    if not caller.may_see(camp):
        raise Forbidden(f"node {node_id!r} belongs to another camp")


def _check_image(kind: CameraKind, image: ImageKind, encoding: ImageEncoding = ImageEncoding.PNG) -> None:
    if image is ImageKind.RADIOMETRIC and kind is not CameraKind.IR:
        raise IMFlySimError(f"image=radiometric needs kind=ir (an {kind.value} camera measures no temperature)")
    if encoding is ImageEncoding.JPEG and image is not ImageKind.PREVIEW:
        raise IMFlySimError(f"encoding=jpeg carries the 8-bit preview only, not image={image.value} (use png)")


def _headers(frame: CachedFrame) -> dict[str, str]:
    d = frame.describe
    return {
        "X-IMFlySim-Frame": str(d["frame"]),
        "X-IMFlySim-Camera-Frame": str(d["camera_frame"]),
        "X-IMFlySim-Time-S": repr(d["time_s"]),
        "Cache-Control": "no-store",
    }


@router.get(
    "/{node_id}/camera",
    summary="A node's camera frame as PNG (rendered from the latest snapshot)",
    response_class=Response,
    responses={
        200: {
            "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
            "description": "8-bit RGB (eo) or grey (ir preview); 16-bit grey for `radiometric` "
            "(centikelvin) and `depth` (decimetres)",
        },
        **responses(NotFoundError, IMFlySimError, Forbidden, CameraUnavailable),
    },
)
def get_camera_image(
    node_id: str,
    caller: Observer,
    runtime: RuntimeDep,
    kind: KindQuery,
    image: Annotated[
        ImageKind,
        Query(description="`preview` (what a person sees), `radiometric` (ir: temperatures), `depth` (range)"),
    ] = ImageKind.PREVIEW,
) -> Response:
    _check_camp(caller, runtime, node_id)
    _check_image(kind, image)
    frame = runtime.camera_frame(node_id, kind, image)
    return Response(frame.png[image], media_type="image/png", headers=_headers(frame))


@router.get(
    "/{node_id}/camera/labels",
    summary="The labels of a node's camera frame (vehicles seen, boxes, ids, camps)",
    response_model=CameraFrameLabels,
    responses=responses(NotFoundError, SimStateError, Forbidden, CameraUnavailable),
)
def get_camera_labels(
    node_id: str,
    caller: Observer,
    runtime: RuntimeDep,
    kind: KindQuery,
    camera_frame: Annotated[
        int | None, Query(ge=0, description="The `X-IMFlySim-Camera-Frame` of a PNG: its labels, or 409")
    ] = None,
) -> CameraFrameLabels:
    _check_camp(caller, runtime, node_id)
    frame = runtime.camera_frame(node_id, kind)
    if camera_frame is not None and camera_frame != frame.camera_frame:
        cached = runtime.cameras.cached(node_id, kind)
        if cached is None or cached.camera_frame != camera_frame:
            raise SimStateError(
                f"camera frame {camera_frame} of {node_id!r} ({kind.value}) is gone; the newest is "
                f"{frame.camera_frame} (ask for the PNG and its labels within one camera period)"
            )
        frame = cached
    return CameraFrameLabels.model_validate(frame.describe)


def _still_allowed(ws: WebSocket, camp: str) -> None:
    """The stream's token resolved again (the access tokens can change while it runs)."""
    caller = policy_of(ws).resolve(ws.scope.get(CREDENTIAL_KEY))
    if caller is None:
        raise NotAuthenticated("the access tokens changed and this stream's token is no longer valid")
    if not caller.may_see(camp):
        raise Forbidden("this stream's token no longer reaches the node's camp")


async def _send_frames(
    ws: WebSocket,
    runtime,
    node_id: str,
    camp: str,
    kind: CameraKind,
    image: ImageKind,
    encoding: ImageEncoding,
    period_s: float,
) -> None:
    jpeg = encoding is ImageEncoding.JPEG
    last: tuple[int, int] | None = None
    while True:
        started = time.monotonic()
        _still_allowed(ws, camp)
        frame = await anyio.to_thread.run_sync(runtime.camera_frame, node_id, kind, None if jpeg else image, jpeg)
        if (frame.run, frame.camera_frame) != last:
            last = (frame.run, frame.camera_frame)
            data = frame.jpeg if jpeg else frame.png[image]
            assert data is not None, "the camera service encoded what was asked"
            header = {"type": "frame", **frame.describe, "image": image.value, "encoding": encoding.value}
            await ws.send_text(json.dumps({**header, "bytes": len(data)}))
            await ws.send_bytes(data)
        await asyncio.sleep(max(0.0, period_s - (time.monotonic() - started)))


@router.websocket("/{node_id}/camera/stream", name="camera_stream")
async def camera_stream(
    ws: WebSocket,
    node_id: str,
    caller: Observer,
    runtime: RuntimeDep,
    kind: KindQuery,
    hz: Annotated[
        float,
        Query(
            gt=0,
            allow_inf_nan=False,
            description=f"Frames per second, at most {STREAM_HZ_MAX:g} and the camera's own rate",
        ),
    ] = STREAM_HZ_DEFAULT,
    image: Annotated[ImageKind, Query(description="`preview`, `radiometric` (ir) or `depth`")] = ImageKind.PREVIEW,
    encoding: Annotated[ImageEncoding, Query(description="`png`, or `jpeg` (the preview only)")] = ImageEncoding.PNG,
) -> None:
    """A node's camera frames as they come: a JSON labels message, then the image (see the module docstring)."""
    snapshot = runtime.runner.latest
    index = visible_node_index(caller, snapshot, node_id)  # 404 / 403 at the handshake
    _, spec = camera_of(runtime.runner.scenario, snapshot, node_id, kind)  # 404: no such camera
    _check_image(kind, image, encoding)
    period_s = 1.0 / min(hz, STREAM_HZ_MAX, spec.frame_rate_hz)
    camp = snapshot.nodes[index].camp
    slots = ws.app.state.camera_slots
    client = ws.client.host if ws.client else "unknown"
    slots.take(client)  # TooMany: refused, 429
    try:
        await ws.accept()
        await run_until_either_ends(
            ws,
            [
                lambda: _send_frames(ws, runtime, node_id, camp, kind, image, encoding, period_s),
                lambda: watch_client(ws, "/api/nodes/{node_id}/camera/stream"),
            ],
            f"camera stream of {node_id}",
        )
    finally:
        slots.give_back(client)
