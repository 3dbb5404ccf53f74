"""The sensor models' per-sample arithmetic as compiled kernels (numba), and their ahead-of-time compilation.

A one-node shard steps its sensor models once per snapshot on one-row arrays, where numpy's fixed cost per
call (≈ 1 µs), not arithmetic, was the models' cost: the IMU's frames of a snapshot took ≈ 40 numpy calls
(docs/benchmarks.md §17). Each kernel here is one call for what was a chain of them, over every row and frame
of a group at once. The arithmetic is that of the numpy formulas it replaced, operation for operation and in
the same order (additions, products, square roots, comparisons: IEEE-exact everywhere, so the results are
bit-identical on any machine); transcendental functions (sine, power, exponential) stay numpy calls in the
models, whose SIMD implementations can differ from the C library's in the last bit. numpy's ``minimum`` and
``maximum`` propagate a NaN; :func:`_clip` does too.

Each has one explicit signature (read-only arrays of any layout), so importing this module compiles them, or
loads them from numba's disk cache; ``python -m imflysim.sensors.kernels`` does it ahead (``make setup`` and the
Docker image run it, as ``imflysim.autopilot.kernels`` for the autopilot's) and calls each once. The kernels
hold the GIL (docs/architecture.md, "No short GIL releases on the sim thread").
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numba import types

from imflysim.frames import LocalFrame

_IMPORTED = time.perf_counter()  # (numba's own import before it: the kernels' compile or cache load after it)

# Every kernel is compiled for one signature (eagerly, or loaded from the disk cache, when this module is
# imported): read-only arrays of any layout, so a read-only sample array, a column view, a block's view of the
# draws and a contiguous copy all take the same machine code instead of compiling one each on first use.
_F8 = types.float64
_R1, _R2, _R3 = (types.Array(_F8, d, "A", readonly=True) for d in (1, 2, 3))
_ROWS = types.Array(types.intp, 1, "A", readonly=True)
_W1, _W2, _W3 = (types.Array(_F8, d, "C") for d in (1, 2, 3))
_WB = types.Array(types.boolean, 1, "C")
# Results go into arrays the caller allocates (``np.empty``: writable, C order, the ``_W*`` types above): numba's
# boxing of a returned array costs ≈ 1 µs each on this machine, an argument ≈ 0.2 µs (docs/benchmarks.md §9, the
# sensk18 session), and the IMU's, the barometer's and the magnetometer's kernels return several.


@numba.njit((_F8, _F8), cache=True)
def _clip(value: float, limit: float) -> float:
    """``np.minimum(np.maximum(value, -limit), limit)`` (a NaN stays NaN)."""
    if value < -limit:
        value = -limit
    if value > limit:
        return limit
    return value


@numba.njit(
    (_R2, _R1, _R1, _R3, _R2, _R1, _R1, _F8, _R3, _ROWS, _ROWS, _F8, _W2, _W2, _W2, _W2, _W2, _W1, _WB), cache=True
)
def imu_frames(
    bias, walk, dts, normal, scale, white, full, period_s, truth, frames, rows, time_s,
    new_bias, accel, gyro, dvel, dtheta, times, valid,
):  # fmt: skip
    """The IMU samples of one snapshot's due frames, for every row of a group.

    ``bias`` (n, 6) the biases before the first sample; ``walk``, ``white``, ``full`` (6,) the random-walk
    densities, white-noise sigmas and full scales; ``dts`` (m,) each sample's time since the previous one;
    ``normal`` (m, n, 12) the samples' draws (white noise in 0–5, the walk's in 6–11); ``scale`` (n, 6);
    ``truth`` (frames, shard rows, 6) the specific force and inertial rates of the snapshot's physics frames
    (SI), of which ``frames`` (m,) are the due ones and ``rows`` (n,) the group's shard rows.

    Writes the biases after the last sample into ``new_bias`` (n, 6), the last sample's accelerometer and gyroscope
    into ``accel`` and ``gyro`` (n, 3), the delta velocity and delta angle into ``dvel`` and ``dtheta`` (n, 3):
    ``bias + cumsum(walk)``, ``min(max(scale · truth + bias + white · normal, −full), full)`` and
    ``value.sum(axis=0) · period_s`` as numpy computes them; ``time_s`` (the last sample's) into every row of
    ``times`` (n,), and into ``valid`` (n,) the rows whose delta velocity is finite (``np.isfinite(dvel).all(1)``).
    """
    m = dts.shape[0]
    n = rows.shape[0]
    root = np.empty(m)
    for j in range(m):
        root[j] = math.sqrt(dts[j])
    for i in range(n):
        r = rows[i]
        for c in range(6):
            b0 = bias[i, c]
            walked = 0.0
            total = 0.0
            value = 0.0
            for j in range(m):
                step = walk[c] * root[j] * normal[j, i, 6 + c]
                walked = step if j == 0 else walked + step
                value = _clip(
                    scale[i, c] * truth[frames[j], r, c] + (b0 + walked) + white[c] * normal[j, i, c], full[c]
                )
                total = value if j == 0 else total + value
            new_bias[i, c] = b0 + walked
            if c < 3:
                accel[i, c] = value
                dvel[i, c] = total * period_s
            else:
                gyro[i, c - 3] = value
                dtheta[i, c - 3] = total * period_s
        times[i] = time_s
        valid[i] = math.isfinite(dvel[i, 0]) and math.isfinite(dvel[i, 1]) and math.isfinite(dvel[i, 2])


@numba.njit((_R2, _R2, _W2), cache=True)
def euler_quat(cos_half, sin_half, out):
    """The body→NED quaternions, w first, of 3-2-1 Euler angles given by the cosines and sines of their halves
    ``(n, 3)`` (roll, pitch, yaw), into ``out`` ``(n, 4)``: the products of ``frames.euler_to_quat``, in its order."""
    n = cos_half.shape[0]
    for i in range(n):
        cr, cp, cy = cos_half[i, 0], cos_half[i, 1], cos_half[i, 2]
        sr, sp, sy = sin_half[i, 0], sin_half[i, 1], sin_half[i, 2]
        out[i, 0] = cr * cp * cy + sr * sp * sy
        out[i, 1] = sr * cp * cy - cr * sp * sy
        out[i, 2] = cr * sp * cy + sr * cp * sy
        out[i, 3] = cr * cp * sy - sr * sp * cy


@numba.njit((_R2, _R2, _R2, types.boolean, _R1, types.boolean, _F8, _R2, _F8, _R1, _R2, _F8, _W2, _W1), cache=True)
def mag_readings(
    quat, field_ned, soft_iron, soft_iron_acts, hard_iron, hard_iron_acts, noise, normal, full, factor, bias, time_s,
    out, times,
):  # fmt: skip
    """The magnetometer readings (gauss, body FRD), into ``out`` ``(n, 3)`` (and ``time_s`` into every row of
    ``times``), of the Earth field ``field_ned`` ``(n, 3)`` seen at
    attitudes ``quat`` ``(n, 4)``: ``frames.quat_rotate_ned_to_body``, the soft-iron matrix and the hard-iron
    offset where they act, white noise ``noise · normal`` (``normal`` ``(n, 3)``; times the failure channel's
    ``factor`` ``(n,)`` and plus its ``bias`` ``(n, 3)`` when ``factor`` is given, else neither), clipped at ``full``.
    """
    n = quat.shape[0]
    failing = factor.shape[0] > 0
    for i in range(n):
        w, x, y, z = quat[i, 0], -1.0 * quat[i, 1], -1.0 * quat[i, 2], -1.0 * quat[i, 3]
        vx, vy, vz = field_ned[i, 0], field_ned[i, 1], field_ned[i, 2]
        tx = 2.0 * (y * vz - z * vy)
        ty = 2.0 * (z * vx - x * vz)
        tz = 2.0 * (x * vy - y * vx)
        r0 = vx + w * tx + (y * tz - z * ty)
        r1 = vy + w * ty + (z * tx - x * tz)
        r2 = vz + w * tz + (x * ty - y * tx)
        if soft_iron_acts:
            s = soft_iron
            r0, r1, r2 = (
                s[0, 0] * r0 + s[0, 1] * r1 + s[0, 2] * r2,
                s[1, 0] * r0 + s[1, 1] * r1 + s[1, 2] * r2,
                s[2, 0] * r0 + s[2, 1] * r1 + s[2, 2] * r2,
            )
        if hard_iron_acts:
            r0, r1, r2 = r0 + hard_iron[0], r1 + hard_iron[1], r2 + hard_iron[2]
        w0, w1, w2 = noise * normal[i, 0], noise * normal[i, 1], noise * normal[i, 2]
        if failing:
            w0, w1, w2 = w0 * factor[i], w1 * factor[i], w2 * factor[i]
            r0, r1, r2 = r0 + bias[i, 0], r1 + bias[i, 1], r2 + bias[i, 2]
        out[i, 0] = _clip(r0 + w0, full)
        out[i, 1] = _clip(r1 + w1, full)
        out[i, 2] = _clip(r2 + w2, full)
        times[i] = time_s


@numba.njit((_R1, _F8, _R1, _R1, _R1, _F8, _F8, _R2, _R1, _R1, _F8, _W1, _W1, _W1, _W1), cache=True)
def baro_readings(
    bias, walk_step, pressure, temperature_k, offset_c, noise_pa, noise_c, normal, factor, step_bias, time_s,
    new_bias, out_p, out_t, times,
):  # fmt: skip
    """One barometer sample of every row: the drifted bias ``bias + walk_step · normal[:, 1]``, the pressure
    ``pressure + bias + noise_pa · normal[:, 0]`` and the temperature ``temperature_k − 273.15 + offset_c + noise_c ·
    normal[:, 2]`` (°C), each ``(n,)``; with a failure channel's ``factor`` ``(n,)`` given, the noise is times it
    and its ``step_bias`` ``(n,)`` adds to the pressure. Writes them into ``new_bias``, ``out_p`` and ``out_t``
    ``(n,)``, and ``time_s`` into every row of ``times``."""
    n = bias.shape[0]
    failing = factor.shape[0] > 0
    for i in range(n):
        b = bias[i] + walk_step * normal[i, 1]
        new_bias[i] = b
        white = noise_pa * normal[i, 0]
        if failing:
            white = white * factor[i]
            b = b + step_bias[i]
        out_p[i] = pressure[i] + b + white
        out_t[i] = temperature_k[i] - 273.15 + offset_c[i] + noise_c * normal[i, 2]
        times[i] = time_s


_I64 = types.int64
_WI8 = types.Array(types.int8, 1, "C")
_WI16 = types.Array(types.int16, 1, "C")
_RB = types.Array(types.boolean, 1, "A", readonly=True)


@numba.njit(
    (
        _R2,
        _R1,
        _R1,
        _R2,
        _R2,
        _F8,
        _R1,
        _R2,
        _R1,
        _R1,
        _R1,
        _R1,
        _R1,
        _R2,
        _F8,
        _F8,
        _F8,
        _F8,
        _F8,
        _I64,
        _I64,
        _RB,
        _F8,
        _F8,
        _F8,
        _F8,
        _F8,
        _W2,
        _W1,
        _W1,
        _W1,
        _W2,
        _WI8,
        _WI16,
        _W1,
        _W1,
        _W1,
        _W1,
        _WB,
        _WB,
    ),
    cache=True,
)
def gps_measurement(
    error, phi, sigma, normal, uniform, velocity_sigma, factor, bias, sin_lat, cos_lat, lat_deg, lon_deg, alt_m,
    vel_ned, semimajor, e2, horizontal_sigma, vertical_sigma, uere, fix_code, satellites,
    channel_bad, loss_good, loss_bad, p_bad_to_good, p_good_to_bad, deg_per_rad,
    new_error, lat_out, lon_out, alt_out, vel_out, fix_out, sats_out, eph_out, epv_out, hdop_out, vdop_out,
    delivered, bad_out,
):  # fmt: skip
    """One GPS epoch of every row (``GpsModel._measure`` before its outage zones), the numpy code's operations in
    its order. The Gauss–Markov position errors ``error`` ``(n, 3)`` step with ``phi`` ``(3,)`` (``exp(−dt / τ)``,
    numpy's) and ``sigma``: ``phi · error + sigma · √(1 − phi²) · normal[:, 0:3]`` into ``new_error``; with a
    failure channel's ``factor`` ``(n,)`` and ``bias`` ``(n, 3)`` given (else ``factor`` is empty) the reported
    error is ``new_error · factor + bias`` and the velocity noise ``velocity_sigma · normal[:, 3:6]`` times
    ``factor``. The fix is the truth moved by that error (``frames.ned_offset_to_geodetic`` with the latitude's
    sine and cosine, numpy's, ``deg_per_rad`` its ``np.degrees``), its velocity the truth's plus the noise, the
    accuracies ``eph = horizontal_sigma · factor`` (and ``epv``), the DOPs those over ``uere``; the fix type
    ``fix_code`` and ``satellites`` in every row. The Gilbert–Elliott channel (``uniform`` ``(n, 2)``): this message
    is lost (``delivered`` false) by the current state ``channel_bad``, then the state moves on into ``bad_out``."""
    n = error.shape[0]
    failing = factor.shape[0] > 0
    b0 = sigma[0] * math.sqrt(1.0 - phi[0] * phi[0])
    b1 = sigma[1] * math.sqrt(1.0 - phi[1] * phi[1])
    b2 = sigma[2] * math.sqrt(1.0 - phi[2] * phi[2])
    for i in range(n):
        e0 = phi[0] * error[i, 0] + b0 * normal[i, 0]
        e1 = phi[1] * error[i, 1] + b1 * normal[i, 1]
        e2_ = phi[2] * error[i, 2] + b2 * normal[i, 2]
        new_error[i, 0], new_error[i, 1], new_error[i, 2] = e0, e1, e2_
        v0 = velocity_sigma * normal[i, 3]
        v1 = velocity_sigma * normal[i, 4]
        v2 = velocity_sigma * normal[i, 5]
        f = 1.0
        if failing:
            f = factor[i]
            e0, e1, e2_ = e0 * f + bias[i, 0], e1 * f + bias[i, 1], e2_ * f + bias[i, 2]
            v0, v1, v2 = v0 * f, v1 * f, v2 * f
        s = sin_lat[i]
        w = math.sqrt(1.0 - e2 * s * s)
        prime_vertical = semimajor / w
        meridian = semimajor * (1.0 - e2) / (w * w * w)
        alt = alt_m[i]
        lat_out[i] = lat_deg[i] + (e0 / (meridian + alt)) * deg_per_rad
        lon_out[i] = lon_deg[i] + (e1 / ((prime_vertical + alt) * cos_lat[i])) * deg_per_rad
        alt_out[i] = alt - e2_
        vel_out[i, 0] = vel_ned[i, 0] + v0
        vel_out[i, 1] = vel_ned[i, 1] + v1
        vel_out[i, 2] = vel_ned[i, 2] + v2
        fix_out[i] = fix_code
        sats_out[i] = satellites
        eph = horizontal_sigma * f
        epv = vertical_sigma * f
        eph_out[i], epv_out[i] = eph, epv
        hdop_out[i], vdop_out[i] = eph / uere, epv / uere
        bad = channel_bad[i]
        delivered[i] = not (uniform[i, 0] < (loss_bad if bad else loss_good))
        bad_out[i] = uniform[i, 1] >= p_bad_to_good if bad else uniform[i, 1] < p_good_to_bad


@numba.njit((_R1, _R1, _F8, _F8, _W1), cache=True)
def troposphere_altitude(powered, pressure_pa, scale_m, tropopause_pa, out):
    """The troposphere's pressure altitude ``scale_m · (1 − powered)`` of every row, ``powered`` the pressure ratio's
    power ``(p / p0) ** exponent`` (numpy's: a power stays numpy's), and whether every row's ``pressure_pa`` is at or
    above ``tropopause_pa`` (a NaN is not, as numpy's comparison): else the caller evaluates the layer above too.
    ``baro.pressure_altitude_m``'s arithmetic after the power, in its order. Writes the altitude into ``out``
    ``(n,)``; returns whether every row is above."""
    n = powered.shape[0]
    above = True
    for i in range(n):
        out[i] = scale_m * (1.0 - powered[i])
        if not pressure_pa[i] >= tropopause_pa:
            above = False
    return above


@numba.njit((_R1, _R1, _F8, _W1), cache=True)
def air_density(pressure_pa, temperature_c, r_air, out):
    """The air density ``pressure_pa / (r_air · (temperature_c + 273.15))`` (kg/m³) of every row, as numpy computes
    it, into ``out``: the estimator's from a barometer sample (sim/sensing.py)."""
    n = pressure_pa.shape[0]
    for i in range(n):
        out[i] = pressure_pa[i] / (r_air * (temperature_c[i] + 273.15))


@numba.njit((_R2, _R1, types.intp, _R3, _F8, _R2, types.intp, _W2, _W3, _W2), cache=True)
def snapshot_truth(air_raw, air_scale, mass_column, imu_raw, lbf_per_slug_to_mps2, states, roll_column, air, imu, half):
    """A shard snapshot's truth for its sensors in one call: the air rows in SI (``air_raw · air_scale`` into
    ``air`` ``(n, k)``), the IMU truth of its frames in SI (:func:`imu_truth_si` of ``imu_raw`` with ``air``'s mass
    column ``mass_column``, into ``imu`` ``(frames, n, 6)``: the forces times ``lbf_per_slug_to_mps2 / mass``, the rates
    as they are; no frame: nothing) and the half Euler angles of the
    state rows (``states[:, roll_column : roll_column + 3] · 0.5`` into ``half`` ``(n, 3)``, whose sines and cosines
    numpy takes): the numpy code's products, in its order (``physics.fdm.imu_si(raw, np.where(mass > 0, mass,
    1.0))`` with the mass guard for the IMU: a vehicle without a positive mass counts as 1 slug)."""
    n, k = air_raw.shape
    frames = imu_raw.shape[0]
    for i in range(n):
        for c in range(k):
            air[i, c] = air_raw[i, c] * air_scale[c]
        for c in range(3):
            half[i, c] = states[i, roll_column + c] * 0.5
        mass = air[i, mass_column]
        if not mass > 0:  # (a NaN too, as np.where's comparison)
            mass = 1.0
        factor = lbf_per_slug_to_mps2 / mass
        for j in range(frames):
            for c in range(3):
                imu[j, i, c] = imu_raw[j, i, c] * factor
            for c in range(3, 6):
                imu[j, i, c] = imu_raw[j, i, c]


@numba.njit((_R2,), cache=True)
def finite_rows(values):
    """``np.isfinite(values).all(axis=1)`` of an ``(n, k)`` array: the rows without a NaN or an infinity."""
    n, k = values.shape
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ok = True
        for c in range(k):
            if not math.isfinite(values[i, c]):
                ok = False
                break
        out[i] = ok
    return out


@numba.njit((_R1, _R1, _R1, _F8, _F8, _F8, _F8, _R1, _R2, types.intp, types.intp), cache=True)
def grid_field(lat_deg, lon_deg, alt_m, center_lon_deg, lat0_deg, dlon0_deg, spacing_deg, alts_m, flat, nlat, nlon):
    """The trilinear interpolation of :meth:`~imflysim.sensors.geomagnetic.GeomagneticGrid.field_ned_nt` at ``n``
    points: the grid's first latitude ``lat0_deg`` and longitude offset ``dlon0_deg`` from ``center_lon_deg``, its
    ``spacing_deg``, altitudes ``alts_m`` and field ``flat`` ``(nlat · nlon · nalt, 3)`` (nT). Returns the field
    ``(n, 3)`` and which points lie on the grid ``(n,)`` (the others, and a point with a NaN coordinate, are the
    caller's to evaluate directly; their rows are the clamped edge's). The numpy code's operations in its order."""
    n = lat_deg.shape[0]
    nalt = alts_m.shape[0]
    out = np.zeros((n, 3))
    inside = np.empty(n, dtype=np.bool_)
    for p in range(n):
        lat, alt = lat_deg[p], alt_m[p]
        dlon = (lon_deg[p] - center_lon_deg + 180.0) % 360.0 - 180.0
        fi = (lat - lat0_deg) / spacing_deg
        fj = (dlon - dlon0_deg) / spacing_deg
        inside[p] = fi >= 0 and fi <= nlat - 1 and fj >= 0 and fj <= nlon - 1 and alt >= alts_m[0] and alt <= alts_m[-1]
        if not (math.isfinite(fi) and math.isfinite(fj) and math.isfinite(alt)):
            inside[p] = False
            continue
        i = min(max(math.floor(fi), 0), nlat - 2)
        j = min(max(math.floor(fj), 0), nlon - 2)
        k = -1
        for a in range(nalt):
            if alts_m[a] <= alt:
                k = a
        k = min(max(k, 0), nalt - 2)
        ti = min(max(fi - i, 0.0), 1.0)
        tj = min(max(fj - j, 0.0), 1.0)
        tk = min(max((alt - alts_m[k]) / (alts_m[k + 1] - alts_m[k]), 0.0), 1.0)
        for di in range(2):
            wi = 1.0 - ti if di == 0 else ti
            for dj in range(2):
                wj = 1.0 - tj if dj == 0 else tj
                for dk in range(2):
                    wk = 1.0 - tk if dk == 0 else tk
                    w = wi * wj * wk
                    idx = ((i + di) * nlon + (j + dj)) * nalt + (k + dk)
                    for c in range(3):
                        out[p, c] = out[p, c] + w * flat[idx, c]
    return out, inside


def _imu_once() -> None:
    n, m = 2, 3
    for normal in (np.zeros((64, n, 12))[0:m], np.zeros((m, n, 12))):  # a block's view, a copy
        v3 = np.empty((n, 3))
        imu_frames(
            np.zeros((n, 6)), np.ones(6), np.full(m, 0.01), normal, np.ones((n, 6)), np.ones(6), np.ones(6), 0.01,
            np.zeros((m, n, 6)), np.arange(m, dtype=np.intp), np.arange(n, dtype=np.intp), 0.0,
            np.empty((n, 6)), v3, v3, v3, v3, np.empty(n), np.empty(n, dtype=np.bool_),
        )  # fmt: skip


def _finite_once() -> None:
    finite_rows(np.zeros((2, 3)))


def _grid_once() -> None:
    point, alts, flat = np.zeros(1), np.array([0.0, 1.0]), np.zeros((8, 3))
    grid_field(point, point, point, 0.0, -1.0, -1.0, 1.0, alts, flat, 2, 2)


def _attitude_once() -> None:
    euler_quat(np.ones((2, 3)), np.zeros((2, 3)), np.empty((2, 4)))
    raw, states = np.zeros((2, 4)), np.zeros((2, 20))
    for imu_raw in (np.zeros((4, 2, 6)), np.zeros((0, 2, 6))):
        snapshot_truth(raw, np.ones(4), 3, imu_raw, 0.3048, states, 6, np.empty((2, 4)), np.empty(imu_raw.shape), raw)


def _mag_once() -> None:
    n, none = 2, np.zeros(0)
    q, v3 = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.ones((n, 3))
    for normal in (np.zeros((64, n, 3))[0], np.zeros((n, 3))):  # a block's view, a copy
        mag_readings(
            q, v3, np.eye(3), False, np.zeros(3), False, 0.01, normal, 4.0, none, np.zeros((0, 3)), 0.0,
            np.empty((n, 3)), np.empty(n),
        )  # fmt: skip


def _baro_once() -> None:
    n, one, column = 2, np.ones(2), np.ones((2, 4))[:, 0]
    view, copy = np.zeros((64, n, 3))[0], np.zeros((n, 3))  # a block's draws; one vehicle's
    for normal, air in ((view, column), (view, one), (copy, one)):  # a whole shard's air column, a group's rows
        out = np.empty(n)
        baro_readings(one, 0.1, air, air, one, 1.0, 0.1, normal, np.zeros(0), np.zeros(0), 0.0, out, out, out, out)
        troposphere_altitude(one, air, 1.0, 0.5, out)
        air_density(air, one, 287.0, out)


def _gps_once() -> None:
    n = 2
    one, v3, none = np.ones(n), np.zeros((n, 3)), np.zeros(0)
    f1, f3 = np.empty(n), np.empty((n, 3))
    for normal, uniform in ((np.zeros((64, n, 6))[0], np.zeros((64, n, 2))[0]), (np.zeros((n, 6)), np.zeros((n, 2)))):
        for column in (np.ones((n, 4))[:, 0], one):  # a state column, a group's rows
            for factor, bias in ((none, np.zeros((0, 3))), (one, v3)):
                gps_measurement(
                    v3, np.ones(3), np.ones(3), normal, uniform, 0.1, factor, bias, one, one, column, column, column,
                    v3, 1.0, 0.01, 1.0, 1.0, 1.0, 3, 16, np.zeros(n, dtype=np.bool_), 0.0, 1.0, 0.5, 0.1, 57.0,
                    f3, f1, f1, f1, f3, np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int16), f1, f1, f1, f1,
                    np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_),
                )  # fmt: skip


def _projection_once() -> None:
    vector = np.zeros(2)
    LocalFrame(0.0, 0.0, 0.0).ned(vector, vector, vector)  # frames' compiled projection, built at its first use


def compile_all() -> dict[str, float]:
    """Call every kernel once (compiled, or loaded from the cache, at this module's import); seconds each took."""
    took = {}
    for name, call in (
        ("imu", _imu_once),
        ("imu validity", _finite_once),
        ("attitude", _attitude_once),
        ("magnetometer", _mag_once),
        ("geomagnetic grid", _grid_once),
        ("barometer", _baro_once),
        ("gps", _gps_once),
        ("projection", _projection_once),
    ):
        t0 = time.perf_counter()
        call()
        took[name] = time.perf_counter() - t0
    return took


if __name__ == "__main__":
    print(f"sensor kernels compiled or loaded from numba's cache at import in {time.perf_counter() - _IMPORTED:.2f} s")
    for kernel, seconds in compile_all().items():
        print(f"sensor {kernel} kernel ready in {seconds:.2f} s")
