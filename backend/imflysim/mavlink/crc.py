"""MAVLink's checksum, CRC-16/MCRF4XX (X.25: polynomial 0x1021 reflected, initial 0xFFFF).

Uses ``fastcrc`` (a pymavlink dependency's accelerator, Rust) when present, else a
table-driven pure-Python version. ``crc16(data)`` is what pymavlink's ``x25crc(data).crc``
gives.
"""

from __future__ import annotations

from collections.abc import Callable

_fast: Callable[[bytes, int], int] | None
try:
    from fastcrc.crc16 import mcrf4xx as _fast
except ImportError:  # pragma: no cover - fastcrc missing
    _fast = None


def _table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_TABLE = _table()


def crc16_python(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ b) & 0xFF]
    return crc


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    return _fast(data, crc) if _fast is not None else crc16_python(data, crc)
