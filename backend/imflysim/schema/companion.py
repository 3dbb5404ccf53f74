"""The companion API's bodies: a data-link message to send from a node, and what a node received and detected
(``/api/nodes/{id}/messages``, ``/detections``, ``WS /api/nodes/{id}/companion``; docs/swarm.md).

A message's payload is bytes; JSON carries it as ``text`` (UTF-8) or ``payload_b64`` (base64), exactly one of
them. This module must not import fastapi (ARCHITECTURE.md).
"""

from __future__ import annotations

import base64
import binascii
import enum
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from imflysim.schema.base import Strict

MAX_PAYLOAD_BYTES = 65_535
"""The largest payload one message carries (a UDP datagram's)."""


class MessageKindName(enum.StrEnum):
    """``datalink.messages.MessageKind`` by name (``destination`` names the node, camp or group)."""

    BROADCAST = "broadcast"
    CAMP = "camp"
    GROUP = "group"
    UNICAST = "unicast"


class MessageSend(Strict):
    """A data-link message for the node to send, as its onboard computer would (``SendMessage``)."""

    text: str | None = Field(None, description="The payload as UTF-8 text (or give payload_b64)")
    payload_b64: str | None = Field(None, description="The payload, base64 (or give text)")
    kind: MessageKindName = MessageKindName.BROADCAST
    destination: str | None = Field(
        None, max_length=256, description="unicast: a node id; camp / group: its name; broadcast: none"
    )
    size_bytes: int | None = Field(
        None, ge=0, le=MAX_PAYLOAD_BYTES, description="Bytes on the air (default: the payload's length)"
    )

    @model_validator(mode="after")
    def _one_payload(self) -> MessageSend:
        if (self.text is None) == (self.payload_b64 is None):
            raise ValueError("give exactly one of text and payload_b64")
        if self.payload_b64 is not None:
            try:
                base64.b64decode(self.payload_b64, validate=True)
            except (binascii.Error, ValueError):
                raise ValueError("payload_b64 is not valid base64") from None
        if len(self.payload()) > MAX_PAYLOAD_BYTES:
            raise ValueError(f"the payload is {len(self.payload())} bytes; at most {MAX_PAYLOAD_BYTES}")
        if self.kind is MessageKindName.BROADCAST and self.destination is not None:
            raise ValueError("destination: a broadcast has none (kind unicast, camp or group names one)")
        if self.kind is not MessageKindName.BROADCAST and self.destination is None:
            raise ValueError(f"destination: a {self.kind.value} message needs one")
        return self

    def payload(self) -> bytes:
        if self.text is not None:
            return self.text.encode()
        return base64.b64decode(self.payload_b64 or "", validate=True)


class _Response(BaseModel):
    model_config = ConfigDict(frozen=True)


class MessageSent(_Response):
    node: str
    bytes: int
    kind: MessageKindName
    destination: str | None
    status: Literal["queued"] = "queued"
    """It goes on the air at the next snapshot boundary; the data link decides whether it arrives."""


class InboxMessageView(_Response):
    seq: int
    """Its number in the receiver's inbox (from 1)."""
    sender: str
    send_time_s: float
    receive_time_s: float
    rssi_dbm: float | None
    snr_db: float | None
    payload_b64: str
    text: str | None
    """The payload as text when it is valid UTF-8."""


class InboxPage(_Response):
    node: str
    cursor: int
    """Pass it as ``since`` next time."""
    missed: int
    """Deliveries after ``since`` the bounded inbox had already dropped."""
    messages: list[InboxMessageView]


class DetectionView(_Response):
    target_id: str
    target_camp: str
    bearing_deg: float
    """From north, clockwise."""
    elevation_deg: float
    range_m: float


class DetectionFixView(_Response):
    seq: int
    time_s: float
    detections: list[DetectionView]


class DetectionPage(_Response):
    node: str
    camera: bool
    """Whether the node has a camera (without one it detects nothing)."""
    cursor: int
    missed: int
    fixes: list[DetectionFixView]
