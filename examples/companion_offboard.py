"""An outside companion computer for one IMFlySim node: MAVSDK flies it in Offboard over the node's MAVLink
endpoint (as a companion computer talks to PX4) while it talks to the other nodes over the data link through
the REST API (docs/swarm.md, "From outside").

It asks the server for the node's MAVLink ports (``GET /api/nodes/{id}``), listens where the node sends its
offboard link (PX4 SITL's layout: UDP 14540+i), arms and takes off if the node is on the ground, starts Offboard
with a velocity setpoint and flies ``--speed`` m/s towards ``--heading`` for ``--seconds`` (wall time), then
holds. Once a second it broadcasts its position to its group as a data-link message (``POST
/api/nodes/{id}/messages``: the radio's loss and latency apply) and prints what the data link delivered to it
(``GET /api/nodes/{id}/messages?since=…``). It ends with a JSON summary on the last line of its output.

Needs ``mavsdk`` (4.x, the native library: ``pip install "mavsdk>=4.1,<5"``) and nothing else beyond Python.

    .venv/bin/imflysim serve scenarios/default.yaml &          # any scenario; the server on :8000
    .venv/bin/python examples/companion_offboard.py --node quad-1 --seconds 20

With tokens configured pass the node's camp operator token (``--token`` or ``IMFLYSIM_TOKEN``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import urllib.error
import urllib.request

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry


class Api:
    """The few REST calls this companion makes (stdlib only)."""

    def __init__(self, base_url: str, token: str | None):
        self.base_url = base_url.rstrip("/")
        self.headers = {"Content-Type": "application/json"}
        if token:
            self.headers["Authorization"] = f"Bearer {token}"

    def call(self, method: str, path: str, body: dict | None = None) -> dict:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.base_url + path, data, self.headers, method=method)
        try:
            with urllib.request.urlopen(request, timeout=10) as response:
                return json.loads(response.read())
        except urllib.error.HTTPError as exc:
            raise SystemExit(f"{method} {path}: {exc.code} {exc.read().decode(errors='replace')}") from None


def wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--server", default="http://127.0.0.1:8000")
    ap.add_argument("--node", required=True, help="the node id (GET /api/nodes lists them)")
    ap.add_argument("--token", default=os.environ.get("IMFLYSIM_TOKEN"))
    ap.add_argument("--seconds", type=float, default=20.0, help="how long to fly in Offboard (wall time)")
    ap.add_argument("--speed", type=float, default=3.0, help="m/s")
    ap.add_argument("--heading", type=float, default=0.0, help="degrees from north")
    ap.add_argument("--altitude", type=float, default=20.0, help="take-off altitude when on the ground (m)")
    args = ap.parse_args()

    api = Api(args.server, args.token)
    node = api.call("GET", f"/api/nodes/{args.node}")
    group, port = node["group"], node["mavlink"]["offboard_remote_port"]
    print(f"{args.node}: group {group}, MAVLink system {node['mavlink']['system_id']} on UDP {port}", flush=True)

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        if int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) != 0:
            raise SystemExit(f"MAVSDK could not listen on UDP {port}")
        system = sdk.first_autopilot(15.0)
        if system is None:
            raise SystemExit(f"no autopilot heard on UDP {port}")
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait(lambda: not math.isnan(telemetry.position().latitude_deg), 15.0, "a position")
        if not telemetry.in_air():
            action.arm()
            action.set_takeoff_altitude(args.altitude)
            action.takeoff()
            wait(lambda: -telemetry.position_velocity_ned().position.down_m > 0.9 * args.altitude, 60.0, "take-off")
        start = telemetry.position_velocity_ned().position
        heading = math.radians(args.heading)
        setpoint = VelocityNedYaw(args.speed * math.cos(heading), args.speed * math.sin(heading), 0.0, args.heading)
        for _ in range(10):  # PX4 engages Offboard only on a stream of setpoints (> 2 Hz), so stream first
            offboard.set_velocity_ned(setpoint)
            time.sleep(0.1)
        offboard.start()
        print(f"{args.node}: offboard, {args.speed:g} m/s towards {args.heading:g} deg", flush=True)

        cursor, sent, heard, senders = 0, 0, 0, set()
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            offboard.set_velocity_ned(setpoint)
            pos = telemetry.position_velocity_ned().position
            text = json.dumps({"from": args.node, "north_m": round(pos.north_m, 2), "east_m": round(pos.east_m, 2)})
            api.call("POST", f"/api/nodes/{args.node}/messages", {"text": text, "kind": "group", "destination": group})
            sent += 1
            page = api.call("GET", f"/api/nodes/{args.node}/messages?since={cursor}")
            cursor = page["cursor"]
            for m in page["messages"]:
                heard += 1
                senders.add(m["sender"])
                print(f"  heard {m['sender']} at {m['receive_time_s']:.2f} s: {m['text'] or m['payload_b64']}")
            time.sleep(1.0)
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, args.heading))
        end_pos = telemetry.position_velocity_ned().position
        mode = telemetry.flight_mode().name
        offboard.stop()  # MAVSDK asks for Hold
        moved = math.hypot(end_pos.north_m - start.north_m, end_pos.east_m - start.east_m)
        print(
            json.dumps(
                {
                    "node": args.node,
                    "moved_m": round(moved, 2),
                    "flight_mode": mode,
                    "messages_sent": sent,
                    "messages_heard": heard,
                    "heard_from": sorted(senders),
                }
            ),
            flush=True,
        )
    finally:
        sdk.destroy()


if __name__ == "__main__":
    sys.exit(main())
