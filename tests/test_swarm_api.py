"""The swarm layer's REST surface on a real runtime (JSBSim, the autopilot, the onboard runners in the shards):
``GET /api/swarm/formations``, ``POST /api/swarm/formation`` (the operator-of-camp rule), ``GET /api/swarm/onboard``,
``GET /api/referee/score``; camp isolation of commands and views; bad input refused, nothing changed.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from imflysim.api import create_app
from imflysim.runtime import Runtime
from scenario_factory import make_scenario

ADMIN, OBSERVER, RED, BLUE = "admin-tok-sw2", "observer-tok-sw2", "red-tok-sw2", "blue-tok-sw2"


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _group(name: str, camp: str, east: float, shape: str, **extra) -> dict:
    return {
        "name": name,
        "count": 3,
        "model": "imfly_quad",
        "camp": camp,
        "altitude_m": 30,
        "estimator": "truth",
        "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 0, "east_m": east}},
        "formation": {"shape": shape, "spacing_m": 10},
        **extra,
    }


@pytest.fixture
def swarm_api(api_settings) -> Iterator[tuple[TestClient, Runtime]]:
    settings = api_settings.model_copy(
        update={
            "mavlink": False,
            "admin_token": SecretStr(ADMIN),
            "observer_token": SecretStr(OBSERVER),
            "operator_tokens": {"red": SecretStr(RED), "blue": SecretStr(BLUE)},
        }
    )
    runtime = Runtime(settings, speed=None)
    runtime.apply_scenario(
        make_scenario(
            groups=[
                _group("rq", "red", 0, "column", onboard={"class": "swarm_algorithms:RaisesAt"}),
                _group("bq", "blue", 300, "line_abreast"),
            ],
            engagement={"weapon": {"half_angle_deg": 10, "range_m": 50}},
        )
    )
    sim = runtime.runner.simulation
    for _ in range(15):  # half a second: the runners have stepped, rq's algorithm has raised
        runtime.runner.latest = sim.step()
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


def test_formations_are_seen_by_camp(swarm_api):
    client, _ = swarm_api
    red = client.get("/api/swarm/formations", headers=bearer(RED)).json()
    assert [f["group"] for f in red] == ["rq"]
    both = client.get("/api/swarm/formations", headers=bearer(OBSERVER)).json()
    assert [f["group"] for f in both] == ["rq", "bq"]
    bq = both[1]
    assert bq["shape"] == "line_abreast" and bq["leader"] == "bq-1"
    assert [s["node"] for s in bq["slots"]] == ["bq-1", "bq-2", "bq-3"] and bq["slots"][0]["frd_m"] == [0.0, 0.0, 0.0]
    assert set(bq["errors_m"]) == {"bq-2", "bq-3"} and bq["summary"]["samples"] >= 1 and bq["rms_series"]


def test_an_operator_changes_its_camps_formation_and_every_member_is_told(swarm_api):
    client, runtime = swarm_api
    r = client.post(
        "/api/swarm/formation", json={"group": "bq", "shape": "column", "spacing_m": 15}, headers=bearer(BLUE)
    )
    assert r.status_code == 200, r.text
    assert (r.json()["shape"], r.json()["spacing_m"]) == ("column", 15.0)
    view = client.get("/api/swarm/formations", headers=bearer(BLUE)).json()[0]
    assert (view["shape"], view["spacing_m"]) == ("column", 15.0)
    sim = runtime.runner.simulation
    runtime.runner.latest = sim.step()  # the command reaches the shard at the next boundary
    for _ in range(3):
        runtime.runner.latest = sim.step()  # and the followers at their next step (10 Hz)
    onboard = sim.shards[0].onboard
    shapes = {
        onboard.node_ids[k]: onboard.runners[k].instance.shape.value
        for k in onboard.rows
        if "bq" in onboard.node_ids[k]
    }
    assert shapes == {"bq-1": "column", "bq-2": "column", "bq-3": "column"}


@pytest.mark.parametrize(
    ("token", "body", "status", "says"),
    [
        (RED, {"group": "bq", "shape": "column"}, 403, "another camp"),
        (OBSERVER, {"group": "bq", "shape": "column"}, 403, "operator"),
        (BLUE, {"group": "nope", "shape": "column"}, 404, "no group 'nope'"),
        (BLUE, {"group": "bq", "shape": "triangle"}, 422, "shape"),
        (BLUE, {"group": "bq", "spacing_m": 0}, 422, "spacing_m"),
        (BLUE, {"group": "bq"}, 422, "at least one of"),
        (BLUE, {"group": "bq", "shape": "user", "slots": [{"forward_m": 0}]}, 400, "1 slots for the 3 nodes"),
    ],
)
def test_a_bad_or_foreign_formation_command_is_refused_and_changes_nothing(swarm_api, token, body, status, says):
    client, _ = swarm_api
    r = client.post("/api/swarm/formation", json=body, headers=bearer(token))
    assert r.status_code == status, r.text
    assert says in r.text
    view = client.get("/api/swarm/formations", headers=bearer(ADMIN)).json()[1]
    assert (view["shape"], view["spacing_m"]) == ("line_abreast", 10.0)


def test_onboard_state_and_faults_by_camp(swarm_api):
    client, _ = swarm_api
    red = client.get("/api/swarm/onboard", headers=bearer(RED)).json()
    assert [n["node"] for n in red] == ["rq-1", "rq-2", "rq-3"]
    assert all(n["state"] == "faulted" for n in red)
    fault = red[0]["last_fault"]
    assert fault["kind"] == "exception" and "ZeroDivisionError" in fault["message"] and "_divide" in fault["traceback"]
    blue = client.get("/api/swarm/onboard", headers=bearer(BLUE)).json()
    assert [n["node"] for n in blue] == ["bq-1", "bq-2", "bq-3"] and all(n["state"] == "running" for n in blue)
    assert client.post("/api/swarm/onboard/rq-1/restart", headers=bearer(BLUE)).status_code == 403
    assert client.post("/api/swarm/onboard/rq-1/restart", headers=bearer(RED)).status_code == 200


def test_the_score(swarm_api):
    client, _ = swarm_api
    score = client.get("/api/referee/score", headers=bearer(OBSERVER)).json()
    assert {c["camp"] for c in score["camps"]} == {"red", "blue"}
    assert score["over"] is False and score["shots"] == 0 and score["survivors"]["red"] == ["rq-1", "rq-2", "rq-3"]


def test_no_engagement_no_score(api_client):
    r = api_client.get("/api/referee/score")
    assert r.status_code == 404 and "no engagement" in r.text


def _swarm_events(ws, want) -> list[dict]:
    """Read the stream until an event for which ``want(event)`` came (frames and tables are skipped)."""
    import json

    events: list[dict] = []
    for _ in range(300):
        text = ws.receive().get("text")
        if text is not None and json.loads(text).get("type") == "swarm_events":
            events += json.loads(text)["events"]
            if any(want(e) for e in events):
                return events
    raise AssertionError(f"only {events} came")


def test_swarm_events_on_the_stream_by_camp(swarm_api):
    client, runtime = swarm_api
    with (
        client.websocket_connect("/api/stream?hz=30", headers=bearer(RED)) as red,
        client.websocket_connect("/api/stream?hz=30", headers=bearer(BLUE)) as blue,
    ):
        # the faults of the fixture's flight come first (before the first frame)
        seen_red = _swarm_events(red, lambda e: e["type"] == "OnboardFault")
        client.post("/api/swarm/formation", json={"group": "bq", "shape": "column"}, headers=bearer(BLUE))
        runtime.runner.run_until(1.0)
        seen_blue = _swarm_events(blue, lambda e: e["type"] == "FormationChanged")
        assert [(e["group"], e["shape"]) for e in seen_blue if e["type"] == "FormationChanged"] == [("bq", "column")]
        assert not [e for e in seen_blue if e["type"] == "OnboardFault"]  # red's faults are red's
        faults = sorted(e["node_id"] for e in seen_red if e["type"] == "OnboardFault")
        assert faults == ["rq-1", "rq-2", "rq-3"] and "ZeroDivisionError" in seen_red[0]["message"]
        assert not [e for e in seen_red if e["type"] == "FormationChanged"]
