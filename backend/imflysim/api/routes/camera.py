"""``/api/nodes/{node_id}/camera``: a node's camera frame as PNG, and its labels as JSON beside it.

Rendered on request from the latest snapshot (``Runtime.camera_frame``; one render per
camera period, however many clients ask; in the camera process, never in this one).
The PNG's headers say which frame it is
(``X-IMFlySim-Frame``, ``X-IMFlySim-Camera-Frame``, ``X-IMFlySim-Time-S``); ``/labels``
answers for the same frame while its camera period lasts, and with ``camera_frame=N``
refuses (409) once that frame is gone, so an image and its labels always belong
together. Handlers are plain ``def``: a render runs in the thread pool, never on the
event loop. See docs/camera.md.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response

from imflysim.api.auth import GuardedRoute, Observer
from imflysim.api.deps import RuntimeDep
from imflysim.api.errors import responses
from imflysim.camera.capture import ImageKind
from imflysim.camera.service import CachedFrame
from imflysim.errors import CameraUnavailable, Forbidden, IMFlySimError, NotFoundError, SimStateError
from imflysim.schema.camera import CameraFrameLabels, CameraKind

router = APIRouter(prefix="/nodes", tags=["camera"], route_class=GuardedRoute)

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
    if image is ImageKind.RADIOMETRIC and kind is not CameraKind.IR:
        raise IMFlySimError(f"image=radiometric needs kind=ir (an {kind.value} camera measures no temperature)")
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
