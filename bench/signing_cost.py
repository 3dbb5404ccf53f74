"""What MAVLink 2 signing costs per frame and per datagram (issue 12), signed against unsigned.

- ``encode``: framing one telemetry message (our ``link.encode``; signed: flag, checksum,
  SHA-256 signature), averaged over the GCS telemetry set (HEARTBEAT, ATTITUDE,
  GLOBAL_POSITION_INT, VFR_HUD, SYS_STATUS, …);
- ``restamp``: the streamer's re-stamping of one answer datagram from the I/O thread
  (a PARAM_VALUE; signed: also signed);
- ``datagram``: the frames of one full telemetry datagram (25 frames, ≤ 1,400 bytes signed)
  framed, as the streamer fills one;
- ``check``: the node's check of one received signed COMMAND_LONG (signature and replay table);
- with ``--streamer-rounds R``: the telemetry streamer process itself, 100 nodes (a fixed
  snapshot, FakeAutopilot handles, no simulation running), signed and unsigned alternating, R
  rounds of ``--window`` seconds each: its CPU per second, per message and per datagram.

Each figure is the median of ``--rounds`` rounds in which the unsigned and the signed variant
run back to back (order alternating), each round timing ``--n`` operations in CPU time of the
thread (``time.thread_time``: on a loaded machine wall time counts the time others ran).
Usage: .venv/bin/python bench/signing_cost.py [--rounds 15] [--n 20000] [--streamer-rounds 6 --window 6]
       [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink.decode import decode_datagram
from imflysim.mavlink.link import MAX_DATAGRAM, encode
from imflysim.mavlink.signing import SigningState, key_from_text, timestamp_now
from imflysim.mavlink.streamer import restamp

KEY = key_from_text("bench")
TELEMETRY = [
    mav.MAVLink_heartbeat_message(2, 12, 81, 0x04040000, 3, 3),
    mav.MAVLink_attitude_message(123456, 0.1, -0.2, 3.0, 0.01, 0.02, 0.03),
    mav.MAVLink_global_position_int_message(1000, 325680000, 1167850000, 145000, 120000, -120, 35, 4, 27000),
    mav.MAVLink_vfr_hud_message(18.2, 18.9, 271, 55, 120.5, -0.3),
    mav.MAVLink_sys_status_message(0x3F, 0x3F, 0x3F, 250, 16200, 350, 87, 0, 0, 0, 0, 0, 0),
    mav.MAVLink_gps_raw_int_message(10**12, 3, 325680000, 1167850000, 145000, 80, 120, 1890, 27000, 12),
    mav.MAVLink_altitude_message(10**6, 145.0, 145.1, 120.0, 120.0, 120.0, 0.0),
]


def sender(signed: bool) -> mav.MAVLink:
    m = mav.MAVLink(None, srcSystem=7, srcComponent=1)
    if signed:
        m.signing.secret_key, m.signing.link_id, m.signing.sign_outgoing = KEY, 0, True
        m.signing.timestamp = timestamp_now()
    return m


def time_encode(signed: bool, n: int) -> float:
    tx = sender(signed)
    msgs = TELEMETRY * (n // len(TELEMETRY))
    t0 = time.thread_time()
    for msg in msgs:
        encode(msg, tx)
    return (time.thread_time() - t0) / len(msgs)


def time_restamp(signed: bool, n: int) -> float:
    data = encode(
        mav.MAVLink_param_value_message(b"MPC_XY_CRUISE", 5.0, mav.MAV_PARAM_TYPE_REAL32, 1000, 17), sender(False)
    )
    signing = sender(True).signing if signed else None
    seq = (k % 256 for k in range(1 << 30)).__next__
    t0 = time.thread_time()
    for _ in range(n):
        restamp(data, seq, signing)
    return (time.thread_time() - t0) / n


FRAMES_PER_DATAGRAM = 25
"""A full telemetry datagram: 25 of these frames are ≈ 1,000 bytes unsigned, ≈ 1,300 signed (≤ MAX_DATAGRAM)."""


def time_datagram(signed: bool, n: int) -> float:
    """One telemetry datagram's frames (:data:`FRAMES_PER_DATAGRAM`), framed."""
    tx = sender(signed)
    msgs = [TELEMETRY[k % len(TELEMETRY)] for k in range(FRAMES_PER_DATAGRAM)]
    count = max(1, n // FRAMES_PER_DATAGRAM)
    t0 = time.thread_time()
    for _ in range(count):
        size = sum(len(encode(msg, tx)) for msg in msgs)
    assert size <= MAX_DATAGRAM
    return (time.thread_time() - t0) / count


def time_check(n: int) -> float:
    tx = sender(True)
    msgs = []
    for _ in range(n):
        msgs.extend(
            decode_datagram(encode(mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), tx)).messages
        )
    state = SigningState(KEY)
    state.check(msgs.pop(0))  # the stream is known: what every later message costs
    t0 = time.thread_time()
    for msg in msgs:
        state.check(msg)
    return (time.thread_time() - t0) / n


def streamer(rounds: int, window_s: float, nodes: int = 100) -> dict:
    """The streamer's CPU with every node streaming its GCS set, signed against unsigned (module docstring)."""
    from imflysim.bench import TELEMETRY_PORT_OFFSET, bench_scenario
    from imflysim.mavlink import MavlinkService
    from imflysim.sim.simulation import Simulation

    sim = Simulation(bench_scenario(nodes, "imfly_quad"))
    sim.step()
    keys = [key_from_text(f"bench node {i}") for i in range(nodes)]
    rows: dict[str, list[dict]] = {"unsigned": [], "signed": []}
    for r in range(rounds):
        for name in ("unsigned", "signed") if r % 2 == 0 else ("signed", "unsigned"):
            service = MavlinkService(
                sim,
                port_offset=TELEMETRY_PORT_OFFSET,
                signing_keys=keys if name == "signed" else None,
            ).start()
            try:
                time.sleep(1.0)  # every stream settles into its phase
                t0, cpu0, w0 = service.totals(), service.streamer_cpu_s, time.monotonic()
                time.sleep(window_s + 0.6)  # the streamer reports every 0.5 s
                t1, cpu1, wall = service.totals(), service.streamer_cpu_s, time.monotonic() - w0
            finally:
                service.close()
            cpu = cpu1 - cpu0
            msgs, grams = t1["tx_messages"] - t0["tx_messages"], t1["tx_datagrams"] - t0["tx_datagrams"]
            rows[name].append(
                {
                    "cpu_s_per_s": cpu / wall,
                    "us_per_message": 1e6 * cpu / msgs,
                    "us_per_datagram": 1e6 * cpu / grams,
                    "messages_per_s": msgs / wall,
                }
            )
    out = {name: {k: round(statistics.median(x[k] for x in v), 3) for k in v[0]} for name, v in rows.items()}
    out["us_per_message_signed_minus_unsigned_round_median"] = round(
        statistics.median(s["us_per_message"] - u["us_per_message"] for s, u in zip(rows["signed"], rows["unsigned"])),
        3,
    )
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--n", type=int, default=20000)
    p.add_argument("--streamer-rounds", type=int, default=0)
    p.add_argument("--window", type=float, default=6.0, help="seconds per streamer round")
    p.add_argument("--json")
    args = p.parse_args()
    out: dict = {"rounds": args.rounds, "n": args.n}
    for name, fn in (("encode", time_encode), ("restamp", time_restamp), ("datagram", time_datagram)):
        plain, signed = [], []
        for r in range(args.rounds):
            pair = ((False, plain), (True, signed)) if r % 2 == 0 else ((True, signed), (False, plain))
            for flag, into in pair:
                into.append(fn(flag, args.n) * 1e6)
        out[f"{name}_unsigned_us"] = round(statistics.median(plain), 3)
        out[f"{name}_signed_us"] = round(statistics.median(signed), 3)
        out[f"{name}_signing_adds_us"] = round(statistics.median(s - u for s, u in zip(signed, plain)), 3)
    out["check_signed_us"] = round(statistics.median(time_check(args.n) * 1e6 for _ in range(args.rounds)), 3)
    if args.streamer_rounds:
        out["streamer"] = streamer(args.streamer_rounds, args.window)
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
