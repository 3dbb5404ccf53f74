"""The state beacon: what a formation member broadcasts about itself over the data link, a few times a second.

Followers know the others only through these (docs/swarm.md). A beacon carries the
sender's simulated send time, its position in the swarm's common frame (north-east-down
about the scenario origin: the onboard computers agree on it before take-off), its
ground velocity, heading and turn rate, flags, and — in the consensus variant — the
sender's estimate of the formation reference with the time of the leader information it
rests on. Little-endian, fixed layout, 28 bytes (52 with the reference), so a 10 Hz
beacon of every node fits a SiK radio's 64 kbps for a dozen nodes:

=======  ======  ==========================================================
offset   type    field
=======  ======  ==========================================================
0        u8      magic ``0xB7``
1        u8      flags: 1 reference present, 2 sender is the leader, 4 holding (lost its leader)
2        u32     send time, ms of simulated time
6        3×f32   position north, east, down, m (float32: 1 mm at 10 km)
18       3×i16   velocity north, east, down, cm/s
24       i16     heading, 1e-4 rad (−π … π)
26       i16     turn rate, 1e-4 rad/s
28       3×f32   reference position (flag 1)
40       3×i16   reference velocity, cm/s
46       i16     reference heading, 1e-4 rad
48       i16     reference turn rate, 1e-4 rad/s
50       u16     age of the leader information behind the reference, ms (65535: older)
=======  ======  ==========================================================

Quantisation is part of the model (what a real link would carry): 5 mm/s in velocity,
5e-5 rad in angles, 0.5 ms in time.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

MAGIC = 0xB7
_BASE = struct.Struct("<BBI3f3hhh")
_REF = struct.Struct("<3f3hhhH")
BASE_SIZE = _BASE.size
FULL_SIZE = _BASE.size + _REF.size
_ANGLE = 1e-4
_MAX_AGE_MS = 0xFFFF


class BeaconError(ValueError):
    """A payload that claims to be a beacon (its first byte is the magic) but is not a valid one."""


class BeaconFlag(enum.IntFlag):
    REFERENCE = 1
    LEADER = 2
    HOLDING = 4


@dataclass(frozen=True)
class ReferenceEstimate:
    """A formation reference (the reference slot's place and motion) as one node estimates it at ``time_s``."""

    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    heading_rad: float
    turn_rate_radps: float
    time_s: float
    """The instant the values are for (in a beacon: the beacon's send time)."""
    info_time_s: float
    """Simulated time of the leader information this estimate rests on."""


@dataclass(frozen=True)
class StateBeacon:
    time_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    heading_rad: float
    turn_rate_radps: float = 0.0
    leader: bool = False
    holding: bool = False
    reference: ReferenceEstimate | None = None


def _cm(v: float, what: str) -> int:
    x = round(v * 100.0)
    if not -32768 <= x <= 32767:
        raise BeaconError(f"{what} {v} m/s does not fit a beacon (±327 m/s)")
    return x


def _ang(a: float, what: str) -> int:
    x = round(a / _ANGLE)
    if not -32768 <= x <= 32767:
        raise BeaconError(f"{what} {a} does not fit a beacon (±3.27)")
    return x


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def encode(beacon: StateBeacon) -> bytes:
    """The beacon's bytes (raises :class:`BeaconError` for a value that does not fit or is not finite)."""
    values = (
        beacon.time_s,
        *beacon.position_ned_m,
        *beacon.velocity_ned_mps,
        beacon.heading_rad,
        beacon.turn_rate_radps,
    )
    if not all(math.isfinite(v) for v in values):
        raise BeaconError(f"a beacon needs finite values: {beacon}")
    if beacon.time_s < 0 or beacon.time_s * 1000.0 >= 2**32:
        raise BeaconError(f"send time {beacon.time_s} s outside 0 … 49 days")
    flags = BeaconFlag(0)
    if beacon.leader:
        flags |= BeaconFlag.LEADER
    if beacon.holding:
        flags |= BeaconFlag.HOLDING
    if beacon.reference is not None:
        flags |= BeaconFlag.REFERENCE
    vel = [_cm(v, "velocity") for v in beacon.velocity_ned_mps]
    out = _BASE.pack(
        MAGIC,
        int(flags),
        round(beacon.time_s * 1000.0),
        *beacon.position_ned_m,
        *vel,
        _ang(_wrap(beacon.heading_rad), "heading"),
        _ang(beacon.turn_rate_radps, "turn rate"),
    )
    ref = beacon.reference
    if ref is None:
        return out
    ref_values = (*ref.position_ned_m, *ref.velocity_ned_mps, ref.heading_rad, ref.turn_rate_radps, ref.info_time_s)
    if not all(math.isfinite(v) for v in ref_values):
        raise BeaconError(f"a beacon's reference needs finite values: {ref}")
    age_ms = min(_MAX_AGE_MS, max(0, round((beacon.time_s - ref.info_time_s) * 1000.0)))
    return out + _REF.pack(
        *ref.position_ned_m,
        *[_cm(v, "reference velocity") for v in ref.velocity_ned_mps],
        _ang(_wrap(ref.heading_rad), "reference heading"),
        _ang(ref.turn_rate_radps, "reference turn rate"),
        age_ms,
    )


def is_beacon(payload: bytes) -> bool:
    """Whether ``payload`` claims to be a beacon (other messages share the link)."""
    return len(payload) > 0 and payload[0] == MAGIC


def decode(payload: bytes) -> StateBeacon:
    """The beacon in ``payload`` (:class:`BeaconError` saying what is wrong otherwise)."""
    if not is_beacon(payload):
        raise BeaconError(f"not a beacon: first byte {payload[:1].hex() or 'missing'}, expected {MAGIC:02x}")
    if len(payload) not in (BASE_SIZE, FULL_SIZE):
        raise BeaconError(f"a beacon is {BASE_SIZE} or {FULL_SIZE} bytes, not {len(payload)}")
    _, flags, ms, n, e, d, vn, ve, vd, hdg, rate = _BASE.unpack_from(payload)
    flags = BeaconFlag(flags & 7)
    has_ref = bool(flags & BeaconFlag.REFERENCE)
    if has_ref != (len(payload) == FULL_SIZE):
        raise BeaconError(
            f"the reference flag says {'with' if has_ref else 'without'} a reference, "
            f"but the beacon is {len(payload)} bytes"
        )
    if not all(math.isfinite(x) for x in (n, e, d)):
        raise BeaconError("a beacon's position is not finite")
    time_s = ms / 1000.0
    reference = None
    if has_ref:
        rn, re_, rd, rvn, rve, rvd, rh, rr, age = _REF.unpack_from(payload, BASE_SIZE)
        if not all(math.isfinite(x) for x in (rn, re_, rd)):
            raise BeaconError("a beacon's reference position is not finite")
        reference = ReferenceEstimate(
            (rn, re_, rd),
            (rvn / 100.0, rve / 100.0, rvd / 100.0),
            rh * _ANGLE,
            rr * _ANGLE,
            time_s,
            -math.inf if age == _MAX_AGE_MS else time_s - age / 1000.0,
        )
    return StateBeacon(
        time_s,
        (n, e, d),
        (vn / 100.0, ve / 100.0, vd / 100.0),
        hdg * _ANGLE,
        rate * _ANGLE,
        bool(flags & BeaconFlag.LEADER),
        bool(flags & BeaconFlag.HOLDING),
        reference,
    )
