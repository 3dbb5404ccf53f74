"""Missions over MAVLink, one node at a time (the service fans these out in parallel).

Upload is node-driven (MAVLink mission protocol): MISSION_COUNT → the node asks for
each item with MISSION_REQUEST_INT (or MISSION_REQUEST) → MISSION_ITEM_INT → … →
MISSION_ACK. The console answers every request (a repeated one again: its item may have
been lost). Silence is waited out, and what the console sends again is always harmless:
before the node's first request the count (a vehicle asks for item 0 again), after it the
item last sent (a vehicle ignores an item it has, PX4 and ours). Never the count again
mid-transfer: a vehicle that is only slow takes it for a new upload (ours did) or refuses
it (PX4), and the items still on their way fall ahead of the transfer. A node that says
the transfer is gone (MISSION_ACK ERROR: "no transfer" — it rebooted, was reset, or timed
out; or OPERATION_CANCELLED) is offered the whole mission once more.

Download is client-driven: MISSION_REQUEST_LIST → MISSION_COUNT, then the console asks
for every item at once (pipelined; PX4 answers each request) and re-asks for the ones
missing, then acknowledges. A push is verified by downloading the mission again and
comparing it item by item (positions to 1e-7°, altitudes to 1 cm).

Patience (:class:`Patience`): a wait for an answer lasts ``timeout_s``; once the node has
answered in the operation, each silent wait lasts twice the one before (0.5, 1, 2, 4 s at
the defaults), ``retries`` of them in a row — a node that answers is busy, not gone, and
asking it for everything again at a fixed rate only adds to what it has to answer. A node
that never answered gets ``timeout_s`` × (``retries`` + 1) and its "no answer".
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import MissionItem
from imflysim.console.link import NodeLink
from imflysim.console.params import exchange
from imflysim.schema.console import NodeMissionResult

MISSION = mav.MAV_MISSION_TYPE_MISSION
_SAME_FRAME = {
    mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


class MissionError(Exception):
    def __init__(self, status: str, message: str):
        self.status, self.message = status, message
        super().__init__(message)


def ack_name(result: int) -> str:
    entry = mav.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_MISSION_") if entry else str(result)


def item_message(link: NodeLink, item: MissionItem, seq: int):
    return mav.MAVLink_mission_item_int_message(
        link.target_system,
        link.component_id,
        seq,
        item.frame,
        item.command,
        0,
        int(item.autocontinue),
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        int(round(item.lat_deg * 1e7)),
        int(round(item.lon_deg * 1e7)),
        item.alt_m,
        MISSION,
    )


def from_message(msg) -> MissionItem:
    """A MissionItem from MISSION_ITEM_INT (or float MISSION_ITEM)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        lat, lon = msg.x * 1e-7, msg.y * 1e-7
    else:
        lat, lon = float(msg.x), float(msg.y)
    return MissionItem(
        seq=int(msg.seq),
        command=int(msg.command),
        frame=int(msg.frame),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        lat_deg=lat,
        lon_deg=lon,
        alt_m=float(msg.z),
        autocontinue=bool(msg.autocontinue),
        current=bool(msg.current),
    )


class Patience:
    """How long the next wait for an answer lasts (module docstring), and whether there is one."""

    def __init__(self, timeout_s: float, retries: int, answered: bool = False):
        self.timeout_s, self.retries = timeout_s, retries
        self.answered_once = answered
        self.silent_waits = 0
        self.waited_s = 0.0
        """Silence since the last answer, s (what the waits added up to)."""

    @property
    def wait_s(self) -> float:
        if not self.answered_once:
            return self.timeout_s
        return self.timeout_s * 2**self.silent_waits

    def silence(self) -> bool:
        """A wait ended in silence: whether to send again and wait once more."""
        self.waited_s += self.wait_s
        self.silent_waits += 1
        return self.silent_waits <= self.retries

    def answered(self) -> None:
        self.answered_once = True
        self.silent_waits = 0
        self.waited_s = 0.0


LOST_TRANSFER = {mav.MAV_MISSION_ERROR, mav.MAV_MISSION_OPERATION_CANCELLED}
"""What a vehicle answers when it has no transfer for an item (PX4: ERROR "no transfer") or gave it up."""


async def upload(link: NodeLink, items: list[MissionItem], *, timeout_s: float = 0.5, retries: int = 3) -> None:
    """Upload ``items``; raises :class:`MissionError` (``refused`` / ``no_answer``)."""
    count = len(items)
    announce = mav.MAVLink_mission_count_message(link.target_system, link.component_id, count, MISSION)
    last = announce
    with link.listen("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK") as queue:
        link.send(last)
        patience = Patience(timeout_s, retries)
        heard = restarted = False  # the node asked for an item in this transfer; the mission was offered again
        while True:
            msg = await queue.next(patience.wait_s)
            if msg is None:
                if patience.silence():
                    link.send(last)  # the count before the first request, else the item last sent: both harmless
                    continue
                if heard:
                    raise MissionError(
                        "no_answer",
                        f"upload stalled: no request or ack for {patience.waited_s:g} s"
                        + (" after starting over" if restarted else ""),
                    )
                raise MissionError("no_answer", f"no answer from {link.address_text}")
            if getattr(msg, "mission_type", MISSION) != MISSION:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mav.MAV_MISSION_ACCEPTED:
                    return
                if msg.type in LOST_TRANSFER and heard and not restarted:
                    # the node has no transfer any more (a reboot, a simulation reset, its own timeout):
                    # offer the whole mission once more
                    restarted, heard, last = True, False, announce
                    patience = Patience(timeout_s, retries, answered=True)
                    link.send(last)
                    continue
                if msg.type in LOST_TRANSFER and restarted and not heard:
                    continue  # a late answer to an item of the transfer that was lost
                raise MissionError("refused", f"MISSION_ACK {ack_name(msg.type)}")
            seq = int(msg.seq)
            if not 0 <= seq < count:
                continue
            heard = True
            patience.answered()
            if msg.get_type() == "MISSION_REQUEST":
                it = items[seq]
                last = mav.MAVLink_mission_item_message(
                    link.target_system,
                    link.component_id,
                    seq,
                    it.frame,
                    it.command,
                    0,
                    int(it.autocontinue),
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.lat_deg,
                    it.lon_deg,
                    it.alt_m,
                    MISSION,
                )
            else:
                last = item_message(link, items[seq], seq)
            link.send(last)


async def download(
    link: NodeLink, *, timeout_s: float = 0.5, retries: int = 3, answered: bool = False
) -> list[MissionItem]:
    """The node's mission; raises :class:`MissionError`. ``answered``: the node answered just before
    (a verifying download after an upload): be patient from the start."""
    request_list = mav.MAVLink_mission_request_list_message(link.target_system, link.component_id, MISSION)
    with link.listen("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK") as queue:
        count = None
        patience = Patience(timeout_s, retries, answered)
        link.send(request_list)
        while count is None:
            msg = await queue.next(patience.wait_s)
            if msg is None:
                if not patience.silence():
                    raise MissionError("no_answer", f"no answer from {link.address_text}")
                link.send(request_list)
                continue
            if getattr(msg, "mission_type", MISSION) != MISSION:
                continue
            if msg.get_type() == "MISSION_COUNT":
                count = int(msg.count)
            elif msg.get_type() == "MISSION_ACK" and msg.type != mav.MAV_MISSION_ACCEPTED:
                raise MissionError("refused", f"MISSION_ACK {ack_name(msg.type)}")
        got: dict[int, MissionItem] = {}

        def request(seq):
            return lambda: mav.MAVLink_mission_request_int_message(link.target_system, link.component_id, seq, MISSION)

        def key_of(msg):
            if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and getattr(msg, "mission_type", 0) == MISSION:
                return int(msg.seq)
            return None

        pending = {seq: request(seq) for seq in range(count)}
        missing = await exchange(
            link,
            queue,
            pending,
            key_of,
            lambda m, seq: got.__setitem__(seq, from_message(m)),
            timeout_s,
            retries,
            backoff=True,
        )  # it told the count: it answers
        if missing:
            raise MissionError("no_answer", f"items {sorted(missing)[:10]} never came")
        link.send(
            mav.MAVLink_mission_ack_message(link.target_system, link.component_id, mav.MAV_MISSION_ACCEPTED, MISSION)
        )
    return [got[seq] for seq in range(count)]


def differences(sent: list[MissionItem], got: list[MissionItem]) -> list[str]:
    """What differs between two missions (empty when equal within wire precision)."""
    if len(sent) != len(got):
        return [f"{len(got)} items on the node, {len(sent)} sent"]
    out = []
    for k, (a, b) in enumerate(zip(sent, got)):
        if a.command != b.command:
            out.append(f"item {k}: command {b.command}, sent {a.command}")
        if _SAME_FRAME.get(a.frame, a.frame) != _SAME_FRAME.get(b.frame, b.frame):
            out.append(f"item {k}: frame {b.frame}, sent {a.frame}")
        if round(a.lat_deg * 1e7) != round(b.lat_deg * 1e7) or round(a.lon_deg * 1e7) != round(b.lon_deg * 1e7):
            out.append(f"item {k}: position {b.lat_deg:.7f},{b.lon_deg:.7f}, sent {a.lat_deg:.7f},{a.lon_deg:.7f}")
        if not _close(a.alt_m, b.alt_m, 0.01):
            out.append(f"item {k}: altitude {b.alt_m:g}, sent {a.alt_m:g}")
        for p in ("param1", "param2", "param3", "param4"):
            if not _close(getattr(a, p), getattr(b, p), 1e-4):
                out.append(f"item {k}: {p} {getattr(b, p):g}, sent {getattr(a, p):g}")
    return out


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol * max(1.0, abs(a))


async def push(
    link: NodeLink, items: list[MissionItem], *, verify: bool = True, timeout_s: float = 0.5, retries: int = 3
) -> NodeMissionResult:
    t0 = time.monotonic()
    try:
        async with link.lock("mission"):
            await upload(link, items, timeout_s=timeout_s, retries=retries)
            if verify:
                diff = differences(items, await download(link, timeout_s=timeout_s, retries=retries, answered=True))
                if diff:
                    return NodeMissionResult(
                        node_id=link.node_id,
                        status="mismatch",
                        message="; ".join(diff[:5]),
                        item_count=len(items),
                        elapsed_s=round(time.monotonic() - t0, 4),
                    )
    except MissionError as exc:
        return NodeMissionResult(
            node_id=link.node_id,
            status=exc.status,
            message=exc.message,
            item_count=len(items),
            elapsed_s=round(time.monotonic() - t0, 4),
        )
    return NodeMissionResult(
        node_id=link.node_id,
        status="ok",
        item_count=len(items),
        message="uploaded and read back" if verify else "uploaded",
        elapsed_s=round(time.monotonic() - t0, 4),
    )


async def fetch(link: NodeLink, *, timeout_s: float = 0.5, retries: int = 3) -> list[MissionItem]:
    async with link.lock("mission"):
        return await download(link, timeout_s=timeout_s, retries=retries)
