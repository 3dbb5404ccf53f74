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

import ctypes
import errno
import socket
import struct

try:
    _libc = ctypes.PyDLL(None, use_errno=True)  # PyDLL: the GIL stays held during the call
    _sendto = _libc.sendto
    _sendto.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_char_p,
                        ctypes.c_uint32]
    _sendto.restype = ctypes.c_ssize_t
    _send = _libc.send
    _send.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int]
    _send.restype = ctypes.c_ssize_t
    _recvfrom = _libc.recvfrom
    _recvfrom.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_char_p,
                          ctypes.POINTER(ctypes.c_uint32)]
    _recvfrom.restype = ctypes.c_ssize_t
except (OSError, AttributeError):  # pragma: no cover - non-POSIX platforms
    _sendto = _send = _recvfrom = None

_MSG_DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0)
_MSG_NOSIGNAL = getattr(socket, "MSG_NOSIGNAL", 0)
_addresses: dict[tuple[str, int], bytes] = {}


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
    raw = _sockaddr_in(address) if _sendto is not None and sock.family == socket.AF_INET else None
    if raw is None:
        sock.sendto(data, address)
        return
    if _sendto(sock.fileno(), data, len(data), _MSG_DONTWAIT | _MSG_NOSIGNAL, raw, len(raw)) < 0:
        code = ctypes.get_errno()
        raise OSError(code, errno.errorcode.get(code, "send failed"))


def send_message(sock: socket.socket, data: bytes) -> bool:
    """Send one message on a connected message socket (datagram or seqpacket) without
    blocking and without letting go of the GIL; ``False`` when it would block."""
    if _send is None:
        try:
            return sock.send(data, _MSG_DONTWAIT) == len(data)
        except BlockingIOError:
            return False
    if _send(sock.fileno(), data, len(data), _MSG_DONTWAIT | _MSG_NOSIGNAL) < 0:
        code = ctypes.get_errno()
        if code in (errno.EAGAIN, errno.EWOULDBLOCK):
            return False
        raise OSError(code, errno.errorcode.get(code, "send failed"))
    return True


_RX_SIZE = 65535
_rx_buffer = ctypes.create_string_buffer(_RX_SIZE) if _recvfrom is not None else None
_rx_address = ctypes.create_string_buffer(16) if _recvfrom is not None else None
_rx_address_len = ctypes.c_uint32(16)


def receive_datagram(sock: socket.socket) -> tuple[bytes, tuple[str, int]]:
    """One datagram from a non-blocking IPv4 socket, like ``recvfrom(65535)``.

    Raises :class:`BlockingIOError` when nothing is waiting, :class:`OSError` otherwise.
    Not reentrant (one static buffer): call it from one thread only — the MAVLink I/O
    thread.
    """
    if _recvfrom is None or sock.family != socket.AF_INET:
        return sock.recvfrom(_RX_SIZE)
    _rx_address_len.value = 16
    n = _recvfrom(sock.fileno(), _rx_buffer, _RX_SIZE, _MSG_DONTWAIT, _rx_address, ctypes.byref(_rx_address_len))
    if n < 0:
        code = ctypes.get_errno()
        if code in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise BlockingIOError(code, "no datagram waiting")
        raise OSError(code, errno.errorcode.get(code, "receive failed"))
    raw = _rx_address.raw
    host = socket.inet_ntoa(raw[4:8])
    port = int.from_bytes(raw[2:4], "big")
    return ctypes.string_at(_rx_buffer, n), (host, port)
