"""The node status table: one row per node, one column per :class:`Column`.

The paper's referee watches every node come up during initialisation. Columns are
providers — ``values(snapshot) -> one string per node`` — replaced by key with
``table.set_column(...)``. The panel shows a **page** of at most :data:`PAGE_ROWS` rows
(a 1,000-row table rebuilt every second was the referee's slowest frame): a column
that can give only some nodes' values (``values_at(snapshot, indices)``) is asked for
the page's; one that cannot gives all and the page is cut from them. The defaults here
know only the snapshot; the service installs MAVLink, GCS, Ready/armed and Mode from ``live.NodeSources`` (the MAVLink
service's link state and the autopilots). The referee reads those through the
provider; it never asks a node.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from imflysim.schema.px4 import AutopilotKind
from imflysim.sim.node import NodeInfo, NodeStatus
from imflysim.sim.snapshot import Snapshot

NOT_AVAILABLE = "n/a"
LOST = NodeStatus.LOST.name.lower()
"""The State column's value for a lost node (its PX4 or its worker is gone); the table greys its row."""
LOST_ROW_COLOR = "#999"
PAGE_ROWS = 50
"""Rows the panel's node table shows at a time (the Nodes folder pages through the rest)."""

ValuesFn = Callable[[Snapshot], list[str]]
ValuesAtFn = Callable[[Snapshot, Sequence[int]], list[str]]


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    values: ValuesFn
    values_at: ValuesAtFn | None = None
    """The values of some nodes only, in the order given (None: the table cuts them from ``values``)."""


def _static_at(attr: str, transform=str) -> ValuesAtFn:
    return lambda snap, indices: [transform(getattr(snap.nodes[i], attr)) for i in indices]


def _all(values_at: ValuesAtFn) -> ValuesFn:
    return lambda snap: values_at(snap, range(len(snap.nodes)))


def not_available(snap: Snapshot) -> list[str]:
    return [NOT_AVAILABLE] * len(snap.nodes)


def _state_at(snap: Snapshot, indices: Sequence[int]) -> list[str]:
    return [NodeStatus(int(snap.status[i])).name.lower() for i in indices]


FLOWN_BY = {
    (AutopilotKind.BUILTIN, "sil"): "built-in",
    (AutopilotKind.PX4, "sil"): "PX4 SITL",
    (AutopilotKind.PX4, "hil"): "PX4 HIL",
    (AutopilotKind.NONE, "sil"): "none",
}
"""The SIL/HIL column: which autopilot flies a node, by (the group's ``autopilot``, its ``link``)."""


def flown_by(info: NodeInfo, builtin_flies: bool) -> str:
    """The SIL/HIL column's value for a node; ``builtin_flies``: the built-in autopilot runs on it (a group's
    ``autopilot: builtin`` on a model without the IMFlySim inner loops, stock c172x, flies with none)."""
    kind = info.flown_by(builtin_flies)
    return FLOWN_BY.get((kind, info.link), f"{kind.value} {info.link.upper()}")


def _flown_by_at(snap: Snapshot, indices: Sequence[int]) -> list[str]:
    table = snap.autopilot
    return [flown_by(snap.nodes[i], table is not None and table.has_autopilot(i)) for i in indices]


def column(key: str, title: str, values_at: ValuesAtFn) -> Column:
    """A column from a provider of some nodes' values (``values`` gives every node's)."""
    return Column(key, title, _all(values_at), values_at)


def default_columns() -> list[Column]:
    """Node, model, camp, SIL/HIL (:data:`FLOWN_BY`), state; MAVLink endpoint, GCS, ready/armed are n/a
    here — ``RefereeService`` replaces them with ``live.NodeSources.columns()``."""
    return [
        column("node", "Node", _static_at("node_id")),
        column("model", "Model", _static_at("model")),
        column("camp", "Camp", _static_at("camp")),
        column("link", "SIL/HIL", _flown_by_at),
        column("state", "State", _state_at),
        Column("mavlink", "MAVLink", not_available),
        Column("gcs", "GCS", not_available),
        Column("armed", "Ready/armed", not_available),
    ]


class StatusTable:
    """The columns, and the rows they give for a snapshot."""

    def __init__(self, columns: list[Column] | None = None):
        self._columns: dict[str, Column] = {c.key: c for c in (columns or default_columns())}
        self._row_html: dict[tuple, str] = {}
        """Each distinct row's HTML (rows rarely change: a 1,000-node table is mostly cache hits)."""

    @property
    def columns(self) -> list[Column]:
        return list(self._columns.values())

    def set_column(self, column: Column) -> None:
        """Add a column, or replace the one with the same key (keeps its place)."""
        self._columns[column.key] = column
        self._row_html.clear()

    def rows(self, snapshot: Snapshot, indices: Sequence[int] | None = None) -> list[list[str]]:
        """The rows of the nodes ``indices`` (default: every node), in that order."""
        wanted = range(len(snapshot.nodes)) if indices is None else indices
        cols = []
        for c in self.columns:
            try:
                if indices is None:
                    values = c.values(snapshot)
                elif c.values_at is not None:
                    values = c.values_at(snapshot, wanted)
                else:
                    every = c.values(snapshot)
                    values = [every[i] for i in wanted]
            except Exception:  # a failing provider shows as such, the table stays up
                values = ["error"] * len(wanted)
            cols.append(values)
        return [list(r) for r in zip(*cols)] if cols else []

    def html(
        self, snapshot: Snapshot, colors: dict[str, str] | None = None, indices: Sequence[int] | None = None
    ) -> str:
        """A compact, scrollable HTML table (viser's GUI has no table widget) of the nodes ``indices``
        (default: every node)."""
        head = "".join(f"<th style='text-align:left;padding:0 6px'>{html.escape(c.title)}</th>" for c in self.columns)
        camp_col = next((k for k, c in enumerate(self.columns) if c.key == "camp"), None)
        state_col = next((k for k, c in enumerate(self.columns) if c.key == "state"), None)
        rows = self.rows(snapshot, indices)
        if len(self._row_html) > 4 * len(rows) + 64:  # bounded: forget rows no longer shown
            self._row_html.clear()
        body = []
        for row in rows:
            camp_color = colors.get(row[camp_col]) if camp_col is not None and colors else None
            key = (*row, camp_color)
            cached = self._row_html.get(key)
            if cached is None:
                lost = state_col is not None and row[state_col] == LOST
                cached = self._row_html[key] = self._format_row(row, camp_col, None if lost else camp_color, lost)
            body.append(cached)
        return (
            "<div style='max-height:260px;overflow:auto;font-size:0.75em' class='imfly-status'>"
            f"<table style='border-collapse:collapse'><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></div>"
        )

    @staticmethod
    def _format_row(row: list[str], camp_col: int | None, camp_color: str | None, lost: bool = False) -> str:
        """One ``<tr>``; a lost node's row greyed (``class='imfly-lost'``), its camp in grey too."""
        cells = []
        for k, v in enumerate(row):
            style = "padding:0 6px;white-space:nowrap"
            if k == camp_col and camp_color is not None:
                style += f";color:{camp_color};font-weight:600"
            if v == "crashed":
                style += ";color:#c00;font-weight:600"
            cells.append(f"<td style='{style}'>{html.escape(v)}</td>")
        opening = f"<tr class='imfly-lost' style='color:{LOST_ROW_COLOR}'>" if lost else "<tr>"
        return opening + "".join(cells) + "</tr>"


def page_label(page: int, node_count: int, page_rows: int = PAGE_ROWS) -> str:
    """The pager's name for page ``page`` (0-based): ``"51–100 of 1000"``."""
    first = page * page_rows
    return f"{first + 1}–{min(node_count, first + page_rows)} of {node_count}"


def page_count(node_count: int, page_rows: int = PAGE_ROWS) -> int:
    return max(1, -(-node_count // page_rows))


def page_indices(page: int, node_count: int, page_rows: int = PAGE_ROWS) -> range:
    """The node indices page ``page`` shows (clamped to the pages there are)."""
    page = min(max(0, page), page_count(node_count, page_rows) - 1)
    return range(page * page_rows, min(node_count, (page + 1) * page_rows))
