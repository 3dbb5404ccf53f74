"""A message as its field values, and its MAVLink 2 frame made from them without a pymavlink message object.

The streamed telemetry (``telemetry.py``) is thousands of messages a second for a swarm; a pymavlink message
object per message (its constructor sets a dozen attributes, its ``pack`` reads them back one by one) cost as
much as everything else in building one. A builder returns an :class:`Outgoing` instead: the message type's
:class:`Layout` and the constructor's arguments as a tuple, in the constructor's order (arrays as sequences).
:func:`encode` frames it — the payload packed in wire order with the type's struct, trailing zeros stripped
(at least one byte), the MAVLink 2 header, CRC-16/MCRF4XX over header, payload and the type's CRC_EXTRA, and
the signature when the sender signs — byte for byte what ``link.encode`` makes of the pymavlink message
(:meth:`Outgoing.message`), which the tests hold it to. Anything that wants the pymavlink object (a field read
by name, a test) asks :meth:`Outgoing.message`.

Only numeric fields are supported (no ``char[]``: none of the streamed messages has one); a layout for a type
with one raises ``ValueError`` when it is made.
"""

from __future__ import annotations

import operator
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink.crc import crc16
from imflysim.mavlink.signing import IFLAG_SIGNED, sign_frame


class Layout:
    """One message type's wire form: its id, CRC_EXTRA, payload struct, and where each wire field's value is
    among the constructor's arguments."""

    __slots__ = (
        "cls",
        "name",
        "msg_id",
        "crc_extra",
        "_id_bytes",
        "_pack",
        "_wire_values",
        "_arrays",
        "_by_wire",
        "_fields",
        "_defaults",
        "in_order",
    )

    def __init__(self, cls: type[mav.MAVLink_message]):
        if "s" in cls.unpacker.format:
            raise ValueError(f"wire.Layout: {cls.msgname} has a char[] field (only numeric fields are supported)")
        self.cls = cls
        self.name: str = cls.msgname
        self.msg_id: int = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self._id_bytes = bytes((cls.id & 0xFF, (cls.id >> 8) & 0xFF, cls.id >> 16))
        self._pack = cls.unpacker.pack
        # cls.orders[i]: the wire position of constructor argument i; cls.lengths[w]: values at wire position w
        by_wire = sorted(range(len(cls.orders)), key=lambda i: cls.orders[i])
        lengths = [cls.lengths[cls.orders[i]] for i in by_wire]
        self._arrays: tuple[tuple[int, int], ...] = tuple(
            (i, n) for i, n in zip(by_wire, lengths) if cls.array_lengths[cls.orders[i]] > 0
        )
        """(argument, length) of the array fields, in wire order (empty: a plain message)."""
        identity = by_wire == list(range(len(by_wire)))
        self.in_order = identity and not self._arrays
        """The arguments pack as they are (no arrays, wire order the constructor's)."""
        self._wire_values = None if identity or self._arrays else operator.itemgetter(*by_wire)
        """The arguments in wire order (``None``: already in it, or arrays: :meth:`payload` flattens)."""
        self._by_wire = by_wire
        self._fields = len(cls.orders)
        self._defaults: tuple = cls.__init__.__defaults__ or ()
        """The constructor's defaults (of its last arguments: the extension fields)."""

    def __repr__(self) -> str:
        return f"Layout({self.name})"

    def payload(self, values: tuple) -> bytes:
        """The packed payload (untruncated) of the constructor arguments ``values``."""
        if not self._arrays:
            getter = self._wire_values
            if getter is None:
                return self._pack(*values)
            return self._pack(*getter(values)) if len(values) > 1 else self._pack(values[0])
        flat: list = []
        arrays = dict(self._arrays)
        for i in self._by_wire:
            n = arrays.get(i)
            if n is None:
                flat.append(values[i])
            else:
                v = values[i]
                flat.extend(v[k] for k in range(n))  # as pymavlink's pack reads them: the first n, IndexError if short
        return self._pack(*flat)

    def __call__(self, *values) -> Outgoing:
        """The message with these constructor arguments (in the constructor's order; left out: their defaults)."""
        missing = self._fields - len(values)
        if missing > 0:
            if missing > len(self._defaults):
                raise TypeError(f"{self.name}: {len(values)} values for {self._fields} fields")
            values += self._defaults[len(self._defaults) - missing :]
        return Outgoing(self, values)


class Outgoing(NamedTuple):
    """A message to send: its type's layout and its constructor's arguments."""

    layout: Layout
    values: tuple

    def message(self) -> mav.MAVLink_message:
        """The pymavlink message with these values."""
        return self.layout.cls(*self.values)

    def get_type(self) -> str:
        return self.layout.name


_LAYOUTS: dict[type, Layout] = {}


def layout(cls: type[mav.MAVLink_message]) -> Layout:
    """The (shared) layout of a pymavlink message class."""
    got = _LAYOUTS.get(cls)
    if got is None:
        got = _LAYOUTS[cls] = Layout(cls)
    return got


def encode(out: Outgoing, mav_link: mav.MAVLink) -> bytes:
    """The MAVLink 2 frame of ``out`` (module docstring) with ``mav_link``'s sequence number (not advanced), ids and
    signing: signed when ``mav_link.signing.sign_outgoing`` (its timestamp then counts up by one)."""
    layout, values = out
    payload = layout._pack(*values) if layout.in_order else layout.payload(values)
    return frame(payload, layout._id_bytes, layout.crc_extra, mav_link)


def frame(payload: bytes, id_bytes: bytes, crc_extra: bytes, mav_link: mav.MAVLink) -> bytes:
    """A packed (untruncated) ``payload`` framed as MAVLink 2 for ``mav_link``: trailing zeros stripped (at least one
    byte), the header with the three ``id_bytes`` of the message id, CRC-16/MCRF4XX over header, payload and
    ``crc_extra`` (one byte), the signature when the link signs. ``encode`` and ``link.encode`` both frame here."""
    payload = payload.rstrip(b"\0") or b"\0"
    signing = mav_link.signing
    signed = signing.sign_outgoing
    body = (
        bytes((len(payload), IFLAG_SIGNED if signed else 0, 0, mav_link.seq, mav_link.srcSystem, mav_link.srcComponent))
        + id_bytes
        + payload
    )
    crc = crc16(body + crc_extra)
    data = b"\xfd" + body + bytes((crc & 0xFF, crc >> 8))
    return sign_frame(data, signing) if signed else data
