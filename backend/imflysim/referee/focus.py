"""The selected node: which node the HUD, the follow and chase cameras and the ▶ label are about.

The selection is shared by everyone watching (viser's GUI is one panel for all
clients). It is kept by node id across a new node set (a restart keeps it; a
scenario without that node drops it). Camera moves live in ``camera.py``; the
selected node's label is the labels layer's first priority (``labels.py``).
"""

from __future__ import annotations

import threading

from imflysim.sim.node import NodeInfo
from imflysim.sim.snapshot import Snapshot


class Focus:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.selected: int | None = None
        self._nodes: tuple[NodeInfo, ...] | None = None

    def select(self, index: int | None) -> None:
        with self._lock:
            self.selected = index

    def rebuild(self, snapshot: Snapshot) -> None:
        """A new node set: keep the selection by node id when it still exists."""
        with self._lock:
            if self.selected is not None and self._nodes is not None:
                old_id = self._nodes[self.selected].node_id if self.selected < len(self._nodes) else None
                ids = {info.node_id: info.index for info in snapshot.nodes}
                self.selected = ids.get(old_id)
            self._nodes = snapshot.nodes
