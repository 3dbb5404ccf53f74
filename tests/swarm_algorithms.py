"""Onboard algorithms for the tests: ones that misbehave in each way the runner must contain."""

from __future__ import annotations

import dataclasses
import gc
import time

from pydantic import Field

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink import randomness
from imflysim.schema.base import Strict
from imflysim.swarm import Actions, OnboardAlgorithm, PositionSetpoint, Send, SetMode
from imflysim.swarm.examples.formation_follower import FollowerConfig, FormationFollower


class Echo(OnboardAlgorithm):
    """Flies to a fixed point and sends back how many messages it got (a well-behaved algorithm)."""

    class Config(Strict):
        point_ned_m: tuple[float, float, float] = (0.0, 0.0, -30.0)
        greeting: str = Field("hi", min_length=1)

    def __init__(self, context):
        super().__init__(context)
        self.steps: list[float] = []
        self.received: list[bytes] = []

    def step(self, obs):
        self.steps.append(obs.time_s)
        self.received += [d.payload for d in obs.messages]
        return Actions(
            PositionSetpoint(self.config.point_ned_m),
            messages=(Send(f"{self.config.greeting} {len(obs.messages)}".encode()),),
        )


class RaisesAt(OnboardAlgorithm):
    """Raises a ZeroDivisionError at its third step."""

    def __init__(self, context):
        super().__init__(context)
        self.count = 0

    def step(self, obs):
        self.count += 1
        if self.count == 3:
            return self._divide(1)
        return Actions(PositionSetpoint((0.0, 0.0, -30.0)))

    def _divide(self, x):
        return x / 0


class RaisesInInit(OnboardAlgorithm):
    def __init__(self, context):
        super().__init__(context)
        raise RuntimeError("no calibration file")

    def step(self, obs):
        return None


class BurnsCpu(OnboardAlgorithm):
    """Computes for ``config['cpu_s']`` of CPU time at its second step."""

    def __init__(self, context):
        super().__init__(context)
        self.count = 0

    def step(self, obs):
        self.count += 1
        if self.count == 2:
            start = time.thread_time()
            while time.thread_time() - start < self.config["cpu_s"]:
                pass
        return None


class Sleeps(OnboardAlgorithm):
    """Blocks for ``config['sleep_s']`` at its first step (it must never block: the wall-clock limit catches it)."""

    def step(self, obs):
        time.sleep(self.config["sleep_s"])
        return None


class Spins(OnboardAlgorithm):
    """An endless loop that swallows every Exception (only the trace watchdog can end it)."""

    def __init__(self, context):
        super().__init__(context)
        self.loops = 0

    def step(self, obs):
        while True:
            try:
                self.loops += 1
            except Exception:  # noqa: BLE001 - the point: it swallows what it can
                pass


class ReturnsJunk(OnboardAlgorithm):
    def step(self, obs):
        return {"setpoint": (0, 0, -30)}


class NotAnAlgorithm:
    pass


class Incomplete(OnboardAlgorithm):
    pass


class Listener(OnboardAlgorithm):
    """Broadcasts its node id at every step and keeps who it heard from and what it detected (camp isolation)."""

    def __init__(self, context):
        super().__init__(context)
        self.heard_from: set[str] = set()
        self.detected: set[str] = set()

    def step(self, obs):
        self.heard_from |= {d.sender for d in obs.messages}
        self.detected |= {d.target_id for d in obs.detections}
        return Actions(messages=(Send(self.context.node_id.encode()),))


class LossyConfig(FollowerConfig):
    loss: float = Field(0.2, ge=0.0, lt=1.0)
    """The fraction of deliveries dropped (a counter-based draw of the node, the sender and the send time)."""


class LossyFollower(FormationFollower):
    """The formation follower behind a link that loses ``loss`` of what it would deliver, independently per
    reception: the issue's "20 % message loss" on top of whatever the data link delivers."""

    Config = LossyConfig

    def __init__(self, context):
        super().__init__(context)
        self.dropped = 0
        self._key = randomness.key_of(f"loss:{context.node_id}")

    def step(self, obs):
        kept = tuple(
            d
            for d in obs.messages
            if randomness.uniform(
                randomness.combine(self._key, randomness.key_of(d.sender), round(d.send_time_s * 1e6))
            )
            >= self.config.loss
        )
        self.dropped += len(obs.messages) - len(kept)
        return super().step(dataclasses.replace(obs, messages=kept))


class GoTo(OnboardAlgorithm):
    """Streams a position setpoint (``config['point_ned_m']``) and asks for Offboard from its third step on,
    as a companion computer does; from the first instant, before the autopilot's estimator has aligned."""

    def __init__(self, context):
        super().__init__(context)
        self.count = 0

    def step(self, obs):
        self.count += 1
        ask = (SetMode(FlightMode.OFFBOARD),) if self.count >= 3 and obs.own.mode is not FlightMode.OFFBOARD else ()
        return Actions(PositionSetpoint(tuple(self.config["point_ned_m"])), commands=ask)


class Allocates(OnboardAlgorithm):
    """Makes many small containers in every step (enough to pass the collector's thresholds many times over) and
    records, through ``gc.callbacks``, whether a collection ran while its step did."""

    def __init__(self, context):
        super().__init__(context)
        self.in_step = False
        self.collections_in_step = 0
        gc.callbacks.append(self._collected)

    def _collected(self, phase, info):
        if phase == "start" and self.in_step:
            self.collections_in_step += 1

    def step(self, obs):
        self.in_step = True
        try:
            garbage = [[k] for k in range(int(self.config.get("containers", 20_000)))]
            del garbage
        finally:
            self.in_step = False
        return Actions()
