"""The cameras' renderer in a process of its own: :class:`CameraProcess`.

moderngl never lets go of the GIL: a frame's GPU work (llvmpipe rasterising on the
CPU, tens of milliseconds at 640×480) runs inside ``glReadPixels`` with the GIL held —
measured: a pure-Python thread advanced at 2 % of its rate during a 0.6 s read-back. In
the simulation process that would stop JSBSim for every frame. So the EGL context, the
scene, the motor heat, the sensor model and the PNG encoding live in a child process
(``imflysim.children``: the one fork server), which takes :class:`RenderRequest`
messages over a pipe and answers each with a :class:`RenderReply` (or the exception,
re-raised in the caller). The simulation process only pickles a snapshot (a few kB)
and unpickles the PNG. The child handles one request at a time on its main thread,
which owns the context; it keeps each node's last frame per kind, so another image of
the same frame (radiometric, depth) is encoded without rendering again.
"""

from __future__ import annotations

import logging
import pickle
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from imflysim import children
from imflysim.camera.capture import CameraFrame, ImageKind, camera_frame_index, capture
from imflysim.errors import CameraUnavailable, IMFlySimError
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.schema.scenario import Scenario
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.camera.renderer import Renderer
    from imflysim.camera.scene import SceneSource

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RenderRequest:
    """Render (or take from the child's cache) node ``node_index``'s camera ``spec`` at ``snapshot``."""

    run: int
    """Which run (scenario and reset) the snapshot belongs to; a new value starts a new scene."""
    scenario: Scenario | None
    """The run's scenario: sent with the first request of a run, ``None`` after."""
    snapshot: Snapshot
    node_index: int
    spec: CameraSpec
    images: tuple[ImageKind, ...] = ()
    """Which images to encode as PNG."""
    jpeg: bool = False
    """Encode the preview as JPEG too."""


@dataclass(frozen=True)
class RenderReply:
    describe: dict
    """:meth:`CameraFrame.describe`: the frame's metadata and labels."""
    png: dict[ImageKind, bytes] = field(default_factory=dict)
    jpeg: bytes | None = None
    """The preview as JPEG, when asked."""
    rendered: bool = False
    """Whether this request drew the frame (``False``: the child's cached frame of that camera period)."""


@dataclass(frozen=True)
class Stop:
    """The parent is closing: release the context and exit."""


class _Child:
    """The child's state: the renderer (made at the first frame), the run's scene, each node's last frames."""

    def __init__(self, scenarios_dir: Path | None, aircraft_dir: Path):
        self.scenarios_dir, self.aircraft_dir = scenarios_dir, aircraft_dir
        self.renderer: Renderer | None = None
        self.run: int | None = None
        self.scenario: Scenario | None = None
        self.source: SceneSource | None = None
        self.frames: dict[tuple[int, CameraKind], CameraFrame] = {}

    def handle(self, request: RenderRequest) -> RenderReply:
        from imflysim.camera.renderer import Renderer
        from imflysim.camera.scene import SceneSource

        if request.run != self.run:
            if request.scenario is None:
                raise IMFlySimError("camera process: a new run's first request carries no scenario")
            self.run, self.scenario, self.frames = request.run, request.scenario, {}
            self.source = SceneSource(self.scenario, request.snapshot.nodes, self.scenarios_dir, self.aircraft_dir)
        key = (request.node_index, request.spec.kind)
        frame = self.frames.get(key)
        index = camera_frame_index(request.spec, request.snapshot.time_s)
        rendered = False
        if frame is None or frame.camera_frame != index:
            if self.renderer is None:
                self.renderer = Renderer()
            assert self.source is not None, "the run's scene is made above"
            frame = capture(self.renderer, self.source, request.snapshot, request.node_index, request.spec)
            self.frames[key] = frame
            rendered = True
        return RenderReply(
            describe=frame.describe(),
            png={which: frame.png(which) for which in request.images},
            jpeg=frame.jpeg() if request.jpeg else None,
            rendered=rendered,
        )

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()


def _portable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return IMFlySimError(f"{type(exc).__name__}: {exc}")


def _child_main(conn, scenarios_dir: Path | None, aircraft_dir: Path) -> None:
    children.ignore_stop_signals()  # the server closes us
    child = _Child(scenarios_dir, aircraft_dir)
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            match message:
                case Stop():
                    break
                case RenderRequest():
                    try:
                        reply: RenderReply | BaseException = child.handle(message)
                    except BaseException as exc:  # every failure is the caller's answer
                        reply = _portable(exc)
                    try:
                        conn.send(reply)
                    except (OSError, EOFError):
                        break
                case _:
                    conn.send(IMFlySimError(f"camera process: unknown message {type(message).__name__}"))
    finally:
        child.close()


class CameraProcess:
    """The camera's child process; :meth:`render` sends a request and waits for its reply (one at a time)."""

    def __init__(self, scenarios_dir: Path | None, aircraft_dir: Path):
        ctx = children.context()
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_child_main, args=(child, scenarios_dir, aircraft_dir), name="imflysim-camera", daemon=True
        )
        self.process.start()
        child.close()
        self._lock = threading.Lock()
        self.closed = False

    @property
    def alive(self) -> bool:
        return not self.closed and self.process.is_alive()

    def render(self, request: RenderRequest) -> RenderReply:
        with self._lock:
            if self.closed:
                raise CameraUnavailable("the camera process is not running")
            try:
                self._conn.send(request)
                reply = self._conn.recv()
            except (OSError, EOFError) as exc:
                self.closed = True
                raise CameraUnavailable(
                    f"the camera process ended ({exc or 'no reply'}); the next request starts another"
                ) from None
        if isinstance(reply, BaseException):
            raise reply
        return reply

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                try:
                    self._conn.send(Stop())
                except (OSError, EOFError, ValueError):
                    pass
            self.closed = True
        self.process.join(timeout=5)
        if self.process.is_alive():  # pragma: no cover - a stuck child
            self.process.kill()
            self.process.join(timeout=2)
        self._conn.close()
