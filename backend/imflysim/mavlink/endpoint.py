"""A node's MAVLink endpoint: its links (GCS, offboard, console), and the microservices they speak.

:class:`NodeEndpoint` is what a PX4 instance's MAVLink module is to PX4: it answers
HEARTBEAT-level identity (system id of its MAVLink network, component 1,
MAV_AUTOPILOT_PX4), routes each incoming message to its microservice (``params``,
``missions``, ``commands``, ``offboard``, ``timesync``, ``ftp``), builds streamed
telemetry (``telemetry``) from the latest snapshot and the node's autopilot status,
and forwards the autopilot's events (MISSION_ITEM_REACHED, MISSION_CURRENT,
STATUSTEXT) to its links. It holds no autopilot: the status comes from ``handle``
(a status source: the service's current snapshot, or in the streamer process the
last status the service sent it), and the microservices change the autopilot with
commands (:meth:`NodeEndpoint.submit`) and answer when the result comes back.
Local positions are in the node's local frame (``status().local_origin``): the
snapshot's positions (about the scenario origin) are carried over by an exact
:class:`~imflysim.frames.FrameChange`.
It never blocks: sockets are non-blocking, a command's result is a callback, and
only the service's I/O thread calls it.
"""

from __future__ import annotations

import collections
import zlib

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import AutopilotStatus, Event, Home
from imflysim.frames import FrameChange, LocalFrame
from imflysim.mavlink import commands, ftp, missions, offboard, params, px4, signing, telemetry, timesync, tunnel
from imflysim.mavlink.link import Link
from imflysim.mavlink.statustext import statustext
from imflysim.mavlink.telemetry import View

HANDLERS = {
    **params.HANDLERS,
    **missions.HANDLERS,
    **commands.HANDLERS,
    **offboard.HANDLERS,
    **timesync.HANDLERS,
    **ftp.HANDLERS,
    **signing.HANDLERS,
}
_NO_TARGET = object()


class NodeEndpoint:
    def __init__(
        self,
        service,
        index: int,
        system_id: int,
        node,
        handle,
        links: tuple[Link, ...],
        signing_key: bytes | None = None,
    ):
        self.service = service
        self.index = index
        self.system_id = system_id
        self.links = links
        for link in links:
            link.owner = self
        self.counters: collections.Counter = collections.Counter()
        self.pending_after_ack: list[str] = []
        self.configured_key = signing_key
        """The key the configuration (settings, scenario) gives this node."""
        self.signing = signing.SigningState(signing_key)
        """What the node checks incoming messages with: the configured key, or the one a
        SETUP_SIGNING set since (it stays over resets while the configured key stays, as PX4's
        key file stays over reboots)."""
        self.bind(node, handle)

    # -- signing --------------------------------------------------------------------
    def configure_signing(self, key: bytes | None) -> None:
        """The configuration's key for this node (at start and after a reset): a changed one replaces
        whatever the node signs with; an unchanged one leaves a key set by SETUP_SIGNING alone."""
        if key != self.configured_key:
            self.configured_key = key
            self.set_signing_key(key)

    def set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Sign and verify with ``key`` from now on (``None``: signing off); the streamer hears at once."""
        self.signing.set_key(key, initial_timestamp)
        self.service.signing_changed(self)

    def bind(self, node, handle) -> None:
        """Attach to a (new) node and its status source (``handle.status()``); the sockets and peers stay."""
        self.node = node
        self.handle = handle
        self.vehicle_type = getattr(node, "vehicle_type", "multicopter")
        names = tuple(getattr(node, "control_names", ()) or ())
        self._throttle_col = telemetry.CTRL0 + names.index("throttle") if "throttle" in names[:4] else None
        self._to_local: tuple[tuple, LocalFrame, FrameChange] | None = None
        """(snapshot origin, local frame, the change between them), rebuilt when either moves."""
        self._sent_on_change: dict[tuple[Link, str], tuple] = {}
        """What each link last got of the messages sent only on change (GPS_GLOBAL_ORIGIN);
        a new node's links hear them afresh."""
        self._param_count: int | None = None
        self._status: AutopilotStatus | None = None
        self.highres_times: dict[str, float] = {}
        """The sample times the last HIGHRES_IMU carried (its ``fields_updated`` bits)."""
        node_id = getattr(node, "node_id", f"node{index_str(self.index)}")
        self.uid = (
            zlib.crc32(f"imflysim:{node_id}".encode()) << 16
        ) | self.system_id  # MAVSDK tells systems apart by it
        for link in self.links:
            link.param_queue = []
            link.upload = link.uploaded = None  # a reset vehicle forgets its transfers
            link.download = None
        self.companion: tunnel.CompanionLink | None = None
        """Where the data link's deliveries to the node go as TUNNEL (``tunnel.py``); a reset node's companion
        subscribes again."""

    # -- state ------------------------------------------------------------------------
    def status(self) -> AutopilotStatus:
        if self._status is None:
            self._status = self.handle.status()
        return self._status

    def invalidate(self, changed: bool = True) -> None:
        """Forget the cached status; ``changed``: it may have changed (the streamer hears)."""
        self._status = None
        if changed:
            self.service.status_changed(self.index)

    def param_count(self) -> int:
        if self._param_count is None:
            self._param_count = self.service.param_count(self.index)
        return self._param_count

    def submit(self, command, on_result=None) -> None:
        """Send the node's autopilot ``command`` (``autopilot/commands.py``); ``on_result(result)`` runs on
        the I/O thread once the shard has applied it (at its next snapshot boundary)."""
        self.service.submit(self.index, command, on_result)

    @property
    def start_unix_s(self) -> float:
        return self.service.start_unix_s

    def _snapshot_row(self):
        snap = self.service.snapshot()
        if snap is None or self.index >= len(snap.nodes):
            return None, None
        return snap, snap.states[self.index]

    def view(self) -> View | None:
        snap, row = self._snapshot_row()
        if snap is None:
            return None
        self._status = None  # a fresh view sees the autopilot's current status (fetched on first use)
        return View(self, row.tolist(), snap.time_s, snap)

    def local_frame(self) -> LocalFrame | None:
        """The node's local frame, or ``None`` while its autopilot reports none."""
        origin = self.status().local_origin
        return origin.frame if origin is not None else None

    @property
    def origin_alt_m(self) -> float:
        """The local origin's altitude AMSL (what relative altitudes fall back to without a home)."""
        frame = self.local_frame()
        return frame.alt_m if frame is not None else 0.0

    def local_ned(self, v: View) -> tuple[float, float, float] | None:
        """The node's position in its local frame (``None``: no local frame yet): the estimate's, or the
        simulated state's for a node without one."""
        frame = self.local_frame()
        if frame is None:
            return None
        if v.estimated:
            lat, lon, alt = v.nav()[:3]
            n, e, d = frame.ned(lat, lon, alt)
            return (float(n), float(e), float(d))
        origin = v.snapshot_origin
        cached = self._to_local
        if cached is None or cached[0] != origin or cached[1] != frame:
            cached = self._to_local = (origin, frame, LocalFrame(*origin).change_to(frame))
        ned = v.ned
        n, e, d = cached[2].apply(float(ned[0]), float(ned[1]), float(ned[2]))
        return (n, e, d)

    def home_local_ned(self, home: Home) -> tuple[float, float, float]:
        frame = self.local_frame()
        if frame is None:
            return (0.0, 0.0, 0.0)
        n, e, d = frame.ned(home.lat_deg, home.lon_deg, home.alt_amsl_m)
        return (float(n), float(e), float(d))

    def current_local_ned(self) -> tuple[float, float, float]:
        v = self.view()
        local = self.local_ned(v) if v else None
        return local or (0.0, 0.0, 0.0)

    def current_global(self) -> tuple[float, float, float]:
        v = self.view()
        return (v.row[telemetry.LAT], v.row[telemetry.LON], v.row[telemetry.ALT]) if v else (0.0, 0.0, 0.0)

    def current_yaw(self) -> float:
        v = self.view()
        return v.row[telemetry.YAW] if v else 0.0

    def throttle(self, row) -> float:
        if self._throttle_col is not None:
            return row[self._throttle_col]
        c = telemetry.CTRL0
        return (row[c] + row[c + 1] + row[c + 2] + row[c + 3]) / 4.0

    def sim_time_ns(self) -> int:
        snap = self.service.snapshot()
        return int(round(snap.time_s * 1e9)) if snap is not None else 0

    # -- incoming -----------------------------------------------------------------------
    def dispatch(self, link: Link, msg) -> None:
        if msg.get_type() == "TUNNEL":  # routed by its target: another node's goes on the radio (tunnel.py)
            self._handle(tunnel.handle_tunnel, link, msg)
            return
        target = getattr(msg, "target_system", _NO_TARGET)
        if target is not _NO_TARGET and target not in (0, self.system_id):
            return
        comp = getattr(msg, "target_component", 0)
        if comp not in (0, px4.COMPONENT_ID):
            return
        fn = HANDLERS.get(msg.get_type())
        if fn is None:
            self.counters["rx_ignored"] += 1
            return
        self._handle(fn, link, msg)

    def _handle(self, fn, link: Link, msg) -> None:
        try:
            fn(self, link, msg)
        except Exception as exc:  # one bad message must never stop the endpoint
            self.counters["handler_errors"] += 1
            self.service.log_handler_error(self, msg, exc)
        finally:
            self._status = None  # the next message reads the status afresh (a newer snapshot, maybe)

    # -- outgoing -----------------------------------------------------------------------
    def build(self, name: str, v: View | None):
        if name == "AUTOPILOT_VERSION":
            return self.autopilot_version()
        if v is None:
            return None
        return telemetry.BUILDERS[name](v)

    def stream(self, link: Link, names) -> None:
        """Queue the messages ``names`` on ``link`` (one snapshot view for all); the
        ``telemetry.SEND_ON_CHANGE`` ones only when the link has not had this content yet."""
        v = self.view()
        if v is None:
            return
        for name in names:
            msg = telemetry.BUILDERS[name](v)
            if msg is None:
                continue
            content = telemetry.SEND_ON_CHANGE.get(name)
            if content is not None:
                key = content(msg)
                if self._sent_on_change.get((link, name)) == key:
                    continue
                self._sent_on_change[(link, name)] = key
            link.queue(msg)

    def send_now(self, link: Link, name: str) -> None:
        self.invalidate(changed=False)
        msg = self.build(name, self.view())
        if msg is not None:
            link.send(msg)

    def flush_after_ack(self, link: Link) -> None:
        names, self.pending_after_ack = self.pending_after_ack, []
        for name in names:
            self.send_now(link, name)

    def autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(
            px4.CAPABILITIES,
            px4.flight_sw_version(),
            0,
            0,
            0,
            bytes(8),
            bytes(8),
            bytes(8),
            0,
            0,
            self.uid & 0xFFFFFFFFFFFFFFFF,
            bytes(18),
        )

    def forward_events(self, events: list[Event]) -> None:
        """Send the autopilot's events (from the snapshots since the last call) on every live link."""
        if not events:
            return
        live = [link for link in self.links if link.live]
        for ev in events:
            for msg in self._event_messages(ev):
                for link in live:
                    link.queue(msg)
        for link in live:
            link.flush()

    def _event_messages(self, ev: Event) -> tuple:
        if ev.kind == "mission_item_reached":
            return (mav.MAVLink_mission_item_reached_message(max(0, min(65535, ev.seq))),)
        if ev.kind == "mission_current":
            v = self.view()
            return (telemetry.mission_current(v),) if v else ()
        if ev.kind == "statustext":
            return statustext(ev.text, max(0, min(7, int(ev.severity))))
        return ()


def index_str(index: int) -> str:
    return str(index)
