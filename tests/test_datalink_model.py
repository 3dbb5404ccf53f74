"""The radio model's pieces against their sources: path loss, antennas, diffraction, the
SNR → error curves and airtime of each modulation, SiK's TDM timing and RADIO_STATUS scaling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imflysim.datalink import spatial
from imflysim.datalink.modulation import LORA_SNR_LIMIT_DB, OFDM_RATES, Modem, orthogonal_noncoherent_ser
from imflysim.datalink.propagation import (
    antenna_gain_dbi,
    free_space_loss_db,
    knife_edge_loss_db,
    log_distance_loss_db,
    thermal_noise_dbm,
    two_ray_loss_db,
)
from imflysim.datalink.radio import Radio
from imflysim.datalink.randomness import correlated_normal_array, normal_array, uniform_array
from imflysim.datalink.sik import register_dbm, rssi_register, rssi_register_array, txbuf_percent
from imflysim.schema.datalink import (
    AntennaPattern,
    AntennaSpec,
    GfskSpec,
    LoraSpec,
    OfdmSpec,
    RadioPreset,
    radio,
    sik_tdm_timing,
)


def _snr_for_unit_error(modem: Modem, p: float) -> float:
    lo, hi = -60.0, 60.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if modem.curve.unit_error_scalar(mid) > p else (lo, mid)
    return (lo + hi) / 2


def test_free_space_and_log_distance_loss():
    # FSPL(1 km, 2.4 GHz) = 20·log10(4π·1000·2.4e9/c) = 100.05 dB
    assert free_space_loss_db(np.array([1000.0]), 2.4e9)[0] == pytest.approx(100.05, abs=0.01)
    assert free_space_loss_db(np.array([2000.0]), 2.4e9)[0] - free_space_loss_db(np.array([1000.0]), 2.4e9)[
        0
    ] == pytest.approx(6.02, abs=0.01)
    d = np.array([10.0, 100.0, 1000.0])
    loss = log_distance_loss_db(d, 915e6, 3.0, 10.0)
    assert loss[0] == pytest.approx(free_space_loss_db(np.array([10.0]), 915e6)[0])
    assert np.diff(loss) == pytest.approx([30.0, 30.0])


def test_two_ray_falls_as_the_fourth_power_far_out_and_oscillates_close_in():
    ht, hr = 2.0, 100.0
    far = np.array([40_000.0, 80_000.0])
    loss = two_ray_loss_db(far, np.full(2, ht), np.full(2, hr), 915e6)
    assert loss[1] - loss[0] == pytest.approx(12.04, abs=0.1)  # 40·log10(2)
    assert loss[0] == pytest.approx(40 * math.log10(far[0]) - 20 * math.log10(ht * hr), abs=0.2)
    near = np.linspace(200.0, 2000.0, 400)
    oscillation = two_ray_loss_db(near, np.full(400, ht), np.full(400, hr), 915e6) - free_space_loss_db(near, 915e6)
    assert oscillation.min() < -5.0 and oscillation.max() > 5.0  # nulls and up to +6 dB gains about free space


def test_antenna_patterns():
    dipole = AntennaSpec(gain_dbi=2.15, pattern=AntennaPattern.DIPOLE)
    horizon = antenna_gain_dbi(dipole, np.array([1.0]), np.array([0.0]), np.array([0.0]))[0]
    overhead = antenna_gain_dbi(dipole, np.array([0.0]), np.array([0.0]), np.array([-1.0]))[0]
    assert horizon == pytest.approx(2.15) and overhead == pytest.approx(2.15 - 20.0)
    # half-wave dipole at 45° elevation: [cos(π/2·sin45°)/cos45°]² = 0.394 → −4.04 dB
    at45 = antenna_gain_dbi(dipole, np.array([1.0]), np.array([0.0]), np.array([-1.0]))[0]
    e = math.radians(45.0)
    assert at45 - 2.15 == pytest.approx(20 * math.log10(math.cos(math.pi / 2 * math.sin(e)) / math.cos(e)), abs=1e-9)
    sector = AntennaSpec(gain_dbi=14.0, pattern=AntennaPattern.SECTOR, azimuth_deg=90.0, beamwidth_deg=60.0)
    east, half, behind = (
        antenna_gain_dbi(sector, np.array([n]), np.array([e]), np.array([0.0]))[0]
        for n, e in ((0.0, 1.0), (math.cos(math.radians(60)), math.sin(math.radians(60))), (0.0, -1.0))
    )
    assert east == pytest.approx(14.0)
    assert half == pytest.approx(14.0 - 3.0, abs=1e-6)  # 12·(30/60)² = 3 dB at half the beamwidth off boresight
    assert behind == pytest.approx(14.0 - 25.0)


def test_knife_edge_follows_itu_p526():
    assert knife_edge_loss_db(np.array([0.0]))[0] == pytest.approx(6.03, abs=0.01)  # a grazing edge: ≈ 6 dB
    assert knife_edge_loss_db(np.array([-0.78, -2.0]))[:] == pytest.approx([0.0, 0.0])
    assert knife_edge_loss_db(np.array([1.0]))[0] == pytest.approx(13.9, abs=0.1)
    assert knife_edge_loss_db(np.array([2.4]))[0] == pytest.approx(20.5, abs=0.2)


def test_the_sik_curve_meets_the_si4432_data_sheet():
    # Si4430/31/32-B1 Table 3: sensitivity at BER 0.1 %, GFSK: 2 kbps −121, 40 kbps −108, 100 kbps −104 dBm
    sik = radio(RadioPreset.SIK_915)
    for rate, sensitivity_dbm in ((2_000.0, -121.0), (40_000.0, -108.0), (100_000.0, -104.0)):
        modem = Modem.build(GfskSpec(data_rate_bps=rate, bandwidth_hz=rate), 14, 250, 2)
        at = thermal_noise_dbm(rate, sik.noise_figure_db) + _snr_for_unit_error(modem, 1e-3)
        assert at == pytest.approx(sensitivity_dbm, abs=0.5), rate


def test_the_lora_curve_against_theory_and_the_sx1276_limits():
    # the quadrature reduces to the closed form for M = 2 (binary FSK, non-coherent)
    for es_n0 in (2.0, 8.0, 14.0):
        assert orthogonal_noncoherent_ser(2, es_n0)[0] == pytest.approx(0.5 * math.exp(-es_n0 / 2), rel=1e-4)
    for sf, limit_db in LORA_SNR_LIMIT_DB.items():
        if sf == 6:
            continue
        modem = Modem.build(LoraSpec(spreading_factor=sf), 0, 255, 0)
        ser = modem.curve.unit_error_scalar(limit_db)
        assert 1e-6 < ser < 1e-3, (sf, ser)  # the data sheet's demodulator limit sits on the waterfall's foot
        assert modem.curve.unit_error_scalar(limit_db - 6.0) > 0.05  # and 6 dB below it the link is gone
    # the preset: −174 + 10·log10(125 kHz) + 6 dB − 12.5 dB = −129.5 dBm, the SX1276's SF9 sensitivity (−129)
    lora = Radio.build(radio(RadioPreset.LORA_868))
    assert lora.noise_dbm + LORA_SNR_LIMIT_DB[9] == pytest.approx(-129.5, abs=0.1)


def test_the_ofdm_curves_sit_on_the_80211_sensitivity_table():
    for rate, (_, _, _, sensitivity_dbm) in OFDM_RATES.items():
        r = Radio.build(radio(RadioPreset.WIFI_MESH_2G4, modulation={"data_rate_bps": rate}))
        payload = 1000 - r.spec.frame_overhead_bytes  # a 1000-octet PSDU
        assert r.sensitivity_dbm(0.10, payload) == pytest.approx(sensitivity_dbm, abs=0.05), rate
    six = Radio.build(radio(RadioPreset.WIFI_MESH_2G4))
    waterfall = six.sensitivity_dbm(0.01, 936) - six.sensitivity_dbm(0.9, 936)
    assert 1.5 < waterfall < 4.0  # 90 % → 1 % PER in a few dB, as coded OFDM


def test_airtime_of_each_modulation():
    # LoRa SF9 / 125 kHz / CR 4/5, explicit header, CRC, 8-symbol preamble, 20 bytes: 33 payload
    # symbols, 185.3 ms (Semtech's LoRa calculator gives the same)
    lora = Modem.build(LoraSpec(spreading_factor=9), 0, 255, 0)
    units, airtime = lora.units_and_airtime(np.array([20]))
    assert units[0] == 33 and airtime[0] == pytest.approx(0.185344, abs=1e-6)
    # SF12 at 125 kHz turns on low-data-rate optimisation: 51 bytes take 2.466 s
    sf12 = Modem.build(LoraSpec(spreading_factor=12), 0, 255, 0)
    assert sf12.units_and_airtime(np.array([51]))[1][0] == pytest.approx(2.465792, abs=1e-6)
    # 802.11g at 6 Mbps: 100 bytes + 64 of headers: 20 µs preamble+SIGNAL, 56 symbols of 4 µs, 6 µs extension
    ofdm = Modem.build(OfdmSpec(), 64, 1472, 0)
    assert ofdm.units_and_airtime(np.array([100]))[1][0] == pytest.approx(250e-6)
    # SiK at 64 kbps: (100 + 14) bytes × 8 / 64 kbps; 600 bytes go as three frames (250 + 250 + 100)
    sik = Modem.build(GfskSpec(), 14, 250, 2)
    assert sik.units_and_airtime(np.array([100]))[1][0] == pytest.approx(114 * 8 / 64_000)
    assert sik.units_and_airtime(np.array([600]))[0][0] == pytest.approx((600 + 3 * 14) * 8)
    for modem in (lora, sf12, ofdm, sik):
        for size in (0, 1, 37, 250, 251, 700):
            vector = modem.units_and_airtime(np.array([size]))
            assert modem.units_and_airtime_scalar(size) == pytest.approx((vector[0][0], vector[1][0]))


def test_a_frames_error_is_its_units_errors_compounded():
    curve = Modem.build(GfskSpec(), 14, 250, 2).curve
    snr = np.array([5.0, 9.0, 12.0, 40.0])
    p = np.array([curve.unit_error_scalar(x) for x in snr])
    assert curve.frame_error(snr, np.full(4, 912.0)) == pytest.approx(1 - (1 - p) ** 912, rel=1e-6, abs=1e-15)
    assert curve.frame_error(np.array([60.0]), np.array([8000.0]))[0] < 1e-290  # a perfect link
    assert curve.frame_error(np.array([-60.0]), np.array([8.0]))[0] == pytest.approx(1 - 0.5**8)


def test_sik_tdm_timing_is_the_firmwares():
    # tdm.c at 64 kbps: 9 ticks of 16 µs per byte, packet latency 130 ticks, window 3·(130 + 250·9) = 7140 ticks
    t = sik_tdm_timing(64_000.0)
    assert t["window_s"] == pytest.approx(7140 * 16e-6) and t["silence_s"] == pytest.approx(260 * 16e-6)
    # at 2 kbps the window hits MAX_WINDOW = 131 ms (131 · 62 ticks)
    assert sik_tdm_timing(2_000.0)["window_s"] == pytest.approx(131 * 62 * 16e-6)


def test_sik_rssi_scaling_and_txbuf():
    # signal_dBm ≈ RSSI / 1.9 − 127 (ArduPilot wiki; QGroundControl's conversion)
    assert rssi_register(-127.0) == 0 and rssi_register(-77.0) == 95
    assert register_dbm(rssi_register(-90.0)) == pytest.approx(-90.0, abs=0.3)
    assert rssi_register(20.0) == 255 and rssi_register(-140.0) == 0
    levels = np.linspace(-150.0, 20.0, 341)
    assert rssi_register_array(levels).tolist() == [rssi_register(x) for x in levels]
    # serial_read_space(): (100 · (space/8)) / (size/8) in integer arithmetic, 1850-byte buffer
    assert txbuf_percent(0, 1850) == 100
    assert txbuf_percent(925, 1850) == (100 * (925 // 8)) // (1850 // 8) == 49
    assert txbuf_percent(1850, 1850) == 0


def test_counter_based_draws_are_uniform_normal_and_smooth():
    keys = np.arange(200_000, dtype=np.uint64)
    u = uniform_array(keys)
    assert abs(u.mean() - 0.5) < 0.003 and 0.0 <= u.min() and u.max() < 1.0
    z = normal_array(keys)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(z) > 1.96) - 0.05) < 0.003
    links = np.arange(20_000, dtype=np.uint64)
    a = correlated_normal_array(7, links, np.full(links.size, 10.0), 2.0)
    b = correlated_normal_array(7, links, np.full(links.size, 10.1), 2.0)
    c = correlated_normal_array(7, links, np.full(links.size, 14.0), 2.0)
    assert abs(a.std() - 1.0) < 0.02 and abs(b.std() - 1.0) < 0.02
    assert np.corrcoef(a, b)[0, 1] > 0.95 and abs(np.corrcoef(a, c)[0, 1]) < 0.03


@pytest.mark.parametrize("dense", [True, False])
def test_the_neighbour_grid_finds_every_node_in_range(dense, monkeypatch):
    if not dense:
        monkeypatch.setattr(spatial, "DENSE_CELLS", 0)  # the searchsorted path of very sparse swarms
    rng = np.random.default_rng(4)
    n = 400
    north, east = rng.uniform(-5000, 5000, n), rng.uniform(-5000, 5000, n)
    north[7] = np.nan  # no position: neither found nor finding
    channel = rng.integers(0, 3, n)
    grid = spatial.SpatialGrid(north, east, channel, 500.0, reach=2)
    assert (grid._first is not None) == dense
    sources = np.array([0, 7, 3, 3, 399])
    rows, found = grid.candidates(sources)
    for k, s in enumerate(sources):
        got = set(found[rows == k].tolist())
        near = np.hypot(north - north[s], east - east[s]) <= 1000.0
        want = set(np.flatnonzero(near & (channel == channel[s])).tolist())
        assert want <= got and all(channel[j] == channel[s] for j in got)
        assert (s == 7) == (not got)


def test_the_link_table_keeps_what_a_plain_loop_would():
    from imflysim.datalink.messages import DROP_CAUSES
    from imflysim.datalink.statistics import EWMA_WEIGHT, LATENCY_WINDOW, LinkTable

    rng = np.random.default_rng(9)
    names = [f"n{k}" for k in range(6)]
    table = LinkTable(names)
    plain: dict[tuple[int, int], dict] = {}
    time_s = 0.0
    for _ in range(40):
        n = int(rng.integers(0, 60))
        src, dst = rng.integers(0, 6, n), rng.integers(0, 6, n)
        cause = np.where(rng.random(n) < 0.7, -1, rng.integers(0, len(DROP_CAUSES), n))
        size = rng.integers(1, 300, n)
        latency, rssi, snr = rng.uniform(1e-4, 0.1, n), rng.uniform(-100, -40, n), rng.uniform(0, 40, n)
        distance = np.where(rng.random(n) < 0.1, np.nan, rng.uniform(10, 5000, n))
        times = time_s + np.sort(rng.uniform(0, 0.03, n))
        table.record(src, dst, times, cause, size, latency, rssi, snr, distance)
        # the plain loop: every entry in order
        for key in sorted(set(zip(src.tolist(), dst.tolist()))):
            m = (src == key[0]) & (dst == key[1])
            p = plain.setdefault(
                key,
                {
                    "sent": 0,
                    "delivered": 0,
                    "bytes": 0,
                    "dropped": [0] * len(DROP_CAUSES),
                    "latency": [],
                    "rssi": np.nan,
                    "snr": np.nan,
                    "distance": np.nan,
                    "first": np.inf,
                    "last": -np.inf,
                },
            )
            p["sent"] += int(m.sum())
            p["first"], p["last"] = min(p["first"], times[m].min()), max(p["last"], times[m].max())
            known = distance[m][np.isfinite(distance[m])]
            if known.size:
                p["distance"] = known[-1]  # the latest known
            for c in cause[m][cause[m] >= 0]:
                p["dropped"][c] += 1
            ok = m & (cause < 0)
            if ok.any():
                p["delivered"] += int(ok.sum())
                p["bytes"] += int(size[ok].sum())
                p["latency"] = (p["latency"] + latency[ok].tolist())[-LATENCY_WINDOW:]
                for name, values in (("rssi", rssi), ("snr", snr)):
                    for v in values[ok]:  # an exponentially weighted mean, one delivery at a time
                        p[name] = v if np.isnan(p[name]) else p[name] + EWMA_WEIGHT * (v - p[name])
        time_s += 0.033
        if rng.random() < 0.3:
            assert len(table) == len(plain)  # a read folds what is buffered; later records go on from there
    rows = {(r["src"], r["dst"]): r for r in table.links()}
    assert len(rows) == len(plain)
    for (a, b), p in plain.items():
        row = rows[(names[a], names[b])]
        assert (row["sent"], row["delivered"]) == (p["sent"], p["delivered"])
        assert row["dropped"] == {c.value: k for c, k in zip(DROP_CAUSES, p["dropped"]) if k}
        if p["latency"]:
            window = np.array(p["latency"], dtype=np.float32)
            assert row["latency_ms_p50"] == pytest.approx(np.percentile(window, 50) * 1e3, abs=1e-3)
            assert row["latency_ms_p95"] == pytest.approx(np.percentile(window, 95) * 1e3, abs=1e-3)
            assert row["rssi_dbm"] == pytest.approx(p["rssi"], abs=0.0051)  # (rows round to 0.01)
            assert row["snr_db"] == pytest.approx(p["snr"], abs=0.0051)
        assert row["distance_m"] == (None if np.isnan(p["distance"]) else pytest.approx(p["distance"], abs=0.06))
        span = p["last"] - p["first"]
        expect = 8 * p["bytes"] / span if span > 0 else None
        assert row["throughput_bps"] == (None if expect is None else pytest.approx(expect, abs=0.06))


def test_the_link_shadowing_memo_gives_the_pure_functions_values():
    from imflysim.datalink.randomness import correlated_normal_array, pair_key
    from imflysim.datalink.shadowing import LinkShadowing

    rng = np.random.default_rng(12)
    keys = rng.integers(0, 2**32, 50).astype(np.uint64)
    memo = LinkShadowing(99, keys, 2.0)
    t = 0.0
    for _ in range(200):  # packets over 40 s: knots are crossed, links come and go, pairs repeat
        n = int(rng.integers(1, 80))
        a, b = rng.integers(0, 50, n), rng.integers(0, 50, n)
        times = t + rng.uniform(0.0, 0.4, n)  # one call may straddle a knot
        got = memo(a, b, times)
        assert np.array_equal(got, correlated_normal_array(99, pair_key(keys[a], keys[b]), times, 2.0))
        assert np.array_equal(memo(b, a, times), got)  # the same both ways
        t += 0.2


def test_the_simulations_heightmap_under_the_radios_its_ridge_blocks_a_path():
    """The data link's line of sight reads the physics Heightmap (the one under the nodes' ground contact)."""
    from imflysim.datalink.terrain import Ground, LineOfSight
    from imflysim.physics.terrain import Heightmap
    from imflysim.schema.datalink import LineOfSightSpec

    heights = np.zeros((3, 4))
    heights[1, :] = 300.0  # an east–west ridge along the middle row (1 km north)
    terrain = Heightmap(heights, 0.0, -1500.0, 1000.0, 20.0)
    ground = Ground(terrain, 20.0)
    assert ground.elevation_m(np.array([500.0]), np.array([0.0]))[0] == pytest.approx(170.0)  # half-way up
    assert ground.elevation_m(np.array([-5e3, 5e3]), np.array([0.0, 0.0])).tolist() == [20.0, 20.0]  # edges held
    assert Ground(None, 20.0).elevation_m(np.array([500.0]), np.array([0.0])).tolist() == [20.0]
    los = LineOfSight(LineOfSightSpec(mode="block"), terrain, 20.0)
    n_a, n_b, e = np.array([0.0]), np.array([2000.0]), np.array([0.0])
    low = los.obstruction(n_a, e, np.array([120.0]), n_b, e, np.array([120.0]), np.array([2000.0]), 915e6)
    high = los.obstruction(n_a, e, np.array([600.0]), n_b, e, np.array([600.0]), np.array([2000.0]), 915e6)
    assert low.blocked[0] and not high.blocked[0]
