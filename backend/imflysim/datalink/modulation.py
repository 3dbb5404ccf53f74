"""SNR → packet error rate, and airtime, for each modulation (docs/datalink.md, "Curves").

A curve gives the error probability of one *unit* — a bit for GFSK and OFDM, a symbol
for LoRa — against the SNR in the receiver's noise bandwidth; a frame of ``u`` units is
lost with ``PER = 1 − (1 − p)^u`` (independent unit errors, no FEC credit beyond the fit).
Each shape comes from theory; where the theory leaves a gap to a real receiver, the
curve is positioned by a data sheet or the standard:

- **GFSK** (SiK: Si1000/Si4432): binary orthogonal FSK with non-coherent detection,
  ``p_b = ½·exp(−E_b/2N₀)`` (Proakis & Salehi, *Digital Communications*, 5th ed., §4.5-3,
  M = 2), ``E_b/N₀ = SNR · B / R``. With the preset's 9.1 dB noise figure it meets the
  Si4432-B1 data sheet's sensitivity (BER 0.1 %, Table 3) at 2, 40 and 100 kbps within
  0.1 dB: −121, −108 and −104 dBm.
- **LoRa** (SX127x): chirp spread spectrum detected as 2^SF orthogonal signals
  (non-coherent): the symbol error rate by numerical integration of
  ``1 − ∫ Rice(r; a) (1 − e^{−r²/2})^{M−1} dr``, ``a² = 2·E_s/N₀ = 2·SNR·2^SF`` (Proakis &
  Salehi §4.5-3; LoRa as orthogonal signalling: Reynders & Pollin 2016). The SX1276 data
  sheet's demodulator SNR limits (−7.5 dB at SF7 … −20 dB at SF12) fall where this gives
  a symbol error rate of 5e-4 (SF7) to 2e-6 (SF12); no fitted loss. Payload symbols and
  time on air: SX1276 data sheet §4.1.1.6–7 (Semtech AN1200.13).
- **OFDM** (802.11a/g, 20 MHz): the uncoded constellation's bit error rate (BPSK, QPSK,
  16-QAM, 64-QAM, Gray mapping) on the per-subcarrier ``E_s/N₀ = SNR·64/52·0.8`` (52 of
  64 subcarriers carry power; the 0.8 µs guard interval), shifted per rate so that a
  1000-octet frame has PER 10 % at the standard's minimum sensitivity (IEEE 802.11-2016
  Table 17-18, −82 dBm at 6 Mbps … −65 dBm at 54 Mbps) with the standard's assumed 10 dB
  noise figure. The shift stands for the convolutional code's gain less the
  implementation margin. TXTIME per §17.4.3.

Curves are tabulated once per modulation (0.01 dB steps) and looked up with plain
arithmetic (no ``np.interp``: docs/architecture.md on short GIL releases).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from imflysim.datalink.kernels import log_survival_array
from imflysim.schema.datalink import GfskSpec, LoraSpec, ModulationSpec, OfdmSpec

SNR_MIN_DB = -60.0
SNR_MAX_DB = 60.0
SNR_STEP_DB = 0.01
_GRID_DB = np.arange(SNR_MIN_DB, SNR_MAX_DB + SNR_STEP_DB / 2, SNR_STEP_DB)
_LOG_P_FLOOR = math.log(1e-300)

OFDM_REFERENCE_BYTES = 1000
OFDM_REFERENCE_PER = 0.10
OFDM_STANDARD_NOISE_FIGURE_DB = 10.0
# IEEE 802.11-2016 Table 17-18 (20 MHz): rate → (bits per subcarrier, code rate, data bits per symbol,
# minimum sensitivity dBm at PER 10 % for a 1000-octet PSDU).
OFDM_RATES: dict[float, tuple[int, float, int, float]] = {
    6e6: (1, 1 / 2, 24, -82.0),
    9e6: (1, 3 / 4, 36, -81.0),
    12e6: (2, 1 / 2, 48, -79.0),
    18e6: (2, 3 / 4, 72, -77.0),
    24e6: (4, 1 / 2, 96, -74.0),
    36e6: (4, 3 / 4, 144, -70.0),
    48e6: (6, 2 / 3, 192, -66.0),
    54e6: (6, 3 / 4, 216, -65.0),
}
OFDM_BANDWIDTH_HZ = 20e6
_OFDM_SUBCARRIER_GAIN = 64.0 / 52.0 * 0.8
# SX1276 data sheet, Table 13: demodulator SNR limit per spreading factor (dB).
LORA_SNR_LIMIT_DB = {6: -5.0, 7: -7.5, 8: -10.0, 9: -12.5, 10: -15.0, 11: -17.5, 12: -20.0}


class ErrorCurve:
    """Error probability ``p`` of one unit against SNR (dB), tabulated on a 0.01 dB grid as
    ``log p`` and as ``log(1 − p)`` (a frame's survival is ``exp(units · log(1 − p))``)."""

    def __init__(self, log_p: np.ndarray):
        if log_p.shape != _GRID_DB.shape:
            raise ValueError("an error curve is tabulated on the module's SNR grid")
        self.log_p = np.maximum(log_p, _LOG_P_FLOOR)
        self.log_p.flags.writeable = False
        self.log_survival = np.log1p(-np.minimum(np.exp(self.log_p), 1.0 - 1e-16))
        self.log_survival.flags.writeable = False
        self._last = len(self.log_p) - 2
        self._log_p_list = self.log_p.tolist()
        self._log_survival_list = self.log_survival.tolist()

    def log_survival_at(self, snr_db: np.ndarray) -> np.ndarray:
        """``log(1 − p(snr))`` for arrays (interpolated in that form: ``kernels.log_survival``)."""
        snr = np.asarray(snr_db, dtype=float)
        return log_survival_array(self.log_survival, snr.ravel(), SNR_MIN_DB, 1.0 / SNR_STEP_DB).reshape(snr.shape)

    def log_survival_scalar(self, snr_db: float) -> float:
        """:meth:`log_survival_at` of one SNR, in plain Python."""
        x = min(max((snr_db - SNR_MIN_DB) * (1.0 / SNR_STEP_DB), 0.0), self._last + 1.0)
        i = min(int(x), self._last)
        lo = self._log_survival_list[i]
        return lo + (x - i) * (self._log_survival_list[i + 1] - lo)

    def frame_error(self, snr_db: np.ndarray, units: np.ndarray) -> np.ndarray:
        """``1 − (1 − p(snr))^units`` for arrays."""
        return -np.expm1(units * self.log_survival_at(snr_db))

    def unit_error_scalar(self, snr_db: float) -> float:
        x = (snr_db - SNR_MIN_DB) / SNR_STEP_DB
        if x <= 0.0:
            return math.exp(self._log_p_list[0])
        if x >= self._last + 1:
            return math.exp(self._log_p_list[-1])
        i = int(x)
        lo = self._log_p_list[i]
        return math.exp(lo + (x - i) * (self._log_p_list[i + 1] - lo))


def _q(x: np.ndarray) -> np.ndarray:
    erfc = np.frompyfunc(math.erfc, 1, 1)
    return 0.5 * np.asarray(erfc(np.asarray(x, dtype=float) / math.sqrt(2.0)), dtype=float)


def _log(p: np.ndarray) -> np.ndarray:
    return np.log(np.maximum(p, 1e-300))


@functools.cache
def _gfsk_curve(bandwidth_over_rate: float) -> ErrorCurve:
    eb_n0 = np.power(10.0, _GRID_DB / 10.0) * bandwidth_over_rate
    return ErrorCurve(math.log(0.5) - eb_n0 / 2.0)


def _log_i0(x: np.ndarray) -> np.ndarray:
    """log of the modified Bessel function I0: numpy's below 30, the asymptotic series above."""
    x = np.asarray(x, dtype=float)
    small = x < 30.0
    out = np.empty_like(x)
    out[small] = np.log(np.i0(x[small]))
    xl = x[~small]
    inv = 1.0 / (8.0 * xl)
    out[~small] = xl - 0.5 * np.log(2.0 * math.pi * xl) + np.log1p(inv * (1.0 + inv * (4.5 + inv * 37.5)))
    return out


def orthogonal_noncoherent_ser(m: int, es_n0) -> np.ndarray:
    """Symbol error rate of M orthogonal signals with non-coherent detection at ``E_s/N₀``
    (an array of them): one minus the probability that the signal's Rician envelope beats
    the M − 1 Rayleigh envelopes, integrated on 2001 points about the Rician peak."""
    a = np.sqrt(2.0 * np.atleast_1d(np.asarray(es_n0, dtype=float)))[:, None]
    r = np.maximum(a + np.linspace(-10.0, 10.0, 2001)[None, :], 1e-3)
    log_pdf = np.log(r) - (r * r + a * a) / 2.0 + _log_i0(a * r)
    log_correct = (m - 1) * np.log1p(-np.exp(-r * r / 2.0))
    correct = np.trapezoid(np.exp(log_pdf + log_correct), r, axis=1)
    return np.clip(1.0 - correct, 0.0, 1.0 - 1.0 / m)


@functools.cache
def _lora_curve(spreading_factor: int) -> ErrorCurve:
    m = 2**spreading_factor
    coarse_db = np.arange(-45.0, 0.0 + 1e-9, 0.2)
    log_ser = _log(orthogonal_noncoherent_ser(m, m * np.power(10.0, coarse_db / 10.0)))
    # resampled once onto the common grid; below the range: chance (1 − 1/M); above: the last slope
    log_p = np.interp(_GRID_DB, coarse_db, log_ser)
    slope = (log_ser[-1] - log_ser[-2]) / (coarse_db[-1] - coarse_db[-2])
    above = _GRID_DB > coarse_db[-1]
    log_p[above] = log_ser[-1] + slope * (_GRID_DB[above] - coarse_db[-1])
    log_p[_GRID_DB < coarse_db[0]] = math.log(1.0 - 1.0 / m)
    return ErrorCurve(log_p)


def _qam_ber(bits_per_symbol: int, es_n0: np.ndarray) -> np.ndarray:
    if bits_per_symbol == 1:
        return _q(np.sqrt(2.0 * es_n0))
    m = 2**bits_per_symbol
    return (4.0 / bits_per_symbol) * (1.0 - 1.0 / math.sqrt(m)) * _q(np.sqrt(3.0 * es_n0 / (m - 1)))


@functools.cache
def ofdm_alignment_db(data_rate_bps: float) -> float:
    """The shift (dB) that puts the uncoded curve of a rate on the standard's sensitivity point."""
    bits, _, _, sensitivity_dbm = OFDM_RATES[data_rate_bps]
    noise_dbm = -174.0 + 10.0 * math.log10(OFDM_BANDWIDTH_HZ) + OFDM_STANDARD_NOISE_FIGURE_DB
    reference_snr_db = sensitivity_dbm - noise_dbm
    target_ber = -math.expm1(math.log1p(-OFDM_REFERENCE_PER) / (8 * OFDM_REFERENCE_BYTES))
    lo, hi = -20.0, 60.0  # bisection on the uncoded curve's SNR for the target BER
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        ber = float(_qam_ber(bits, np.array([10.0 ** (mid / 10.0) * _OFDM_SUBCARRIER_GAIN]))[0])
        lo, hi = (mid, hi) if ber > target_ber else (lo, mid)
    return 0.5 * (lo + hi) - reference_snr_db


@functools.cache
def _ofdm_curve(data_rate_bps: float) -> ErrorCurve:
    bits = OFDM_RATES[data_rate_bps][0]
    shifted_db = _GRID_DB + ofdm_alignment_db(data_rate_bps)
    es_n0 = np.power(10.0, shifted_db / 10.0) * _OFDM_SUBCARRIER_GAIN
    return ErrorCurve(_log(_qam_ber(bits, es_n0)))


def lora_payload_symbols(spec: LoraSpec, payload_bytes: np.ndarray) -> np.ndarray:
    """Payload symbols (with the 8 header symbols) of LoRa packets: SX1276 data sheet §4.1.1.7."""
    sf = spec.spreading_factor
    low_rate_optimize = 1 if (2**sf) / spec.bandwidth_hz > 0.016 else 0
    implicit = 0 if spec.explicit_header else 1
    numerator = 8 * np.asarray(payload_bytes) - 4 * sf + 28 + 16 * int(spec.crc) - 20 * implicit
    blocks = np.ceil(np.maximum(numerator, 0) / (4 * (sf - 2 * low_rate_optimize)))
    return 8 + blocks * (spec.coding_rate + 4)


@dataclass(frozen=True)
class Modem:
    """A modulation compiled for use: its curve, noise bandwidth and frame timing."""

    spec: ModulationSpec
    curve: ErrorCurve
    bandwidth_hz: float
    frame_overhead_bytes: int
    max_frame_payload_bytes: int
    detect_bytes: int

    @staticmethod
    def build(
        spec: ModulationSpec, frame_overhead_bytes: int, max_frame_payload_bytes: int, detect_bytes: int
    ) -> Modem:
        if isinstance(spec, GfskSpec):
            curve, bandwidth = _gfsk_curve(spec.bandwidth_hz / spec.data_rate_bps), spec.bandwidth_hz
        elif isinstance(spec, LoraSpec):
            curve, bandwidth = _lora_curve(spec.spreading_factor), spec.bandwidth_hz
        elif isinstance(spec, OfdmSpec):
            curve, bandwidth = _ofdm_curve(spec.data_rate_bps), OFDM_BANDWIDTH_HZ
        else:  # pragma: no cover - the schema admits only the three
            raise TypeError(f"no modem for {spec!r}")
        return Modem(spec, curve, bandwidth, frame_overhead_bytes, max_frame_payload_bytes, detect_bytes)

    def _frames(self, payload_bytes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whole frames and the size of the last, partial frame (0: none) of each message."""
        size = np.asarray(payload_bytes, dtype=np.int64)
        full, rest = np.divmod(size, self.max_frame_payload_bytes)
        rest = np.where(size == 0, -1, rest)  # an empty message is one empty frame (marked −1)
        return full, rest

    def _frame_units_and_airtime(self, frame_bytes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spec = self.spec
        if isinstance(spec, LoraSpec):
            symbols = lora_payload_symbols(spec, frame_bytes)
            symbol_s = 2**spec.spreading_factor / spec.bandwidth_hz
            return symbols, (spec.preamble_symbols + 4.25 + symbols) * symbol_s
        bits = 8.0 * (np.asarray(frame_bytes) + self.frame_overhead_bytes)
        if isinstance(spec, GfskSpec):
            return bits, bits / spec.data_rate_bps
        n_dbps = OFDM_RATES[spec.data_rate_bps][2]
        symbols = np.ceil((16.0 + bits + 6.0) / n_dbps)
        extension = 6e-6 if spec.erp_signal_extension else 0.0
        return bits, 20e-6 + 4e-6 * symbols + extension

    def units_and_airtime(self, payload_bytes) -> tuple[np.ndarray, np.ndarray]:
        """Error units (bits or symbols) and seconds on the air of messages of ``payload_bytes``."""
        full, rest = self._frames(payload_bytes)
        u_full, t_full = self._frame_units_and_airtime(np.full(np.shape(full), self.max_frame_payload_bytes))
        u_rest, t_rest = self._frame_units_and_airtime(np.maximum(rest, 0))
        has_rest = rest != 0
        return full * u_full + has_rest * u_rest, full * t_full + has_rest * t_rest

    def units_and_airtime_scalar(self, payload_bytes: int) -> tuple[float, float]:
        """:meth:`units_and_airtime` of one message in plain Python (the per-datagram path)."""
        full, rest = divmod(int(payload_bytes), self.max_frame_payload_bytes)
        units = airtime = 0.0
        for count, frame in ((full, self.max_frame_payload_bytes), (1 if rest or payload_bytes == 0 else 0, rest)):
            if count:
                u, t = self._frame_scalar(frame)
                units += count * u
                airtime += count * t
        return units, airtime

    def _frame_scalar(self, frame_bytes: int) -> tuple[float, float]:
        spec = self.spec
        if isinstance(spec, LoraSpec):
            sf = spec.spreading_factor
            low_rate_optimize = 1 if (2**sf) / spec.bandwidth_hz > 0.016 else 0
            numerator = 8 * frame_bytes - 4 * sf + 28 + 16 * int(spec.crc) - 20 * (0 if spec.explicit_header else 1)
            symbols = 8 + math.ceil(max(numerator, 0) / (4 * (sf - 2 * low_rate_optimize))) * (spec.coding_rate + 4)
            return float(symbols), (spec.preamble_symbols + 4.25 + symbols) * (2**sf / spec.bandwidth_hz)
        bits = 8.0 * (frame_bytes + self.frame_overhead_bytes)
        if isinstance(spec, GfskSpec):
            return bits, bits / spec.data_rate_bps
        symbols = math.ceil((16.0 + bits + 6.0) / OFDM_RATES[spec.data_rate_bps][2])
        return bits, 20e-6 + 4e-6 * symbols + (6e-6 if spec.erp_signal_extension else 0.0)

    def detect_units(self) -> float:
        """Units a receiver must get right to see a frame at all (its sync word)."""
        if isinstance(self.spec, LoraSpec):
            return 0.0
        return 8.0 * self.detect_bytes

    def packet_error(self, snr_db: np.ndarray, units: np.ndarray) -> np.ndarray:
        return self.curve.frame_error(snr_db, units)

    def snr_for_packet_error(self, per: float, payload_bytes: int) -> float:
        """The SNR (dB) at which a message of ``payload_bytes`` is lost with probability ``per``."""
        units = float(self.units_and_airtime(np.array([payload_bytes]))[0][0])
        lo, hi = SNR_MIN_DB, SNR_MAX_DB
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if -math.expm1(units * self.curve.log_survival_scalar(mid)) > per:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)
