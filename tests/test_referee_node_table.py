"""The referee's node table with more nodes than a page: a bounded page of rows, a pager, and providers asked for
the page's nodes only (a 1,000-row table rebuilt every second was the referee's slowest frame)."""

from __future__ import annotations

import re

import pytest

from imflysim.referee import RefereeService
from imflysim.referee import status as st
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import free_port

NODES = st.PAGE_ROWS + 7
SCENARIO = {
    "name": "many",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": "#e03c31"}],
    "groups": [
        {
            "name": "q",
            "count": NODES,
            "model": "F450",
            "camp": "red",
            "altitude_m": 0,
            "layout": {"type": "grid", "spacing_m": 5},
        }
    ],
}


@pytest.fixture(scope="module")
def referee(tmp_path_factory):
    settings = Settings(scenarios_dir=tmp_path_factory.mktemp("scenarios"), referee_port=0, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    service = RefereeService(runtime, port=free_port(), start_thread=False)
    yield service
    service.close()
    runtime.close()


def _shown_nodes(panel) -> list[str]:
    return re.findall(r"<tr><td[^>]*>(q-\d+)</td>", panel.table_html.content)


def test_the_node_table_shows_a_page_of_rows_and_pages_through_the_rest(referee):
    panel = referee.panel
    referee.frame()
    panel.refresh(referee.runtime.runner.latest, force=True)
    ids = [info.node_id for info in referee.runtime.runner.latest.nodes]
    assert _shown_nodes(panel) == ids[: st.PAGE_ROWS]
    assert panel.table_page.visible
    assert panel.table_page.options == (f"1–{st.PAGE_ROWS} of {NODES}", f"{st.PAGE_ROWS + 1}–{NODES} of {NODES}")
    panel.table_page.value = panel.table_page.options[1]  # as the dropdown does
    assert _shown_nodes(panel) == ids[st.PAGE_ROWS :]
    panel.table_page.value = panel.table_page.options[0]
    assert _shown_nodes(panel) == ids[: st.PAGE_ROWS]
    panel.node.value = ids[-1]  # selecting a node turns the table to its page
    assert panel.table_page.value == panel.table_page.options[1] and ids[-1] in _shown_nodes(panel)


def test_a_column_is_asked_for_the_page_only_when_it_can_be(referee):
    asked: list[list[int]] = []

    def values_at(snap, indices):
        asked.append(list(indices))
        return [f"at {i}" for i in indices]

    table = st.StatusTable([st.Column("node", "Node", lambda s: [i.node_id for i in s.nodes])])
    table.set_column(st.column("probe", "Probe", values_at))
    table.set_column(st.Column("whole", "Whole", lambda s: [f"w{i}" for i in range(len(s.nodes))]))
    snap = referee.runtime.runner.latest
    rows = table.rows(snap, st.page_indices(1, NODES))
    assert asked == [list(range(st.PAGE_ROWS, NODES))]  # the page's nodes, not all of them
    assert rows[0] == [f"q-{st.PAGE_ROWS + 1}", f"at {st.PAGE_ROWS}", f"w{st.PAGE_ROWS}"]  # cut from every value
    assert len(table.rows(snap)) == NODES and table.rows(snap)[-1][1] == f"at {NODES - 1}"
    assert st.page_indices(99, NODES) == range(st.PAGE_ROWS, NODES)  # a page beyond the last: the last
