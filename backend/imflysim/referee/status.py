"""The node status table: one row per node, one column per :class:`Column`.

The paper's referee watches every node come up during initialisation. Columns are
providers — ``values(snapshot) -> one string per node`` — replaced by key with
``table.set_column(...)``. The defaults here know only the snapshot; the service
installs MAVLink, GCS, Ready/armed and Mode from ``live.NodeSources`` (the MAVLink
service's link state and the autopilots). The referee reads those through the
provider; it never asks a node.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from dataclasses import dataclass

from imflysim.sim.node import NodeStatus
from imflysim.sim.snapshot import Snapshot

NOT_AVAILABLE = "n/a"

ValuesFn = Callable[[Snapshot], list[str]]


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    values: ValuesFn


def _static(attr: str, transform=str) -> ValuesFn:
    return lambda snap: [transform(getattr(info, attr)) for info in snap.nodes]


def not_available(snap: Snapshot) -> list[str]:
    return [NOT_AVAILABLE] * len(snap.nodes)


def _state(snap: Snapshot) -> list[str]:
    return [NodeStatus(int(s)).name.lower() for s in snap.status]


def default_columns() -> list[Column]:
    """Node, model, camp, SIL/HIL, state; MAVLink endpoint, GCS, ready/armed are n/a
    here — ``RefereeService`` replaces them with ``live.NodeSources.columns()``."""
    return [
        Column("node", "Node", _static("node_id")),
        Column("model", "Model", _static("model")),
        Column("camp", "Camp", _static("camp")),
        Column("link", "SIL/HIL", _static("link", str.upper)),
        Column("state", "State", _state),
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

    def rows(self, snapshot: Snapshot) -> list[list[str]]:
        cols = []
        for c in self.columns:
            try:
                values = c.values(snapshot)
            except Exception:  # a failing provider shows as such, the table stays up
                values = ["error"] * len(snapshot.nodes)
            cols.append(values)
        return [list(r) for r in zip(*cols)] if cols else []

    def html(self, snapshot: Snapshot, colors: dict[str, str] | None = None) -> str:
        """A compact, scrollable HTML table (viser's GUI has no table widget)."""
        head = "".join(f"<th style='text-align:left;padding:0 6px'>{html.escape(c.title)}</th>" for c in self.columns)
        camp_col = next((k for k, c in enumerate(self.columns) if c.key == "camp"), None)
        rows = self.rows(snapshot)
        if len(self._row_html) > 4 * len(rows) + 64:  # bounded: forget rows no longer shown
            self._row_html.clear()
        body = []
        for row in rows:
            camp_color = colors.get(row[camp_col]) if camp_col is not None and colors else None
            key = (*row, camp_color)
            cached = self._row_html.get(key)
            if cached is None:
                cached = self._row_html[key] = self._format_row(row, camp_col, camp_color)
            body.append(cached)
        return (
            "<div style='max-height:260px;overflow:auto;font-size:0.75em' class='imfly-status'>"
            f"<table style='border-collapse:collapse'><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></div>"
        )

    @staticmethod
    def _format_row(row: list[str], camp_col: int | None, camp_color: str | None) -> str:
        cells = []
        for k, v in enumerate(row):
            style = "padding:0 6px;white-space:nowrap"
            if k == camp_col and camp_color is not None:
                style += f";color:{camp_color};font-weight:600"
            if v == "crashed":
                style += ";color:#c00;font-weight:600"
            cells.append(f"<td style='{style}'>{html.escape(v)}</td>")
        return "<tr>" + "".join(cells) + "</tr>"
