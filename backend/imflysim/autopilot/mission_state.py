"""The mission state machine: where a node's mission stands, as MISSION_CURRENT reports it.

PX4 derives MISSION_CURRENT's ``mission_state`` from its navigator's mission result
(``MavlinkMissionManager::get_mission_state``): NOT_STARTED while no item of the
mission has been reached since it was uploaded or restarted, COMPLETE once the last
item is done (in any flight mode, until a new mission or a restart), ACTIVE in
mission mode in between and PAUSED in Hold. MAVSDK's Mission plugin calls a mission
finished when, and only when, it reads COMPLETE (``MissionImpl::is_mission_finished``);
its progress then reads ``total/total``.

Here the states are :class:`~imflysim.autopilot.interface.MissionState`, the things
that move them are :class:`MissionEvent`, and :data:`TRANSITIONS` is the whole
machine. Where PX4 reports UNKNOWN (a started mission suspended in a mode other than
Hold, e.g. Return) this machine says PAUSED, as the MAVLink spec describes a
suspended mission; where PX4 briefly falls back to NOT_STARTED on resuming a paused
mission (it forgets the last reached item on leaving mission mode) this one goes
straight back to ACTIVE.
"""

from __future__ import annotations

import enum

from imflysim.autopilot.interface import MissionState


class MissionEvent(enum.Enum):
    UPLOADED = "uploaded"
    """A mission with at least one item replaced the stored one."""
    CLEARED = "cleared"
    """MISSION_CLEAR_ALL, or an upload of zero items."""
    STARTED = "started"
    """The mission executes (again) in mission mode: MISSION_START, a switch to Mission, arming in Mission."""
    ITEM_REACHED = "item_reached"
    """An item of the mission completed (MISSION_ITEM_REACHED)."""
    FINISHED = "finished"
    """The last item is done (the executor ran past the end, landed on a land item, or handed over to Return)."""
    SUSPENDED = "suspended"
    """The vehicle left mission mode (Hold, Return, Land, Offboard, ...)."""
    RESET = "reset"
    """DO_SET_MISSION_CURRENT with param2 = 1: a completed mission may run again."""


_S, _E = MissionState, MissionEvent
TRANSITIONS: dict[tuple[MissionState, MissionEvent], MissionState] = {
    **{(s, _E.UPLOADED): _S.NOT_STARTED for s in _S},
    **{(s, _E.CLEARED): _S.NO_MISSION for s in _S},
    (_S.PAUSED, _E.STARTED): _S.ACTIVE,
    (_S.COMPLETE, _E.STARTED): _S.NOT_STARTED,  # a restart: nothing reached yet
    (_S.NOT_STARTED, _E.ITEM_REACHED): _S.ACTIVE,
    (_S.PAUSED, _E.ITEM_REACHED): _S.ACTIVE,
    (_S.NOT_STARTED, _E.FINISHED): _S.COMPLETE,
    (_S.ACTIVE, _E.FINISHED): _S.COMPLETE,
    (_S.PAUSED, _E.FINISHED): _S.COMPLETE,
    (_S.ACTIVE, _E.SUSPENDED): _S.PAUSED,
    (_S.COMPLETE, _E.RESET): _S.PAUSED,
}
"""(state, event) → next state; a pair that is not listed leaves the state as it is."""
MISSION_STATES = tuple(MissionState)
MISSION_STATE_CODES = {s: i for i, s in enumerate(MISSION_STATES)}
"""Each state's code in the status table (``AutopilotTable.mission_state``)."""


class MissionProgress:
    """One node's mission state; :meth:`on` is the only way it changes."""

    def __init__(self) -> None:
        self.state = MissionState.NO_MISSION

    def on(self, event: MissionEvent) -> bool:
        """Apply ``event``; True if the state changed."""
        new = TRANSITIONS.get((self.state, event), self.state)
        changed = new is not self.state
        self.state = new
        return changed
