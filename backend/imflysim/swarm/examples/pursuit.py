"""The pursuit: an onboard algorithm that chases the nearest enemy its camera detects.

It knows the enemy only through its detections (bearing, elevation, range with noise:
``swarm/detections.py``), never their truth. Each detection of an enemy (a camp other
than its own, or one of ``target_camps``) puts the target at ``own position + offset``;
the algorithm keeps the target it chases until it has not seen it for ``memory_s``, and
estimates its velocity from successive fixes (an α–β filter), so it aims ahead of it
(pure pursuit of the predicted point ``lead_s`` ahead, standing off ``standoff_m`` behind
it so its nose, and weapon, points at the target). A multirotor flies a velocity setpoint
(its speed limited to ``max_speed_mps``, its yaw at the target), a fixed wing airspeed,
course and altitude. With no target it searches: a multirotor turns in place at
``search_yaw_rate_dps``, a fixed wing flies a circle at its cruise airspeed. It asks for
Offboard once it has streamed two setpoints.
"""

from __future__ import annotations

import math

from pydantic import Field

from imflysim.autopilot.interface import FlightMode
from imflysim.schema.base import Strict
from imflysim.swarm.actions import Actions, GuidanceSetpoint, SetMode, VelocitySetpoint
from imflysim.swarm.algorithm import OnboardAlgorithm, OnboardContext, VehicleKind
from imflysim.swarm.observation import Observation


class PursuitConfig(Strict):
    target_camps: list[str] | None = None
    """Camps to chase (default: every camp but the node's own)."""
    max_speed_mps: float = Field(10.0, gt=0.0, le=100.0)
    max_climb_mps: float = Field(3.0, gt=0.0, le=50.0)
    standoff_m: float = Field(30.0, ge=0.0, le=5000.0)
    """Multirotor: how far behind the target to stay."""
    lead_s: float = Field(1.0, ge=0.0, le=30.0)
    position_gain_per_s: float = Field(0.6, gt=0.0, le=10.0)
    memory_s: float = Field(3.0, gt=0.0, le=600.0)
    """How long a target that is no longer detected is still chased (at its predicted place)."""
    filter_alpha: float = Field(0.5, gt=0.0, le=1.0)
    filter_beta: float = Field(0.1, ge=0.0, le=1.0)
    search_yaw_rate_dps: float = Field(30.0, ge=0.0, le=360.0)
    cruise_airspeed_mps: float = Field(18.0, gt=0.0, le=300.0)
    min_airspeed_mps: float = Field(14.0, gt=0.0, le=300.0)
    max_airspeed_mps: float = Field(24.0, gt=0.0, le=300.0)
    search_turn_rate_dps: float = Field(6.0, ge=0.0, le=90.0)


class Pursuit(OnboardAlgorithm):
    Config = PursuitConfig

    def __init__(self, context: OnboardContext):
        super().__init__(context)
        cfg = context.config if isinstance(context.config, PursuitConfig) else PursuitConfig()
        if cfg.min_airspeed_mps >= cfg.max_airspeed_mps:
            raise ValueError(
                f"min_airspeed_mps {cfg.min_airspeed_mps} must be below max_airspeed_mps {cfg.max_airspeed_mps}"
            )
        self.cfg = cfg
        self.target_id: str | None = None
        self.target_ned_m: tuple[float, float, float] | None = None
        self.target_vel_ned_mps = (0.0, 0.0, 0.0)
        self.target_time_s = -math.inf
        self.streamed = 0
        self.offboard_asked = False
        self.search_course_rad: float | None = None

    def _hostile(self, camp: str) -> bool:
        wanted = self.cfg.target_camps
        return camp != self.context.camp if wanted is None else camp in wanted

    def step(self, obs: Observation) -> Actions:
        t, own = obs.time_s, obs.own
        enemies = [d for d in obs.detections if self._hostile(d.target_camp)]
        if self.target_id is not None and t - self.target_time_s > self.cfg.memory_s:
            self.target_id, self.target_ned_m = None, None
        seen = [d for d in enemies if d.target_id == self.target_id] if self.target_id else []
        if not seen and enemies:
            nearest = min(enemies, key=lambda d: d.range_m)
            self.target_id, self.target_ned_m, self.target_vel_ned_mps = nearest.target_id, None, (0.0, 0.0, 0.0)
            seen = [nearest]
        if seen:
            off = seen[0].offset_ned_m()
            self._fix(t, tuple(p + o for p, o in zip(own.position_ned_m, off)))
        if self.target_ned_m is None:
            setpoint = self._search(t, own)
        else:
            dt = t - self.target_time_s
            aim = tuple(p + v * (dt + self.cfg.lead_s) for p, v in zip(self.target_ned_m, self.target_vel_ned_mps))
            setpoint = self._chase(own, aim)
        self.streamed += 1
        commands = ()
        if self.streamed >= 2 and not self.offboard_asked and own.mode is not FlightMode.OFFBOARD:
            commands = (SetMode(FlightMode.OFFBOARD),)
            self.offboard_asked = True
        return Actions(setpoint, commands)

    def _fix(self, t: float, measured: tuple[float, float, float]) -> None:
        """An α–β update of the target's position and velocity with a new fix."""
        if self.target_ned_m is None:
            self.target_ned_m, self.target_time_s = measured, t
            return
        dt = t - self.target_time_s
        if dt <= 0:
            return
        a, b = self.cfg.filter_alpha, self.cfg.filter_beta
        predicted = [p + v * dt for p, v in zip(self.target_ned_m, self.target_vel_ned_mps)]
        residual = [m - p for m, p in zip(measured, predicted)]
        self.target_ned_m = tuple(p + a * r for p, r in zip(predicted, residual))
        self.target_vel_ned_mps = tuple(v + b * r / dt for v, r in zip(self.target_vel_ned_mps, residual))
        self.target_time_s = t

    def _chase(self, own, aim):
        dn, de, dd = (a - p for a, p in zip(aim, own.position_ned_m))
        horizontal = math.hypot(dn, de)
        bearing = math.atan2(de, dn) if horizontal > 0.1 else own.yaw_rad
        if self.context.vehicle is VehicleKind.FIXED_WING:
            speed = self.cfg.max_airspeed_mps if horizontal > 100.0 else self.cfg.cruise_airspeed_mps
            return GuidanceSetpoint(speed, bearing, aim[2])
        gap = horizontal - self.cfg.standoff_m
        k = self.cfg.position_gain_per_s
        vn, ve = k * gap * math.cos(bearing), k * gap * math.sin(bearing)
        h = math.hypot(vn, ve)
        if h > self.cfg.max_speed_mps:
            vn, ve = vn * self.cfg.max_speed_mps / h, ve * self.cfg.max_speed_mps / h
        vd = max(-self.cfg.max_climb_mps, min(self.cfg.max_climb_mps, k * dd))
        return VelocitySetpoint((vn, ve, vd), yaw_rad=bearing)

    def _search(self, t: float, own):
        if self.context.vehicle is VehicleKind.FIXED_WING:
            if self.search_course_rad is None:
                self.search_course_rad = own.course_rad
            self.search_course_rad += math.radians(self.cfg.search_turn_rate_dps) / self.context.rate_hz
            self.search_course_rad = (self.search_course_rad + math.pi) % (2 * math.pi) - math.pi
            return GuidanceSetpoint(self.cfg.cruise_airspeed_mps, self.search_course_rad, own.position_ned_m[2])
        return VelocitySetpoint((0.0, 0.0, 0.0), yaw_rate_radps=math.radians(self.cfg.search_yaw_rate_dps))
