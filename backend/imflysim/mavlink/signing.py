"""MAVLink 2 message signing: the signature on a frame, the replay check, keys, and SETUP_SIGNING.

A signed MAVLink 2 frame (mavlink.io, "Message Signing") has incompat flag 0x01 and 13 more
bytes after its checksum: the link id (1 byte), a timestamp (6 bytes, little-endian, in 10 µs
units since 2015-01-01 00:00 UTC) and the signature, the first 6 bytes of SHA-256(secret key ‖
the frame from its magic byte to its checksum ‖ link id ‖ timestamp). The checksum is computed
with the flag set, so signing a frame changes its checksum too.

**Receiving** (:class:`SigningState`): a node has one, shared by its three links, as PX4 shares
its signing streams across its MAVLink instances so that a signed message cannot be replayed on
another link; each console link has one. With a key, a signed frame is accepted when

1. its signature matches (checked first: a forger never touches the replay table), and
2. its timestamp is newer than the last one accepted on its *stream* (link id, system id,
   component id); a stream not seen before may start at most one minute behind the receiver's
   own timestamp (the newer of its clock and the newest timestamp it accepted), and the table
   holds at most :data:`MAX_STREAMS` streams (the MAVLink C library's and PX4's 16).

Unsigned frames are refused then, except the few a receiver lets through: a node
:data:`NODE_UNSIGNED_ALLOWED` (PX4 1.18: HEARTBEAT and RADIO_STATUS), the console
:data:`GCS_UNSIGNED_ALLOWED` (QGroundControl: RADIO_STATUS). Without a key every frame is
accepted and nothing is verified: signing is off, the default, as for PX4 without a key file.

**Sending**: :func:`sign_frame` appends the 13 bytes to a frame framed with the flag set, with
the sender's timestamp, which then counts up by one per frame (pymavlink's and the C library's
rule), and never falls behind the clock (:func:`timestamp_now`, applied by the sender).

**Keys** are 32 bytes (:func:`key_from_text`): 64 hex digits are the key itself; any other text
is a passphrase whose SHA-256 is the key, as MAVProxy's ``signing setup``, Mission Planner and
QGroundControl derive it. Where a node's key comes from (settings, scenario):
:func:`node_keys`.

**SETUP_SIGNING** (:func:`on_setup_signing`), as PX4 1.18 handles it: with no key yet, any link
may set one (the unsigned message is accepted: trust on first use); with a key, the message must
be signed with it (unsigned ones are refused like any other unsigned message) and changes the key
or, with an all-zero key and timestamp, turns signing off; refused while the vehicle is armed.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from pydantic import SecretStr
from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink.statustext import statustext
from imflysim.schema.scenario import MavlinkSigning

IFLAG_SIGNED = 0x01
"""MAVLink 2 incompat flag: a signature follows the checksum."""
SIGNATURE_LEN = 13
KEY_LEN = 32
EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 UTC, where signing timestamps start."""
TICKS_PER_S = 100_000
"""Signing timestamps count 10 µs."""
NEW_STREAM_MAX_AGE = 60 * TICKS_PER_S
"""A stream seen for the first time may be this much behind the receiver's timestamp (one minute)."""
MAX_STREAMS = 16
"""Streams (link id, system, component) a receiver remembers (MAVLINK_MAX_SIGNING_STREAMS; PX4's)."""
NODE_UNSIGNED_ALLOWED = frozenset({mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_RADIO_STATUS})
"""What a node with a key accepts unsigned (PX4 1.18's ``unsigned_messages``)."""
GCS_UNSIGNED_ALLOWED = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})
"""What the console with a node's key accepts unsigned from it (QGroundControl's list)."""
_TAIL = struct.Struct("<BQ")  # link id, then the timestamp's 6 low bytes (of 8 packed)
_TIMESTAMP = struct.Struct("<Q")


class Verdict(enum.Enum):
    """What a receiver made of one frame."""

    OPEN = "open"
    """No key: accepted, nothing verified."""
    SIGNED = "signed"
    """Signature and timestamp good: accepted."""
    UNSIGNED_ALLOWED = "unsigned_allowed"
    """Unsigned, of a type let through unsigned: accepted."""
    UNSIGNED = "unsigned"
    """Unsigned while signing is on: refused."""
    BAD_SIGNATURE = "bad_signature"
    """Signed, but not with this key (or altered): refused."""
    REPLAYED = "replayed"
    """Timestamp not newer than the stream's last one: refused."""
    STALE_STREAM = "stale_stream"
    """A new stream more than a minute behind: refused."""
    TOO_MANY_STREAMS = "too_many_streams"
    """A new stream when the table is full: refused."""

    @property
    def accepted(self) -> bool:
        return self in _ACCEPTED


_ACCEPTED = frozenset({Verdict.OPEN, Verdict.SIGNED, Verdict.UNSIGNED_ALLOWED})


class SigningKeyError(ValueError):
    """A signing key that cannot be used (empty)."""


def key_from_text(text: str) -> bytes:
    """The 32-byte key a configured text stands for (module docstring); raises :class:`SigningKeyError`."""
    if not text.strip():
        raise SigningKeyError("a signing key is empty: give 64 hex digits or a passphrase")
    if len(text.strip()) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.strip())
        except ValueError:
            pass  # 64 characters that are not hex: a passphrase
    return hashlib.sha256(text.encode("utf-8")).digest()  # the text as given, as QGC and MAVProxy hash it


def timestamp_now(now_unix_s: float | None = None) -> int:
    """The signing timestamp of the wall clock now (10 µs since 2015-01-01)."""
    now = time.time() if now_unix_s is None else now_unix_s
    return max(0, int((now - EPOCH_UNIX_S) * TICKS_PER_S))


_PREFIXES: dict[bytes, hashlib._Hash] = {}


def _keyed(key: bytes):
    """SHA-256 with ``key`` already fed (copied per frame: the key's block is hashed once)."""
    h = _PREFIXES.get(key)
    if h is None:
        h = hashlib.sha256(key)
        if len(_PREFIXES) < 4096:
            _PREFIXES[key] = h
    return h.copy()


def sign_frame(frame: bytes, signing: mav.MAVLinkSigning) -> bytes:
    """``frame`` (one MAVLink 2 frame framed with :data:`IFLAG_SIGNED` set, ending at its checksum)
    with the 13 signature bytes of ``signing`` (key, link id, timestamp) appended; the timestamp
    then counts up by one. Byte for byte what pymavlink's ``pack`` makes with the same state."""
    tail = _TAIL.pack(signing.link_id, signing.timestamp)[:7]
    h = _keyed(signing.secret_key)
    h.update(frame)
    h.update(tail)
    signing.timestamp += 1
    return frame + tail + h.digest()[:6]


def keep_up(signing: mav.MAVLinkSigning) -> None:
    """A sender's signing timestamp never falls behind the clock (between, it counts one per frame)."""
    now = timestamp_now()
    if now > signing.timestamp:
        signing.timestamp = now


def configure_outgoing(signing: mav.MAVLinkSigning, key: bytes | None, link_id: int, timestamp: int = 0) -> None:
    """Make a pymavlink signing state sign with ``key`` on ``link_id`` (``None``: unsigned), its
    timestamp no older than ``timestamp`` and the clock."""
    signing.secret_key = key
    signing.sign_outgoing = key is not None
    signing.link_id = link_id
    signing.timestamp = max(signing.timestamp, int(timestamp), timestamp_now())


@dataclass
class SigningCounters:
    """Frames a receiver refused (the same names are in ``link.LinkCounters``)."""

    rx_unsigned: int = 0
    rx_bad_signature: int = 0
    rx_replayed: int = 0
    """Replayed or stale timestamps, and new streams beyond :data:`MAX_STREAMS`."""


class SigningState:
    """A receiver's signing: its key and its replay table (module docstring).

    ``key`` ``None``: signing off, everything accepted. One per node (its links share it) and
    one per console link; only the thread that receives for it calls it.
    """

    def __init__(self, key: bytes | None = None, unsigned_allowed: frozenset[int] = NODE_UNSIGNED_ALLOWED):
        self.unsigned_allowed = unsigned_allowed
        self.key: bytes | None = None
        self.streams: dict[tuple[int, int, int], int] = {}
        """Stream (link id, system, component) → its newest accepted timestamp."""
        self.timestamp = 0
        """The newest timestamp accepted (the receiver's own is the newer of this and its clock)."""
        self.set_key(key)

    @property
    def active(self) -> bool:
        return self.key is not None

    def set_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Use ``key`` from now on (``None``: signing off); a new key starts a new replay table."""
        if key is not None and len(key) != KEY_LEN:
            raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, not {len(key)}")
        if key != self.key:
            self.streams = {}
        self.key = key
        self.timestamp = max(self.timestamp, int(initial_timestamp))

    def check(self, msg) -> Verdict:
        """Whether to accept ``msg`` (a decoded message with its frame in ``_msgbuf``)."""
        key = self.key
        if key is None:
            return Verdict.OPEN
        header = msg._header
        if not header.incompat_flags & IFLAG_SIGNED:
            return Verdict.UNSIGNED_ALLOWED if header.msgId in self.unsigned_allowed else Verdict.UNSIGNED
        frame = msg._msgbuf
        h = _keyed(key)
        h.update(frame[:-6])
        if not hmac.compare_digest(h.digest()[:6], frame[-6:]):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        (stamp,) = _TIMESTAMP.unpack(frame[-12:-6] + b"\0\0")
        stream = (link_id, header.srcSystem, header.srcComponent)
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= MAX_STREAMS:
                return Verdict.TOO_MANY_STREAMS
            if stamp + NEW_STREAM_MAX_AGE < max(self.timestamp, timestamp_now()):
                return Verdict.STALE_STREAM
        elif stamp <= last:
            return Verdict.REPLAYED
        self.streams[stream] = stamp
        if stamp > self.timestamp:
            self.timestamp = stamp
        msg._signed, msg._link_id = True, link_id  # as pymavlink marks a verified message
        return Verdict.SIGNED

    def admit(self, msgs: Iterable, counters) -> tuple[list, bool]:
        """The messages of ``msgs`` to handle, and whether one of them was verified signed;
        refusals are counted on ``counters`` (``rx_unsigned``, ``rx_bad_signature``, ``rx_replayed``)."""
        accepted, verified = [], False
        for msg in msgs:
            verdict = self.check(msg)
            if verdict.accepted:
                accepted.append(msg)
                verified = verified or verdict is Verdict.SIGNED
            elif verdict is Verdict.UNSIGNED:
                counters.rx_unsigned += 1
            elif verdict is Verdict.BAD_SIGNATURE:
                counters.rx_bad_signature += 1
            else:
                counters.rx_replayed += 1
        return accepted, verified


# -- where a node's key comes from ---------------------------------------------------------
def node_keys(nodes: Sequence, *configs: MavlinkSigning | None) -> list[bytes | None]:
    """Each node's signing key (``None``: signing off), in the order of ``nodes``.

    ``nodes`` have ``node_id``, ``group`` and ``camp`` (``NodeInfo``); ``configs`` are the
    scenario's ``mavlink_signing`` section, then the settings' keys (``None``: none). The most
    specific key wins — the node's, its group's, its camp's, every node's — and at one level
    the first config that has one.
    """
    present = [c for c in configs if c is not None]
    derived: dict[str, bytes] = {}

    def key_of(text: SecretStr) -> bytes:
        value = text.get_secret_value()
        if value not in derived:
            derived[value] = key_from_text(value)
        return derived[value]

    out: list[bytes | None] = []
    for node in nodes:
        found = None
        for table, name in (("nodes", node.node_id), ("groups", node.group), ("camps", node.camp)):
            found = next((getattr(c, table)[name] for c in present if name in getattr(c, table)), None)
            if found is not None:
                break
        if found is None:
            found = next((c.key for c in present if c.key is not None), None)
        out.append(None if found is None else key_of(found))
    return out


# -- SETUP_SIGNING ---------------------------------------------------------------------------
def on_setup_signing(ep, link, msg) -> None:
    """SETUP_SIGNING (module docstring). It reached here through the node's signing check: with
    a key it was signed with it; without one anybody's is taken. Answered with one STATUSTEXT."""
    key = bytes(msg.secret_key)
    blank = not any(key) and msg.initial_timestamp == 0
    signing: SigningState = ep.signing
    if ep.status().armed:
        link.send(*statustext("Signing change rejected: vehicle is armed", mav.MAV_SEVERITY_WARNING))
        return
    if blank:
        if signing.active:
            ep.set_signing_key(None)
        link.send(*statustext("Signing disabled", mav.MAV_SEVERITY_INFO))
        return
    ep.set_signing_key(key, int(msg.initial_timestamp))
    link.send(*statustext("Signing key accepted", mav.MAV_SEVERITY_INFO))


HANDLERS = {"SETUP_SIGNING": on_setup_signing}
