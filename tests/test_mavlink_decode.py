"""Our datagram decoder (mavlink/decode.py) against pymavlink's parser, which it replaces
on both ends of every link: the same messages, fields, headers and bytes for every
message type of the dialect, MAVLink 1 and 2, full and truncated payloads; and
what it skips (garbage, bad checksums, cut frames, unknown ids) counted, with the
good frames around it kept."""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink.crc import crc16
from imflysim.mavlink.decode import decode_datagram
from imflysim.mavlink.link import encode


def _v2_frame(msg_id: int, payload: bytes, seq: int = 7, src: int = 42, comp: int = 1, incompat: int = 0) -> bytes:
    extra = mav.mavlink_map[msg_id].crc_extra
    head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), incompat, 0, seq, src, comp, msg_id & 0xFFFF, msg_id >> 16)
    body = head[1:] + payload
    return head[:1] + body + struct.pack("<H", crc16(body + bytes((extra,))))


def _v1_frame(msg_id: int, payload: bytes, seq: int = 9, src: int = 3, comp: int = 1) -> bytes:
    body = bytes((len(payload), seq, src, comp, msg_id)) + payload
    return b"\xfe" + body + struct.pack("<H", crc16(body + bytes((mav.mavlink_map[msg_id].crc_extra,))))


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _reference(frame: bytes) -> list:
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    return [m for m in parser.parse_buffer(frame) or [] if m.get_type() != "BAD_DATA"]


def _assert_equal(ours, ref) -> None:
    assert ours.get_type() == ref.get_type()
    for name in ref.get_fieldnames():
        assert _same(getattr(ours, name), getattr(ref, name)), (ref.get_type(), name)
    assert (ours.get_srcSystem(), ours.get_srcComponent(), ours.get_seq()) == (
        ref.get_srcSystem(),
        ref.get_srcComponent(),
        ref.get_seq(),
    )
    assert ours.get_msgbuf() == ref.get_msgbuf() and ours.get_crc() == ref.get_crc()


@pytest.mark.parametrize("truncate", [False, True], ids=["full", "truncated"])
def test_every_message_type_decodes_as_pymavlink_decodes_it(truncate):
    rng = random.Random(5)
    for msg_id, cls in mav.mavlink_map.items():
        for _ in range(3):
            payload = bytes(rng.randrange(256) for _ in range(cls.unpacker.size))
            if truncate:
                payload = payload[: rng.randrange(1, len(payload) + 1)]
            frame = _v2_frame(msg_id, payload)
            ref = _reference(frame)
            got = decode_datagram(frame + frame)
            if not ref:  # pymavlink refuses a few random payloads (e.g. enum checks): so must we
                assert got.messages == [] and got.malformed == 2, cls.msgname
                continue
            assert len(got.messages) == 2 and got.malformed == got.unknown == 0, cls.msgname
            _assert_equal(got.messages[0], ref[0])


def test_mavlink1_frames_decode_too():
    rng = random.Random(6)
    for msg_id, cls in mav.mavlink_map.items():
        if msg_id > 255:
            continue
        frame = _v1_frame(msg_id, bytes(rng.randrange(256) for _ in range(min(cls.unpacker.size, 255))))
        ref = _reference(frame)
        got = decode_datagram(frame)
        assert len(got.messages) == len(ref), cls.msgname
        if ref:
            _assert_equal(got.messages[0], ref[0])


def test_what_does_not_parse_is_counted_and_the_rest_kept():
    tx = mav.MAVLink(None, srcSystem=5, srcComponent=1)
    good = encode(mav.MAVLink_mission_request_int_message(255, 190, 3, 0), tx)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytes((0xFD, 1, 0, 0, 0, 5, 1, 0x39, 0x30, 0x00, 0x01, 0x00, 0x00))  # message id 12345, no such type
    data = b"\x00\x13garbage" + good + bytes(bad_crc) + unknown + good + good[:8]
    got = decode_datagram(data)
    assert [m.seq for m in got.messages] == [3, 3]
    assert got.unknown == 1
    assert got.malformed == 3  # the garbage run, the bad checksum, the cut frame at the end
    assert decode_datagram(b"").messages == [] and decode_datagram(b"\xfd").malformed == 1


def test_signed_frames_are_accepted_unverified_like_pymavlink():
    payload = struct.pack("<IBBBBB", 0x04040000, 2, 12, 81, 3, 3)
    frame = _v2_frame(0, payload, incompat=mav.MAVLINK_IFLAG_SIGNED) + bytes(13)
    got = decode_datagram(frame)
    assert [m.get_type() for m in got.messages] == ["HEARTBEAT"] and got.messages[0].autopilot == 12


def test_real_messages_round_trip_strings_arrays_and_extensions():
    from mavlink_samples import MESSAGES

    tx = mav.MAVLink(None, srcSystem=42, srcComponent=1)
    frames = [encode(m, tx) for m in MESSAGES]
    got = decode_datagram(b"".join(frames))
    assert [m.get_type() for m in got.messages] == [m.get_type() for m in MESSAGES]
    for ours, frame in zip(got.messages, frames):
        _assert_equal(ours, _reference(frame)[0])
    assert got.messages[4].text == "Takeoff detected" and got.messages[7].param_id == "MPC_XY_CRUISE"
