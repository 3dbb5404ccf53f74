"""Decoding MAVLink datagrams: the frames in one UDP datagram, as pymavlink messages.

pymavlink's ``parse_buffer`` walks a byte stream one frame at a time through a
stateful parser written for serial lines, and computes nothing once: ground
stations and endpoints that handle thousands of messages a second spend most of
their MAVLink time in it. Over UDP every datagram carries whole frames (PX4, QGC,
MAVSDK and our endpoints never split one), so :func:`decode_datagram` parses a
datagram on its own: it checks each frame's length and CRC-16/MCRF4XX
(``imflysim.mavlink.crc``), unpacks the payload with the message class's struct
(zero-padding a truncated MAVLink 2 payload or a MAVLink 1 frame without
extensions), and builds the same message object pymavlink would, header included.

Like pymavlink's robust parser it skips what does not parse: a byte that starts no
frame, a frame whose CRC is wrong or that runs past the datagram's end counts as
malformed and the search resumes after its first byte; a well-formed frame with a
message id the dialect does not know counts as unknown. Signed frames are decoded
unverified, as pymavlink does without a signing key; each message keeps its whole frame
(``_msgbuf``, signature included), so a receiver with a key checks it afterwards
(``signing.SigningState``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink.crc import crc16

V1_MAGIC, V2_MAGIC = 0xFE, 0xFD
V2_SIGNED = 0x01  # incompat flag: a 13-byte signature follows the CRC
SIGNATURE_LEN = 13
_V2_HEADER = struct.Struct("<xBBBBBBHB")  # after the magic byte: len, incompat, compat, seq, sys, comp, id
_V1_HEADER = struct.Struct("<xBBBBB")  # len, seq, sys, comp, id
_CRC = struct.Struct("<H")


@dataclass
class Decoded:
    messages: list = field(default_factory=list)
    malformed: int = 0
    unknown: int = 0


class _Layout:
    """How one message type's payload unpacks into its constructor's arguments."""

    __slots__ = ("cls", "unpack", "size", "crc_extra", "plain", "args")

    def __init__(self, cls):
        self.cls = cls
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        lengths = cls.lengths
        self.plain = sum(lengths) == len(lengths)  # no arrays (char fields: the constructor strips them)
        # wire position of each constructor argument (fields sorted by size on the wire),
        # and how many values it spans (arrays); pymavlink's decode computes this every time
        starts, pos = [], 0
        for n in lengths:
            starts.append(pos)
            pos += n
        self.args = [(order, starts[order], lengths[order]) for order in cls.orders]

    def build(self, payload: bytes):
        if len(payload) < self.size:
            payload = payload + bytes(self.size - len(payload))
        values = self.unpack(payload[: self.size] if len(payload) > self.size else payload)
        if self.plain:
            return self.cls(*[values[order] for order, _, _ in self.args])
        out = []
        for _, start, n in self.args:
            v = values[start]
            if isinstance(v, bytes):
                v = v.rstrip(b"\0")
            elif n > 1:
                v = list(values[start : start + n])
            out.append(v)
        return self.cls(*out)


_LAYOUTS: dict[int, _Layout] = {}


def _layout(msg_id: int) -> _Layout | None:
    layout = _LAYOUTS.get(msg_id)
    if layout is None:
        cls = mav.mavlink_map.get(msg_id)
        if cls is None:
            return None
        layout = _LAYOUTS[msg_id] = _Layout(cls)
    return layout


def decode_datagram(data: bytes) -> Decoded:
    """Every MAVLink 1 and 2 frame in ``data`` (module docstring)."""
    out = Decoded()
    msgs = out.messages
    end = len(data)
    i = 0
    while i < end:
        magic = data[i]
        if magic == V2_MAGIC:
            header = 10
            if i + header > end:
                out.malformed += 1
                break
            length, incompat, compat, seq, src, comp, id_low, id_high = _V2_HEADER.unpack_from(data, i)
            msg_id = id_low | id_high << 16
            tail = 2 + (SIGNATURE_LEN if incompat & V2_SIGNED else 0)
        elif magic == V1_MAGIC:
            header = 6
            if i + header > end:
                out.malformed += 1
                break
            length, seq, src, comp, msg_id = _V1_HEADER.unpack_from(data, i)
            incompat = compat = 0
            tail = 2
        else:
            nxt = _next_magic(data, i + 1)
            out.malformed += 1
            i = nxt
            continue
        frame_end = i + header + length + tail
        if frame_end > end:
            out.malformed += 1
            i = _next_magic(data, i + 1)
            continue
        layout = _layout(msg_id)
        if layout is None:
            out.unknown += 1
            i = frame_end
            continue
        body_end = i + header + length
        (crc,) = _CRC.unpack_from(data, body_end)
        if crc16(layout.crc_extra, crc16(data[i + 1 : body_end])) != crc:
            out.malformed += 1
            i = _next_magic(data, i + 1)
            continue
        payload = data[i + header : body_end]
        try:
            msg = layout.build(payload)
        except Exception:  # a payload the dialect's class refuses (pymavlink: MAVError)
            out.malformed += 1
            i = frame_end
            continue
        msg._header = mav.MAVLink_header(msg_id, incompat, compat, length, seq, src, comp)
        msg._payload = payload
        msg._crc = crc
        msg._msgbuf = data[i:frame_end]
        msg._signed = False
        msgs.append(msg)
        i = frame_end
    return out


def _next_magic(data: bytes, start: int) -> int:
    """The index of the next byte that may start a frame, or ``len(data)``."""
    v2 = data.find(V2_MAGIC, start)
    v1 = data.find(V1_MAGIC, start)
    if v2 < 0:
        return v1 if v1 >= 0 else len(data)
    return v2 if v1 < 0 else min(v1, v2)
