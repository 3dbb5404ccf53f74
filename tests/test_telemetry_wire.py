"""The streamed telemetry's frames made from field values (``mavlink/wire.py``) and the streamer's burst send.

Every telemetry builder returns a ``wire.Outgoing``; its frame must be, byte for byte, what the framing it replaced
(``link.encode`` of the pymavlink message, itself held to pymavlink's ``pack`` in test_mavlink_wire.py) makes of the
same message — on real snapshots (JSBSim, the sensor models and the EKF, or truth), on snapshots with edge values
(NaN, infinities, negative altitudes, values out of range), unsigned and signed; pymavlink parses it with the right
checksum. The streamer queues a pass's datagrams and sends them back to back at its end (``send_pending``).
"""

from __future__ import annotations

import dataclasses
import math
import socket
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.bench import bench_scenario
from imflysim.mavlink import px4, telemetry, wire
from imflysim.mavlink.link import LinkKind, encode
from imflysim.mavlink.signing import configure_outgoing
from imflysim.mavlink.streamer import LinkSetup, _Streamer, link_id
from imflysim.sim.simulation import Simulation
from mavlink_samples import MESSAGES

KEY = bytes(range(32))


def _tx(seq: int = 7, system_id: int = 42, signed: bool = False) -> mav.MAVLink:
    tx = mav.MAVLink(None, srcSystem=system_id, srcComponent=px4.COMPONENT_ID)
    tx.seq = seq
    if signed:
        configure_outgoing(tx.signing, KEY, 1, 0)
        tx.signing.timestamp = 123_456_789  # both senders at the same timestamp (configure_outgoing takes the clock)
    return tx


def _frames_agree(out: wire.Outgoing, seq: int = 7, signed: bool = False) -> bytes:
    """``out``'s frame from ``wire.encode`` equals ``link.encode`` of its pymavlink message (or both refuse the
    values with the same error); returns the frame."""
    ours, old = _tx(seq, signed=signed), _tx(seq, signed=signed)
    try:
        reference = encode(out.message(), old)
    except Exception as exc:  # noqa: BLE001 - the same refusal is what is asserted
        with pytest.raises(type(exc)):
            wire.encode(out, ours)
        return b""
    data = wire.encode(out, ours)
    assert data == reference, out.layout.name
    assert ours.signing.timestamp == old.signing.timestamp
    return data


def _parses(data: bytes, name: str, signed: bool = False) -> None:
    parser = mav.MAVLink(None)
    if signed:
        parser.signing.secret_key = KEY
    got = parser.parse_buffer(data)
    assert [m.get_type() for m in got] == [name]  # a wrong checksum or signature parses to nothing (or BAD_DATA)
    assert got[0]._signed == signed


@pytest.mark.parametrize("msg", [m for m in MESSAGES if "s" not in type(m).unpacker.format], ids=lambda m: m.get_type())
@pytest.mark.parametrize("seq", [0, 1, 255])
def test_layout_frames_every_sample_as_link_encode(msg, seq):
    out = wire.layout(type(msg))(*(getattr(msg, name) for name in msg.fieldnames))
    data = _frames_agree(out, seq)
    assert data == msg.pack(_tx(seq))
    _parses(data, msg.get_type())


def test_a_char_field_is_refused_when_the_layout_is_made():
    with pytest.raises(ValueError, match="STATUSTEXT has a char"):
        wire.layout(mav.MAVLink_statustext_message)


def test_missing_extension_fields_take_the_constructors_defaults_and_too_few_values_are_refused():
    full = mav.MAVLink_gps_raw_int_message(5, 3, 1, 2, 3, 4, 5, 6, 7, 8)  # extensions left to their defaults
    out = wire.layout(mav.MAVLink_gps_raw_int_message)(5, 3, 1, 2, 3, 4, 5, 6, 7, 8)
    assert wire.encode(out, _tx()) == encode(full, _tx())
    with pytest.raises(TypeError, match="GPS_RAW_INT: 3 values for 16 fields"):
        wire.layout(mav.MAVLink_gps_raw_int_message)(5, 3, 1)


_FLOAT_EDGES = (math.nan, math.inf, -math.inf, -0.0, 3.4e38, -3.4e38, 1e39, 1e-46, -123.456)
_INT_EDGES = {"B": (0, 255, 256, -1), "b": (-128, 127, 128), "H": (0, 65535, 65536), "h": (-32768, 32767, -32769),
              "I": (0, 2**32 - 1, 2**32), "i": (-(2**31), 2**31 - 1, 2**31), "Q": (0, 2**64 - 1, -1),
              "q": (-(2**63), 2**63 - 1)}  # fmt: skip


@pytest.mark.parametrize("name", sorted(telemetry.BUILDERS))
def test_every_telemetry_layout_frames_edge_values_as_link_encode(name):
    """Per field, each edge value of its type (the others at 1): the same frame, or the same refusal."""
    layout = vars(telemetry)[f"_{name}"]
    fmt = mav.mavlink_map[layout.msg_id]
    codes = list(fmt.native_format.decode()[1:])  # one type code per field, in wire order
    n_fields = len(fmt.fieldnames)
    wire_code = dict(zip(fmt.ordered_fieldnames, codes))
    base: list = []
    for field_name in fmt.fieldnames:
        n = fmt.array_lengths[fmt.ordered_fieldnames.index(field_name)]
        base.append([1] * n if n else 1)
    tried = 0
    for k, field_name in enumerate(fmt.fieldnames):
        code = wire_code[field_name]
        edges = _FLOAT_EDGES if code in "fd" else _INT_EDGES[code]
        for edge in edges:
            values = list(base)
            n = fmt.array_lengths[fmt.ordered_fieldnames.index(field_name)]
            values[k] = [edge] * n if n else edge
            out = layout(*values)
            assert len(out.values) == n_fields
            for seq in (0, 255):
                _frames_agree(out, seq)
            _frames_agree(out, 3, signed=True)
            tried += 1
    assert tried >= n_fields


def _streamer_on(sim: Simulation, gcs: socket.socket) -> _Streamer:
    """The streamer's own code (endpoints, builders, links) over ``sim``'s latest snapshot, every node's GCS link
    streaming PX4's default set to ``gcs`` (as bench/streamer.py --in-process)."""
    snap = sim.latest
    streamer = _Streamer(ctl=None, board=None, start_unix_s=1.7e9)
    streamer._snapshot = snap
    intervals = {name: 1.0 / hz for name, hz in px4.NORMAL_RATES_HZ.items()}
    setups, fds, meta = [], [], {}
    for i, node in enumerate(sim.nodes):
        meta[i] = SimpleNamespace(node_id=node.node_id, vehicle_type=node.vehicle_type, control_names=())
        setups.append(LinkSetup(link_id(i, LinkKind.GCS), i, LinkKind.GCS, i + 1, gcs.getsockname(), intervals, 0.0))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        fds.append(sock.detach())
    streamer._add(setups, meta, fds)
    for i in range(len(sim.nodes)):
        streamer.handles[i].current = snap.autopilot.status(i, snap.time_s)
    return streamer


def _close(streamer: _Streamer) -> None:
    for link in streamer.links.values():
        link.sock.close()


def _edge_snapshots(snap):
    """The snapshot as flown, and with NaN, infinite, negative and out-of-range state and sensor values."""
    yield "as flown", snap
    states, sensors = np.array(snap.states, dtype=float), np.array(snap.sensor_rows, dtype=float)
    for label, value in (("NaN", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        filled = np.full_like(states, value), np.full_like(sensors, value)
        yield label, dataclasses.replace(snap, states=filled[0], sensor_table=filled[1])
    low = states.copy()
    low[:, telemetry.ALT] = -412.0  # below sea level (the Dead Sea) and below the ground
    low[:, telemetry.AGL] = -3.0
    low_sensors = sensors.copy()
    low_sensors[:, telemetry._S["est_alt_amsl_m"]] = -412.0
    low_sensors[:, telemetry._S["gps_alt_amsl_m"]] = -412.5
    yield "negative altitudes", dataclasses.replace(snap, states=low, sensor_table=low_sensors)
    yield "out of range", dataclasses.replace(snap, states=states * 1e12, sensor_table=sensors * 1e12)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's on the NaN and infinite snapshots
@pytest.mark.parametrize("sensors", [True, False], ids=["sensors+EKF", "truth"])
def test_every_builder_on_real_and_edge_snapshots_frames_as_link_encode(sensors):
    sim = Simulation(bench_scenario(3, "imfly_quad", sensors=sensors))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    try:
        for _ in range(240):  # two seconds: the EKF aligned, every sensor sampled
            sim.step()
        streamer = _streamer_on(sim, gcs)
        framed = refused = 0
        try:
            for label, snap in _edge_snapshots(sim.latest):
                streamer._snapshot = snap
                for index, ep in streamer.endpoints.items():
                    for name, build in telemetry.BUILDERS.items():
                        try:
                            out = build(ep.view())
                        except (ValueError, OverflowError):  # int(NaN), int(inf): the builder refuses, as before
                            assert label != "as flown", name
                            refused += 1
                            continue
                        if out is None:
                            continue
                        assert type(out) is wire.Outgoing and out.layout.name == name
                        for signed in (False, True):
                            data = _frames_agree(out, index, signed)
                            if data:
                                _parses(data, name, signed)
                                framed += 1
        finally:
            _close(streamer)
    finally:
        gcs.close()
        sim.close()
    assert framed > 3 * len(telemetry.BUILDERS) * 2 and refused > 0


def test_the_clamp_is_the_old_expression():
    old = lambda v, lo, hi: 0 if not math.isfinite(v) else max(lo, min(hi, int(round(v))))  # noqa: E731
    for v in (math.nan, math.inf, -math.inf, 0.5, 1.5, 2.5, -0.5, -2.5, 65534.5, 1e300, -1e300, 7, -7, 32767.49):
        for lo, hi in ((0, 65534), (-1, 100), (-32768, 32767)):
            assert telemetry._clamp_i(v, lo, hi) == old(v, lo, hi)


def test_a_pass_sends_its_datagrams_at_its_end_and_a_failed_send_counts_as_dropped():
    sim = Simulation(bench_scenario(3, "imfly_quad"))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5.0)
    try:
        sim.step()
        streamer = _streamer_on(sim, gcs)
        try:
            broken = streamer.links[link_id(2, LinkKind.GCS)]
            broken.default_remote = ("127.0.0.1", 0)  # sendto port 0: EINVAL, every time
            early: list[bytes] = []
            first = streamer.links[link_id(1, LinkKind.GCS)]
            stream = first.owner.stream

            def watched(link, names):  # node 1's pass comes after node 0's: node 0's datagram waits in the burst
                gcs.setblocking(False)
                try:
                    early.append(gcs.recv(65535))
                except BlockingIOError:
                    pass
                finally:
                    gcs.settimeout(5.0)
                stream(link, names)

            first.owner.stream = watched
            now = max(link.next_due for link in streamer.links.values())  # every link due (each set up on its own)
            streamer.fire(now)
            assert early == []  # nothing left before the pass was done
            assert not streamer.pending
            good = [streamer.links[link_id(i, LinkKind.GCS)] for i in (0, 1)]
            assert [link.counters.tx_datagrams for link in good] == [1, 1]
            assert broken.counters.tx_datagrams == 0 and broken.counters.tx_dropped == 1
            got = [gcs.recv(65535) for _ in range(2)]
            assert sorted(d[5] for d in got) == [1, 2]  # systems 1 and 2, a whole pass each
            with pytest.raises(TimeoutError):  # (nothing more: the broken link's datagram was dropped)
                gcs.settimeout(0.2)
                gcs.recv(65535)
        finally:
            _close(streamer)
    finally:
        gcs.close()
        sim.close()
