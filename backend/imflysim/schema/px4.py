"""Which autopilot flies a node group, and the ``px4:`` block of a group flown by real PX4.

``groups[i].autopilot`` is ``builtin`` (the IMFlySim autopilot; ``true`` means the same),
``px4`` (PX4 firmware in the loop through its simulator interface, docs/px4.md) or
``none`` (bare JSBSim; ``false`` means the same). A ``px4`` group's ``px4:`` block says
which PX4 airframe the firmware runs, whether ``imflysim serve`` starts the PX4
instances itself (``build_dir``) or waits for instances the user starts, the
lockstep timeouts, and an optional RC transmitter (``rc:``) whose channels the
simulator sends PX4 as RC_CHANNELS.
"""

from __future__ import annotations

import enum

from pydantic import Field, field_validator, model_validator

from imflysim.schema.base import Strict


class AutopilotKind(enum.StrEnum):
    BUILTIN = "builtin"
    PX4 = "px4"
    NONE = "none"

    @classmethod
    def parse(cls, value: object) -> object:
        """``true``/``false`` (the older boolean field) → ``builtin``/``none``; anything else unchanged."""
        if value is True:
            return cls.BUILTIN
        if value is False:
            return cls.NONE
        return value


RC_CHANNELS_MAX = 18
"""RC_CHANNELS carries 18 channels (MAVLink common); PX4's ``input_rc`` takes the first 18."""
RC_PULSE_MIN_US, RC_PULSE_MAX_US = 800, 2200
"""The pulse widths accepted, µs (PX4's RC calibration spans about 1000–2000; RCn_MIN/MAX default 1000/2000)."""


class Px4RcSpec(Strict):
    """An RC transmitter for a PX4 node: the channels the simulator sends PX4 as RC_CHANNELS on its simulator
    link (PX4's ``simulator_mavlink`` publishes them as ``input_rc``), at ``rate_hz`` of the node's clock.

    PX4 maps channels to sticks and switches with its own ``RC_MAP_*`` parameters (unset in SITL), and takes
    RC only when ``COM_RC_IN_MODE`` allows it; set both in PX4 (docs/px4.md). ``PUT /api/nodes/{id}/rc`` moves
    the sticks while the simulation runs."""

    channels: list[int] = Field(min_length=1, max_length=RC_CHANNELS_MAX)
    """Pulse widths in µs, channel 1 first."""
    rate_hz: float = Field(50.0, gt=0.0, le=500.0)
    rssi: int = Field(255, ge=0, le=255)
    """RC_CHANNELS ``rssi`` (0–254; 255: unknown, as PX4 reads it)."""

    @field_validator("channels")
    @classmethod
    def _pulses(cls, v: list[int]) -> list[int]:
        bad = [f"channel {k + 1}: {us}" for k, us in enumerate(v) if not RC_PULSE_MIN_US <= us <= RC_PULSE_MAX_US]
        if bad:
            raise ValueError(f"RC pulse widths are {RC_PULSE_MIN_US}..{RC_PULSE_MAX_US} µs; got {', '.join(bad)}")
        return v


class Px4Spec(Strict):
    """How the PX4 instances of a ``px4`` group are run and watched (docs/px4.md)."""

    build_dir: str | None = None
    """A PX4 SITL build folder (``PX4-Autopilot/build/px4_sitl_default``, holding ``bin/px4`` and
    ``etc/``): ``imflysim serve`` starts one instance per node. ``null``: wait for instances the user
    starts (``PX4_SIM_MODEL=… bin/px4 -i N``)."""
    airframe: int = Field(10016, ge=1, le=99_999)
    """PX4 airframe (``SYS_AUTOSTART``): it fixes PX4's output order, which the simulator maps to the
    JSBSim model's actuators (``px4sim/airframes.yaml`` lists the supported ones)."""
    tcp_port_base: int = Field(4560, ge=1024, le=65_000)
    """Node ``i`` listens on TCP ``tcp_port_base + i`` (PX4 instance ``i`` connects to 4560 + i)."""
    bind_host: str = "127.0.0.1"
    """Address the simulator listens on (``0.0.0.0`` for PX4 on another machine, ``PX4_SIM_HOST_ADDR``)."""
    serial_port: str | None = None
    """HITL: the serial device of a Pixhawk running PX4 with ``SYS_HITL`` = 1 (``/dev/ttyACM0``); the same
    messages go over it instead of TCP. Needs ``link: hil`` and a group of one node; no ``build_dir``."""
    serial_baud: int = Field(921_600, ge=9600, le=3_000_000)
    stall_report_s: float = Field(0.5, gt=0.0, le=60.0)
    """Wall time without HIL_ACTUATOR_CONTROLS after which a lockstepped node is reported stalled."""
    lost_timeout_s: float = Field(5.0, gt=0.0, le=600.0)
    """Wall time without HIL_ACTUATOR_CONTROLS after which the node is marked lost (the swarm goes on)."""
    rc: Px4RcSpec | None = None
    """An RC transmitter whose channels go to PX4 as RC_CHANNELS (none: PX4 gets no RC, as in PX4 SITL)."""

    @field_validator("build_dir")
    @classmethod
    def _not_blank(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("build_dir is blank: give a PX4 build folder, or leave it out to wait for PX4")
        return v

    @model_validator(mode="after")
    def _stall_before_lost(self) -> Px4Spec:
        if self.serial_port is not None and self.build_dir is not None:
            raise ValueError(
                "serial_port (HITL: PX4 runs on the flight controller) and build_dir (SITL) exclude each other"
            )
        if self.stall_report_s >= self.lost_timeout_s:
            raise ValueError(
                f"stall_report_s ({self.stall_report_s}) must be below lost_timeout_s ({self.lost_timeout_s})"
            )
        return self
