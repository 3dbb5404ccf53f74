"""The referee's picture-in-picture: the selected node's camera, in a small frame of the panel.

A **Camera** folder holds a choice — *off* (the default: nothing streams, nothing is rendered),
*EO* or *IR* — and, for the selected node (View → Node, or a click on a vehicle), a frame of the
console's camera page (``frontend/pip.html``: the same stream code as the console's camera pane,
``frontend/src/camera_stream.ts``): it opens ``WS /api/nodes/{id}/camera/stream`` and draws the JPEG
frames with the labels' boxes in the camps' colours and a line per vehicle. A new selection or kind
changes the frame's address, so the stream follows the selection. A node whose group carries no
camera of that kind says so in the folder (the camera service's words) and streams nothing.

The frame's address is the API server's: relative (``/console/pip.html``) when browsers reach the
referee through the API server (``/referee/``, where the sign-in cookie reaches the stream too), and
the server's own ``http://host:port`` when the server listens on loopback, where a browser may also
open viser's own port (the cookie is the host's, whatever the port).
"""

from __future__ import annotations

import enum
import html
from typing import TYPE_CHECKING
from urllib.parse import urlencode

import viser

from imflysim.camera.service import camera_of
from imflysim.errors import NotFoundError
from imflysim.schema.camera import CameraKind
from imflysim.settings import is_loopback
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.referee.focus import Focus
    from imflysim.runtime import Runtime

PIP_PAGE = "/console/pip.html"
"""The console's picture-in-picture page (frontend/pip.html, built into frontend/dist)."""
PIP_HZ = 5
"""Frames per second the picture-in-picture asks for (the console pane's default)."""
PIP_WIDTH_PX = 380
"""The frame's width in the panel (viser's large control width); its height follows the camera's aspect."""
TEXT_LINES_PX = 44
"""Below the picture: the status line and the line per vehicle."""


class PipChoice(str, enum.Enum):
    """What the picture-in-picture shows."""

    OFF = "off"
    EO = "EO"
    IR = "IR"

    @property
    def kind(self) -> CameraKind | None:
        return None if self is PipChoice.OFF else CameraKind(self.value.lower())


def pip_base_url(host: str, port: int) -> str:
    """Where the frame's page is (see module docstring): ``""`` (the page's own origin) unless the API server
    listens on loopback."""
    if not is_loopback(host):
        return ""
    shown = f"[{host.strip('[]')}]" if ":" in host else host
    return f"http://{shown}:{port}"


class CameraPip:
    """The Camera folder of the referee panel (see module docstring)."""

    def __init__(self, gui: viser.GuiApi, runtime: Runtime, focus: Focus, order: float = 2.5):
        self._runtime = runtime
        self._focus = focus
        self._base_url = pip_base_url(runtime.settings.host, runtime.settings.port)
        self._content = ""
        with gui.add_folder("Camera", order=order, expand_by_default=True):
            self.choice = gui.add_dropdown(
                "Picture-in-picture",
                tuple(c.value for c in PipChoice),
                initial_value=PipChoice.OFF.value,
                hint="The selected node's camera (EO visible or IR thermal), streamed from the server; off renders "
                "nothing",
            )
            self.frame_html = gui.add_html("")
        self.choice.on_update(lambda _: self.refresh(self._runtime.runner.latest))

    @property
    def content(self) -> str:
        """What the folder shows now (the frame, or why there is none)."""
        return self._content

    def refresh(self, snapshot: Snapshot) -> None:
        """Show the selected node's camera of the chosen kind (the same selection and kind: nothing changes)."""
        content = self._html(snapshot)
        if content != self._content:
            self._content = content
            self.frame_html.content = content

    def _html(self, snapshot: Snapshot) -> str:
        kind = PipChoice(self.choice.value).kind
        if kind is None:
            return ""
        index = self._focus.selected
        if index is None or index >= len(snapshot.nodes):
            return _note("select a node (View → Node, or click a vehicle) to see its camera")
        node_id = snapshot.nodes[index].node_id
        try:
            _, spec = camera_of(self._runtime.scenario, snapshot, node_id, kind)
        except NotFoundError as exc:
            return _note(str(exc), node_id=node_id)
        query = urlencode({"node": node_id, "kind": kind.value, "hz": PIP_HZ})
        height_px = round(PIP_WIDTH_PX * spec.height_px / spec.width_px) + TEXT_LINES_PX
        src = html.escape(f"{self._base_url}{PIP_PAGE}?{query}")
        return (
            f'<iframe class="imflysim-pip" data-node="{html.escape(node_id)}" data-kind="{kind.value}" src="{src}" '
            f'title="{html.escape(node_id)} {kind.value} camera" '
            f'style="width:{PIP_WIDTH_PX}px;height:{height_px}px;border:0;display:block"></iframe>'
        )


def _note(text: str, node_id: str | None = None) -> str:
    node = f' data-node="{html.escape(node_id)}"' if node_id is not None else ""
    return f'<div class="imflysim-pip-note"{node} style="color:#57606a;font-size:0.85em">{html.escape(text)}</div>'
