"""Where the mode machine stands inside a flight mode, and inside the current mission item.

A :class:`~imflysim.autopilot.interface.FlightMode` is what was asked for (PX4's
navigation state); its :class:`Phase` is the step the mode machine is at (Return:
``CLIMB`` → ``RETURN`` → ``DESCEND`` → ``WAIT`` → ``LAND``; a fixed-wing take-off:
``RUNWAY`` → ``CLIMBOUT`` → ``CLIMB``), and in Mission mode the :class:`ItemPhase` is
the step of the current item (a waypoint: ``GO`` → ``HOLD``; a loiter: ``TO_LOITER``
→ ``TURNS``). Both live on the vehicle (``Autopilot.phase``, ``Autopilot.item_phase``);
the group keeps their codes (``PHASE_CODES``) so the status table derives the landed
state for every vehicle at once (:func:`landed_states`).
"""

from __future__ import annotations

import enum

import numpy as np

from imflysim.autopilot.interface import MODE_CODES, FlightMode, LandedState


class Phase(enum.Enum):
    NONE = "none"
    """No phase: disarmed, or a mode entered on the ground."""
    HOLD = "hold"
    """Holding (multicopter: braked, position held; fixed wing: orbiting)."""
    LANDED = "landed"
    """Armed on the ground; the auto-disarm timer (COM_DISARM_LAND) runs."""
    CLIMB = "climb"
    """Climbing to the take-off altitude, or Return's climb to RTL_RETURN_ALT."""
    RUNWAY = "runway"
    """Fixed wing: the take-off roll, until FW_TKO_AIRSPD."""
    CLIMBOUT = "climbout"
    """Fixed wing: climb-out at FW_TKO_PITCH_MIN, until FW_CLMBOUT_DIFF."""
    RETURN = "return"
    """Return: flying home."""
    DESCEND = "descend"
    """Return: descending to RTL_DESCEND_ALT over home."""
    WAIT = "wait"
    """Return: waiting RTL_LAND_DELAY before landing."""
    LOITER = "loiter"
    """Return: over home for ever (RTL_LAND_DELAY −1, fixed wing RTL_TYPE 1)."""
    TO_APPROACH = "to_approach"
    """Fixed-wing Return: to the entry of the approach."""
    LAND = "land"
    """Landing (descent, or the fixed wing's approach, flare and rollout)."""
    REPOSITION = "reposition"
    """Flying to a DO_REPOSITION target (then holding there)."""
    OFFBOARD = "offboard"
    """Flying the latest offboard setpoint."""


class ItemPhase(enum.Enum):
    NONE = "none"
    GO = "go"
    """Flying to the item's position."""
    HOLD = "hold"
    """At the item, its hold (loiter) time running."""
    DELAY = "delay"
    """NAV_DELAY: waiting in place."""
    LOITER = "loiter"
    """NAV_LOITER_UNLIM: at the item for ever."""
    TO_LOITER = "to_loiter"
    """Fixed wing: flying to the loiter circle."""
    TURNS = "turns"
    """Fixed wing: flying the loiter's turns."""
    APPROACH = "approach"
    """Multicopter NAV_LAND at a position: flying there before descending."""
    LAND = "land"
    """Landing on the item."""


PHASES = tuple(Phase)
ITEM_PHASES = tuple(ItemPhase)
PHASE_CODES = {p: np.int8(i) for i, p in enumerate(PHASES)}
ITEM_PHASE_CODES = {p: np.int8(i) for i, p in enumerate(ITEM_PHASES)}
LANDED_STATES = (LandedState.ON_GROUND, LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING)
""":func:`landed_states` codes → states."""


def landed_states(
    mode_code: np.ndarray, phase_code: np.ndarray, item_phase_code: np.ndarray, landed: np.ndarray, armed: np.ndarray
) -> np.ndarray:
    """MAV_LANDED_STATE of every vehicle, as :data:`LANDED_STATES` codes.

    On the ground: TAKEOFF when armed in Takeoff (about to lift off), else ON_GROUND. In the
    air: LANDING in Land mode or in a landing phase (Return's, a mission's land item), TAKEOFF
    while Takeoff climbs, else IN_AIR.
    """
    takeoff_mode = mode_code == MODE_CODES[FlightMode.TAKEOFF]
    landing = (
        (mode_code == MODE_CODES[FlightMode.LAND])
        | (phase_code == PHASE_CODES[Phase.LAND])
        | (item_phase_code == ITEM_PHASE_CODES[ItemPhase.LAND])
    )
    air = np.where(landing, 3, np.where(takeoff_mode & (phase_code == PHASE_CODES[Phase.CLIMB]), 2, 1))
    ground = np.where(armed & takeoff_mode, 2, 0)
    return np.where(landed, ground, air).astype(np.int8)
