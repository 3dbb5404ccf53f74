"""The referee's node table for a mixed swarm, in a real headless Chromium: the SIL/HIL column says which autopilot
flies each node (built-in, PX4 SITL, PX4 HIL, none) and a lost PX4 node's row is greyed.

Real JSBSim physics, real TCP and a real pseudo-terminal pair: two PX4 SITL nodes whose PX4 is the protocol peer
(``imflysim.px4sim.peer``; one stops answering and is marked lost), one PX4 HIL node over a serial port (the peer on
the pty's other side, free running as a flight controller), a built-in quadrotor and a stock c172x (no autopilot).
"""

from __future__ import annotations

import os
import time
import tty

import pytest

from imflysim.px4sim.peer import Px4Peer
from imflysim.referee import status as st
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.node import NodeStatus
from live_server import CHROMIUM_ARGS, chromium_page, free_port, serving
from px4_helpers import builtin_group, free_tcp_base, px4_group, px4_scenario, stock_wing_group

EXPECTED_FLOWN_BY = {"px-1": "PX4 SITL", "px-2": "PX4 SITL", "fc": "PX4 HIL", "quad": "built-in", "wing": "none"}

ROWS_JS = """() => Array.from(document.querySelectorAll('.imfly-status tbody tr')).map(tr => ({
    cells: Array.from(tr.querySelectorAll('td')).map(td => td.textContent),
    colors: Array.from(tr.querySelectorAll('td')).map(td => getComputedStyle(td).color),
}))"""


def _scenario(base: int, device: str):
    hil = dict(px4_group(0, name="fc"), link="hil")
    hil["px4"] = {"serial_port": device, "serial_baud": 921600, "stall_report_s": 0.5, "lost_timeout_s": 30.0}
    return px4_scenario(
        px4_group(base, count=2, stall_report_s=0.1, lost_timeout_s=0.5), hil, builtin_group(), stock_wing_group()
    )


def test_flown_by_names_every_kind_from_the_group_and_the_link():
    from imflysim.schema.px4 import AutopilotKind
    from imflysim.sim.node import NodeInfo

    def info(kind: AutopilotKind, link: str) -> NodeInfo:
        return NodeInfo(0, "n", "g", "blue", "#000", "imfly_quad", "multicopter", link, (), kind)

    assert st.flown_by(info(AutopilotKind.BUILTIN, "sil"), builtin_flies=True) == "built-in"
    assert st.flown_by(info(AutopilotKind.BUILTIN, "sil"), builtin_flies=False) == "none"  # stock model
    assert st.flown_by(info(AutopilotKind.PX4, "sil"), builtin_flies=False) == "PX4 SITL"
    assert st.flown_by(info(AutopilotKind.PX4, "hil"), builtin_flies=False) == "PX4 HIL"
    assert st.flown_by(info(AutopilotKind.NONE, "sil"), builtin_flies=False) == "none"


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_the_node_table_says_who_flies_each_node_and_greys_a_lost_px4_node(tmp_path):
    base = free_tcp_base(2)
    master, slave = os.openpty()
    tty.setraw(slave)
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, _scenario(base, os.ttyname(slave)), speed=None)
    peers = [
        Px4Peer(base, policy="hover", target_alt_agl_m=20.0).start(),
        Px4Peer(base + 1, policy="constant", constant=(0.514,) * 4, stall_after=40).start(),
    ]
    try:
        sim = runtime.runner.simulation
        runtime.runner.run_until(0.02)  # opens the HIL node's serial port (what waited before is dropped)
        peers.append(Px4Peer(0, policy="constant", constant=(0.55,) * 4, lockstep=False).start_on_fd(master))
        lost = sim.latest.index_of("px-2")
        deadline = time.monotonic() + 120
        while runtime.runner.latest.status[lost] != NodeStatus.LOST:
            assert time.monotonic() < deadline, "px-2 never became lost"
            runtime.runner.run_until(sim.time_s + 0.1)
        snap = runtime.runner.run_until(sim.time_s + 0.2)
        assert [NodeStatus(int(s)).name for s in snap.status] == ["ACTIVE", "LOST", "ACTIVE", "ACTIVE", "ACTIVE"]
        with (
            serving(settings, runtime) as url,
            chromium_page({"width": 1400, "height": 900}, CHROMIUM_ARGS) as (page, errors),
        ):
            page.set_default_timeout(180_000)
            page.goto(f"{url}/referee/")
            page.get_by_text("IMFlySim referee").first.wait_for()
            page.locator(".imfly-status tbody tr").nth(len(EXPECTED_FLOWN_BY) - 1).wait_for(state="attached")
            titles = page.eval_on_selector_all(".imfly-status thead th", "ths => ths.map(th => th.textContent)")
            node_col, state_col, camp_col = titles.index("Node"), titles.index("State"), titles.index("Camp")
            flown_col = titles.index("SIL/HIL")
            rows = {r["cells"][node_col]: r for r in page.evaluate(ROWS_JS)}
            assert {n: r["cells"][flown_col] for n, r in rows.items()} == EXPECTED_FLOWN_BY
            assert rows["px-2"]["cells"][state_col] == st.LOST
            grey = "rgb(153, 153, 153)"  # LOST_ROW_COLOR, #999
            assert set(rows["px-2"]["colors"]) == {grey}  # every cell of the lost node's row, its camp too
            for node in ("px-1", "fc", "quad"):
                assert grey not in rows[node]["colors"], node
                assert rows[node]["cells"][state_col] == "active"
            assert rows["px-1"]["colors"][camp_col] != rows["px-1"]["colors"][node_col]  # camp in its colour
            assert not errors
    finally:
        for p in peers:
            p.stop()
        runtime.close()
        os.close(master)
        os.close(slave)
