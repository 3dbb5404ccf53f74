"""``/api/datalink``: link figures, a node's links, the overview, switching a jammer, camp tokens.

A real runtime (real JSBSim) on a small scenario with the data link modelled: a Wi-Fi mesh
between the UAVs (camps on one shared channel, so red hears blue), a ground station per camp
and a jammer zone. Messages are sent with the ``SendMessage`` boundary command and routed by
the running simulation; the figures are what the router counted.
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from imflysim.api import create_app
from imflysim.datalink.messages import MessageKind
from imflysim.runtime import Runtime
from imflysim.sim.boundary import SendMessage

LINKED_YAML = textwrap.dedent(
    """\
    name: linked
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    camps:
      - {name: blue, color: "#3070ff"}
      - {name: red, color: "#ff3030"}
    groups:
      - {name: fw, count: 2, model: imfly_fw, camp: blue, altitude_m: 150, estimator: truth}
      - {name: quad, model: imfly_quad, camp: red, altitude_m: 0, layout: {center: {north_m: -200}}, estimator: truth}
    datalink:
      inter_uav: {radio: {preset: wifi_mesh_2g4}, channels: shared}
      ground_stations:
        - {name: blue-gcs, position: {north_m: 0, east_m: 100}, camps: [blue]}
        - {name: red-gcs, position: {north_m: -200, east_m: 100}, camps: [red]}
      jammers:
        - {name: valley, position: {north_m: 5000, east_m: 0}, radius_m: 500, noise_rise_db: 40, start_s: 1000}
    """
)
ADMIN, RED, BLUE = "admin-tok-0123", "red-tok-89ab", "blue-tok-cdef"


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def linked(api_settings) -> Iterator[tuple[TestClient, Runtime]]:
    path = api_settings.scenarios_dir / "linked.yaml"
    path.write_text(LINKED_YAML)
    settings = api_settings.model_copy(
        update={
            "scenario": path,
            "mavlink": False,
            "admin_token": SecretStr(ADMIN),
            "operator_tokens": {"red": SecretStr(RED), "blue": SecretStr(BLUE)},
        }
    )
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


def _exchange(runtime: Runtime) -> None:
    """fw-1 broadcasts, quad unicasts to fw-2; flown long enough for every reception to be decided."""
    sim = runtime.runner.simulation
    sim.submit(0, SendMessage(b"b" * 60))
    sim.submit(2, SendMessage(b"u" * 30, MessageKind.UNICAST, "fw-2"))
    runtime.runner.run_until(sim.time_s + 0.5)


def test_links_have_the_issue_shape_and_count_what_was_routed(linked):
    client, runtime = linked
    _exchange(runtime)
    body = client.get("/api/datalink/links", headers=_auth(ADMIN)).json()
    inter = {(r["src"], r["dst"]): r for r in body["links"] if r["kind"] == "inter_uav"}
    assert set(inter) == {("fw-1", "fw-2"), ("fw-1", "quad"), ("quad", "fw-2")}
    row = inter[("quad", "fw-2")]
    for key in ("sent", "delivered", "dropped", "latency_ms_p50", "latency_ms_p95", "rssi_dbm", "snr_db", "distance_m"):
        assert key in row
    assert row["sent"] == 1 and row["delivered"] == 1 and row["dropped"] == {}
    assert 180 < row["distance_m"] < 260 and row["rssi_dbm"] < -40 and row["latency_ms_p50"] > 0
    only = client.get("/api/datalink/links", params={"node": "quad"}, headers=_auth(ADMIN)).json()["links"]
    assert {(r["src"], r["dst"]) for r in only} == {("fw-1", "quad"), ("quad", "fw-2")}


def test_a_camp_token_sees_its_camp_only(linked):
    client, runtime = linked
    _exchange(runtime)
    blue = client.get("/api/datalink/links", headers=_auth(BLUE)).json()["links"]
    assert {(r["src"], r["dst"]) for r in blue} == {("fw-1", "fw-2")}
    red = client.get("/api/datalink/links", headers=_auth(RED)).json()["links"]
    assert red == []  # the quad's links all have a blue end
    assert client.get("/api/datalink/links", params={"camp": "blue"}, headers=_auth(RED)).status_code == 403
    assert client.get("/api/datalink/links", params={"node": "fw-1"}, headers=_auth(RED)).status_code == 403
    assert client.get("/api/datalink/nodes/fw-1", headers=_auth(RED)).status_code == 403
    assert client.get("/api/datalink/links").status_code == 401
    over = client.get("/api/datalink", headers=_auth(RED)).json()
    assert [s["name"] for s in over["ground_stations"]] == ["red-gcs"]


def test_unknown_node_or_camp_is_404_naming_it(linked):
    client, _ = linked
    r = client.get("/api/datalink/nodes/nobody", headers=_auth(ADMIN))
    assert r.status_code == 404 and "nobody" in r.json()["detail"]
    r = client.get("/api/datalink/links", params={"camp": "green"}, headers=_auth(ADMIN))
    assert r.status_code == 404 and "green" in r.json()["detail"] and "blue" in r.json()["detail"]


def test_node_view_has_its_radio_and_its_ground_link(linked):
    client, runtime = linked
    _exchange(runtime)
    body = client.get("/api/datalink/nodes/quad", headers=_auth(RED)).json()
    assert body["node_id"] == "quad" and body["camp"] == "red"
    assert body["inter_uav"]["messages_sent"] == 1 and body["inter_uav"]["messages_received"] == 1
    ground = body["ground"]
    assert ground["station"] == "red-gcs" and ground["connected"] is True
    assert 90 < ground["distance_m"] < 120 and ground["downlink"]["rssi_dbm"] < 0
    assert set(ground["radio_status"]) == {"ground", "air"}


def test_switching_a_jammer_is_the_referees_and_an_unknown_one_changes_nothing(linked):
    client, runtime = linked
    over = client.get("/api/datalink", headers=_auth(ADMIN)).json()
    assert over["inter_uav_modelled"] and over["ground_link_modelled"]
    (jam,) = over["jammers"]
    assert jam["name"] == "valley" and jam["kind"] == "zone" and jam["active"] is False and jam["forced"] is None
    assert client.put("/api/datalink/jammers/valley", json={"active": True}, headers=_auth(RED)).status_code == 403
    r = client.put("/api/datalink/jammers/valley", json={"active": True}, headers=_auth(ADMIN))
    assert r.status_code == 200 and r.json()["active"] is True and r.json()["forced"] is True
    r = client.put("/api/datalink/jammers/nope", json={"active": True}, headers=_auth(ADMIN))
    assert r.status_code == 404 and "nope" in r.json()["detail"] and "valley" in r.json()["detail"]
    assert client.put("/api/datalink/jammers/valley", json={"on": 1}, headers=_auth(ADMIN)).status_code == 422
    r = client.put("/api/datalink/jammers/valley", json={"active": None}, headers=_auth(ADMIN))
    assert r.json()["active"] is False and r.json()["forced"] is None
    seq, events = runtime.datalink.events_after(0)
    assert [(e.jammer, e.active) for e in events if hasattr(e, "jammer")] == [("valley", True), ("valley", None)]


def _stream_events(ws, want: int) -> list[dict]:
    """Read the stream until ``want`` data-link events came (frames and tables are skipped)."""
    import json

    events: list[dict] = []
    for _ in range(200):
        message = ws.receive()
        text = message.get("text")
        if text is not None and json.loads(text).get("type") == "datalink_events":
            events += json.loads(text)["events"]
            if len(events) >= want:
                return events
    raise AssertionError(f"only {events} came")


def test_link_events_on_the_stream_by_camp(linked):
    client, runtime = linked
    with (
        client.websocket_connect("/api/stream?hz=30", headers=_auth(ADMIN)) as admin,
        client.websocket_connect("/api/stream?hz=30", headers=_auth(RED)) as red,
    ):
        for ws in (admin, red):
            ws.receive()  # the node table
            ws.receive()  # the first frame
        runtime.runner.run_until(0.5)  # the ground links come up at the first update
        client.put("/api/datalink/jammers/valley", json={"active": True}, headers=_auth(ADMIN))
        runtime.runner.run_until(1.0)
        seen = _stream_events(admin, 4)
        assert sorted((e["node_id"], e["station"], e["state"]) for e in seen if e["kind"] == "link") == [
            ("fw-1", "blue-gcs", "connected"),
            ("fw-2", "blue-gcs", "connected"),
            ("quad", "red-gcs", "connected"),
        ]
        assert [(e["jammer"], e["active"]) for e in seen if e["kind"] == "jammer"] == [("valley", True)]
        (only,) = _stream_events(red, 1)
        assert only["kind"] == "link" and only["node_id"] == "quad"
