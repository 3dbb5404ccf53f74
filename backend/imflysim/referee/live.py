"""What the referee shows besides poses: autopilot and MAVLink state, read cheaply.

:class:`NodeSources` feeds the node status table (MAVLink, GCS, Ready/armed, Mode),
the HUD (mode, armed, battery, link) and the mission and home layers. It holds no
autopilot; it reads

- the **snapshot's** :class:`~imflysim.autopilot.status.AutopilotTable` (mode, armed,
  battery, home, the arming check and its reason, each node's mission version) — free,
  it comes with every snapshot; homes are re-read where the table's changed;
- the **MAVLink service** (``runtime.mavlink``): :meth:`MavlinkService.link_statuses`
  — whether each endpoint's sockets are bound and whether a GCS / offboard client
  has sent something within ``PEER_TIMEOUT_S`` — at most every
  :data:`LINKS_MAX_AGE_S` (the table refreshes at 1 Hz);
- each node's **mission items**, with a ``MissionItems`` query through the shard
  boundary (``Simulation.submit``) when the node's mission version in the snapshot
  differs from the one its items were read at — at most :attr:`max_per_frame` queries
  a frame; the answers arrive on the simulation thread and are taken up by the next
  frame.

It never steps JSBSim and never touches a node's FDM or autopilot.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from imflysim import frames
from imflysim.autopilot import mission as M
from imflysim.autopilot.arming import ArmCheck
from imflysim.autopilot.commands import MissionItems
from imflysim.autopilot.status import MODE_NAMES
from imflysim.referee.hud import HudField
from imflysim.referee.status import NOT_AVAILABLE, Column, column
from imflysim.sim.node import NodeInfo
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

NONE = "—"
"""Shown where a node has no such thing (no autopilot, no endpoint)."""
LINKS_MAX_AGE_S = 0.5


def mode_name(snapshot: Snapshot, index: int) -> str | None:
    """The node's flight mode from the snapshot (``None``: no autopilot)."""
    table = snapshot.autopilot
    if table is None or index >= len(table.mode):
        return None
    code = int(table.mode[index])
    return MODE_NAMES[code] if code >= 0 else None


class NodeSources:
    """Autopilot and MAVLink state for the referee (see module docstring)."""

    def __init__(self, runtime: Runtime, rate_hz: float = 20.0, max_per_frame: int = 100):
        self.runtime = runtime
        self.rate_hz = rate_hz
        self.max_per_frame = max_per_frame
        self._nodes: tuple[NodeInfo, ...] | None = None
        self._simulation: object | None = None
        """The runner's simulation while its node set is the one shown (commands go to it)."""
        self._table = None
        self.homes: list = []
        """Per node: the autopilot's :class:`~imflysim.autopilot.interface.Home`, or None."""
        self._home_rows: np.ndarray | None = None
        self.missions: list[list] = []
        """Per node: its mission items as last read."""
        self._read_version: np.ndarray = np.zeros(0, dtype=np.int64)
        """Per node: the mission version its items were read at (−1: never read)."""
        self._asked: dict[int, int] = {}
        """Node → the mission version a query is out for."""
        self._arrived: collections.deque = collections.deque()
        """(node, version, items) answers, appended on the simulation thread, taken up by :meth:`update`."""
        self.missions_version = 0
        self.homes_version = 0
        self._dirty_missions: set[int] = set()
        self._paths: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._paths_for = None
        self._links: list[dict] | None = None
        self._links_t = -math.inf
        self.queries = 0
        """Mission-item queries sent (each is one command through the shard boundary)."""

    # -- the MAVLink service ----------------------------------------------------------
    @property
    def mavlink(self):
        return getattr(self.runtime, "mavlink", None)

    def links(self) -> list[dict] | None:
        """Every node's ``link_status`` (cached for :data:`LINKS_MAX_AGE_S`); None: no MAVLink."""
        service = self.mavlink
        if service is None:
            return None
        now = time.monotonic()
        if self._links is None or now - self._links_t > LINKS_MAX_AGE_S:
            self._links = service.link_statuses()
            self._links_t = now
        return self._links

    def link(self, index: int) -> dict | None:
        service = self.mavlink
        return None if service is None else service.link_status(index)

    # -- the autopilots ------------------------------------------------------------------
    def rebuild(self, snapshot: Snapshot) -> None:
        """A new node set: forget what was read, then read the new one."""
        n = len(snapshot.nodes)
        sim = self.runtime.runner.simulation
        self._simulation = sim if sim.nodes is snapshot.nodes else None
        self._nodes = snapshot.nodes
        self._table = None
        self.homes, self.missions = [None] * n, [[] for _ in range(n)]
        self._home_rows = None
        self._read_version = np.full(n, -1, dtype=np.int64)
        self._asked = {}
        self._arrived.clear()
        self._dirty_missions = set(range(n))
        self._links = None
        self.update(snapshot)
        self.missions_version += 1
        self.homes_version += 1

    def update(self, snapshot: Snapshot) -> None:
        """Take up the snapshot's status table and the mission answers that came in; ask for the
        items of missions that changed."""
        if snapshot.nodes is not self._nodes:
            self.rebuild(snapshot)
            return
        while self._arrived:
            i, version, items = self._arrived.popleft()
            if self._asked.get(i) == version:
                del self._asked[i]
            self._read_version[i] = version
            old = self.missions[i]
            if len(items) != len(old) or any(a != b for a, b in zip(items, old)):
                self.missions[i] = items
                self._dirty_missions.add(i)
                self.missions_version += 1
        table = snapshot.autopilot
        if table is None or table is self._table or len(table.mode) != len(self.homes):
            return
        self._table = table
        self._take_homes(table)
        self._ask_missions(table)

    def _take_homes(self, table) -> None:
        rows = table.home
        old = self._home_rows
        if old is not None:
            changed = np.nonzero(((rows != old) & ~(np.isnan(rows) & np.isnan(old))).any(axis=1))[0].tolist()
        else:
            changed = list(range(len(rows)))
        self._home_rows = rows
        for i in changed:
            home = table.home_of(i)
            if home != self.homes[i]:
                self.homes[i] = home
                self.homes_version += 1
                if self.missions[i]:
                    self._dirty_missions.add(i)  # relative altitudes and "here" items follow home
                    self.missions_version += 1

    def _ask_missions(self, table) -> None:
        sim = self._simulation
        if sim is None:
            return
        versions = table.mission_version
        stale = np.nonzero((versions != self._read_version) & (table.mode >= 0))[0].tolist()
        budget = self.max_per_frame
        for i in stale:
            version = int(versions[i])
            if self._asked.get(i) == version:
                continue  # already asked
            if budget == 0:
                break
            budget -= 1
            self._asked[i] = version
            self.queries += 1
            sim.submit(i, MissionItems(), lambda items, i=i, v=version: self._arrived.append((i, v, list(items))))

    # -- for the layers ---------------------------------------------------------------------
    def mission_paths(
        self, origin: tuple[float, float, float], ground_amsl_m: float
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Node index → (path, waypoints) ENU for every node with a mission; only the
        missions that changed since the last call are converted again."""
        dirty, self._dirty_missions = self._dirty_missions, set()
        if self._paths_for is not self._nodes:
            self._paths, self._paths_for = {}, self._nodes
            dirty = set(range(len(self.missions)))
        for i in dirty:
            self._paths.pop(i, None)
        fresh = self.mission_enu(sorted(i for i in dirty if self.missions[i]), origin, ground_amsl_m)
        self._paths.update({i: pw for i, pw in fresh.items() if len(pw[0])})
        return dict(self._paths)

    def mission_enu(
        self, indices, origin: tuple[float, float, float], ground_amsl_m: float
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Node index → (path (k, 3), waypoints (m, 3)) in ENU for the given nodes' missions."""
        geo: list[tuple[float, float, float]] = []
        shapes: dict[int, tuple[list[int], list[int]]] = {}
        for i in indices:
            home = self.homes[i]
            path, wps = mission_polyline(self.missions[i], home, ground_amsl_m)
            base = len(geo)
            geo.extend(path)
            shapes[i] = ([base + k for k in range(len(path))], [base + k for k in wps])
        if not geo:
            return {i: (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)) for i in shapes}
        lat, lon, alt = (np.array(c, dtype=float) for c in zip(*geo))
        e, n, u = frames.geodetic_to_enu(lat, lon, alt, *origin)
        enu = np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1).astype(np.float32)
        return {i: (enu[p], enu[w]) for i, (p, w) in shapes.items()}

    def home_enu(self, origin: tuple[float, float, float]) -> dict[int, np.ndarray]:
        """Node index → its home (ENU) for every node whose home is known."""
        known = [(i, h) for i, h in enumerate(self.homes) if h is not None]
        if not known:
            return {}
        geo = [(h.lat_deg, h.lon_deg, h.alt_amsl_m) for _, h in known]
        lat, lon, alt = (np.array(c, dtype=float) for c in zip(*geo))
        e, n, u = frames.geodetic_to_enu(lat, lon, alt, *origin)
        enu = np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1)
        return {i: enu[k] for k, (i, _) in enumerate(known)}

    # -- table columns and HUD fields ---------------------------------------------------------
    def columns(self) -> list[Column]:
        return [
            column("mavlink", "MAVLink", self._col_mavlink),
            column("gcs", "GCS", self._col_gcs),
            column("armed", "Ready/armed", self._col_armed),
            column("mode", "Mode", self._col_mode),
        ]

    def hud_fields(self) -> list[HudField]:
        return [
            HudField("mode", "Mode", lambda s, i: mode_name(s, i) or f"{NONE} (no autopilot)"),
            HudField("armed", "Armed", self._hud_armed),
            HudField("battery", "Battery", self._hud_battery),
            HudField("link", "Link", self._hud_link),
        ]

    def _col_mavlink(self, snap: Snapshot, indices: Sequence[int]) -> list[str]:
        links = self.links()
        if links is None:
            return ["off"] * len(indices)
        service = self.mavlink
        out = []
        for i in indices:
            if i < len(links) and links[i]["endpoint"]:
                p = service.ports(i)
                out.append(f"up {p.gcs_local}/{p.offboard_local}")
            else:
                out.append(NONE)
        return out

    def _col_gcs(self, snap: Snapshot, indices: Sequence[int]) -> list[str]:
        links = self.links()
        if links is None:
            return [NOT_AVAILABLE] * len(indices)
        return [_peers(links[i]) if i < len(links) else NONE for i in indices]

    def _col_armed(self, snap: Snapshot, indices: Sequence[int]) -> list[str]:
        if snap.autopilot is None:
            return [NONE] * len(indices)
        return [self._armed_text(snap, i, short=True) for i in indices]

    def _col_mode(self, snap: Snapshot, indices: Sequence[int]) -> list[str]:
        return [mode_name(snap, i) or NONE for i in indices]

    @staticmethod
    def _armed_text(snap: Snapshot, i: int, short: bool) -> str:
        table = snap.autopilot
        if table is None or i >= len(table.mode) or table.mode[i] < 0:
            return NONE
        if table.armed[i]:
            return "armed"
        if int(table.arm_check[i]) == ArmCheck.READY:
            return "ready" if short else "disarmed · ready to arm"
        reason = table.not_ready_reason(i)
        return f"not ready: {reason}" if short else f"disarmed · not ready: {reason}"

    def _hud_armed(self, snap: Snapshot, i: int) -> str:
        return self._armed_text(snap, i, short=False)

    @staticmethod
    def _hud_battery(snap: Snapshot, i: int) -> str:
        table = snap.autopilot
        if table is None or table.mode[i] < 0 or not np.isfinite(table.battery[i, 2]):
            return NONE
        return f"{float(table.battery[i, 2]) * 100.0:.1f} %"

    def _hud_link(self, snap: Snapshot, i: int) -> str:
        service = self.mavlink
        if service is None:
            return "MAVLink off"
        st = service.link_status(i)
        if not st["endpoint"]:
            return "no MAVLink endpoint"
        p = service.ports(i)
        age = st["last_rx_age_s"]
        heard = "never heard from a client" if age is None else f"last client message {age:.1f} s ago"
        ports = f"sysid {p.system_id}, GCS {p.gcs_local}, offboard {p.offboard_local}"
        return f"endpoint up ({ports}) · {_peers(st)} · {heard}"


def _peers(st: dict) -> str:
    if not st["endpoint"]:
        return NONE
    kinds = [
        k for k, key in (("GCS", "gcs_peer"), ("offboard", "offboard_peer"), ("console", "console_peer")) if st[key]
    ]
    return " + ".join(kinds) if kinds else "no client"


def mission_polyline(items, home, ground_amsl_m: float) -> tuple[list[tuple[float, float, float]], list[int]]:
    """A mission as a path of (lat, lon, alt AMSL) vertices and the indices of its waypoints.

    Items with a position (``M.NAV_COMMANDS``) are vertices; a takeoff or land "here"
    (lat/lon 0) is at the previous vertex (or home); RTL returns to home; DO_JUMP
    draws the segment back to its target once (the path then goes on from the jump).
    """
    home_alt = home.alt_amsl_m if home is not None else ground_amsl_m
    path: list[tuple[float, float, float]] = []
    wps: list[int] = []
    vertex_of_seq: dict[int, int] = {}
    for seq, it in enumerate(items):
        if it.command in M.NAV_COMMANDS:
            alt = M.item_amsl(it, home_alt, ground_amsl_m)
            if it.lat_deg == 0.0 and it.lon_deg == 0.0:
                if path:
                    lat, lon = path[-1][0], path[-1][1]
                elif home is not None:
                    lat, lon = home.lat_deg, home.lon_deg
                else:
                    continue
            else:
                lat, lon = it.lat_deg, it.lon_deg
            vertex_of_seq[seq] = len(path)
            wps.append(len(path))
            path.append((lat, lon, alt))
        elif it.command == M.NAV_RETURN_TO_LAUNCH and home is not None:
            path.append((home.lat_deg, home.lon_deg, home.alt_amsl_m))
        elif it.command == M.DO_JUMP and path:
            target = next((vertex_of_seq[s] for s in sorted(vertex_of_seq) if s >= int(it.param1)), None)
            if target is not None:
                back = path[-1]
                path.append(path[target])
                if any(later.command in M.NAV_COMMANDS for later in items[seq + 1 :]):
                    path.append(back)
    return path, wps
