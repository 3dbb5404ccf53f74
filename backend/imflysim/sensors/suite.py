"""A node group's sensors as one object: built from the group's ``sensors:`` block.

:class:`GroupSensors` (the model objects of one group) lives inside the shard that
steps the group; :meth:`GroupSensors.step` takes the group's :class:`GroundTruth` and
returns a :class:`SensorFrame`, the latest sample of every fitted sensor — plain
frozen data that travels in a snapshot. Failure commands (the scenario's schedule,
later REST) are routed to the model that owns the channel.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

from imflysim.schema.sensors import GpsOutageZone, SensorName, SensorsSpec
from imflysim.sensors.airspeed import AirspeedModel, AirspeedSample
from imflysim.sensors.baro import BaroModel, BaroSample
from imflysim.sensors.base import PeriodicSensor
from imflysim.sensors.failures import FailureCommand
from imflysim.sensors.gps import GpsModel, GpsSample
from imflysim.sensors.imu import ImuModel, ImuSample
from imflysim.sensors.magnetometer import MagModel, MagSample
from imflysim.sensors.rangefinder import RangefinderModel, RangefinderSample
from imflysim.sensors.truth import GroundTruth


@dataclass(frozen=True)
class SensorFrame:
    """The latest sample of each sensor of a group (``None``: not fitted)."""

    gps: GpsSample | None
    imu: ImuSample | None
    baro: BaroSample | None
    mag: MagSample | None
    airspeed: AirspeedSample | None
    rangefinder: RangefinderSample | None

    def row(self, i: int) -> dict:
        """Vehicle ``i``'s samples as JSON data (``GET /api/nodes/{id}/sensors``)."""
        out = {}
        for name in ("gps", "imu", "baro", "mag", "airspeed", "rangefinder"):
            sample = getattr(self, name)
            if sample is not None:
                out[name] = sample.row(i)
        return out


class GroupSensors:
    """The sensor models of one group of ``len(node_ids)`` vehicles."""

    def __init__(
        self,
        spec: SensorsSpec,
        node_ids: Sequence[str],
        node_seeds: Sequence[int],
        physics_rate_hz: float,
        date: datetime,
        origin: tuple[float, float, float],
        outage_zones: Sequence[GpsOutageZone] = (),
        fixed_wing: bool = False,
    ):
        if len(node_ids) != len(node_seeds):
            raise ValueError(f"{len(node_ids)} node ids but {len(node_seeds)} seeds")
        self.node_ids = list(node_ids)
        airspeed_fitted = fixed_wing if spec.airspeed.enabled is None else spec.airspeed.enabled
        self.gps = GpsModel(spec.gps, node_seeds, outage_zones, origin) if spec.gps.enabled else None
        self.imu = ImuModel(spec.imu, node_seeds, physics_rate_hz) if spec.imu.enabled else None
        self.baro = BaroModel(spec.baro, node_seeds) if spec.baro.enabled else None
        self.mag = MagModel(spec.mag, node_seeds, date, origin[:2]) if spec.mag.enabled else None
        self.airspeed = AirspeedModel(spec.airspeed, node_seeds) if airspeed_fitted else None
        self.rangefinder = RangefinderModel(spec.rangefinder, node_seeds) if spec.rangefinder.enabled else None
        self._owners: dict[SensorName, PeriodicSensor] = {}
        for model in (self.gps, self.imu, self.baro, self.mag, self.airspeed, self.rangefinder):
            if model is not None:
                self._owners.update({ch: model for ch in model.failures})
        for k, failure in enumerate(spec.failures):
            try:
                self.command(FailureCommand.from_spec(failure, self.node_ids))
            except ValueError as exc:
                raise ValueError(f"sensors.failures[{k}]: {exc}") from None

    def command(self, command: FailureCommand) -> None:
        """Send a failure command to the model owning its channel (ValueError if none is fitted)."""
        owner = self._owners.get(command.sensor)
        if owner is None:
            raise ValueError(f"this group has no {command.sensor.value} sensor")
        owner.command(command)

    def step(self, truth: GroundTruth) -> SensorFrame:
        return SensorFrame(
            gps=None if self.gps is None else self.gps.step(truth),
            imu=None if self.imu is None else self.imu.step(truth),
            baro=None if self.baro is None else self.baro.step(truth),
            mag=None if self.mag is None else self.mag.step(truth),
            airspeed=None if self.airspeed is None else self.airspeed.step(truth),
            rangefinder=None if self.rangefinder is None else self.rangefinder.step(truth),
        )
