"""STATUSTEXT: a text of any length as MAVLink 2 chunks, as PX4 sends it.

STATUSTEXT carries 50 bytes of text. PX4 (``streams/STATUSTEXT.hpp``) sends a longer text
as consecutive messages that share an ``id`` and count ``chunk_seq`` from 0, each with the
next 50 bytes (UTF-8, split where the 50 bytes end, as PX4 splits); the last chunk is the
one with fewer than 50 bytes (its text is NUL-padded). A text of exactly a multiple of 50
bytes has no shorter chunk: receivers close it by time, as they do for PX4.

``id`` follows the MAVLink definition: 0 says "the only chunk, show it now", so a text that
fits one message has id 0, and a longer one the next of a counter that runs 1..65535 and
skips 0 (PX4 numbers every text from 0, which would mark its first long text as complete
after the first chunk). Every text of a process draws from one counter: an id is unique
among the texts a client sees in a while, whichever node and link sent them.
"""

from __future__ import annotations

import itertools

from pymavlink.dialects.v20 import common as mav

CHUNK_BYTES = 50
"""STATUSTEXT's text field."""
_ids = itertools.count()


def statustext(text: str, severity: int = mav.MAV_SEVERITY_WARNING) -> tuple:
    """``text`` as STATUSTEXT messages (one when it fits, else chunks sharing a nonzero id).

    Send them together and in order: ``link.send(*statustext("..."))``.
    """
    data = text.encode("utf-8", "replace")
    if len(data) <= CHUNK_BYTES:
        return (mav.MAVLink_statustext_message(severity, data, 0, 0),)
    text_id = next(_ids) % 65535 + 1  # 1..65535
    return tuple(
        mav.MAVLink_statustext_message(severity, data[k : k + CHUNK_BYTES], text_id, seq)
        for seq, k in enumerate(range(0, len(data), CHUNK_BYTES))
    )


class StatustextAssembler:
    """Whole texts from the STATUSTEXT messages of one system, for a ground station.

    A message with id 0 is a whole text. Chunks of a nonzero id are kept (per component and
    id) until the one with fewer than :data:`CHUNK_BYTES` bytes arrives; a text whose end
    never comes (a lost chunk, or a length that is a multiple of 50) is given out with what
    arrived once it is :attr:`max_age_s` old (:meth:`expire`), as QGroundControl does.
    """

    def __init__(self, max_age_s: float = 1.0):
        self.max_age_s = max_age_s
        self.pending: dict[tuple[int, int], _Partial] = {}
        """Texts still being received, by (source component, id)."""

    def add(self, msg, now: float) -> list:
        """The whole texts ``msg`` (a STATUSTEXT) completes, as STATUSTEXT messages whose
        ``text`` is the whole text (built here, never sent)."""
        done = self.expire(now)
        text_id = getattr(msg, "id", 0) or 0  # a MAVLink 2 extension: 0 from MAVLink 1 senders
        text = _text_bytes(msg)
        if text_id == 0:
            return done + [_whole(msg.severity, text)]
        key = (msg.get_srcComponent(), text_id)
        part = self.pending.get(key)
        if part is None:
            part = self.pending[key] = _Partial(msg.severity, now)
        part.chunks[int(getattr(msg, "chunk_seq", 0) or 0)] = text
        if len(text) < CHUNK_BYTES:
            del self.pending[key]
            done.append(part.whole())
        return done

    def expire(self, now: float) -> list:
        """Texts that waited :attr:`max_age_s` for their last chunk, as they are."""
        if not self.pending:
            return []
        old = [key for key, part in self.pending.items() if now - part.first_s >= self.max_age_s]
        return [self.pending.pop(key).whole() for key in old]


class _Partial:
    __slots__ = ("severity", "first_s", "chunks")

    def __init__(self, severity: int, first_s: float):
        self.severity = severity
        self.first_s = first_s
        self.chunks: dict[int, bytes] = {}

    def whole(self):
        last = max(self.chunks)
        data = b"".join(self.chunks.get(seq, b"...") for seq in range(last + 1))
        return _whole(self.severity, data)


def _text_bytes(msg) -> bytes:
    """A chunk's bytes up to its first NUL. pymavlink keeps them as received (``_text_raw``)
    and decodes ``text`` as ASCII; a UTF-8 character split between two chunks needs the bytes."""
    raw = getattr(msg, "_text_raw", None)
    if not isinstance(raw, (bytes, bytearray)):
        raw = msg.text.encode("utf-8", "replace") if isinstance(msg.text, str) else bytes(msg.text)
    return bytes(raw).split(b"\0", 1)[0]


def _whole(severity: int, data: bytes):
    msg = mav.MAVLink_statustext_message(severity, data, 0, 0)
    msg.text = data.decode("utf-8", "replace")  # the whole text, UTF-8 (the constructor decodes ASCII)
    return msg
