"""A radio compiled for use: one ``RadioSpec`` on one channel.

:class:`Radio` holds what the link budget and the medium need, in SI units and dBm:
the channel's centre frequency, transmit power, antenna, thermal noise floor
(``−174 dBm/Hz + 10·log10(B) + NF``), the modem (curve and frame timing), the hard range,
the queue limit and the fixed latency. Radios are plain frozen data: they pickle, so a
shard in another process builds the same one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imflysim.datalink.modulation import Modem
from imflysim.datalink.propagation import dbm_to_mw, thermal_noise_dbm
from imflysim.schema.datalink import RadioSpec


@dataclass(frozen=True)
class Radio:
    spec: RadioSpec
    channel: int
    frequency_hz: float
    bandwidth_hz: float
    noise_dbm: float
    noise_mw: float
    modem: Modem

    @staticmethod
    def build(spec: RadioSpec, channel: int = 0) -> Radio:
        modem = Modem.build(spec.modulation, spec.frame_overhead_bytes, spec.max_frame_payload_bytes, spec.detect_bytes)
        noise = thermal_noise_dbm(modem.bandwidth_hz, spec.noise_figure_db)
        return Radio(
            spec=spec,
            channel=channel,
            frequency_hz=spec.frequency_hz + channel * spec.channel_spacing_hz,
            bandwidth_hz=modem.bandwidth_hz,
            noise_dbm=noise,
            noise_mw=float(dbm_to_mw(noise)),
            modem=modem,
        )

    @property
    def max_range_m(self) -> float:
        return self.spec.max_range_m

    def units_and_airtime(self, payload_bytes) -> tuple[np.ndarray, np.ndarray]:
        return self.modem.units_and_airtime(payload_bytes)

    def sensitivity_dbm(self, packet_error: float, payload_bytes: int) -> float:
        """Received power at which a ``payload_bytes`` message is lost with ``packet_error``."""
        return self.noise_dbm + self.modem.snr_for_packet_error(packet_error, payload_bytes)
