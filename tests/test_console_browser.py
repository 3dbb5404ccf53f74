"""The web console in a real headless Chromium: load a waypoint file, push it to a selection, see the results.

At the operator's 1400×850: the map frames every node on first load, each node's own mission is
drawn, every node-list column is on screen, and a push in flight says so.

The API app serves the built page (frontend/dist, built here when missing) in uvicorn;
behind it three real nodes with real MAVLink endpoints (test_console_api's scenario).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from console_helpers import CONSOLE_YAML, start_endpoints
from imflysim.settings import PROJECT_ROOT, Settings
from live_server import chromium_page, free_port, serving

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,  # a real Chromium per test
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]
FRONTEND = PROJECT_ROOT / "frontend"
DATA = Path(__file__).parent / "data"
WAYPOINTS = DATA / "console" / "square.waypoints"


VIEWPORT = {"width": 1400, "height": 850}


def _inside(inner: dict | None, outer: dict | None, slack: float = 0.5) -> bool:
    return (
        inner is not None
        and outer is not None
        and inner["width"] > 0
        and inner["height"] > 0
        and inner["x"] >= outer["x"] - slack
        and inner["y"] >= outer["y"] - slack
        and inner["x"] + inner["width"] <= outer["x"] + outer["width"] + slack
        and inner["y"] + inner["height"] <= outer["y"] + outer["height"] + slack
    )


def _boxes(page, selector: str) -> list[dict]:
    """Every element matching ``selector``: its box, text and ``data-node``, read in one go
    (the page redraws its node list and map every second; boxes read one by one can fall
    between two drawings)."""
    return page.evaluate(
        """sel => [...document.querySelectorAll(sel)].map(e => {
        const r = e.getBoundingClientRect();
        return { x: r.x, y: r.y, width: r.width, height: r.height, text: e.textContent.trim(),
                 node: e.closest("[data-node]")?.dataset.node ?? null };
    })""",
        selector,
    )


def _markers_outside_map(page) -> list[str]:
    """Ids of node markers (their arrow) not wholly inside the map's visible box."""
    box = page.locator("#map").bounding_box()
    return [f"{b['node']} at {b} (map {box})" for b in _boxes(page, "#map g.node-marker path") if not _inside(b, box)]


def _expect_markers_inside_map(page, timeout_s: float = 5.0) -> None:
    """Every node marker inside the map, allowing the page a moment to reframe (a mission just downloaded)."""
    deadline = time.monotonic() + timeout_s
    while (outside := _markers_outside_map(page)) and time.monotonic() < deadline:
        page.wait_for_timeout(100)
    assert outside == [], f"node markers outside the map: {outside}"


def _pan_away(page) -> None:
    """Drag the map twice, far enough that no node stays in view (the map stops framing by itself)."""
    box = page.locator("#map").bounding_box()
    for _ in range(2):
        page.mouse.move(box["x"] + 100, box["y"] + 100)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] - 5, box["y"] + box["height"] - 5, steps=4)
        page.mouse.up()
    assert _markers_outside_map(page) != []


def _ensure_built() -> None:
    if (FRONTEND / "dist" / "index.html").is_file():
        return
    npm = shutil.which("npm")
    if npm is None:
        pytest.fail("frontend/dist is missing and npm is not installed (make frontend builds it)")
    if not (FRONTEND / "node_modules").is_dir():
        subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=FRONTEND, check=True)
    subprocess.run([npm, "run", "build"], cwd=FRONTEND, check=True)


@pytest.fixture
def live(tmp_path, request):
    """(base URL, runtime); indirect parameters are more Settings (tokens, …)."""
    from imflysim.runtime import Runtime

    _ensure_built()
    (tmp_path / "console.yaml").write_text(CONSOLE_YAML)
    port = free_port()
    settings = Settings(
        port=port,
        scenario=tmp_path / "console.yaml",
        scenarios_dir=tmp_path,
        referee_port=0,
        mavlink=False,
        **getattr(request, "param", {}),
    )
    runtime = Runtime(settings, speed=1.0)
    start_endpoints(runtime)
    runtime.start()
    try:
        with serving(settings, runtime) as base:
            yield base, runtime
    finally:
        runtime.close()


@pytest.fixture
def console_page(live):
    """A page at the operator's size and its page errors (the test goes to the console
    itself: it may route requests first)."""
    with chromium_page(VIEWPORT) as page_and_errors:
        yield page_and_errors


def test_load_waypoints_push_to_selection_and_see_results(live, console_page, tmp_path):
    from playwright.sync_api import expect

    base, runtime = live
    page, errors = console_page
    page.goto(f"{base}/console/")
    rows = page.locator("tr.node")
    expect(rows).to_have_count(3, timeout=15_000)
    expect(page.locator("tr.node[data-node=quad] td.link-connected")).to_have_count(1, timeout=15_000)
    expect(page.locator("h4", has_text="blue")).to_have_count(1)

    # (1) the map frames the whole swarm by itself once the nodes report positions
    expect(page.locator("#map g.node-marker")).to_have_count(3, timeout=15_000)
    _expect_markers_inside_map(page)
    # (3) every column of the node list is on screen, inside the panel, at 1400 px wide
    panel = page.locator("#nodes-panel").bounding_box()
    assert _inside(panel, {"x": 0, "y": 0, **VIEWPORT})
    heads = _boxes(page, "#node-list table.nodes thead th")
    assert {"mode", "arm", "alt", "spd", "bat", "link", "GPS"} <= {h["text"] for h in heads}
    for th in heads:
        assert _inside(th, panel), f"column {th['text']!r} is cut off: {th} (panel {panel})"
    cells = _boxes(page, "tr.node[data-node=quad] td")
    assert len(cells) == 9
    for cell in cells:
        assert _inside(cell, panel), f"a cell of quad's row is cut off: {cell}"
    # the fit button brings them back after a pan
    _pan_away(page)
    page.click("#fit")
    _expect_markers_inside_map(page)
    labels = page.locator("#map g.node-marker text")
    expect(labels).to_have_count(3)
    # zoomed far out the markers crowd: labels that would overlap are left out, tooltips stay
    box = page.locator("#map").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    for _ in range(16):
        page.mouse.wheel(0, 100)
    page.wait_for_timeout(200)
    assert 1 <= labels.count() < 3, labels.count()
    assert sorted(page.locator("#map g.node-marker title").all_text_contents()) == ["fw-1", "fw-2", "quad"]
    page.click("#fit")
    expect(labels).to_have_count(3)

    page.locator("input.node-select[data-node=fw-1]").check()
    page.locator("input.node-select[data-node=fw-2]").check()
    expect(page.locator("#sel-count")).to_contain_text("2 selected of 3")
    # every column of the mission table stays inside the panel, with the widest numbers too
    far = "lat,lon,alt,speed\n-33.8675679,-151.2069902,120.5,12.5\n-33.8685679,-151.2079902,1250,15\n"
    page.set_input_files("#mission-file", files=[{"name": "far.csv", "mimeType": "text/csv", "buffer": far.encode()}])
    expect(page.locator("#mission-table tbody tr")).to_have_count(2)
    ops = page.locator("#ops-panel").bounding_box()
    for cell in _boxes(page, "#mission-table tr > *"):
        assert _inside(cell, ops), f"mission table cell {cell['text']!r} is cut off: {cell}"
    page.set_input_files("#mission-file", str(WAYPOINTS))
    expect(page.locator("#mission-table tbody tr")).to_have_count(5)  # 6 items, the speed folded into a row
    waypoint = page.locator("#mission-table tbody tr").nth(1).locator("td").nth(1)
    expect(waypoint).to_have_text("waypoint")  # MAV_CMD by name, its number on hover
    expect(waypoint.locator("span")).to_have_attribute("title", "MAV_CMD 16")
    # (4) while the push is in flight the page says so and the push button waits
    held = []
    page.route("**/api/console/mission", held.append)
    page.click("#mission-push")
    expect(page.locator("#mission-push")).to_be_disabled()
    expect(page.locator("#result-title")).to_contain_text("pushing mission to 2 nodes")
    deadline = time.monotonic() + 10
    while not held:
        assert time.monotonic() < deadline, "the push request was not sent"
        page.wait_for_timeout(50)
    held[0].continue_()
    page.unroute("**/api/console/mission")
    expect(page.locator("#mission-push")).to_be_enabled(timeout=15_000)
    results = page.locator("#results tbody tr")
    expect(results).to_have_count(2, timeout=15_000)
    expect(page.locator("#results tbody td.status-ok")).to_have_count(2)
    expect(page.locator("#result-title")).to_contain_text("2/2 ok")
    assert sorted(results.evaluate_all("rows => rows.map(r => r.dataset.node)")) == ["fw-1", "fw-2"]
    # (2) each node's own mission, downloaded from the node, is on the map (selected: bolder)
    for nid in ("fw-1", "fw-2"):
        path = page.locator(f"#map g.mission-path.selected[data-node={nid}] polyline.mission-line")
        expect(path).to_have_count(1, timeout=15_000)
        expect(path).to_have_attribute("points", re.compile(r"^(\S+ ){3,}\S+$"))  # the square's 4+ waypoints
    expect(page.locator("#mission-warning")).to_contain_text("km from the nearest selected node")

    # the mission editor: click to add on the map, then delete it again
    page.check("input[name=tool][value=edit]")
    box = page.locator("#map").bounding_box()
    page.mouse.click(box["x"] + 40, box["y"] + 40)
    expect(page.locator("#mission-table tbody tr")).to_have_count(6)
    page.locator("#mission-table button[data-del='5']").click()
    expect(page.locator("#mission-table tbody tr")).to_have_count(5)

    # parameters: type a set, push it to one node, see the per-node table
    page.locator("input.node-select[data-node=fw-2]").uncheck()
    page.fill("#param-text", "NAV_ACC_RAD=8\nRTL_RETURN_ALT=high\n")  # typed text: the server's parser says where
    page.click("#param-push")
    expect(page.locator("#error")).to_contain_text("parameter editor")
    expect(page.locator("#error")).to_contain_text("line 2, field value: 'high' is not a number")
    page.fill("#param-text", "NAV_ACC_RAD=8\nRTL_RETURN_ALT=9999\n")
    page.click("#param-push")
    expect(page.locator("#results tbody td.status-partial")).to_have_count(1, timeout=15_000)
    expect(page.locator("#results tbody tr")).to_contain_text("RTL_RETURN_ALT refused")
    expect(page.locator("#results tbody tr")).to_contain_text("1 verified")
    # the diff across a selection: who differs from the set, grouped by what they have
    page.locator("input.node-select[data-node=fw-2]").check()
    page.fill("#param-text", "NAV_ACC_RAD=8\n")
    page.click("#param-read")
    expect(page.locator("#result-title")).to_contain_text("parameters read from 2 nodes: 1 differ", timeout=15_000)
    groups = page.locator("#param-diff td.groups .value-group")
    expect(groups).to_have_count(2)
    expect(groups.nth(0)).to_have_text("as set: fw-1")
    expect(groups.nth(1)).to_have_class(re.compile(r"\bdiffers\b"))
    expect(groups.nth(1)).to_contain_text(": fw-2")

    # what a vehicle says (STATUSTEXT, from any PX4 on the network) is shown as text, never as markup
    from imflysim.autopilot.interface import Event
    from imflysim.sim.boundary import NodeEvent

    sim = runtime.runner.simulation
    fw1 = next(n.index for n in sim.nodes if n.node_id == "fw-1")
    # white box: an autopilot event as a snapshot brings it to the node's endpoint (which sends it on every link)
    runtime.mavlink._events.append(
        (NodeEvent(fw1, Event("statustext", text='<img src=x onerror="window.__pwned=1">')),)
    )
    page.locator("tr.node[data-node=fw-1] td").nth(1).click()
    expect(page.locator("#detail pre")).to_contain_text('<img src=x onerror="window.__pwned=1">', timeout=10_000)
    assert page.locator("#detail img").count() == 0 and page.evaluate("window.__pwned") is None
    # where the node runs (its shard, on this machine) and the ports a ground station reaches it on
    ports = runtime.mavlink.ports(fw1)
    expect(page.locator("#detail pre")).to_contain_text(
        f"shard 0 on {socket.gethostname()} · GCS {ports.gcs_local}→{ports.gcs_remote} · "
        f"offboard {ports.offboard_local}→{ports.offboard_remote}"
    )

    # a reset flies the same nodes afresh: the page says so and frames the swarm again, even after a pan
    expect(page.locator("#sim-status")).to_contain_text("console · running")
    _pan_away(page)
    urllib.request.urlopen(urllib.request.Request(f"{base}/api/sim/reset", method="POST"), timeout=30).read()
    expect(page.locator("#sim-status")).to_contain_text("reset 1×", timeout=10_000)
    _expect_markers_inside_map(page)
    page.screenshot(path=str(tmp_path / "console.png"))
    assert errors == []


def test_add_a_vehicle_by_address_and_remove_it(live, console_page):
    """An external MAVLink endpoint — a second simulator's quadrotor (JSBSim, autopilot, its
    own endpoint), as a PX4 SITL instance would be — is added from the page by address,
    links up, and is removed again."""
    from playwright.sync_api import expect

    from console_stub import real_swarm
    from imflysim.ports import node_ports
    from imflysim.sim.scenarios import validate_scenario

    base, _ = live
    other = validate_scenario(
        {
            "name": "elsewhere",
            "origin": {"lat_deg": 47.001, "lon_deg": 8.0, "alt_m": 400},
            "camps": [{"name": "green"}],
            "groups": [{"name": "sitl", "model": "imfly_quad", "camp": "green", "altitude_m": 0}],
        }
    )
    runner, endpoints, offset = real_swarm(other)
    page, errors = console_page
    try:
        page.goto(f"{base}/console/")
        expect(page.locator("tr.node")).to_have_count(3, timeout=15_000)
        page.click("#add-node summary")
        page.fill("#add-id", "sitl-1")
        page.fill("#add-port", str(node_ports(0, offset).gcs_local))
        page.fill("#add-camp", "green")
        page.click("#add-node-form button[type=submit]")
        expect(page.locator("#result-title")).to_contain_text("added sitl-1", timeout=10_000)
        row = page.locator("tr.node[data-node='sitl-1']")
        expect(row.locator("td.link-connected")).to_have_count(1, timeout=15_000)
        expect(page.locator("h4", has_text="green")).to_have_count(1)
        # the same address twice is refused, and says why
        page.fill("#add-id", "sitl-again")
        page.click("#add-node-form button[type=submit]")
        expect(page.locator("#error")).to_contain_text("sitl-1", timeout=10_000)
        expect(page.locator("tr.node")).to_have_count(4)
        # a scenario node has no remove button; the external one has
        page.locator("tr.node[data-node=quad] td").nth(1).click()
        expect(page.locator("#detail button[data-remove]")).to_have_count(0)
        row.locator("td").nth(1).click()
        page.click("#detail button[data-remove='sitl-1']")
        expect(page.locator("tr.node")).to_have_count(3, timeout=10_000)
        expect(page.locator("#result-title")).to_contain_text("removed sitl-1")
        assert errors == []
    finally:
        endpoints.close()
        runner.close()


PNG_1PX = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360f8cfc0f01f0005000201a1d3a3b80000000049454e44ae426082"
)


def test_online_tiles_are_optional_and_line_up_with_the_nodes(live, console_page):
    """Off at first (the map needs no network); switched on, the Web Mercator tiles under
    the grid are the ones covering the view, and the tile holding a node lies under its
    marker. The tile server is the test's (the browser never leaves the machine)."""
    import json
    import math

    from playwright.sync_api import expect

    base, _ = live
    page, errors = console_page
    asked: list[str] = []

    def tile(route):
        asked.append(route.request.url)
        route.fulfill(status=200, content_type="image/png", body=PNG_1PX)

    page.route("https://tile.openstreetmap.org/**", tile)
    page.goto(f"{base}/console/")
    markers = page.locator("#map g.node-marker")
    expect(markers).to_have_count(3, timeout=15_000)
    expect(page.locator("#tiles-switch")).to_be_visible()
    page.wait_for_timeout(500)
    assert page.locator("#map image.tile").count() == 0 and asked == []
    page.check("#tiles")
    expect(page.locator("#attribution")).to_contain_text("OpenStreetMap contributors")
    images = page.locator("#map image.tile")
    expect(images).not_to_have_count(0)
    deadline = time.monotonic() + 10
    while not asked and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    assert asked and all(re.search(r"/\d+/\d+/\d+\.png$", u) for u in asked), asked
    # a wheel notch: the operator's view, which the map keeps (it no longer re-frames flying nodes)
    box = page.locator("#map").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.wheel(0, -100)
    page.wait_for_timeout(300)
    # the tile that holds the quad, at the zoom drawn, lies under the quad's marker (both
    # measured in one go: the map redraws every second)
    quad = next(
        n
        for n in json.loads(urllib.request.urlopen(f"{base}/api/console/nodes", timeout=10).read())
        if n["node_id"] == "quad"
    )
    lat, lon = math.radians(quad["telemetry"]["lat_deg"]), quad["telemetry"]["lon_deg"]
    got = page.evaluate("""() => {
        const href = document.querySelector("#map image.tile").getAttribute("href");
        const z = Number(/\\/(\\d+)\\/\\d+\\/\\d+\\.png$/.exec(href)[1]);
        const tiles = [...document.querySelectorAll("#map image.tile")].map(t => {
            const r = t.getBoundingClientRect();
            return { href: t.getAttribute("href"), x: r.x, y: r.y, w: r.width, h: r.height };
        });
        const m = document.querySelector("#map g.node-marker[data-node=quad] path").getBoundingClientRect();
        return { z, tiles, cx: m.x + m.width / 2, cy: m.y + m.height / 2 };
    }""")
    z = got["z"]
    assert all(f"/{z}/" in t["href"] for t in got["tiles"])
    tx = int((lon + 180) / 360 * 2**z)
    ty = int((1 - math.log(math.tan(lat) + 1 / math.cos(lat)) / math.pi) / 2 * 2**z)
    (t,) = [t for t in got["tiles"] if t["href"].endswith(f"/{z}/{tx}/{ty}.png")]
    assert t["x"] <= got["cx"] <= t["x"] + t["w"] and t["y"] <= got["cy"] <= t["y"] + t["h"], (t, got["cx"], got["cy"])
    page.uncheck("#tiles")
    expect(images).to_have_count(0)
    expect(page.locator("#attribution")).to_be_hidden()
    assert errors == []


@pytest.mark.parametrize(
    "live", [{"admin_token": "admin-secret-1", "operator_tokens": {"red": "red-secret-3"}}], indirect=True
)
def test_an_operator_sees_its_camp_and_no_endpoint_form(live, console_page):
    from playwright.sync_api import expect

    base, _ = live
    page, errors = console_page
    page.goto(f"{base}/console/")
    expect(page.locator("#whoami")).to_contain_text("not signed in")
    page.fill("#token", "red-secret-3")
    page.locator("#token").dispatch_event("change")
    expect(page.locator("#whoami")).to_contain_text("operator of red")
    expect(page.locator("tr.node")).to_have_count(1, timeout=15_000)  # the red quad only
    expect(page.locator("tr.node[data-node=quad]")).to_have_count(1)
    expect(page.locator("#add-node")).to_be_hidden()
    page.fill("#token", "admin-secret-1")
    page.locator("#token").dispatch_event("change")
    expect(page.locator("#whoami")).to_contain_text("admin")
    expect(page.locator("tr.node")).to_have_count(3, timeout=15_000)
    expect(page.locator("#add-node")).to_be_visible()
    assert errors == []


def _posts(page, path: str) -> list[dict]:
    """The JSON bodies the page posts to ``path``, as they leave the page."""
    bodies: list[dict] = []
    page.on(
        "request", lambda r: bodies.append(r.post_data_json) if r.method == "POST" and r.url.endswith(path) else None
    )
    return bodies


def _answers(page, path: str) -> list[dict]:
    """The JSON answers the page gets from ``path``."""
    out: list[dict] = []
    page.on("response", lambda r: out.append(r.json()) if r.url.endswith(path) and r.ok else None)
    return out


def _saved(page, button: str) -> str:
    """Click a save button and read the file the page hands to the browser."""
    with page.expect_download() as download:
        page.click(button)
    return Path(download.value.path()).read_text()


# DO_CHANGE_SPEED as Mission Planner and PX4 users write it: airspeed (param1 0), a throttle (param3), frame 3;
# one right after another, and one before an item without a position
SPEEDS_WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.001000\t8.001000\t412.500000\t1
1\t0\t3\t22\t15\t0\t0\tnan\t47.001100\t8.001000\t30\t1
2\t0\t3\t178\t0\t14\t40\t0\t0\t0\t0\t1
3\t0\t3\t16\t0\t0\t0\tnan\t47.002000\t8.002000\t40\t1
4\t0\t2\t178\t1\t6\t-1\t0\t0\t0\t0\t1
5\t0\t2\t178\t0\t18\t55\t0\t0\t0\t0\t1
6\t0\t3\t16\t0\t0\t0\tnan\t47.003000\t8.001500\t45\t1
7\t0\t2\t178\t0\t9\t30\t0\t0\t0\t0\t1
8\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


def test_the_mission_editor_leaves_unedited_items_as_they_came_and_saves_the_files_home(live, console_page):
    """Items the operator did not touch leave the page exactly as the server parsed them (DO_CHANGE_SPEED's speed
    type, frame and throttle too), in a save and in a push; a saved WPL or .plan carries the file's home."""
    from playwright.sync_api import expect

    base, _ = live
    page, errors = console_page
    parsed, exports, pushes = (
        _answers(page, "/api/console/files/mission"),
        _posts(page, "/api/console/files/mission/export"),
        _posts(page, "/api/console/mission"),
    )
    page.goto(f"{base}/console/")
    expect(page.locator("tr.node")).to_have_count(3, timeout=15_000)
    page.set_input_files(
        "#mission-file", files=[{"name": "speeds.waypoints", "mimeType": "text/plain", "buffer": SPEEDS_WPL.encode()}]
    )
    expect(page.locator("#mission-table tbody tr")).to_have_count(6)  # 8 items: 2 speeds folded into their waypoints
    expect(page.locator("#mission-home")).to_contain_text("home 47.0010000, 8.0010000, 412.5 m AMSL")
    (items,) = [p["items"] for p in parsed]
    saved = _saved(page, "#mission-save")
    assert exports[-1]["items"] == items  # byte for byte: nothing re-made
    assert saved.splitlines()[1] == "0\t1\t0\t16\t0\t0\t0\t0\t47.00100000\t8.00100000\t412.500\t1"
    assert saved.splitlines()[3] == "2\t0\t3\t178\t0.0\t14.0\t40.0\t0.0\t0.00000000\t0.00000000\t0.000\t1"
    page.locator("input.node-select[data-node=quad]").check()
    page.click("#mission-push")
    expect(page.locator("#results tbody td.status-ok")).to_have_count(1, timeout=15_000)
    assert pushes[-1]["items"] == items
    # an edited speed changes that item's speed only
    page.locator("#mission-table input[data-f=speed][data-k='1']").fill("11")
    page.locator("#mission-table input[data-f=speed][data-k='1']").dispatch_event("change")
    _saved(page, "#mission-save")
    edited = exports[-1]["items"]
    assert edited[1] == {**items[1], "param2": 11} and edited[:1] + edited[2:] == items[:1] + items[2:]

    # a real QGroundControl plan: null yaws stay null, the file's plannedHomePosition is written back
    page.select_option("#mission-format", "plan")
    page.set_input_files("#mission-file", str(DATA / "mavsdk" / "qgroundcontrol_sample.plan"))
    expect(page.locator("#mission-ignored")).to_contain_text("IMAGE_START_CAPTURE (2000) at item 2")
    expect(page.locator("#mission-home")).to_contain_text("home 47.3977507, 8.5456075")
    plan = json.loads(_saved(page, "#mission-save"))
    assert exports[-1]["items"] == parsed[-1]["items"] and parsed[-1]["items"][1]["param4"] is None
    assert plan["mission"]["plannedHomePosition"] == [47.3977507, 8.5456075, 488.93101752001763]
    assert [it["params"][3] for it in plan["mission"]["items"] if it["command"] == 16] == [None, None, None]
    assert errors == []


def test_parameter_types_survive_load_edit_save_and_push_through_the_page(live, console_page):
    """A real PX4 export loaded, edited and saved keeps every MAV_PARAM_TYPE (365 whole-valued REAL32 stay 9);
    a push carries the file's types and the node refuses a mismatch; ArduPilot files load too."""
    from playwright.sync_api import expect

    base, _ = live
    page, errors = console_page
    exports, pushes = _posts(page, "/api/console/files/params/export"), _posts(page, "/api/console/params")
    page.goto(f"{base}/console/")
    expect(page.locator("tr.node")).to_have_count(3, timeout=15_000)
    accept = page.locator("#param-file").get_attribute("accept").split(",")
    assert {".params", ".parm", ".param"} <= set(accept)
    px4 = DATA / "px4" / "SITL_RC_MANUAL_SYSID_BASELINE.params"
    rows = {r[2]: r for r in (line.split("\t") for line in px4.read_text().splitlines() if not line.startswith("#"))}
    page.set_input_files("#param-file", str(px4))
    expect(page.locator("#param-text")).to_have_value(re.compile(r"ASPD_FS_INTEG=5\n"))
    text = page.locator("#param-text").input_value().replace("ASPD_FS_INTEG=5\n", "ASPD_FS_INTEG=6\n")
    page.fill("#param-text", text)  # an edit: the value changes, the type does not
    saved = {
        r[2]: r
        for r in (line.split("\t") for line in _saved(page, "#param-save").splitlines() if not line.startswith("#"))
    }
    assert {n: r[4] for n, r in saved.items()} == {n: r[4] for n, r in rows.items()}
    assert sum(1 for r in saved.values() if r[4] == "9" and float(r[3]) == int(float(r[3]))) == 365
    assert saved["ASPD_FS_INTEG"][3:] == ["6.0", "9"] and saved["ASPD_BETA_GATE"][3:] == ["1", "6"]
    assert len(exports[-1]["types"]) == 710

    small = "1\t1\tNAV_ACC_RAD\t7.000000000000000000\t9\n1\t1\tBAT1_N_CELLS\t4\t6\n1\t1\tMIS_TAKEOFF_ALT\t5\t6\n"
    page.set_input_files(
        "#param-file", files=[{"name": "small.params", "mimeType": "text/plain", "buffer": small.encode()}]
    )
    expect(page.locator("#param-text")).to_have_value("NAV_ACC_RAD=7\nBAT1_N_CELLS=4\nMIS_TAKEOFF_ALT=5")
    page.locator("input.node-select[data-node=quad]").check()
    page.click("#param-push")
    expect(page.locator("#results tbody td.status-partial")).to_have_count(1, timeout=15_000)
    expect(page.locator("#results tbody tr")).to_contain_text("MIS_TAKEOFF_ALT refused")
    expect(page.locator("#results tbody tr")).to_contain_text("2 verified")
    assert pushes[-1]["types"] == {"NAV_ACC_RAD": 9, "BAT1_N_CELLS": 6, "MIS_TAKEOFF_ALT": 6}

    page.set_input_files("#param-file", str(DATA / "ardupilot" / "copter.parm"))
    expect(page.locator("#param-text")).to_have_value(re.compile(r"^EK2_ENABLE=1\nFRAME_TYPE=0\n"))
    page.set_input_files("#param-file", str(DATA / "ardupilot" / "Holybro-S500.param"))
    expect(page.locator("#param-text")).to_have_value(re.compile(r"^ATC_ACCEL_P_MAX=70000\n"))
    assert errors == []
