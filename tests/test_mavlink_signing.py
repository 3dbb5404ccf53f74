"""MAVLink 2 message signing (issue 12): the signature against pymavlink's, the receiver's checks, keys,
and a node that signs over real UDP — signed commands, parameters and missions accepted, unsigned,
wrongly signed and replayed ones refused, SETUP_SIGNING as PX4 1.18 handles it.

pymavlink's signing (``MAVLink.signing``) is the independent reference: it signs what the tests send,
and it verifies what the nodes send back.
"""

from __future__ import annotations

import hashlib
import itertools
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from conftest import TINY_YAML
from imflysim.autopilot.interface import MissionItem
from imflysim.errors import ScenarioError
from imflysim.mavlink import MavlinkService, node_ports
from imflysim.mavlink.crc import crc16
from imflysim.mavlink.decode import decode_datagram
from imflysim.mavlink.link import encode
from imflysim.mavlink.signing import (
    MAX_STREAMS,
    NEW_STREAM_MAX_AGE,
    SigningKeyError,
    SigningState,
    Verdict,
    key_from_text,
    node_keys,
    timestamp_now,
)
from imflysim.mavlink.streamer import restamp
from imflysim.mavlink.testing import FakeAutopilot, FakeShard
from imflysim.schema.scenario import MavlinkSigning
from imflysim.sim.scenarios import parse_scenario, validate_scenario
from imflysim.sim.simulation import Simulation
from mavlink_client import Client, free_offset
from mavlink_samples import MESSAGES

KEY = key_from_text("correct horse battery staple")
OTHER_KEY = key_from_text("not the key")


def signer(key: bytes = KEY, link_id: int = 0, sysid: int = 255, compid: int = 190, timestamp: int | None = None):
    """A pymavlink sender that signs with ``key``."""
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.signing.secret_key, m.signing.link_id, m.signing.sign_outgoing = key, link_id, True
    m.signing.timestamp = timestamp_now() if timestamp is None else timestamp
    return m


def frame(msg, sender: mav.MAVLink) -> bytes:
    data = msg.pack(sender)
    sender.seq = (sender.seq + 1) % 256
    return data


def decoded(data: bytes):
    msgs = decode_datagram(data).messages
    assert len(msgs) == 1
    return msgs[0]


# -- the wire: our framing is pymavlink's, signed ----------------------------------------------
@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.get_type())
def test_signed_encode_is_pymavlinks_pack_byte_for_byte(msg):
    for seq, link_id, stamp in ((0, 0, 1), (77, 2, timestamp_now()), (255, 200, 2**48 - 5)):
        ours, reference = (
            signer(link_id=link_id, sysid=42, compid=1, timestamp=stamp),
            signer(link_id=link_id, sysid=42, compid=1, timestamp=stamp),
        )
        ours.seq = reference.seq = seq
        data = encode(msg, ours)
        assert data == msg.pack(reference)
        assert data[2] & mav.MAVLINK_IFLAG_SIGNED and ours.signing.timestamp == reference.signing.timestamp == stamp + 1
        check = mav.MAVLink(None)
        check.signing.secret_key = KEY  # pymavlink verifies it
        assert [m.get_type() for m in check.parse_buffer(data)] == [msg.get_type()]


def test_the_streamer_signs_the_answers_it_restamps_as_pymavlink_would():
    """The I/O thread frames answers unsigned; the streamer gives them the link's sequence and signature."""
    unsigned = mav.MAVLink(None, srcSystem=3, srcComponent=1)
    data = b"".join(encode(m, unsigned) for m in MESSAGES)
    ours, reference = (
        signer(link_id=1, sysid=3, compid=1, timestamp=123456789),
        signer(link_id=1, sysid=3, compid=1, timestamp=123456789),
    )
    seqs = iter(range(40, 60))
    got = restamp(data, lambda: next(seqs), ours.signing)
    want = b""
    for k, m in enumerate(MESSAGES):
        reference.seq = 40 + k
        want += m.pack(reference)
    assert got == want and ours.signing.timestamp == reference.signing.timestamp
    assert restamp(data, iter(range(40, 60)).__next__) != got  # unsigned links stay unsigned
    assert restamp(got, iter(range(0, 20)).__next__, ours.signing) == got  # a signed frame passes as it is


# -- the receiver's checks ---------------------------------------------------------------------
def command(sender, cmd=mav.MAV_CMD_COMPONENT_ARM_DISARM, p1=1.0) -> bytes:
    return frame(mav.MAVLink_command_long_message(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0), sender)


def tampered(data: bytes) -> bytes:
    """``data`` with one payload byte changed and its checksum fixed up: only the signature can tell."""
    out = bytearray(data)
    out[12] ^= 0x40
    body_end = 10 + out[1]
    extra = mav.mavlink_map[out[7] | out[8] << 8 | out[9] << 16].crc_extra
    out[body_end : body_end + 2] = struct.pack("<H", crc16(bytes(out[1:body_end]) + bytes((extra,))))
    return bytes(out)


def test_a_receiver_accepts_what_is_signed_with_its_key_once():
    state = SigningState(KEY)
    sender = signer()
    first = command(sender)
    assert state.check(decoded(first)) is Verdict.SIGNED
    msg = decoded(command(sender))
    assert msg._signed is False  # decoding alone verifies nothing
    assert state.check(msg) is Verdict.SIGNED and msg._signed and msg._link_id == 0
    assert state.check(decoded(first)) is Verdict.REPLAYED  # the same frame again
    assert state.check(decoded(tampered(command(sender)))) is Verdict.BAD_SIGNATURE
    assert state.check(decoded(command(signer(OTHER_KEY)))) is Verdict.BAD_SIGNATURE
    assert SigningState(None).check(decoded(command(signer(OTHER_KEY)))) is Verdict.OPEN  # no key: signing off


def test_unsigned_messages_are_refused_but_heartbeat_and_radio_status():
    state = SigningState(KEY)
    plain = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    assert state.check(decoded(command(plain))) is Verdict.UNSIGNED
    hb = frame(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), plain)
    radio = frame(mav.MAVLink_radio_status_message(200, 190, 90, 40, 30, 0, 0), plain)
    assert state.check(decoded(hb)) is Verdict.UNSIGNED_ALLOWED
    assert state.check(decoded(radio)) is Verdict.UNSIGNED_ALLOWED
    setup = frame(mav.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), timestamp_now()), plain)
    assert state.check(decoded(setup)) is Verdict.UNSIGNED  # nobody takes a signing node's key away unsigned


def test_timestamps_per_stream_and_the_one_minute_rule():
    state = SigningState(KEY)
    now = timestamp_now()
    assert state.check(decoded(command(signer(timestamp=now)))) is Verdict.SIGNED
    old = signer(link_id=1, timestamp=now - NEW_STREAM_MAX_AGE - 100_000)  # a new stream, 61 s behind
    assert state.check(decoded(command(old))) is Verdict.STALE_STREAM
    late = signer(link_id=2, timestamp=now - NEW_STREAM_MAX_AGE + 100_000)  # 59 s behind: still taken
    assert state.check(decoded(command(late))) is Verdict.SIGNED
    back = signer(timestamp=now - 1)  # stream (0, 255, 190) again, older than its last
    assert state.check(decoded(command(back))) is Verdict.REPLAYED
    assert state.check(decoded(command(signer(timestamp=now + 5)))) is Verdict.SIGNED
    assert state.check(decoded(command(signer(sysid=254, timestamp=now - 1)))) is Verdict.SIGNED  # its own stream


def test_the_stream_table_is_bounded_and_a_forger_cannot_fill_it():
    state = SigningState(KEY)
    for k in range(50):
        assert state.check(decoded(command(signer(OTHER_KEY, link_id=k)))) is Verdict.BAD_SIGNATURE
    assert state.streams == {}
    for k in range(MAX_STREAMS):
        assert state.check(decoded(command(signer(link_id=k)))) is Verdict.SIGNED
    assert state.check(decoded(command(signer(link_id=MAX_STREAMS)))) is Verdict.TOO_MANY_STREAMS
    state.set_key(OTHER_KEY)  # a new key starts a new table
    assert state.check(decoded(command(signer(OTHER_KEY, link_id=MAX_STREAMS)))) is Verdict.SIGNED


# -- keys and where they come from -----------------------------------------------------------------
def test_keys_from_hex_or_passphrase():
    raw = bytes(range(32))
    assert key_from_text(raw.hex()) == raw and key_from_text(raw.hex().upper()) == raw
    # a passphrase is hashed, as MAVProxy's passphrase_to_key and QGroundControl do
    assert key_from_text("hunter2") == hashlib.sha256(b"hunter2").digest()
    assert key_from_text("z" * 64) == hashlib.sha256(b"z" * 64).digest()  # 64 characters, not hex
    assert key_from_text(" two words ") == hashlib.sha256(b" two words ").digest()  # the passphrase as given
    with pytest.raises(SigningKeyError):
        key_from_text("   ")


def test_the_most_specific_key_wins_and_the_scenario_before_the_settings():
    scenario = validate_scenario(
        parse_scenario(TINY_YAML, "tiny").model_dump(mode="json")
        | {"mavlink_signing": {"camps": {"blue": "blue-key"}, "nodes": {"fw-2": "fw2-key"}}}
    )
    nodes = Simulation(scenario).nodes  # fw-1, fw-2 (blue), quad (red)
    settings = MavlinkSigning(key="everyone", camps={"red": "red-key", "blue": "settings-blue"})
    k = key_from_text
    assert node_keys(nodes, scenario.mavlink_signing, settings) == [k("blue-key"), k("fw2-key"), k("red-key")]
    assert node_keys(nodes, None, MavlinkSigning(key="everyone")) == [k("everyone")] * 3
    assert node_keys(nodes, None, None) == [None] * 3  # off by default
    assert node_keys(nodes, MavlinkSigning(groups={"quad": "q"}), MavlinkSigning()) == [None, None, k("q")]


def test_scenario_keys_are_checked_and_never_dumped():
    data = parse_scenario(TINY_YAML, "tiny").model_dump(mode="json")
    scenario = validate_scenario(data | {"mavlink_signing": {"key": "s3cret-key-text"}})
    assert "mavlink_signing" not in scenario.model_dump(mode="json") and "s3cret" not in scenario.model_dump_json()
    with pytest.raises(ScenarioError) as bad:
        validate_scenario(data | {"mavlink_signing": {"camps": {"green": "k"}}}, "x.yaml")
    assert "mavlink_signing.camps names ['green']" in str(bad.value) and "x.yaml" in str(bad.value)
    with pytest.raises(ScenarioError) as blank:
        validate_scenario(data | {"mavlink_signing": {"nodes": {"quad": "   "}}})
    assert "nodes.quad is empty" in str(blank.value)


# -- a node that signs, over UDP -------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim():
    return Simulation(parse_scenario(TINY_YAML, "tiny"))


@pytest.fixture
def rig(sim):
    """Node 0 signs with KEY, nodes 1 and 2 do not (the default)."""
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    svc = MavlinkService(FakeShard(sim, handles), port_offset=free_offset(), signing_keys=[KEY, None, None]).start()
    clients: list[Client] = []

    def client(node: int = 0, link: str = "offboard", key: bytes | None = None, link_id: int = 0, **kw) -> Client:
        p = svc.ports(node)
        port = {"offboard": p.offboard_local, "gcs": p.gcs_local, "console": p.console_local}[link]
        c = Client(port, target=p.system_id, **kw)
        if key is not None:
            c.mav.signing.secret_key, c.mav.signing.link_id, c.mav.signing.sign_outgoing = key, link_id, True
            c.mav.signing.timestamp = timestamp_now()
        clients.append(c)
        return c

    yield svc, handles, client
    for c in clients:
        c.close()
    svc.close()


def verifying(c: Client, key: bytes = KEY) -> Client:
    """Make ``c`` accept only what is signed with ``key`` (pymavlink verifies)."""
    c.mav.signing.secret_key = key
    c.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    return c


def test_signed_commands_are_obeyed_and_everything_the_node_sends_is_signed(rig):
    svc, handles, client = rig
    c = verifying(client(key=KEY))
    ack = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED and ack._signed and handles[0].armed
    msgs = c.collect(1.5)  # the streamed telemetry, verified by pymavlink with the node's key
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"} <= {m.get_type() for m in msgs}
    assert all(m._signed for m in msgs) and c.mav.signing.badsig_count == 0
    seqs = [m.get_seq() for m in msgs]
    assert not [(a, b) for a, b in zip(seqs, seqs[1:]) if (b - a) % 256 != 1]  # one gap-free sequence still
    assert svc.signing(0) and not svc.signing(1)


def test_unsigned_commands_params_and_missions_are_refused_when_signing_is_on(rig):
    svc, handles, client = rig
    plain = client()
    assert plain.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None and not handles[0].armed
    plain.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0))
    plain.send(mav.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 11.0, mav.MAV_PARAM_TYPE_REAL32))
    plain.send(mav.MAVLink_mission_count_message(1, 1, 1, 0))
    plain.send(mav.MAVLink_mission_clear_all_message(1, 1, 0))
    plain.send(mav.MAVLink_param_request_list_message(1, 1))
    assert plain.wait(("COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_ACK"), timeout=1.0) is None
    assert handles[0].params["MPC_XY_CRUISE"].value == 5.0 and handles[0].mode.name == "HOLD"
    assert not [c for c in handles[0].calls if c[0] != "status"]
    counters = svc.stats()[0]["offboard"]
    assert counters["rx_unsigned"] == 6 and counters["peer"] is None  # refused, and nothing latched the link
    # a node without a key takes the same unsigned command (signing is off by default, as in PX4)
    assert client(1).command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED and handles[1].armed


def test_a_wrong_key_or_a_replayed_command_is_refused(rig):
    svc, handles, client = rig
    wrong = client(key=OTHER_KEY)
    assert wrong.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None and not handles[0].armed
    assert svc.stats()[0]["offboard"]["rx_bad_signature"] == 1
    good = client(key=KEY)
    captured = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        good.mav
    )  # what an eavesdropper records
    good.raw(captured)
    assert good.wait("COMMAND_ACK") is not None and handles[0].armed
    assert good.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) is not None and not handles[0].armed
    good.raw(captured)  # replayed on the same link …
    client(link="gcs").raw(captured)  # … and on another of the node's links: one replay table for all three (PX4)
    assert good.wait("COMMAND_ACK", timeout=1.0) is None and not handles[0].armed
    stats = svc.stats()[0]
    assert stats["offboard"]["rx_replayed"] == 1 and stats["gcs"]["rx_replayed"] == 1
    assert good.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) is not None and handles[0].armed  # fresh ones pass


def test_signed_parameters_and_missions_work(rig):
    svc, handles, client = rig
    c = verifying(client(key=KEY))
    c.send(mav.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 11.0, mav.MAV_PARAM_TYPE_REAL32))
    echo = c.wait("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_CRUISE")
    assert echo is not None and echo.param_value == 11.0 and echo._signed
    c.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    for seq in range(2):
        req = c.wait("MISSION_REQUEST_INT", cond=lambda m, s=seq: m.seq == s)
        assert req is not None and req._signed
        c.send(
            mav.MAVLink_mission_item_int_message(1, 1, seq, 3, 16, 0, 1, 0, 0, 0, 0, 470000000 + seq, 80000000, 30.0, 0)
        )
    ack = c.wait("MISSION_ACK")
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and len(handles[0].mission) == 2


_marks = itertools.count()


def _toggle_arm(rig, node: int, key: bytes | None) -> bool:
    """Send an arm/disarm that flips node ``node``'s state from a new client signing with ``key``
    (``None``: unsigned); the state it asks for."""
    _, handles, client = rig
    want = not handles[node].armed
    client(node, key=key).send(
        mav.MAVLink_command_long_message(
            node + 1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, float(want), 0, 0, 0, 0, 0, 0
        )
    )
    return want


def obeys(rig, node: int, key: bytes | None) -> bool:
    """Whether node ``node`` carries out an arm/disarm from a new client that signs with ``key``. (The
    answer would go to the client the link latched onto first, as PX4's, so the test reads the autopilot.)"""
    handles = rig[1]
    want = _toggle_arm(rig, node, key)
    deadline = time.monotonic() + 5.0
    while handles[node].armed != want and time.monotonic() < deadline:
        time.sleep(0.01)
    return handles[node].armed == want


def refuses(rig, node: int, key: bytes | None, good: bytes | None) -> bool:
    """Whether node ``node`` ignores an arm/disarm signed with ``key``: a parameter set signed with
    ``good`` (what it accepts) is sent after it, and once that one took effect the arm state must
    be as it was (the node reads one socket in order)."""
    handles = rig[1]
    want = _toggle_arm(rig, node, key)
    value = 5.5 + 0.25 * (next(_marks) % 40)
    rig[2](node, key=good).send(
        mav.MAVLink_param_set_message(node + 1, 1, b"MPC_XY_CRUISE", value, mav.MAV_PARAM_TYPE_REAL32)
    )
    deadline = time.monotonic() + 5.0
    while handles[node].params["MPC_XY_CRUISE"].value != value and time.monotonic() < deadline:
        time.sleep(0.01)
    assert handles[node].params["MPC_XY_CRUISE"].value == value, "the marker never arrived"
    return handles[node].armed != want


def test_setup_signing_as_px4_handles_it(rig):
    svc, handles, client = rig
    plain = client(1)  # node 1 has no key: anyone may give it one (trust on first use) …
    assert plain.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    plain.send(mav.MAVLink_setup_signing_message(2, 1, list(OTHER_KEY), timestamp_now()))
    assert plain.wait("STATUSTEXT", cond=lambda m: "armed" in m.text) is not None  # … but not while armed
    assert not svc.signing(1) and obeys(rig, 1, None)
    plain.send(mav.MAVLink_setup_signing_message(2, 1, list(OTHER_KEY), timestamp_now()))
    assert verifying(plain, OTHER_KEY).wait("STATUSTEXT", cond=lambda m: "accepted" in m.text) is not None
    assert svc.signing(1)
    # unsigned, or signed with another key: refused; signed with the new key: obeyed
    assert refuses(rig, 1, None, OTHER_KEY) and refuses(rig, 1, KEY, OTHER_KEY) and obeys(rig, 1, OTHER_KEY)
    client(1).send(mav.MAVLink_setup_signing_message(2, 1, [0] * 32, 0))  # an unsigned "off" is refused …
    client(1).send(mav.MAVLink_setup_signing_message(2, 1, list(KEY), timestamp_now()))  # … and so is a new key
    assert obeys(rig, 1, OTHER_KEY) and refuses(rig, 1, None, OTHER_KEY)
    plain.mav.signing.sign_outgoing, plain.mav.signing.timestamp = True, timestamp_now()
    plain.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True  # (the answer comes unsigned)
    plain.send(mav.MAVLink_setup_signing_message(2, 1, [0] * 32, 0))  # signed with the key, it turns signing off
    assert plain.wait("STATUSTEXT", cond=lambda m: "disabled" in m.text) is not None and not svc.signing(1)
    assert obeys(rig, 1, None)
    assert svc.stats()[1]["offboard"]["rx_unsigned"] >= 3


def test_the_configured_key_survives_resets_unless_the_configuration_changes(rig, sim):
    svc, handles, client = rig
    keyed = client(key=KEY)
    keyed.send(mav.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), timestamp_now()))  # rotate node 0's key
    assert verifying(keyed, OTHER_KEY).wait("STATUSTEXT", cond=lambda m: "accepted" in m.text) is not None
    assert obeys(rig, 0, OTHER_KEY) and refuses(rig, 0, KEY, OTHER_KEY)
    svc.rebind(FakeShard(sim, handles), signing_keys=[KEY, None, None])  # a reset with the same configuration:
    assert obeys(rig, 0, OTHER_KEY) and refuses(rig, 0, KEY, OTHER_KEY)  # SETUP_SIGNING's key stays (PX4's file)
    svc.rebind(FakeShard(sim, handles), signing_keys=[None, KEY, None])  # a new configuration replaces it
    assert obeys(rig, 0, None) and obeys(rig, 1, KEY) and refuses(rig, 1, None, KEY)
    assert not svc.signing(0) and svc.signing(1)


def test_mission_items_signed_by_the_node_reach_a_verifying_client_whole(rig):
    """A download through the node's signed answers, each verified."""
    svc, handles, client = rig
    handles[0].mission = [
        MissionItem(seq=k, command=16, lat_deg=47.0 + k * 1e-4, lon_deg=8.0, alt_m=30.0) for k in range(5)
    ]
    c = verifying(client(key=KEY))
    c.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    assert c.wait("MISSION_COUNT").count == 5
    for seq in range(5):
        c.send(mav.MAVLink_mission_request_int_message(1, 1, seq, 0))
    got = [c.wait("MISSION_ITEM_INT") for _ in range(5)]
    assert [m.seq for m in got] == list(range(5)) and all(m._signed for m in got)


# -- the console signs ---------------------------------------------------------------------------
def test_the_console_pushes_to_nodes_that_sign():
    """Three nodes sign with their own keys, one does not; the console, given each node's key,
    pushes a mission (read back), parameters (read back) and a command to all four. A console
    without the keys, taking the links over, is obeyed by the open node only."""
    from console_stub import free_stub_endpoints
    from imflysim.console import ConsoleService, NodeSpec
    from imflysim.console.link import SIGNING_LINK_ID

    keys = [key_from_text(f"node {i}") for i in range(3)] + [None]
    endpoints, autopilots, offset = free_stub_endpoints(4, signing_keys=keys)
    items = [MissionItem(seq=0, command=22, lat_deg=47.0, lon_deg=8.0, alt_m=20.0)]
    items += [MissionItem(seq=k, command=16, lat_deg=47.0 + 1e-3 * k, lon_deg=8.0, alt_m=30.0) for k in range(1, 9)]
    ids = [f"n{i}" for i in range(4)]
    console = ConsoleService(port_offset=offset)
    stranger = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec(f"n{i}", i, "blue", signing_key=k) for i, k in enumerate(keys)])
        res = console.push_mission(ids, items)
        assert [r.status for r in res.results] == ["ok"] * 4, res.results
        assert all(
            [round(it.lat_deg * 1e7) for it in ap.mission] == [round(it.lat_deg * 1e7) for it in items]
            for ap in autopilots
        )
        params = console.push_params(ids, {"MPC_XY_CRUISE": 8.5})
        assert [r.status for r in params.results] == ["ok"] * 4, params.results
        arm = console.command(ids, "arm")
        assert [r.ok for r in arm.results] == [True] * 4 and all(ap.armed for ap in autopilots)
        assert sum(endpoints.stats()[i]["console"]["rx_unsigned"] for i in range(3)) == 0
        assert all(console.link(n).signing_counters.rx_bad_signature == 0 for n in ids)
        assert console.link("n0").signing.streams and all(s[0] == 2 for s in console.link("n0").signing.streams)
        assert all(s[0] == SIGNING_LINK_ID for s in endpoints.endpoints[0].signing.streams)

        console.close()  # a console without the keys takes over the links (after 3 s of silence, as a restart)
        stranger.sync_nodes([NodeSpec(f"n{i}", i, "blue") for i in range(4)])
        deadline = time.monotonic() + 15
        while autopilots[3].armed and time.monotonic() < deadline:
            stranger.command(["n3"], "disarm", timeout_s=0.2, retries=1)
        assert not autopilots[3].armed  # the node that does not sign obeys it …
        refused = stranger.command(ids[:3], "disarm", timeout_s=0.2, retries=1)
        assert [r.ok for r in refused.results] == [False] * 3 and all(ap.armed for ap in autopilots[:3])  # … no other
        assert all(endpoints.stats()[i]["console"]["rx_unsigned"] > 0 for i in range(3))
    finally:
        stranger.close()
        console.close()
        endpoints.close()


SIGNED_YAML = """\
name: signed
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
camps: [{name: blue}, {name: red}]
groups:
  - {name: fw, count: 2, model: imfly_fw, camp: blue, altitude_m: 120}
  - {name: quad, model: imfly_quad, camp: red, altitude_m: 0, layout: {center: {north_m: -100}}}
mavlink_signing:
  nodes: {fw-2: "fw-2's own passphrase"}
"""


def test_keys_from_settings_and_scenario_reach_the_nodes_and_the_console(tmp_path):
    """The server as deployed: the red camp's key in the settings, fw-2's in the scenario, fw-1 open.
    The console (its own process, behind the API) pushes a mission to all three; an unsigned
    client commands fw-1 only."""
    from fastapi.testclient import TestClient

    from imflysim.api import create_app
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings

    (tmp_path / "signed.yaml").write_text(SIGNED_YAML)
    offset = free_offset()
    settings = Settings(
        scenario=tmp_path / "signed.yaml",
        scenarios_dir=tmp_path,
        referee_port=0,
        mavlink_port_offset=offset,
        mavlink_signing_keys={"red": "red camp key"},
    )
    runtime = Runtime(settings, speed=1.0)
    try:
        assert [runtime.mavlink.signing(i) for i in range(3)] == [False, True, True]
        runtime.start()
        with TestClient(create_app(settings, runtime)) as api:
            api.get("/api/console/nodes")
            assert api.app.state.console.wait_connected(timeout_s=20) == []
            items = [
                {"command": 22, "lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 30.0},
                {"command": 16, "lat_deg": 47.001, "lon_deg": 8.0, "alt_m": 40.0},
            ]
            res = api.post("/api/console/mission", json={"nodes": "all", "items": items})
            assert res.status_code == 200, res.text
            assert [r["status"] for r in res.json()["results"]] == ["ok"] * 3, res.json()
        stats = runtime.mavlink.stats()
        assert all(
            stats[i]["console"]["rx_unsigned"] == 0 and stats[i]["console"]["rx_bad_signature"] == 0 for i in range(3)
        )
        for index, obeyed in ((0, True), (1, False), (2, False)):
            c = Client(node_ports(index, offset).offboard_local, target=index + 1)
            try:
                ack = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout=3.0 if obeyed else 1.0)
            finally:
                c.close()
            assert (ack is not None) == obeyed, index
        stats = runtime.mavlink.stats()
        assert stats[1]["offboard"]["rx_unsigned"] >= 1 and stats[2]["offboard"]["rx_unsigned"] >= 1
    finally:
        runtime.close()


def test_the_documented_pymavlink_example_commands_a_signing_node(rig, monkeypatch):
    """docs/mavlink.md, "Message signing": mavutil with the node's passphrase, on the offboard port."""
    from pymavlink import mavutil

    dialect = mavutil.current_dialect
    monkeypatch.setenv("MAVLINK20", "1")  # the example sets it before importing mavutil; here it is imported
    mavutil.set_dialect("common")
    svc, handles, _ = rig
    off = svc.port_offset
    key = hashlib.sha256(b"correct horse battery staple").digest()  # KEY's passphrase
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + off}", source_system=255, source_component=190)
    try:
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, msgid: False)
        hb = conn.wait_heartbeat(timeout=5)
        assert hb is not None and hb._signed
        conn.mav.command_long_send(
            conn.target_system, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED and handles[0].armed
    finally:
        conn.close()
        monkeypatch.undo()
        mavutil.set_dialect(dialect)  # as it was for the other tests
