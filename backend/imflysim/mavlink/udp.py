"""Sending and receiving UDP datagrams without letting go of the GIL.

CPython releases the GIL around every socket call. For the MAVLink I/O thread that
is the expensive part of a send or a receive: the simulation thread, which holds the
GIL while JSBSim steps, takes it at once, and the I/O thread must then wait for it to
be handed back — one hand-off per datagram, hundreds per second for a swarm. A
non-blocking ``sendto``/``recvfrom`` on a datagram socket returns in microseconds, so
this module calls libc's through :class:`ctypes.PyDLL`, which keeps the GIL: a
telemetry round of a hundred datagrams costs one hand-off instead of a hundred.

POSIX with IPv4 ``sockaddr_in`` only; elsewhere, for other address families, or when
libc cannot be loaded, the functions fall back to the socket methods.
"""

from __future__ import annotations

import _socket
import asyncio
import ctypes
import errno
import os
import socket
import struct
import threading
from typing import Any

_sendto: Any  # libc's functions through ctypes, or None where there is no libc
_send: Any
_recvfrom: Any
try:
    _libc = ctypes.PyDLL(None, use_errno=True)  # PyDLL: the GIL stays held during the call
    _sendto = _libc.sendto
    _sendto.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint32]
    _sendto.restype = ctypes.c_ssize_t
    _send = _libc.send
    _send.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int]
    _send.restype = ctypes.c_ssize_t
    _recvfrom = _libc.recvfrom
    _recvfrom.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_size_t,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.POINTER(ctypes.c_uint32),
    ]
    _recvfrom.restype = ctypes.c_ssize_t
except (OSError, AttributeError):  # pragma: no cover - non-POSIX platforms
    _sendto = _send = _recvfrom = None


def _error() -> OSError:
    """The failed call's errno as the exception the socket module would raise
    (``OSError`` picks the subclass: ``BlockingIOError`` for EAGAIN, …)."""
    code = ctypes.get_errno()
    return OSError(code, os.strerror(code))


_NOTHING_WAITING = frozenset({errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR})
_MSG_DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0)
_MSG_NOSIGNAL = getattr(socket, "MSG_NOSIGNAL", 0)
_addresses: dict[tuple[str, int], bytes] = {}
_senders: dict[bytes, tuple[str, int]] = {}
_family = _socket.socket.family.__get__
"""A socket's address family as a plain int (``sock.family`` builds an enum: ≈ 1.5 µs)."""


def _sockaddr_in(address: tuple[str, int]) -> bytes | None:
    """``struct sockaddr_in`` for an IPv4 (host, port); ``None`` for anything else."""
    raw = _addresses.get(address)
    if raw is None:
        host, port = address[0], address[1]
        try:
            packed = socket.inet_aton(host)
        except OSError:
            return None
        raw = struct.pack("=H", socket.AF_INET) + struct.pack("!H", port) + packed + bytes(8)
        if len(_addresses) < 4096:
            _addresses[address] = raw
    return raw


def send_datagram(sock: socket.socket, data: bytes, address: tuple[str, int]) -> None:
    """Send one datagram on a non-blocking socket; raises :class:`OSError` like ``sendto``."""
    raw = _sockaddr_in(address) if _sendto is not None and _family(sock) == socket.AF_INET else None
    if raw is None:
        sock.sendto(data, address)
        return
    if _sendto(sock.fileno(), data, len(data), _MSG_DONTWAIT | _MSG_NOSIGNAL, raw, len(raw)) < 0:
        raise _error()


def send_message(sock: socket.socket, data: bytes) -> bool:
    """Send one message on a connected message socket (datagram or seqpacket) without
    blocking and without letting go of the GIL; ``False`` when it would block."""
    try:
        if _send is None:
            sock.send(data, _MSG_DONTWAIT)
        elif _send(sock.fileno(), data, len(data), _MSG_DONTWAIT | _MSG_NOSIGNAL) < 0:
            raise _error()
    except BlockingIOError:
        return False
    return True


_RX_SIZE = 65535
_local = threading.local()


def _rx_buffers():
    """This thread's receive buffers (each thread that receives has its own)."""
    bufs = getattr(_local, "buffers", None)
    if bufs is None:
        bufs = _local.buffers = (
            ctypes.create_string_buffer(_RX_SIZE),
            ctypes.create_string_buffer(16),
            ctypes.c_uint32(16),
        )
    return bufs


def receive_datagram(sock: socket.socket) -> tuple[bytes, tuple[str, int]] | None:
    """One datagram from a non-blocking IPv4 socket, like ``recvfrom(65535)``, or ``None``
    when nothing is waiting (no exception: a receive loop ends on every socket it reads).

    Raises :class:`OSError` for other errors.
    """
    if _recvfrom is None or _family(sock) != socket.AF_INET:
        try:
            return sock.recvfrom(_RX_SIZE)
        except (BlockingIOError, InterruptedError):
            return None
    buffer, address, address_len = _rx_buffers()
    address_len.value = 16
    n = _recvfrom(sock.fileno(), buffer, _RX_SIZE, _MSG_DONTWAIT, address, ctypes.byref(address_len))
    if n < 0:
        code = ctypes.get_errno()
        if code in _NOTHING_WAITING:
            return None
        raise OSError(code, os.strerror(code))
    raw = address.raw[2:8]  # port, IPv4 address
    sender = _senders.get(raw)
    if sender is None:
        sender = (socket.inet_ntoa(raw[2:]), int.from_bytes(raw[:2], "big"))
        if len(_senders) < 4096:
            _senders[raw] = sender
    return ctypes.string_at(buffer, n), sender


def _receive_plain(sock: socket.socket):
    """:func:`receive_datagram` through the socket method (which lets go of the GIL)."""
    try:
        return sock.recvfrom(_RX_SIZE)
    except (BlockingIOError, InterruptedError):
        return None


class DatagramTransport(asyncio.DatagramTransport):
    """An asyncio datagram transport whose sends and receives keep the GIL.

    asyncio's own UDP transport calls ``sock.sendto``/``recvfrom``, each a GIL hand-off;
    a ground station that talks to a hundred nodes in a process where JSBSim holds the
    GIL most of the time waits for one on every datagram. This one reads everything
    waiting when the loop says the socket is readable, and sends at once (a send that
    would block is dropped and counted, as UDP may). Open it with
    :func:`open_datagram_endpoint`.

    ``keep_gil=False`` uses the socket methods instead: in a process where no other
    thread wants the GIL a hand-off is free, and the socket module's calls cost a third
    of the ctypes ones (≈ 2 µs for a send and a receive against ≈ 6 µs).
    """

    RX_BURST = 256

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        sock: socket.socket,
        protocol: asyncio.DatagramProtocol,
        keep_gil: bool = True,
    ):
        super().__init__()
        self._loop, self._sock, self._protocol = loop, sock, protocol
        self._receive = receive_datagram if keep_gil else _receive_plain
        self._send = send_datagram if keep_gil else socket.socket.sendto
        self._closing = False
        self.dropped = 0
        loop.add_reader(sock.fileno(), self._read_ready)
        protocol.connection_made(self)

    def _read_ready(self) -> None:
        for _ in range(self.RX_BURST):
            try:
                got = self._receive(self._sock)
            except OSError as exc:  # ICMP port unreachable from an earlier send, …
                self._protocol.error_received(exc)
                continue
            if got is None:
                return
            self._protocol.datagram_received(*got)

    def sendto(self, data, addr=None) -> None:
        if self._closing:
            return
        try:
            self._send(self._sock, bytes(data), addr)
        except (BlockingIOError, InterruptedError):
            self.dropped += 1
        except OSError as exc:
            self._protocol.error_received(exc)

    def get_extra_info(self, name, default=None):
        if name == "socket":
            return self._sock
        if name == "sockname":
            return self._sock.getsockname()
        return default

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._loop.remove_reader(self._sock.fileno())
        self._sock.close()
        self._loop.call_soon(self._protocol.connection_lost, None)

    def abort(self) -> None:
        self.close()


async def open_datagram_endpoint(protocol_factory, local_addr: tuple[str, int], keep_gil: bool = True):
    """``loop.create_datagram_endpoint(protocol_factory, local_addr=…)`` with a
    :class:`DatagramTransport`: ``(transport, protocol)``."""
    loop = asyncio.get_running_loop()
    family = socket.AF_INET6 if ":" in local_addr[0] else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind(local_addr)
    except OSError:
        sock.close()
        raise
    protocol = protocol_factory()
    return DatagramTransport(loop, sock, protocol, keep_gil), protocol
