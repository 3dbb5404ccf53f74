"""MAVLink telemetry logs (``.tlog``): what QGroundControl and MAVProxy record, readable by pymavlink.

A tlog is a plain sequence of entries, each an 8-byte **big-endian** timestamp in
microseconds since the Unix epoch followed by one raw MAVLink packet (v1 or v2, as it
went over the wire). There is no header and no index; readers (pymavlink's
``mavutil.mavlink_connection(path)``, MAVExplorer, QGroundControl's log replay) parse
the packet after each timestamp. MAVProxy writes ``int(time.time() * 1e6) & ~3`` and
pymavlink reads the two low bits back as the link number (``msg._link``); here they
are the node's link the packet went over: :data:`LINK_BITS` (GCS 0, offboard 1,
console 2). Whether a packet was sent or received shows in its source system id (the
node's own id for what it sent).

:class:`TlogWriter` splits datagrams into packets (a datagram may carry several:
telemetry is batched) and writes them through a buffer; :meth:`TlogWriter.flush`
is called at least every :data:`FLUSH_S`, so a killed process loses at most that.
:func:`packets` splits a datagram; :func:`read_entries` reads a tlog back (tests,
tools) without pymavlink.
"""

from __future__ import annotations

import struct
from pathlib import Path

FLUSH_S = 0.5
_STAMP = struct.Struct(">Q")
LINK_BITS = {"gcs": 0, "offboard": 1, "console": 2}
"""A link kind's value in a timestamp's two low bits."""
_V1, _V2 = 0xFE, 0xFD
BUFFER_BYTES = 256 * 1024


def packets(data: bytes) -> list[bytes]:
    """The MAVLink packets in a datagram, by their length fields (a torn tail is dropped; a byte that
    starts no packet ends the split: what follows it is not MAVLink)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == _V2 and i + 3 <= n:
            end = i + 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif magic == _V1 and i + 2 <= n:
            end = i + 8 + data[i + 1]
        else:
            break
        if end > n:
            break
        out.append(data[i:end])
        i = end
    return out


def stamp(wall_unix_s: float, link_bits: int) -> bytes:
    return _STAMP.pack((int(wall_unix_s * 1e6) & ~3) | (link_bits & 3))


class TlogWriter:
    """One node's tlog, appended to (see module docstring)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "ab", buffering=BUFFER_BYTES)  # noqa: SIM115 - closed in close()
        self.packets = 0
        self.bytes = 0

    def write(self, wall_unix_s: float, link_bits: int, datagram: bytes) -> None:
        """Append every packet of ``datagram``, stamped ``wall_unix_s``."""
        got = packets(datagram)
        if not got:
            return
        head = stamp(wall_unix_s, link_bits)
        entry = head + head.join(got)  # each packet after its own timestamp: one write per datagram
        self._file.write(entry)
        self.packets += len(got)
        self.bytes += len(entry)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_entries(path: Path) -> list[tuple[int, bytes]]:
    """``(timestamp µs, packet)`` for every entry of a tlog we wrote (a torn last entry is left out)."""
    data = Path(path).read_bytes()
    out = []
    i, n = 0, len(data)
    while i + 8 < n:
        (usec,) = _STAMP.unpack_from(data, i)
        got = packets(data[i + 8 : i + 8 + 280])
        if not got:
            break
        out.append((usec, got[0]))
        i += 8 + len(got[0])
    return out
