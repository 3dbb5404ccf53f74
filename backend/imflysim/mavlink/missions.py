"""Mission microservice: upload, download, clear, set current (MAVLink mission protocol).

Upload: MISSION_COUNT → we request every item with MISSION_REQUEST_INT (or
MISSION_REQUEST, if the client sent MISSION_ITEM) → MISSION_ITEM_INT / MISSION_ITEM →
MISSION_ACK. The complete mission goes to the autopilot as one ``MissionUpload`` command,
whose verdict becomes the MISSION_ACK result when it comes back from the shard; a partial
upload never replaces a mission.

Answers cross and repeat when a link lags (each side's timer fires while the other's
answer is on its way), so the node does what PX4's ``mavlink_mission.cpp`` does with
every message that comes twice or early:

- an item other than the one asked for (a duplicate, or one ahead) is ignored — not
  answered, so a copy never begets another request; the next request comes from the timer:
  the item asked for is requested again every :data:`RETRY_S` until it comes;
- MISSION_COUNT again before item 0 came: item 0 is asked for again; after it, MISSION_ACK
  ERROR and the transfer goes on (PX4: "busy"), never a fresh start with items in flight;
  MISSION_COUNT from another client meanwhile: ERROR;
- an item outside a transfer: the last item of the upload just finished is answered with its
  MISSION_ACK again (the client missed it); any other, MISSION_ACK ERROR ("no transfer");
- a client that has sent nothing of the transfer for :data:`TRANSFER_TIMEOUT_S` (PX4's
  protocol timeout) loses it: MISSION_ACK OPERATION_CANCELLED (PX4 only says so in a
  STATUSTEXT), the stored mission stays; a client's own MISSION_ACK OPERATION_CANCELLED
  ends it at once.

Download: MISSION_REQUEST_LIST → the stored items are read once (a ``MissionItems``
query) → MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST → MISSION_ITEM_INT /
MISSION_ITEM from what was read (read again if the mission changed since, as the
snapshot's mission version tells). Fence and rally transfers (``mission_type`` 1
and 2) are not supported and are answered MISSION_ACK MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.commands import MissionClear, MissionItems, MissionSetCurrent, MissionUpload
from imflysim.autopilot.interface import CommandResult, MissionItem, Result
from imflysim.mavlink.statustext import statustext

MAX_ITEMS = 2000
RETRY_S = 0.5
"""An item not come this long after it was asked for is asked for again (PX4: 0.25 s, MAV_MIS_RETRY_T)."""
TRANSFER_TIMEOUT_S = 5.0
"""An upload whose client has sent nothing of it for this long is cancelled (PX4's protocol timeout)."""
GLOBAL_FRAMES = {
    mav.MAV_FRAME_GLOBAL: mav.MAV_FRAME_GLOBAL,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
}
"""Frames we fly, and how they are stored (the _INT variants are the same frames)."""
SUPPORTED_FRAMES = set(GLOBAL_FRAMES) | {mav.MAV_FRAME_MISSION}
RESULTS = {
    Result.ACCEPTED: mav.MAV_MISSION_ACCEPTED,
    Result.DENIED: mav.MAV_MISSION_DENIED,
    Result.TEMPORARILY_REJECTED: mav.MAV_MISSION_DENIED,
    Result.UNSUPPORTED: mav.MAV_MISSION_UNSUPPORTED,
    Result.FAILED: mav.MAV_MISSION_INVALID,
}


@dataclass
class Upload:
    """An upload in progress on a link."""

    count: int
    peer: tuple[int, int]  # client's (system, component)
    use_int: bool = True
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    """``time.monotonic()`` of the last request for :attr:`next_seq`."""
    last_heard: float = field(default_factory=time.monotonic)
    """``time.monotonic()`` when the client last sent a message of this transfer."""

    @property
    def next_seq(self) -> int:
        return len(self.items)


@dataclass(frozen=True)
class Download:
    """The stored mission as a client reads it (one read per MISSION_REQUEST_LIST)."""

    version: int
    """The mission version (status table) when it was read."""
    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class Finished:
    """The upload a link completed last: its last item, sent again, is answered with the same ACK."""

    count: int
    peer: tuple[int, int]
    result: int | None
    """The MISSION_ACK result (``None`` while the shard has not answered the upload)."""


def _ack(link, peer: tuple[int, int], result: int, mission_type: int = mav.MAV_MISSION_TYPE_MISSION) -> None:
    link.send(mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))


def _peer(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _mission_type(msg) -> int:
    return int(getattr(msg, "mission_type", 0) or 0)


def _refuse_type(link, msg) -> bool:
    """Answer fence/rally (and unknown types) with UNSUPPORTED; True if refused."""
    mt = _mission_type(msg)
    if mt == mav.MAV_MISSION_TYPE_MISSION:
        return False
    _ack(link, _peer(msg), mav.MAV_MISSION_UNSUPPORTED, mt)
    return True


def _request(link, up: Upload) -> None:
    seq = up.next_seq
    if up.use_int:
        link.send(mav.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], seq, 0))
    else:
        link.send(mav.MAVLink_mission_request_message(up.peer[0], up.peer[1], seq, 0))
    up.last_request = time.monotonic()


# -- upload ---------------------------------------------------------------------------
def on_count(ep, link, msg) -> None:
    if _refuse_type(link, msg):
        return
    peer = _peer(msg)
    up: Upload | None = link.upload
    if up is not None:
        if peer != up.peer:  # another client while one uploads (PX4)
            _ack(link, peer, mav.MAV_MISSION_ERROR)
            return
        up.last_heard = time.monotonic()
        if up.next_seq == 0:  # our request for item 0 got lost, says the client: ask again (PX4)
            _request(link, up)
        else:  # busy receiving: ERROR, and the transfer goes on (PX4); items in flight stay in order
            _ack(link, peer, mav.MAV_MISSION_ERROR)
        return
    if msg.count > MAX_ITEMS:
        _ack(link, peer, mav.MAV_MISSION_NO_SPACE)
        return
    if msg.count == 0:
        link.download = None
        ep.submit(MissionClear(), lambda res: _ack(link, peer, RESULTS.get(res.result, mav.MAV_MISSION_ERROR)))
        return
    link.uploaded = None
    link.upload = Upload(count=int(msg.count), peer=peer)
    _request(link, link.upload)
    ep.service.wants_tick(link)


def _item_from(msg, is_int: bool) -> MissionItem | None:
    frame = int(msg.frame)
    if frame not in SUPPORTED_FRAMES:
        return None
    if frame in GLOBAL_FRAMES:
        scale = 1e-7 if is_int else 1.0
        lat, lon = msg.x * scale, msg.y * scale
        frame = GLOBAL_FRAMES[frame]
    else:
        lat, lon = float(msg.x), float(msg.y)
    return MissionItem(
        seq=int(msg.seq),
        command=int(msg.command),
        frame=frame,
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        lat_deg=float(lat),
        lon_deg=float(lon),
        alt_m=float(msg.z),
        autocontinue=bool(msg.autocontinue),
        current=bool(msg.current),
    )


def on_item(ep, link, msg) -> None:
    is_int = msg.get_type() == "MISSION_ITEM_INT"
    up: Upload | None = link.upload
    if _mission_type(msg) != mav.MAV_MISSION_TYPE_MISSION:
        _refuse_type(link, msg)
        return
    peer = _peer(msg)
    if up is None:  # outside a transfer (PX4)
        done: Finished | None = link.uploaded
        if done is not None and peer == done.peer and msg.seq == done.count - 1:
            if done.result is not None:  # (None: the verdict has not come back from the shard yet; it will be sent)
                _ack(link, peer, done.result)  # the client missed our ACK: the same again
        else:
            _ack(link, peer, mav.MAV_MISSION_ERROR)  # no transfer
        return
    if peer != up.peer:  # another client's item while one uploads: not ours to take (PX4)
        return
    up.last_heard = time.monotonic()
    if not is_int:
        up.use_int = False  # the client speaks the float protocol: answer it in kind
    if msg.seq != up.next_seq:  # a duplicate, or one ahead: ignored (PX4); the timer asks again
        return
    item = _item_from(msg, is_int)
    if item is None:
        link.upload = None
        _ack(link, up.peer, mav.MAV_MISSION_UNSUPPORTED_FRAME)
        link.send(*statustext(f"mission item {msg.seq}: frame {msg.frame} unsupported"))
        return
    up.items.append(item)
    if up.next_seq < up.count:
        _request(link, up)
        return
    link.upload = None
    link.download = None
    link.uploaded = Finished(up.count, up.peer, None)  # the shard's verdict is on its way

    def answer(res: CommandResult) -> None:
        result = RESULTS.get(res.result, mav.MAV_MISSION_ERROR)
        link.uploaded = Finished(up.count, up.peer, result)
        _ack(link, up.peer, result)
        why = res.warning if res.ok else res.reason  # refused, or stored but not flyable (PX4 acks those too)
        if why:
            link.send(*statustext(f"Mission rejected: {why}", mav.MAV_SEVERITY_CRITICAL))  # PX4's words

    ep.submit(MissionUpload(tuple(up.items)), answer)


def pump(link) -> bool:
    """Upload retries and the timeout; True while an upload is in progress."""
    up: Upload | None = link.upload
    if up is None:
        return False
    now = time.monotonic()
    if now - up.last_heard > TRANSFER_TIMEOUT_S:
        link.upload = None
        _ack(link, up.peer, mav.MAV_MISSION_OPERATION_CANCELLED)
        link.send(*statustext(f"mission upload timed out: nothing from the client for {TRANSFER_TIMEOUT_S:g} s"))
        return False
    if now - up.last_request >= RETRY_S:
        _request(link, up)
    return True


# -- download -------------------------------------------------------------------------
def _read_items(ep, link, then) -> None:
    """Read the node's stored mission (a query through the shard boundary), keep it on the link as
    the client's download, then ``then(items)``."""

    def got(items: tuple[MissionItem, ...]) -> None:
        link.download = Download(ep.service.mission_version(ep.index), items)
        then(items)

    ep.submit(MissionItems(), got)


def on_request_list(ep, link, msg) -> None:
    if _refuse_type(link, msg):
        return
    peer = _peer(msg)
    _read_items(ep, link, lambda items: link.send(mav.MAVLink_mission_count_message(peer[0], peer[1], len(items), 0)))


def _item_msg(item: MissionItem, peer, as_int: bool, current_seq: int):
    """The item as the vehicle holds it; ``current`` marks the active item (PX4), not the uploaded flag."""
    frame, x, y = item.frame, item.lat_deg, item.lon_deg
    if as_int:
        if frame in GLOBAL_FRAMES:
            x, y = int(round(x * 1e7)), int(round(y * 1e7))
        else:
            x, y = int(round(x)), int(round(y))
        cls = mav.MAVLink_mission_item_int_message
    else:
        cls = mav.MAVLink_mission_item_message
    return cls(
        peer[0],
        peer[1],
        item.seq,
        frame,
        item.command,
        int(item.seq == current_seq),
        int(item.autocontinue),
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        x,
        y,
        item.alt_m,
        0,
    )


def on_request(ep, link, msg) -> None:
    if _refuse_type(link, msg):
        return
    peer = _peer(msg)
    seq, as_int = int(msg.seq), msg.get_type() == "MISSION_REQUEST_INT"

    def answer(items: tuple[MissionItem, ...]) -> None:
        if not 0 <= seq < len(items):
            _ack(link, peer, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        link.send(_item_msg(items[seq], peer, as_int, ep.status().mission_current))

    download: Download | None = link.download
    if download is not None and download.version == ep.service.mission_version(ep.index):
        answer(download.items)
    else:  # no MISSION_REQUEST_LIST first, or the mission changed since: read it again
        _read_items(ep, link, answer)


def on_ack(ep, link, msg) -> None:
    """The client's ACK: at the end of a download nothing to do; OPERATION_CANCELLED from the client
    of an upload ends it (PX4), the stored mission stays."""
    up: Upload | None = link.upload
    if (
        up is not None
        and msg.type == mav.MAV_MISSION_OPERATION_CANCELLED
        and _peer(msg) == up.peer
        and _mission_type(msg) == mav.MAV_MISSION_TYPE_MISSION
    ):
        link.upload = None


# -- clear / set current -------------------------------------------------------------
def on_clear_all(ep, link, msg) -> None:
    mt = _mission_type(msg)
    if mt not in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
        _ack(link, _peer(msg), mav.MAV_MISSION_UNSUPPORTED, mt)
        return
    peer = _peer(msg)
    link.download = None
    ep.submit(MissionClear(), lambda res: _ack(link, peer, RESULTS.get(res.result, mav.MAV_MISSION_ERROR), mt))


def on_set_current(ep, link, msg) -> None:
    seq = int(msg.seq)

    def answer(res: CommandResult) -> None:
        if not res.ok:
            link.send(*statustext(f"set current {seq}: {res.reason or res.result.value}"))
        ep.send_now(link, "MISSION_CURRENT")

    ep.submit(MissionSetCurrent(seq), answer)


HANDLERS = {
    "MISSION_COUNT": on_count,
    "MISSION_ITEM_INT": on_item,
    "MISSION_ITEM": on_item,
    "MISSION_REQUEST_LIST": on_request_list,
    "MISSION_REQUEST_INT": on_request,
    "MISSION_REQUEST": on_request,
    "MISSION_ACK": on_ack,
    "MISSION_CLEAR_ALL": on_clear_all,
    "MISSION_SET_CURRENT": on_set_current,
}
