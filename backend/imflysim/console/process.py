"""The console in a process of its own: :class:`ConsoleProcess`.

A ground station that talks to a hundred nodes at once decodes and answers thousands
of MAVLink messages a second. In the simulation process that work competes with
JSBSim for the GIL (the simulation thread holds it about half the time at 100
quadrotors in real time), so a push took twice as long and slowed the physics while it
ran. :class:`ConsoleProcess` runs a :class:`~imflysim.console.service.ConsoleService`
in a child process (``imflysim.children``: one fork server for all children) and
offers the same methods; the API server holds one.

Calls travel as pickles over a ``multiprocessing`` pipe: ``(id, method, args,
kwargs)`` there, ``(id, ok, result or exception)`` back. The child runs each call on a
pool thread (:data:`CALL_THREADS`), so a long push never holds up ``nodes()``; the
parent's reader thread completes the caller's future. The named methods (and
:meth:`ConsoleProcess.call`) wait for the result; :meth:`ConsoleProcess.acall` is
awaitable from any event loop. If the child dies,
every pending and later call raises :class:`ConsoleGone` (the API then starts a new
console); the simulation is not affected.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import itertools
import logging
import pickle
import threading
from collections.abc import Sequence
from typing import Any

from imflysim import children
from imflysim.errors import IMFlySimError

log = logging.getLogger(__name__)
CALL_THREADS = 8
METHODS = frozenset(
    {
        "sync_nodes",
        "add_external",
        "remove",
        "node_ids",
        "camps",
        "camp_of",
        "nodes",
        "identity",
        "wait_connected",
        "push_params",
        "read_params",
        "push_mission",
        "download_mission",
        "command",
    }
)
"""What a client may call (ConsoleService's public, picklable-in-and-out methods)."""


class ConsoleGone(IMFlySimError):
    """The console process is not running (it died, or was closed)."""


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else an IMFlySimError saying what it was."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return IMFlySimError(f"{type(exc).__name__}: {exc}")


def _child_main(conn, kwargs: dict) -> None:
    children.ignore_stop_signals()  # the server closes us
    from imflysim.console.service import ConsoleService

    service = ConsoleService(keep_gil=False, **kwargs)  # this process has the GIL to itself
    pool = concurrent.futures.ThreadPoolExecutor(CALL_THREADS, thread_name_prefix="imflysim-console-call")
    send_lock = threading.Lock()

    def reply(rid: int, ok: bool, value) -> None:
        try:
            with send_lock:
                conn.send((rid, ok, value))
        except (OSError, EOFError):
            pass  # the parent is gone
        except Exception as exc:  # an unpicklable result: a bug, but the caller must hear
            with send_lock:
                conn.send((rid, False, IMFlySimError(f"console result of call {rid} not sendable: {exc}")))

    def run(rid: int, name: str, args, kw) -> None:
        try:
            reply(rid, True, getattr(service, name)(*args, **kw))
        except BaseException as exc:  # every failure is the caller's answer
            reply(rid, False, _portable(exc))

    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            if message is None:
                break
            rid, name, args, kw = message
            if name not in METHODS:
                reply(rid, False, AttributeError(f"the console has no method {name!r}"))
                continue
            pool.submit(run, rid, name, args, kw)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        service.close()
        reply(-1, True, "closed")


class ConsoleProcess:
    """A :class:`ConsoleService` in a child process, with the same methods (module docstring).

    ``kwargs`` are ConsoleService's (``port_offset``, ``node_host``, ``bind_host``, …).
    """

    def __init__(self, **kwargs):
        ctx = children.context()
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_child_main, args=(child, kwargs), name="imflysim-console", daemon=True)
        self.process.start()
        child.close()
        self._pending: dict[int, concurrent.futures.Future] = {}
        self._ids = itertools.count()
        self._lock = threading.Lock()
        self._closed_ack = threading.Event()
        self._closing = False
        self.closed = False
        self._reader = threading.Thread(target=self._read, name="imflysim-console-client", daemon=True)
        self._reader.start()

    # -- the channel
    def _read(self) -> None:
        while True:
            try:
                rid, ok, value = self._conn.recv()
            except (EOFError, OSError):
                break
            if rid == -1:
                self._closed_ack.set()
                continue
            with self._lock:
                fut = self._pending.pop(rid, None)
            if fut is None:
                continue
            if ok:
                fut.set_result(value)
            else:
                fut.set_exception(value)
        self._gone("the console process ended")

    def _gone(self, why: str) -> None:
        with self._lock:
            was_open = not self.closed
            self.closed = True
            pending, self._pending = self._pending, {}
        for fut in pending.values():
            fut.set_exception(ConsoleGone(why))
        if was_open and not self._closing:
            log.error("%s", why)

    @property
    def alive(self) -> bool:
        return not self.closed and self.process.is_alive()

    def submit(self, name: str, *args, **kwargs) -> concurrent.futures.Future:
        """Call ``name`` in the console process; a future of its result."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        with self._lock:
            if self.closed:
                raise ConsoleGone("the console process is not running")
            rid = next(self._ids)
            self._pending[rid] = fut
            try:
                self._conn.send((rid, name, args, kwargs))
            except (OSError, EOFError, ValueError):
                self._pending.pop(rid, None)
                raise ConsoleGone("the console process is not running") from None
            except Exception:  # arguments that do not pickle: nothing was sent
                self._pending.pop(rid, None)
                raise
        return fut

    def call(self, name: str, *args, **kwargs):
        return self.submit(name, *args, **kwargs).result()

    async def acall(self, name: str, *args, **kwargs):
        return await asyncio.wrap_future(self.submit(name, *args, **kwargs))

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self._closing = True
            try:
                self._conn.send(None)
            except (OSError, EOFError, ValueError):
                pass
        self._closed_ack.wait(timeout=5)
        self.process.join(timeout=5)
        if self.process.is_alive():  # pragma: no cover - a stuck child
            self.process.kill()
            self.process.join(timeout=2)
        self._gone("closed")
        self._conn.close()

    def __enter__(self) -> ConsoleProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- ConsoleService's methods
    def sync_nodes(self, specs: Sequence) -> None:
        self.call("sync_nodes", list(specs))

    def add_external(
        self,
        node_id: str,
        host: str,
        port: int,
        camp: str = "external",
        system_id: int | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.call("add_external", node_id, host, port, camp, system_id, signing_key)

    def remove(self, node_id: str) -> None:
        self.call("remove", node_id)

    def node_ids(self) -> list[str]:
        return self.call("node_ids")

    def camps(self) -> dict[str, str]:
        return self.call("camps")

    def camp_of(self, node_id: str) -> str:
        return self.call("camp_of", node_id)

    def nodes(self, node_ids: Sequence[str] | None = None):
        return self.call("nodes", None if node_ids is None else list(node_ids))

    def identity(self, node_id: str):
        return self.call("identity", node_id)

    def wait_connected(self, node_ids: Sequence[str] | None = None, timeout_s: float = 5.0) -> list[str]:
        return self.call("wait_connected", None if node_ids is None else list(node_ids), timeout_s)

    def push_params(self, node_ids, values, **kw):
        return self.call("push_params", list(node_ids), dict(values), **kw)

    def read_params(self, node_ids, names=None, **kw):
        return self.call("read_params", list(node_ids), names, **kw)

    def push_mission(self, node_ids, items, **kw):
        return self.call("push_mission", list(node_ids), list(items), **kw)

    def download_mission(self, node_id: str, **kw):
        return self.call("download_mission", node_id, **kw)

    def command(self, node_ids, command: str, args: dict[str, Any] | None = None, **kw):
        return self.call("command", list(node_ids), command, args, **kw)
