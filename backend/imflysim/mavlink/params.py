"""Parameter microservice: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET → PARAM_VALUE.

Values are PX4-encoded (:func:`px4.encode_param`: int32 parameters bytewise). Each
request goes to the autopilot as a command (``ParamList``, ``ParamGet``, ``ParamSet``)
and is answered when the result comes back from the shard. A list is then streamed
paced by the I/O loop (:data:`PARAMS_PER_TICK` per link per tick), never in one burst.
A PARAM_SET whose value the autopilot refuses (out of range, wrong type) is answered
with the *current* value, so the client sees that nothing changed, plus a STATUSTEXT
with the reason; a PARAM_SET or PARAM_REQUEST_READ naming an unknown parameter gets no
PARAM_VALUE (there is nothing to echo) but a STATUSTEXT saying so — clients time out
and report the parameter as missing.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.commands import ParamGet, ParamList, ParamSet, ParamSetResult
from imflysim.autopilot.interface import ParamInfo
from imflysim.mavlink import px4
from imflysim.mavlink.statustext import statustext

PARAMS_PER_TICK = 25
"""Parameters sent per link per I/O tick while a list is streaming (≈2,500/s)."""


def param_value(info: ParamInfo, count: int):
    return mav.MAVLink_param_value_message(
        px4.param_id(info.name), px4.encode_param(info.value, info.type), px4.param_type(info.type), count, info.index
    )


def on_request_list(ep, link, msg) -> None:
    def stream(params: tuple[ParamInfo, ...]) -> None:
        link.param_queue = [(p, len(params)) for p in params]
        ep.service.wants_tick(link)

    ep.submit(ParamList(), stream)


def on_request_read(ep, link, msg) -> None:
    key = int(msg.param_index) if msg.param_index >= 0 else px4.param_name(msg.param_id)

    def answer(info: ParamInfo | None) -> None:
        if info is None:
            link.send(*statustext(f"param {key} unknown"))
            return
        link.send(param_value(info, ep.param_count()))

    ep.submit(ParamGet(key), answer)


def on_set(ep, link, msg) -> None:
    name = px4.param_name(msg.param_id)
    # INT32 types carry the int bytewise; a REAL32 value is taken as a plain number
    value = px4.decode_param(msg.param_value, msg.param_type)

    def answer(result: ParamSetResult) -> None:
        if result.info is None:
            link.send(*statustext(f"param {name} unknown"))
            return
        link.send(param_value(result.info, ep.param_count()))
        if not result.accepted:
            link.send(*statustext(refusal_text(name, result.reason)))

    ep.submit(ParamSet(name, value), answer)


def refusal_text(name: str, reason: str) -> str:
    """ "param NAME: why" for a refused PARAM_SET, the name said once (the autopilot's reasons
    begin with it: "MPC_XY_VEL_MAX: 100 is above the maximum 20")."""
    if not reason:
        return f"param {name}: refused"
    return f"param {reason}" if reason.startswith((f"{name}:", f"{name} ")) else f"param {name}: {reason}"


def pump(link) -> bool:
    """Send the next slice of a streaming list; True while more remain."""
    queue = link.param_queue
    if not queue:
        return False
    for info, count in queue[:PARAMS_PER_TICK]:
        link.queue(param_value(info, count))
    del queue[:PARAMS_PER_TICK]
    link.flush()
    return bool(queue)


HANDLERS = {
    "PARAM_REQUEST_LIST": on_request_list,
    "PARAM_REQUEST_READ": on_request_read,
    "PARAM_SET": on_set,
}
