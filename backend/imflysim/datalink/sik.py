"""A SiK radio's link-quality figures: what it puts in MAVLink ``RADIO_STATUS`` (id 109).

Checked against the SiK firmware (ArduPilot/SiK, ``Firmware/radio``):
- ``rssi`` — ``statistics.average_rssi``: the Si1000/Si443x RSSI register of each
  received packet, filtered ``avg = (rssi + 7·avg) / 8`` in integer arithmetic
  (``tdm.c``). The radios of a pair exchange packets every TDM round, user data or not,
  so the model runs the filter once per ground-link update while the link is up. The
  register reads about 1.9 counts per dB: ``dBm ≈ rssi/1.9 − 127`` (ArduPilot wiki,
  *SiK Radio — Advanced Configuration*; QGroundControl converts with exactly this for a
  radio whose MAVLink ids are ``'3'``/``'D'``, clamped to −120…0 dBm).
- ``noise`` — ``statistics.average_noise``: the register on an idle channel,
  ``avg = (rssi + 3·avg) / 4``.
- ``remrssi``, ``remnoise`` — the other radio's two figures, carried in its packets (so
  they go stale when nothing arrives).
- ``txbuf`` — ``serial_read_space()``: free space of the serial buffer the radio sends
  from, in percent, ``100·(space/8) / (size/8)`` (integer; 1850 bytes on Si1000 boards).
- ``rxerrors`` — packets seen (sync word) but failing their CRC, saturating at 0xFFFF.
- ``fixed`` — packets repaired by Golay ECC; 0 with SiK's default ``ECC=0``.

The radio sends it with system id ``'3'`` (51) and component id ``'D'`` (68) whenever it
has seen a heartbeat on its serial port (about 1 Hz). With no packets for a second we
report the noise reading as ``rssi``, as a radio that hears only the channel.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

SIK_SYSTEM_ID = ord("3")
SIK_COMPONENT_ID = ord("D")
RSSI_COUNTS_PER_DB = 1.9
RSSI_OFFSET_DBM = -127.0
_SATURATE = 0xFFFF
_STALE_S = 1.0


class RadioSide(enum.IntEnum):
    AIR = 0
    """The node's radio (its RADIO_STATUS goes to the autopilot)."""
    GROUND = 1
    """The station's radio paired with the node (its RADIO_STATUS goes to the ground station software)."""


def rssi_register(power_dbm: float) -> int:
    """The Si1000 RSSI register for a received power (0…255)."""
    return int(min(max(round(RSSI_COUNTS_PER_DB * (power_dbm - RSSI_OFFSET_DBM)), 0), 255))


def rssi_register_array(power_dbm: np.ndarray) -> np.ndarray:
    """:func:`rssi_register` of many powers."""
    return np.clip(np.round(RSSI_COUNTS_PER_DB * (np.asarray(power_dbm) - RSSI_OFFSET_DBM)), 0, 255).astype(np.int64)


def noise_average(average: np.ndarray, reading: np.ndarray) -> np.ndarray:
    """``statistics.average_noise`` after one idle-channel reading: ``(rssi + 3·avg) / 4`` in integers."""
    return (np.asarray(reading) + 3 * np.asarray(average)) // 4


def register_dbm(register: int) -> float:
    """The power a register value stands for (the inverse of :func:`rssi_register`)."""
    return register / RSSI_COUNTS_PER_DB + RSSI_OFFSET_DBM


def txbuf_percent(used_bytes: int, size_bytes: int) -> int:
    """SiK's ``serial_read_space()``: free buffer space in percent, in its integer arithmetic."""
    space = max(size_bytes - used_bytes, 0)
    return (100 * (space // 8)) // max(size_bytes // 8, 1)


@dataclass(frozen=True)
class RadioStatus:
    """The fields of MAVLink RADIO_STATUS as one SiK radio reports them."""

    rssi: int
    remrssi: int
    txbuf: int
    noise: int
    remnoise: int
    rxerrors: int
    fixed: int


@dataclass(frozen=True)
class SikFigures:
    """The SiK filters of the radios at one end of many nodes' links after one ground-link update (per
    node): what every copy of the link reports RADIO_STATUS from. Receive errors are counted where the
    datagrams are decided, so they are not here."""

    average_rssi: tuple[int, ...]
    average_noise: tuple[int, ...]
    remote_rssi: tuple[int, ...]
    remote_noise: tuple[int, ...]
    last_heard_s: tuple[float, ...]

    def part(self, lo: int, hi: int) -> SikFigures:
        return SikFigures(*(column[lo:hi] for column in vars(self).values()))

    @staticmethod
    def join(parts: list[SikFigures]) -> SikFigures:
        return SikFigures(*(sum((vars(p)[name] for p in parts), ()) for name in vars(parts[0])))

    def status(self, i: int, txbuf: int, rxerrors: int, fixed: int, time_s: float) -> RadioStatus:
        """RADIO_STATUS of radio ``i`` at ``time_s``; after a second without packets it hears only
        the channel, so ``rssi`` reads the noise."""
        noise = self.average_noise[i]
        stale = time_s - self.last_heard_s[i] > _STALE_S
        return RadioStatus(
            rssi=noise if stale else self.average_rssi[i],
            remrssi=self.remote_rssi[i],
            txbuf=txbuf,
            noise=noise,
            remnoise=self.remote_noise[i],
            rxerrors=rxerrors,
            fixed=fixed,
        )


class SikRadios:
    """The SiK figures of the radios at one end (air or ground) of many nodes' links, as arrays.

    SiK's two radios exchange packets every TDM round whether or not there is user data,
    so each keeps hearing the other while the link holds: :meth:`hear` runs the RSSI filter
    once per ground-link update for the links that are up, and each end learns the other's
    figures then (:meth:`figures`: frozen, what RADIO_STATUS is read from). Receive errors count per
    datagram (:meth:`corrupted`), in the copy that decides them."""

    def __init__(self, noise_register: np.ndarray):
        n = len(noise_register)
        self.average_rssi = np.zeros(n, dtype=np.int64)
        self.average_noise = np.asarray(noise_register, dtype=np.int64).copy()
        self.remote_rssi = np.zeros(n, dtype=np.int64)
        self.remote_noise = np.zeros(n, dtype=np.int64)
        self.last_heard_s = np.full(n, -np.inf)
        self.rx_errors = [0] * n
        self.corrected_packets = [0] * n

    def hear(self, rows: np.ndarray, register: np.ndarray, time_s: float) -> None:
        """Packets heard on ``rows`` with RSSI ``register``: ``(rssi + 7·avg)/8`` in integers (``tdm.c``)."""
        self.average_rssi[rows] = (register + 7 * self.average_rssi[rows]) // 8
        self.last_heard_s[rows] = time_s

    def sample_noise(self, rows: np.ndarray, reading: np.ndarray) -> None:
        self.average_noise[rows] = noise_average(self.average_noise[rows], reading)

    def learn_remote(self, rows: np.ndarray, other: SikRadios) -> None:
        """The other end's figures, as its packets carry them (they go stale when none arrive)."""
        self.remote_rssi[rows] = other.average_rssi[rows]
        self.remote_noise[rows] = other.average_noise[rows]

    def corrupted(self, i: int) -> None:
        """A packet seen (its sync word) whose CRC failed."""
        self.rx_errors[i] = min(self.rx_errors[i] + 1, _SATURATE)

    def figures(self) -> SikFigures:
        """The filters now, frozen (the ground link's state carries them to every copy)."""
        return SikFigures(
            tuple(self.average_rssi.tolist()),
            tuple(self.average_noise.tolist()),
            tuple(self.remote_rssi.tolist()),
            tuple(self.remote_noise.tolist()),
            tuple(self.last_heard_s.tolist()),
        )
