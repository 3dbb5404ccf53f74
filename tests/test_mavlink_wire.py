"""The wire layer under the endpoints: our MAVLink 2 framing (link.encode), the
checksum (crc.py) and the GIL-keeping UDP calls (udp.py), each checked against the
reference it replaces (pymavlink's pack, pymavlink's x25crc, the socket methods)."""

from __future__ import annotations

import os
import socket
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mav
from pymavlink.generator.mavcrc import x25crc_slow

from imflysim.mavlink.crc import crc16, crc16_python
from imflysim.mavlink.link import encode
from imflysim.mavlink.udp import receive_datagram, send_datagram
from mavlink_samples import MESSAGES


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.get_type())
@pytest.mark.parametrize("seq", [0, 1, 255])
def test_encode_is_pymavlinks_pack_byte_for_byte(msg, seq):
    ours, reference = (mav.MAVLink(None, srcSystem=42, srcComponent=1) for _ in range(2))
    ours.seq = reference.seq = seq
    data = encode(msg, ours)
    assert data == msg.pack(reference)
    parsed = mav.MAVLink(None).parse_buffer(data)
    assert [m.get_type() for m in parsed] == [msg.get_type()]
    assert "_pack" not in vars(msg)  # the message is left as it was


def test_crc_matches_pymavlinks_reference():
    for _ in range(200):
        data = os.urandom(int.from_bytes(os.urandom(1), "little"))
        assert crc16(data) == crc16_python(data) == x25crc_slow(data).crc
    assert crc16(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


@pytest.fixture
def pair():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    yield a, b
    a.close()
    b.close()


def test_udp_send_and_receive_like_the_socket_methods(pair):
    a, b = pair
    assert receive_datagram(a) is None  # nothing waiting
    send_datagram(b, b"\xfd" + bytes(range(200)), a.getsockname())
    data, addr = receive_datagram(a)
    assert data == b"\xfd" + bytes(range(200)) and addr == b.getsockname()
    b.sendto(b"plain", a.getsockname())  # and what the socket module sent arrives the same way
    assert receive_datagram(a) == (b"plain", b.getsockname())


def test_udp_errors_are_oserrors(pair):
    a, _ = pair
    with pytest.raises(OSError):
        send_datagram(a, b"x" * 70000, ("127.0.0.1", 9))  # larger than any datagram


def test_udp_falls_back_for_other_address_families():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    a = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    try:
        a.bind(("::1", 0))
        b.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback")
    a.setblocking(False)
    send_datagram(b, b"six", a.getsockname()[:2])
    time.sleep(0.05)
    data, addr = receive_datagram(a)
    assert data == b"six" and addr[1] == b.getsockname()[1]
    a.close()
    b.close()


def test_udp_receive_buffers_are_per_thread():
    """The MAVLink I/O thread and the console's loop receive at the same time."""
    import threading

    pairs = []
    for _ in range(2):
        a, b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        a.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        pairs.append((a, b))
    wrong: list = []

    def reader(sock, tag: bytes) -> None:
        got, deadline = 0, time.monotonic() + 5
        while got < 300 and time.monotonic() < deadline:
            received = receive_datagram(sock)
            if received is None:
                time.sleep(0.0005)
                continue
            data = received[0]
            got += 1
            if not data.startswith(tag):
                wrong.append(data)
        if got < 300:
            wrong.append(f"only {got} datagrams")

    threads = [threading.Thread(target=reader, args=(a, tag)) for (a, _), tag in zip(pairs, (b"one", b"two"))]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads between any two bytecodes: a shared buffer shows
    for t in threads:
        t.start()
    for i in range(300):
        for (a, b), tag in zip(pairs, (b"one", b"two")):
            send_datagram(b, tag + bytes(500 + i % 7), a.getsockname())
    for t in threads:
        t.join(5)
    sys.setswitchinterval(interval)
    for a, b in pairs:
        a.close()
        b.close()
    assert not wrong
