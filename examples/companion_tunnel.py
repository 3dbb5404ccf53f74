"""A companion computer that talks to the other nodes over its node's MAVLink endpoint only: TUNNEL (pymavlink).

It binds a UDP socket, sends its node an empty TUNNEL (payload type 40000: it subscribes the link), then once a
second a text message to every node (``target_system`` 0) — or to one (``--to SYSID``) — and prints every TUNNEL
the data link delivered to its node: who sent it (the MAVLink source system) and the text. It ends with a JSON
summary line. The node's offboard port is PX4 SITL's 14580 + i (node i, system id i + 1; docs/mavlink.md).

    .venv/bin/python examples/companion_tunnel.py --port 14581 --sysid 2 --seconds 20
"""

from __future__ import annotations

import argparse
import json
import socket
import time

from pymavlink.dialects.v20 import common as mav

TO_TARGET = 40_000
"""IMFlySim's TUNNEL payload type for inter-UAV messages (docs/swarm.md, "Over MAVLink: TUNNEL")."""
ONBOARD_COMPUTER = 191


def tunnel(payload: bytes, target_system: int = 0):
    return mav.MAVLink_tunnel_message(target_system, 0, TO_TARGET, len(payload), payload.ljust(128, b"\0"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=14580, help="the node's offboard port (14580 + node index)")
    ap.add_argument("--sysid", type=int, default=1, help="the node's MAVLink system id (node index + 1)")
    ap.add_argument("--to", type=int, default=0, help="a system id to send to (0: every node)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--text", default="hello")
    args = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    node = (args.host, args.port)
    tx = mav.MAVLink(None, srcSystem=args.sysid, srcComponent=ONBOARD_COMPUTER)
    rx = mav.MAVLink(None)
    rx.robust_parsing = True

    def send(msg) -> None:
        sock.sendto(msg.pack(tx), node)
        tx.seq = (tx.seq + 1) % 256

    send(tunnel(b""))  # subscribe: deliveries come to this socket from now on
    sent, heard, refused = 0, [], []
    next_send = time.monotonic()
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            send(tunnel(f"{args.text} #{sent} from system {args.sysid}".encode(), args.to))
            sent += 1
            next_send += 1.0
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            continue
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "TUNNEL" and m.payload_type == TO_TARGET:
                text = bytes(m.payload[: m.payload_length]).decode("utf-8", "replace")
                heard.append({"from": m.get_srcSystem(), "text": text})
                print(f"from system {m.get_srcSystem()}: {text}", flush=True)
            elif m.get_type() == "STATUSTEXT" and m.text.startswith("TUNNEL refused"):
                refused.append(m.text)
    print(json.dumps({"sent": sent, "heard": len(heard), "heard_from": sorted({h["from"] for h in heard}),
                      "refused": refused}))  # fmt: skip


if __name__ == "__main__":
    main()
