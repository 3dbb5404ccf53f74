"""HITL: one PX4 flight controller's link over a serial port instead of TCP.

A Pixhawk running PX4 with ``SYS_HITL`` = 1 takes the same simulator messages
(HIL_SENSOR, HIL_GPS, …) over its USB or telemetry serial port and answers with
HIL_ACTUATOR_CONTROLS, as it does for jMAVSim's ``-serial`` mode. There is no connect
step: the link counts as connected as soon as the port is open. The flight controller
runs on its own clock (no lockstep flag), so its node runs free, paced by the simulation
(run HITL at speed 1). Everything else — parsing, refusals, the airframe mapping — is
:class:`~imflysim.px4sim.link.Px4Link`'s.
"""

from __future__ import annotations

import logging

import serial

from imflysim.px4sim.link import LinkPhase, Px4Link

log = logging.getLogger(__name__)


class Px4SerialLink(Px4Link):
    """The simulator end of a flight controller's serial port."""

    def __init__(self, node_id: str, system_id: int, device: str, baud: int, used_channels: tuple[int, ...]):
        super().__init__(node_id, system_id, "", 0, used_channels)
        self.device = device
        self.baud = baud

    @property
    def where(self) -> str:
        return f"serial {self.device}"

    def open(self) -> None:
        try:
            port = serial.Serial(self.device, self.baud, timeout=0, write_timeout=2.0)
        except (serial.SerialException, OSError) as exc:
            raise OSError(
                f"PX4 node {self.node_id}: cannot open serial port {self.device} at {self.baud} baud ({exc})"
            ) from None
        self.conn = port
        self.phase = LinkPhase.STARTING
        log.info("PX4 node %s: HITL on serial %s at %d baud", self.node_id, self.device, self.baud)

    def try_accept(self) -> bool:
        return False

    def send(self, messages) -> None:
        if self.conn is None:
            return
        data = b"".join(m.pack(self.mav) for m in messages)
        try:
            self.conn.write(data)
        except (serial.SerialException, OSError) as exc:
            self.lose(f"the serial port failed while sending ({exc})")

    def receive(self) -> None:
        if self.conn is None:
            return
        try:
            data = self.conn.read(self.conn.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self.lose(f"the serial port failed ({exc})")
            return
        if data:
            self.feed(data)
