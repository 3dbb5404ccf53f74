"""The swarm layer: the onboard-algorithm slot of every node, formations, camps and engagements.

Plain, picklable, deterministic models (docs/swarm.md); the shard wires them to its
nodes and the data link (phase B of issue 16). The names a user's algorithm needs are
imported here: subclass :class:`OnboardAlgorithm`, read an :class:`Observation`,
return :class:`Actions`.
"""

from imflysim.swarm.actions import (
    Actions,
    AttitudeSetpoint,
    GuidanceSetpoint,
    MissionStart,
    Notice,
    NoticeLevel,
    PositionSetpoint,
    Send,
    SetMode,
    VelocitySetpoint,
)
from imflysim.swarm.algorithm import OnboardAlgorithm, OnboardContext, OnboardLoadError, VehicleKind
from imflysim.swarm.observation import Detection, Observation, OwnState, Resume, SetFormation

__all__ = [
    "Actions",
    "AttitudeSetpoint",
    "Detection",
    "GuidanceSetpoint",
    "MissionStart",
    "Notice",
    "NoticeLevel",
    "Observation",
    "OnboardAlgorithm",
    "OnboardContext",
    "OnboardLoadError",
    "OwnState",
    "PositionSetpoint",
    "Resume",
    "Send",
    "SetFormation",
    "SetMode",
    "VehicleKind",
    "VelocitySetpoint",
]
