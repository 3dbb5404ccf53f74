"""Node labels that stay readable: decluttered by priority, never overlapping.

Labels are placed for the camera of the browser that moved last (the service's
"primary" view; with one referee watching, that is the referee): :func:`declutter`
projects every node, ranks them by :class:`Priority`
(the selected node first, then crashed nodes, then each group's leader, then the
rest; nearer before farther within a rank) and greedily keeps a label only where its
screen box (:func:`label_box_px`, viser's label size in pixels) overlaps no label
already kept, up to :attr:`LabelsLayer.max_labels`. Nodes whose label did not fit are
still one click away: clicking a vehicle selects it, and the selected node's label
is always shown. (viser reports clicks but not hovers to the server, so there is no
label on hover. Labels in viser's per-client scenes would let each browser have its
own; in viser 1.1.1 client-scoped labels draw a translucent veil over the whole
canvas, so the labels are shared.)

Cost: the declutter runs at :attr:`LabelsLayer.declutter_hz` (4 Hz); in between,
kept labels only move, and a label is re-sent only when its vehicle moved more than
a pixel (:data:`MOVE_TOLERANCE_PX`) on the primary screen. The label boxes carry a margin of
:data:`BOX_MARGIN_PX` so labels that move between declutter runs do not touch.
"""

from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass

import numpy as np
import viser

from imflysim.autopilot.status import MODE_NAMES
from imflysim.referee.camera import CameraView
from imflysim.sim.node import NodeStatus
from imflysim.sim.snapshot import Snapshot

FONT_SCREEN_SCALE = 0.9
EM_PX = 12.0
"""viser draws a screen-space label's font at 12 px × ``font_screen_scale`` (its LabelUtils)."""
CHAR_WIDTH_EM = 0.47
"""Advance of viser's label font (Inter) per character, a little above what it drew for our
texts in Chromium (0.43 em for "red-wing-1 · mission")."""
LINE_HEIGHT_EM = 0.95
PADDING_EM = 0.2
"""viser's label background padding on each side."""
BOX_MARGIN_PX = 4.0
MOVE_TOLERANCE_PX = 1.0
"""A shown label is re-sent when its vehicle moved more than this on the primary screen."""


class Priority(enum.IntEnum):
    SELECTED = 0
    CRASHED = 1
    LEADER = 2
    OTHER = 3


def label_text(snapshot: Snapshot, index: int) -> str:
    """``node id · mode`` (the mode from the snapshot's autopilot table, when it has one)."""
    info = snapshot.nodes[index]
    text = info.node_id
    table = snapshot.autopilot
    if table is not None and index < len(table.mode) and table.mode[index] >= 0:
        text += f" · {MODE_NAMES[int(table.mode[index])]}"
    if snapshot.status[index] == NodeStatus.CRASHED:
        text += " (crashed)"
    elif snapshot.status[index] == NodeStatus.LOST:
        text += " (lost)"  # its PX4 or its worker process is gone; frozen where it was last seen
    return text


def label_box_px(text: str, font_screen_scale: float = FONT_SCREEN_SCALE) -> tuple[float, float]:
    """(width, height) in pixels of a screen-space label showing ``text``."""
    em = EM_PX * font_screen_scale
    return (len(text) * CHAR_WIDTH_EM + 2 * PADDING_EM) * em, (LINE_HEIGHT_EM + 2 * PADDING_EM) * em


def priorities(snapshot: Snapshot, selected: int | None) -> np.ndarray:
    """(n,) :class:`Priority` per node."""
    n = len(snapshot.nodes)
    out = np.full(n, int(Priority.OTHER), np.int8)
    seen: set[str] = set()
    for info in snapshot.nodes:
        if info.group not in seen:
            seen.add(info.group)
            out[info.index] = Priority.LEADER
    out[np.asarray(snapshot.status) != NodeStatus.ACTIVE] = Priority.CRASHED  # crashed or lost
    if selected is not None and 0 <= selected < n:
        out[selected] = Priority.SELECTED
    return out


@dataclass(frozen=True)
class PlacedLabel:
    index: int
    box: tuple[float, float, float, float]
    """(x0, y0, x1, y1) pixels, margin not included."""


def declutter(
    anchor_px: np.ndarray,
    depth_m: np.ndarray,
    widths_px: np.ndarray,
    height_px: float,
    priority: np.ndarray,
    region: tuple[float, float, float, float],
    max_labels: int,
    margin_px: float = BOX_MARGIN_PX,
) -> list[PlacedLabel]:
    """The labels to show: greedy by (priority, depth), no two boxes (with margin) overlapping.

    ``anchor_px`` is where each label's bottom centre goes (NaN: behind the camera).
    A label whose box leaves ``region`` is not shown, except the selected one's.
    """
    n = len(anchor_px)
    if n == 0 or max_labels <= 0:
        return []
    x0r, y0r, x1r, y1r = region
    ax, ay = anchor_px[:, 0], anchor_px[:, 1]
    half = widths_px / 2
    with np.errstate(invalid="ignore"):
        inside = (
            (depth_m > 0)
            & np.isfinite(ax)
            & (ax - half >= x0r)
            & (ax + half <= x1r)
            & (ay - height_px >= y0r)
            & (ay <= y1r)
        )
    inside |= (priority == Priority.SELECTED) & (depth_m > 0) & np.isfinite(ax)
    candidates = np.nonzero(inside)[0]
    if len(candidates) == 0:
        return []
    order = candidates[np.lexsort((depth_m[candidates], priority[candidates]))]
    # Coarse pre-filter: of the candidates whose anchors share a cell one label high,
    # only the best can win that cell's middle, so drop the rest cheaply.
    cell = max(height_px, 1.0)
    keys = (np.floor(ax[order] / cell).astype(np.int64) << 32) + np.floor(ay[order] / cell).astype(np.int64)
    _, first = np.unique(keys, return_index=True)
    keep = np.zeros(len(order), bool)
    keep[first] = True
    keep |= priority[order] == Priority.SELECTED
    order = order[keep]
    order = order[np.lexsort((depth_m[order], priority[order]))]
    placed: list[PlacedLabel] = []
    boxes = np.zeros((0, 4))
    for i in order:
        b = np.array([ax[i] - half[i], ay[i] - height_px, ax[i] + half[i], ay[i]])
        if len(boxes):
            hit = (
                (boxes[:, 0] < b[2] + margin_px)
                & (boxes[:, 2] + margin_px > b[0])
                & (boxes[:, 1] < b[3] + margin_px)
                & (boxes[:, 3] + margin_px > b[1])
            )
            if hit.any():
                continue
        placed.append(PlacedLabel(int(i), tuple(float(v) for v in b)))
        boxes = np.vstack([boxes, b])
        if len(placed) >= max_labels:
            break
    return placed


class LabelsLayer:
    """Decluttered labels (see module docstring); a :class:`~imflysim.referee.layers.Layer`."""

    name, label = "labels", "Labels"
    default_visible = True

    def __init__(self, max_labels: int = 24, declutter_hz: float = 4.0, clock=time.monotonic):
        self.visible = self.default_visible
        self.max_labels = max_labels
        self.declutter_hz = declutter_hz
        self._clock = clock
        self._lock = threading.Lock()
        self.handles: list[viser.LabelHandle] = []
        self.shown: dict[int, int] = {}
        """node index → pool slot."""
        self._texts: list[str] = []
        self._sent_pos: list[np.ndarray | None] = []
        self.placed: list[PlacedLabel] = []
        """What the last declutter kept (boxes in the primary view's pixels)."""
        self.view: CameraView | None = None
        """The view the labels were last placed for."""
        self._last_declutter_s = -1e9
        self.selected: int | None = None
        self.lift_m = np.zeros(0)
        """Per node: how far above its position the label sits (the vehicle's drawn size)."""
        self.sends = 0
        """Label updates sent (for tests and the bench)."""
        self._text_key: np.ndarray | None = None
        self._text_cache: list[str] = []
        self._text_nodes = None

    def texts(self, snapshot: Snapshot) -> list[str]:
        """Every node's label text; only nodes whose mode or status changed are formatted again."""
        table = snapshot.autopilot
        n = len(snapshot.nodes)
        has_table = table is not None and len(table.mode) == n
        mode = np.asarray(table.mode, np.int16) if has_table else np.full(n, -1, np.int16)
        key = mode * 16 + np.asarray(snapshot.status, np.int16)
        if self._text_nodes is not snapshot.nodes or self._text_key is None or len(self._text_key) != n:
            self._text_cache = [label_text(snapshot, i) for i in range(n)]
        else:
            for i in np.nonzero(key != self._text_key)[0]:
                self._text_cache[int(i)] = label_text(snapshot, int(i))
        self._text_key, self._text_nodes = key, snapshot.nodes
        return self._text_cache

    def _widths(self, texts: list[str]) -> np.ndarray:
        em = EM_PX * FONT_SCREEN_SCALE
        lengths = np.fromiter((len(t) for t in texts), np.float64, len(texts))
        return (lengths * CHAR_WIDTH_EM + 2 * PADDING_EM) * em

    def _clear(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles, self._texts, self._sent_pos, self.shown, self.placed = [], [], [], {}, []

    # Layer protocol (layers.Layer) ---------------------------------------------------
    def rebuild(self, ctx, snapshot: Snapshot) -> None:
        with self._lock:
            self._clear()
            self._last_declutter_s = -1e9

    def set_visible(self, visible: bool) -> None:
        self.visible = bool(visible)
        if not self.visible:
            with self._lock:
                self._clear()  # hidden labels cost nothing; they come back on the next frame
        self._last_declutter_s = -1e9

    def update(self, ctx, snapshot: Snapshot, view: CameraView | None = None) -> None:
        """Place (at most :attr:`declutter_hz`) and move the labels for ``view``."""
        if not self.visible or not snapshot.nodes or view is None:
            return
        from imflysim.referee.camera import free_region
        from imflysim.referee.scene import enu_positions

        pos = enu_positions(snapshot)
        lift = self.lift_m if len(self.lift_m) == len(pos) else np.full(len(pos), 2.0)
        anchors_world = pos.copy()
        anchors_world[:, 2] += lift
        now = self._clock()
        prio = priorities(snapshot, self.selected)
        with self._lock:
            texts = self.texts(snapshot)
            px, depth = view.project(anchors_world)
            selected = np.nonzero(prio == Priority.SELECTED)[0]
            reselect = len(selected) > 0 and int(selected[0]) not in self.shown
            if now - self._last_declutter_s >= 1.0 / self.declutter_hz or reselect or not view.same_as(self.view):
                self._last_declutter_s = now
                widths = self._widths(texts)
                self.placed = declutter(
                    px,
                    depth,
                    widths,
                    label_box_px("")[1],
                    prio,
                    free_region(view.width_px, view.height_px),
                    self.max_labels,
                )
                self._assign(ctx.server.scene, [p.index for p in self.placed], texts, anchors_world)
                self.view = view
            self._move(anchors_world, depth, view, prio, texts)

    def _assign(self, scene, indices: list[int], texts: list[str], anchors_world: np.ndarray) -> None:
        """Give each shown node a pool slot, keeping the slots of nodes still shown.

        A new slot is created with its text and position: viser draws an empty label's
        background over the whole canvas.
        """
        wanted = set(indices)
        keep = {i: s for i, s in self.shown.items() if i in wanted}
        free = [s for s in range(len(self.handles)) if s not in keep.values()]
        for i in indices:
            if i in keep:
                continue
            if free:
                keep[i] = free.pop(0)
            else:
                handle = scene.add_label(
                    f"/labels/slot-{len(self.handles)}",
                    texts[i],
                    position=anchors_world[i],
                    anchor="bottom-center",
                    font_screen_scale=FONT_SCREEN_SCALE,
                )
                self.handles.append(handle)
                self._texts.append(texts[i])
                self._sent_pos.append(np.array(anchors_world[i], float))
                keep[i] = len(self.handles) - 1
                self.sends += 1
        for s in free:
            if self.handles[s].visible:
                self.handles[s].visible = False
                self.sends += 1
        self.shown = keep

    def _move(
        self, anchors_world: np.ndarray, depth: np.ndarray, view: CameraView, prio: np.ndarray, texts: list[str]
    ) -> None:
        for i, s in self.shown.items():
            if i >= len(anchors_world):
                continue
            handle = self.handles[s]
            text = ("▶ " + texts[i]) if prio[i] == Priority.SELECTED else texts[i]
            if text != self._texts[s]:
                handle.text = text
                self._texts[s] = text
                self.sends += 1
            p = anchors_world[i]
            last = self._sent_pos[s]
            tolerance_m = MOVE_TOLERANCE_PX * max(float(depth[i]), 0.0) / view.focal_px
            if last is None or float(np.max(np.abs(p - last))) > tolerance_m:
                handle.position = p  # bottom-centre anchored just above the vehicle (``lift_m``)
                self._sent_pos[s] = p.copy()
                self.sends += 1
            if not handle.visible:
                handle.visible = True
                self.sends += 1
