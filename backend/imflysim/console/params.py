"""Parameters over MAVLink, one node at a time (the service fans these out in parallel).

A push to one node has three phases, each pipelined (every request of the phase in
one go, packed into as few datagrams as fit) and retried for what went unanswered:

1. **read** the parameters whose type the link does not know yet (PARAM_REQUEST_READ
   by name): the type decides the wire encoding (PX4: int32 bytewise), and the value
   is the ``previous`` one in the result;
2. **set** (PARAM_SET, with the node's MAV_PARAM_TYPE) and check the PARAM_VALUE echo —
   a node that refuses a value echoes the value it kept. As QGroundControl does
   (``ParameterManager``: the write is resent until its PARAM_VALUE comes, a bounded number
   of times), a PARAM_SET without an echo is sent again. A parameter whose file gave
   another type than the node's is not sent but refused as a type mismatch (as
   QGroundControl skips it when it loads a file);
3. **read back** every value by name and compare it with the request. A parameter
   whose echo never came is read back before it is called failed: if the node has the
   requested value the echo was lost and the set is ``ok``; if it still has another value
   the PARAM_SET was lost on the way (a refusal is echoed), so it is set again, up to
   :data:`SET_ROUNDS` rounds of tries, and only then reported ``no_answer`` — never
   ``refused``, which is what the node says.

"Silence" is the timeout: an attempt ends after ``timeout_s`` without a relevant
message, so a busy node that keeps answering is never cut off.
"""

from __future__ import annotations

import re
import struct
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from imflysim.console.link import NodeLink
from imflysim.console.param_files import INT_TYPES, type_label
from imflysim.mavlink import px4
from imflysim.schema.console import NodeParamResult, NodeParamValues, ParamOutcome, ParamValue

_F32 = struct.Struct("<f")
SET_ROUNDS = 2
"""Rounds of PARAM_SET tries (each ``1 + retries`` sends until the echo) for a parameter whose read-back
shows the set never arrived: the read-back proves the link carries, so the set is worth another round."""


def type_name(mav_type: int) -> str:
    return "int32" if mav_type in INT_TYPES else "float"


def decode(msg) -> tuple[str, float, int]:
    """(name, value, MAV_PARAM_TYPE) of a PARAM_VALUE."""
    return px4.param_name(msg.param_id), px4.decode_param(msg.param_value, msg.param_type), int(msg.param_type)


def same_value(requested: float, value: float, mav_type: int) -> bool:
    if mav_type in INT_TYPES:
        return int(round(requested)) == int(round(value))
    as_f32 = _F32.unpack(_F32.pack(requested))[0]
    return abs(as_f32 - value) <= 1e-6 * max(1.0, abs(requested))


async def exchange(
    link: NodeLink,
    queue,
    pending: dict,
    key_of: Callable,
    on_answer: Callable,
    timeout_s: float,
    retries: int,
    backoff: bool = False,
) -> dict:
    """Send every request in ``pending`` (key → message factory), collect answers, resend the rest.

    An attempt ends after ``timeout_s`` of silence (``backoff``: twice as long as the one before,
    for a node known to answer: late answers are waited for, not asked for again and again).
    Returns (in ``pending``) what stayed unanswered after ``retries`` resends.
    """
    attempts = 0
    wait_s = timeout_s
    while pending and attempts <= retries:
        attempts += 1
        link.send(*[make() for make in pending.values()])
        while pending:
            msg = await queue.next(wait_s)
            if msg is None:
                if backoff:
                    wait_s *= 2
                break
            key = key_of(msg)
            if key in pending:
                del pending[key]
                on_answer(msg, key)
    return pending


_UNKNOWN = re.compile(r"^param (\S+) unknown")
_REFUSED = re.compile(r"^param ([A-Za-z0-9_]+):? (.+)")
"""Our endpoints' refusal: "param NAME: why" (or "param NAME is …"), the name said once."""


def _text(msg) -> str:
    text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
    return text.split("\x00", 1)[0]


def param_key(msg):
    """The parameter name a PARAM_VALUE answers, or a STATUSTEXT "param NAME unknown" (our endpoints) refuses."""
    if msg.get_type() == "STATUSTEXT":
        m = _UNKNOWN.match(_text(msg))
        return m.group(1) if m else None
    return px4.param_name(msg.param_id)


def _read_request(link: NodeLink, name: str):
    return lambda: mav.MAVLink_param_request_read_message(link.target_system, link.component_id, px4.param_id(name), -1)


async def read_by_name(
    link: NodeLink, queue, names, timeout_s: float, retries: int, unknown: set[str] | None = None
) -> dict[str, tuple[float, int]]:
    """``{name: (value, MAV_PARAM_TYPE)}`` for the names the node answered; ``unknown`` collects
    the names the node said it does not have."""
    got: dict[str, tuple[float, int]] = {}
    unknown = set() if unknown is None else unknown

    def on_answer(msg, name):
        if msg.get_type() == "STATUSTEXT":
            unknown.add(name)
            return
        _, value, mtype = decode(msg)
        link.param_types[name] = mtype
        got[name] = (value, mtype)

    pending = {n: _read_request(link, n) for n in names}
    await exchange(link, queue, pending, param_key, on_answer, timeout_s, retries)
    return got


async def push(
    link: NodeLink,
    params: dict[str, float],
    *,
    types: dict[str, int] | None = None,
    read_back: bool = True,
    timeout_s: float = 0.5,
    retries: int = 3,
) -> NodeParamResult:
    """Set ``params`` on one node, verify, and say per parameter what happened.

    ``types``: the MAV_PARAM_TYPE each parameter has in its file; one the node holds with
    another type is refused here, not sent."""
    types = types or {}
    t0 = time.monotonic()
    outcomes: dict[str, dict] = {
        n: {"name": n, "requested": float(v), "value": None, "previous": None, "status": "no_answer", "message": ""}
        for n, v in params.items()
    }
    heard = False
    async with link.lock("param"):
        with link.listen("PARAM_VALUE", "STATUSTEXT") as queue:
            unknown = [n for n in params if n not in link.param_types]
            refused_names: set[str] = set()
            if unknown:
                got = await read_by_name(link, queue, unknown, timeout_s, retries, refused_names)
                heard = bool(got) or bool(refused_names)
                for name, (value, _) in got.items():
                    outcomes[name]["previous"] = value
                for name in unknown:
                    if name not in got:
                        outcomes[name]["message"] = f"no answer to a read of {name}"
            if not heard and unknown and link.link_state() != "connected" and len(unknown) == len(params):
                return _node_result(link, outcomes, t0)
            to_set = {}
            for name, value in params.items():
                mtype = link.param_types.get(name)
                if mtype is None:
                    continue
                if name in types and types[name] != mtype:
                    outcomes[name].update(
                        status="refused",
                        message=f"type mismatch: the file says "
                        f"{type_label(types[name])}, the node has {type_label(mtype)}; not sent",
                    )
                    continue
                if mtype in INT_TYPES and float(value) != round(value):
                    outcomes[name].update(
                        status="refused", message=f"{name} is an integer parameter; {value} is not whole"
                    )
                    continue
                to_set[name] = (value, mtype)

            def set_request(name, value, mtype):
                wire = px4.encode_param(value, type_name(mtype))
                return lambda: mav.MAVLink_param_set_message(
                    link.target_system, link.component_id, px4.param_id(name), wire, mtype
                )

            echoed: dict[str, float] = {}
            reasons: dict[str, str] = {}

            def key_of(msg):
                if msg.get_type() == "STATUSTEXT":
                    m = _REFUSED.match(_text(msg))
                    if m:
                        reasons[m.group(1)] = m.group(2)
                return param_key(msg)

            def on_echo(msg, name):
                nonlocal heard
                heard = True
                if msg.get_type() == "PARAM_VALUE":
                    echoed[name] = decode(msg)[1]

            final: dict[str, float] = {}
            unset: set[str] = set()
            """Parameters without an echo whose read-back shows another value: their PARAM_SET was lost."""
            to_send = dict(to_set)
            for round_ in range(1, SET_ROUNDS + 1):
                pending = {n: set_request(n, v, t) for n, (v, t) in to_send.items()}
                await exchange(link, queue, pending, key_of, on_echo, timeout_s, retries)
                verify = list(to_send) if read_back else [n for n in to_send if n not in echoed]
                final.update({n: echoed[n] for n in to_send if n in echoed})
                if verify:
                    got = await read_by_name(link, queue, verify, timeout_s, retries)
                    heard = heard or bool(got)
                    final.update({n: v for n, (v, _) in got.items()})
                unset = {
                    n
                    for n in to_send
                    if n not in echoed and n in final and not same_value(to_send[n][0], final[n], to_send[n][1])
                }
                if not unset or round_ == SET_ROUNDS:
                    break
                to_send = {n: to_set[n] for n in unset}
            tries = SET_ROUNDS * (retries + 1)
            for name, (value, mtype) in to_set.items():
                out = outcomes[name]
                if name not in final:
                    out.update(status="no_answer", message="no echo and no answer to the read-back")
                    continue
                out["value"] = final[name]
                if name in unset:
                    out.update(
                        status="no_answer",
                        message=f"no echo to {tries} PARAM_SETs; the node still has {final[name]:g}",
                    )
                    continue
                if same_value(value, final[name], mtype):
                    out.update(status="ok", message="")
                else:
                    why = reasons.get(name, "")
                    out.update(status="refused", message=f"node kept {final[name]:g}" + (f": {why}" if why else ""))
            for name, out in outcomes.items():
                if name not in to_set and out["status"] == "no_answer" and heard:
                    out.update(status="unknown", message=f"the node has no parameter {name}")
    return _node_result(link, outcomes, t0)


def _node_result(link: NodeLink, outcomes: dict[str, dict], t0: float) -> NodeParamResult:
    items = [ParamOutcome(**o) for o in outcomes.values()]
    statuses = {o.status for o in items}
    if statuses == {"ok"}:
        status, message = "ok", ""
    elif statuses == {"no_answer"}:
        status, message = "no_answer", f"no answer from {link.address_text}"
    elif "ok" in statuses:
        bad = [o.name for o in items if o.status != "ok"]
        status, message = "partial", f"not set: {', '.join(bad)}"
    else:
        status, message = "refused", "no value was taken"
    return NodeParamResult(
        node_id=link.node_id, status=status, message=message, params=items, elapsed_s=round(time.monotonic() - t0, 4)
    )


async def read(link: NodeLink, names: list[str] | None, *, timeout_s: float = 0.5, retries: int = 3) -> NodeParamValues:
    """Read ``names`` (or every parameter, with PARAM_REQUEST_LIST) from one node."""
    async with link.lock("param"):
        with link.listen("PARAM_VALUE", "STATUSTEXT") as queue:
            if names is not None:
                got = await read_by_name(link, queue, names, timeout_s, retries)
                values = {n: ParamValue(value=v, type=type_name(t), mav_type=t) for n, (v, t) in got.items()}
                missing = [n for n in names if n not in got]
            else:
                values, missing = await _read_all(link, queue, timeout_s, retries)
    if not values and (missing or names is None):
        return NodeParamValues(node_id=link.node_id, status="no_answer", message=f"no answer from {link.address_text}")
    if missing:
        return NodeParamValues(
            node_id=link.node_id,
            status="partial",
            values=values,
            message=f"no answer for {', '.join(map(str, missing[:10]))}",
        )
    return NodeParamValues(node_id=link.node_id, status="ok", values=values)


async def _read_all(link: NodeLink, queue, timeout_s: float, retries: int):
    by_index: dict[int, tuple[str, float, int]] = {}
    count: int | None = None
    attempts = 0
    request_list = mav.MAVLink_param_request_list_message(link.target_system, link.component_id)
    while count is None and attempts <= retries:
        attempts += 1
        link.send(request_list)
        while True:
            msg = await queue.next(timeout_s)
            if msg is None:
                break
            if msg.get_type() != "PARAM_VALUE":
                continue
            count = int(msg.param_count)
            name, value, mtype = decode(msg)
            link.param_types[name] = mtype
            by_index[int(msg.param_index)] = (name, value, mtype)
    if count is None:
        return {}, []

    def index_request(i):
        return lambda: mav.MAVLink_param_request_read_message(link.target_system, link.component_id, b"", i)

    def on_answer(msg, i):
        name, value, mtype = decode(msg)
        link.param_types[name] = mtype
        by_index[i] = (name, value, mtype)

    pending = {i: index_request(i) for i in range(count) if i not in by_index}
    missing = await exchange(
        link,
        queue,
        pending,
        lambda m: int(m.param_index) if m.get_type() == "PARAM_VALUE" else None,
        on_answer,
        timeout_s,
        retries,
    )
    values = {
        name: ParamValue(value=value, type=type_name(mtype), mav_type=mtype)
        for _, (name, value, mtype) in sorted(by_index.items())
    }
    return values, sorted(missing)
