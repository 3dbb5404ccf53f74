"""The navigation EKF's step as one compiled kernel over all of a group's vehicles (numba).

:class:`~imflysim.autopilot.ekf.NavigationEkf` holds the filter's state as float64 arrays with a
leading vehicle axis and calls :func:`ekf_step` once per outer step: prediction, the tilt/heading
alignment, the delayed-state buffer, the sequential GPS / baro / heading / airspeed updates and the
error injection, vehicle by vehicle in one compiled loop. Rows are independent, so a row's result does
not depend on which other rows share its group, shard or worker (the determinism tests hold exactly).
The mathematics is that of the module docstring of :mod:`imflysim.autopilot.ekf`; this module is the
only implementation.

Why compiled: the vectorised numpy filter made ≈ 150 numpy calls a step on arrays of 100–22,500
elements, and numpy's per-call overhead, not arithmetic, was its cost (docs/benchmarks.md §9,
"The compiled kernel"). Here the covariance prediction uses the transition's sparsity (identity plus
four 3×3 blocks) instead of two dense 15×15 products. Measured (bench/core_costs.py, 100 quadrotors in Hold
with sensors, the numpy filter and this kernel in the same minutes, load 15–20): the EKF step 4.2 → 0.9 µs per
vehicle-step (one vehicle, one physics frame; ×400 for the swarm's snapshot period).

The kernel is compiled on first use and cached on disk (``cache=True``: numba's cache next to this
file, or under ``NUMBA_CACHE_DIR`` / the user's cache directory where the tree is read-only); the
first-call cost is in docs/benchmarks.md §9 (``python -m imflysim.autopilot.kernels`` pays it ahead). The
kernels hold the GIL (no ``nogil``): a group of a few vehicles would release it for microseconds per snapshot,
the short release docs/architecture.md ("No short GIL releases on the sim thread") forbids.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imflysim.autopilot.kernel_scalars import clip, maximum

G_MPS2 = 9.80665
EARTH_RADIUS_M = 6_371_000.0

# the tuning vector's slots (EkfTuning's fields, in this order: one table, built by ekf.tuning_vector)
(
    T_GPS_POS_MIN,
    T_GPS_VEL_NOISE,
    T_BARO_NOISE,
    T_HEADING_NOISE,
    T_AIRSPEED_NOISE,
    T_AIRSPEED_MIN,
    T_FAKE_POS_AT_REST,
    T_FAKE_POS_ON_GROUND,
    T_ZERO_VEL_NOISE,
) = range(9)
TUNING_SLOTS = 9

# the limits vector's slots (alignment and convergence constants of ekf.py)
(
    L_ALIGN_FILTER_S,
    L_ALIGN_G_TOLERANCE,
    L_CONVERGE_S,
    L_MAX_POS_STD_M,
    L_MAX_TILT_STD_RAD,
    L_MAX_YAW_STD_RAD,
    L_NOAID_TIMEOUT_S,
    L_GPS_AIDING_TIMEOUT_S,
    L_AT_REST_RATE_RADPS,
    L_AT_REST_S,
    L_GROUND_CONSTRAINT_PERIOD_S,
) = range(11)
LIMIT_SLOTS = 11


@numba.njit(cache=True)
def _rotation(q: np.ndarray, r: np.ndarray) -> None:
    """Body → NED rotation matrix of the unit quaternion ``q`` (wxyz) into ``r`` (3×3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)


@numba.njit(cache=True)
def _quat_from_rotvec(v0: float, v1: float, v2: float, out: np.ndarray) -> None:
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    half = 0.5 * angle
    scale = math.sin(half) / max(angle, 1e-12) if angle > 1e-9 else 0.5
    out[0] = math.cos(half)
    out[1] = v0 * scale
    out[2] = v1 * scale
    out[3] = v2 * scale


@numba.njit(cache=True)
def _quat_multiply_normalised(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a ⊗ b / |a ⊗ b|`` (``out`` may be ``a`` or ``b``)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    out[0], out[1], out[2], out[3] = w / norm, x / norm, y / norm, z / norm


@numba.njit(cache=True)
def _mag_heading(mag: np.ndarray, roll: float, pitch: float, declination: float) -> float:
    """True heading from a body-frame field levelled with ``roll``/``pitch``, plus the declination."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    bx, by, bz = mag[0], mag[1], mag[2]
    lx = cp * bx + sp * sr * by + sp * cr * bz
    ly = cr * by - sr * bz
    return declination - math.atan2(ly, lx)


@numba.njit(cache=True)
def _finite3(x: np.ndarray) -> bool:
    return np.isfinite(x[0]) and np.isfinite(x[1]) and np.isfinite(x[2])


@numba.njit(cache=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@numba.njit(cache=True)
def _predict_cov(cov: np.ndarray, dt: float, dv_ned: np.ndarray, r: np.ndarray, q_density: np.ndarray) -> None:
    """``cov ← F cov Fᵀ + Q dt``, symmetrised, with ``F = I`` plus its four 3×3 blocks: ``δp/δv = dt I``,
    ``δv/δθ = −[dv_ned]×``, ``δv/δb_a = −R dt``, ``δθ/δb_g = −R dt`` (the wind's block is the identity)."""
    dim = cov.shape[0]
    # the blocks of F below its identity, as three dense 3×3 matrices (δp/δv is dt·I)
    m_th = np.empty((3, 3))  # −[dv_ned]×
    m_th[0, 0], m_th[0, 1], m_th[0, 2] = 0.0, dv_ned[2], -dv_ned[1]
    m_th[1, 0], m_th[1, 1], m_th[1, 2] = -dv_ned[2], 0.0, dv_ned[0]
    m_th[2, 0], m_th[2, 1], m_th[2, 2] = dv_ned[1], -dv_ned[0], 0.0
    m_r = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m_r[i, j] = -r[i, j] * dt
    # A = F cov (rows 0–8 change)
    a = cov.copy()
    for c in range(dim):
        for i in range(3):
            a[i, c] = cov[i, c] + dt * cov[3 + i, c]
            s = cov[3 + i, c]
            u = cov[6 + i, c]
            for j in range(3):
                s += m_th[i, j] * cov[6 + j, c] + m_r[i, j] * cov[9 + j, c]
                u += m_r[i, j] * cov[12 + j, c]
            a[3 + i, c] = s
            a[6 + i, c] = u
    # cov = A Fᵀ (columns 0–8 change)
    for row in range(dim):
        for i in range(3):
            cov[row, i] = a[row, i] + dt * a[row, 3 + i]
            s = a[row, 3 + i]
            u = a[row, 6 + i]
            for j in range(3):
                s += a[row, 6 + j] * m_th[i, j] + a[row, 9 + j] * m_r[i, j]
                u += a[row, 12 + j] * m_r[i, j]
            cov[row, 3 + i] = s
            cov[row, 6 + i] = u
        for c in range(9, dim):
            cov[row, c] = a[row, c]
    for i in range(dim):
        cov[i, i] += q_density[i] * dt
    for i in range(dim):
        for j in range(i + 1, dim):
            m = 0.5 * (cov[i, j] + cov[j, i])
            cov[i, j] = m
            cov[j, i] = m


@numba.njit(cache=True)
def _fuse_scalar(cov: np.ndarray, dx: np.ndarray, h: np.ndarray, y: float, r: float, ph: np.ndarray) -> None:
    """Sequential scalar update with measurement row ``h`` (the full state width), innovation ``y`` against
    the nominal state; ``dx`` accumulates the correction, ``cov`` is updated in place (``ph`` is scratch)."""
    dim = cov.shape[0]
    for i in range(dim):
        s = 0.0
        for c in range(dim):
            if h[c] != 0.0:
                s += cov[i, c] * h[c]
        ph[i] = s
    s = r
    resid = y
    for c in range(dim):
        if h[c] != 0.0:
            s += h[c] * ph[c]
            resid -= h[c] * dx[c]
    for i in range(dim):
        k = ph[i] / s
        dx[i] += k * resid
        for j in range(dim):
            cov[i, j] -= k * ph[j]


@numba.njit(cache=True)
def _fuse_state(cov: np.ndarray, dx: np.ndarray, i: int, y: float, r: float) -> None:
    """Sequential scalar update of a direct measurement of state ``i`` (H = e_i)."""
    dim = cov.shape[0]
    ph = cov[:, i].copy()
    s = ph[i] + r
    resid = y - dx[i]
    for a in range(dim):
        k = ph[a] / s
        dx[a] += k * resid
        for b in range(dim):
            cov[a, b] -= k * ph[b]


@numba.njit(cache=True)
def alignment_covariance(c: np.ndarray, eph_m: float, wind: bool) -> None:
    """Write the covariance a row starts with once aligned into ``c`` (dim × dim): ``eph_m`` horizontal
    position std, 1 m vertical, 0.5 m/s velocity, 2°/2°/10° tilt and heading, the bias and wind priors."""
    c[:, :] = 0.0
    c[0, 0] = c[1, 1] = eph_m**2
    c[2, 2] = 1.0
    for i in range(3, 6):
        c[i, i] = 0.5**2
    c[6, 6] = c[7, 7] = math.radians(2.0) ** 2
    c[8, 8] = math.radians(10.0) ** 2
    for i in range(9, 12):
        c[i, i] = 0.2**2
    for i in range(12, 15):
        c[i, i] = math.radians(0.5) ** 2
    if wind:
        c[15, 15] = c[16, 16] = 3.0**2


@numba.njit(cache=True)
def ekf_status(
    time_s: float,
    q: np.ndarray,
    cov: np.ndarray,
    aligned: np.ndarray,
    aligned_s: np.ndarray,
    last_gps_s: np.ndarray,
    limits: np.ndarray,
    euler_out: np.ndarray,
    converged_out: np.ndarray,
    pos_valid_out: np.ndarray,
) -> None:
    """What the autopilot reads at ``time_s``: attitude (roll, pitch, yaw), convergence (PX4's preflight
    estimator checks) and whether the horizontal position is valid (GPS within EKF2_NOAID_TOUT)."""
    r = np.empty((3, 3))
    for k in range(q.shape[0]):
        _rotation(q[k], r)
        euler_out[k, 0] = math.atan2(r[2, 1], r[2, 2])
        euler_out[k, 1] = -math.asin(clip(r[2, 0], -1.0, 1.0))
        euler_out[k, 2] = math.atan2(r[1, 0], r[0, 0])
        pos_valid = aligned[k] and time_s - last_gps_s[k] <= limits[L_NOAID_TIMEOUT_S]
        pos_valid_out[k] = pos_valid
        c = cov[k]
        converged_out[k] = (
            pos_valid
            and time_s - aligned_s[k] >= limits[L_CONVERGE_S]
            and math.sqrt(c[0, 0] + c[1, 1]) < limits[L_MAX_POS_STD_M]
            and math.sqrt(c[6, 6] + c[7, 7]) < limits[L_MAX_TILT_STD_RAD]
            and math.sqrt(c[8, 8]) < limits[L_MAX_YAW_STD_RAD]
        )


_T = numba.types
_F1, _F2, _F3, _B1 = _T.float64[::1], _T.float64[:, ::1], _T.float64[:, :, ::1], _T.boolean[::1]
"""The kernels' array types: C-contiguous and writable, as the filter keeps its state and the shard's sensing hands over
its inputs (``sim/sensing.py``: every array the sample's own)."""
EKF_STEP_SIGNATURE = _T.int64(
    _T.float64, _T.float64, _T.float64, _T.float64, _F1, _F1, _F1, _F1, _F1,  # times, frame, constants, GPS delays
    _F2, _F2, _F2, _F2, _F2, _F2, _F3, _F1, _B1, _F1, _F1, _F2, _F2, _F1,  # p v q ba bg w cov … force_lp_s
    _F3, _F3, _F1, _T.int64, _F1, _B1, _F2, _F1,  # the delayed-state buffer and its head, the ground constraint
    _F2, _F2, _F2, _B1,  # the IMU
    _B1, _F1, _F2, _F2, _F1, _B1, _B1, _F1, _F1, _B1, _F2, _F1, _B1, _F1,  # the aiding measurements
    _B1, _F2, _B1, _B1,  # ground contact; the outputs
)  # fmt: skip
""":func:`ekf_step`'s one signature (compiled by ``make setup``): the dispatcher matches the arrays as they come, no
conversion per call (an array of another type is a ``TypeError``: ``NavigationEkf`` names it)."""


@numba.njit(EKF_STEP_SIGNATURE, cache=True)
def ekf_step(
    time_s: float,
    dt: float,
    period_s: float,
    frame_alt_m: float,
    earth_rate_ned: np.ndarray,
    q_density: np.ndarray,
    tuning: np.ndarray,
    limits: np.ndarray,
    gps_delay_s: np.ndarray,
    # the filter's state (updated in place)
    p: np.ndarray,
    v: np.ndarray,
    q: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    w: np.ndarray,
    cov: np.ndarray,
    baro_offset_m: np.ndarray,
    aligned: np.ndarray,
    aligned_s: np.ndarray,
    last_gps_s: np.ndarray,
    rates: np.ndarray,
    force_lp: np.ndarray,
    force_lp_s: np.ndarray,
    buf_p: np.ndarray,
    buf_v: np.ndarray,
    buf_t: np.ndarray,
    head: int,
    rest_s: np.ndarray,
    fake_active: np.ndarray,
    fake_anchor: np.ndarray,
    last_fake_s: np.ndarray,
    # the IMU over the step
    imu_dtheta: np.ndarray,
    imu_dvel: np.ndarray,
    imu_gyro: np.ndarray,
    imu_valid: np.ndarray,
    # the aiding measurements
    gps_fresh: np.ndarray,
    gps_time_s: np.ndarray,
    gps_ned: np.ndarray,
    gps_vel: np.ndarray,
    gps_eph: np.ndarray,
    gps_3d: np.ndarray,
    baro_fresh: np.ndarray,
    baro_alt: np.ndarray,
    air_density: np.ndarray,
    mag_fresh: np.ndarray,
    mag_body: np.ndarray,
    declination: np.ndarray,
    airspeed_fresh: np.ndarray,
    ias: np.ndarray,
    # the land detector's ground contact
    on_ground: np.ndarray,
    # outputs: attitude (roll, pitch, yaw), converged, horizontal position valid
    euler_out: np.ndarray,
    converged_out: np.ndarray,
    pos_valid_out: np.ndarray,
) -> int:
    """One filter step of every vehicle; returns the buffer's new head. ``wind`` states exist when
    ``cov`` is 17 wide. Every array has the vehicle axis first (the buffers: depth first).

    On the ground without GPS (none fused for ``L_GPS_AIDING_TIMEOUT_S``) a row fuses, every
    ``L_GROUND_CONSTRAINT_PERIOD_S``, a fake horizontal position at the estimate it had when that began and,
    at rest (on the ground with its rates under ``L_AT_REST_RATE_RADPS`` for ``L_AT_REST_S``), zero
    velocity: PX4 EKF2's fake-position fusion and zero-velocity update (``ekf.py``'s docstring)."""
    n = p.shape[0]
    dim = cov.shape[1]
    wind = dim == 17
    depth = buf_t.shape[0]
    align_s = limits[L_ALIGN_FILTER_S]
    r = np.empty((3, 3))
    dq = np.empty(4)
    dth = np.empty(3)
    dv = np.empty(3)
    dv_ned = np.empty(3)
    dx = np.empty(dim)
    h = np.empty(dim)
    ph = np.empty(dim)
    head = (head + 1) % depth
    buf_t[head] = time_s
    any_aligned = False
    for k in range(n):
        if dt > 0:
            # -- prediction on the IMU's delta angle and delta velocity
            _rotation(q[k], r)
            for i in range(3):
                earth_body = r[0, i] * earth_rate_ned[0] + r[1, i] * earth_rate_ned[1] + r[2, i] * earth_rate_ned[2]
                dth[i] = imu_dtheta[k, i] - (bg[k, i] + earth_body) * dt
                dv[i] = imu_dvel[k, i] - ba[k, i] * dt
            c0 = dth[1] * dv[2] - dth[2] * dv[1]
            c1 = dth[2] * dv[0] - dth[0] * dv[2]
            c2 = dth[0] * dv[1] - dth[1] * dv[0]
            dv[0] += 0.5 * c0
            dv[1] += 0.5 * c1
            dv[2] += 0.5 * c2
            for i in range(3):
                dv_ned[i] = r[i, 0] * dv[0] + r[i, 1] * dv[1] + r[i, 2] * dv[2]
            if imu_valid[k] and aligned[k]:
                for i in range(3):
                    v_new = v[k, i] + dv_ned[i] + (G_MPS2 * dt if i == 2 else 0.0)
                    p[k, i] = p[k, i] + 0.5 * (v[k, i] + v_new) * dt
                    v[k, i] = v_new
                _quat_from_rotvec(dth[0], dth[1], dth[2], dq)
                _quat_multiply_normalised(q[k], dq, q[k])
            if imu_valid[k]:
                for i in range(3):
                    rates[k, i] = imu_gyro[k, i] - bg[k, i]
            # -- at rest: on the ground and not rotating (PX4's vehicle_at_rest), for the zero-velocity update
            turn = math.sqrt(dth[0] * dth[0] + dth[1] * dth[1] + dth[2] * dth[2]) / dt
            if on_ground[k] and imu_valid[k] and turn < limits[L_AT_REST_RATE_RADPS]:
                rest_s[k] += dt
            else:
                rest_s[k] = 0.0
            if aligned[k]:
                _predict_cov(cov[k], dt, dv_ned, r, q_density)
            # -- the specific force, low-passed for the tilt alignment
            if imu_valid[k]:
                alpha = min(1.0, dt / align_s)
                first = force_lp_s[k] == 0
                for i in range(3):
                    f = imu_dvel[k, i] / dt
                    force_lp[k, i] = f if first else force_lp[k, i] + alpha * (f - force_lp[k, i])
                force_lp_s[k] += dt
            else:
                force_lp_s[k] = 0.0
        # -- alignment: tilt from the filtered specific force, heading from the magnetometer, the fix
        fx, fy, fz = force_lp[k, 0], force_lp[k, 1], force_lp[k, 2]
        g_err = abs(math.sqrt(fx * fx + fy * fy + fz * fz) / G_MPS2 - 1.0)
        if (
            dt > 0
            and not aligned[k]
            and gps_fresh[k]
            and gps_3d[k]
            and imu_valid[k]
            and mag_fresh[k]
            and baro_fresh[k]
            and _finite3(gps_ned[k])
            and force_lp_s[k] >= align_s
            and g_err < limits[L_ALIGN_G_TOLERANCE]
        ):
            roll = math.atan2(-fy, -fz)
            pitch = math.atan2(fx, math.hypot(fy, fz))
            yaw = _mag_heading(mag_body[k], roll, pitch, declination[k])
            cr, sr = math.cos(roll / 2), math.sin(roll / 2)
            cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
            cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
            q[k, 0] = cr * cp * cy + sr * sp * sy
            q[k, 1] = sr * cp * cy - cr * sp * sy
            q[k, 2] = cr * sp * cy + sr * cp * sy
            q[k, 3] = cr * cp * sy - sr * sp * cy
            age = time_s - (gps_time_s[k] - gps_delay_s[k])
            for i in range(3):
                v[k, i] = gps_vel[k, i]
                p[k, i] = gps_ned[k, i] + gps_vel[k, i] * age
                ba[k, i] = 0.0
                bg[k, i] = 0.0
            w[k, 0] = w[k, 1] = 0.0
            alt = frame_alt_m - p[k, 2] + (p[k, 0] ** 2 + p[k, 1] ** 2) / (2 * EARTH_RADIUS_M)
            baro_offset_m[k] = baro_alt[k] - alt
            alignment_covariance(cov[k], maximum(gps_eph[k], tuning[T_GPS_POS_MIN]), wind)
            aligned[k] = True
            aligned_s[k] = time_s
            last_gps_s[k] = time_s
            for j in range(depth):
                for i in range(3):
                    buf_p[j, k, i] = p[k, i]
                    buf_v[j, k, i] = v[k, i]
        for i in range(3):
            buf_p[head, k, i] = p[k, i]
            buf_v[head, k, i] = v[k, i]
        any_aligned = any_aligned or aligned[k]
    if any_aligned:
        for k in range(n):
            dx[:] = 0.0
            c = cov[k]
            if aligned[k]:
                # -- GPS velocity and horizontal position against the state at the fix's measurement time
                if gps_fresh[k] and gps_3d[k] and _finite3(gps_ned[k]):
                    measured = gps_time_s[k] - gps_delay_s[k]
                    steps = np.rint((time_s - measured) / period_s)
                    steps = 0.0 if steps != steps else clip(steps, 0.0, depth - 1.0)
                    idx = (head - int(steps)) % depth
                    eph = gps_eph[k]
                    eph = 1e3 if eph != eph else min(eph, 1.7976931348623157e308)  # np.nan_to_num's
                    r_pos = maximum(eph, tuning[T_GPS_POS_MIN]) ** 2
                    r_vel = tuning[T_GPS_VEL_NOISE] ** 2
                    for axis in range(3):
                        _fuse_state(c, dx, 3 + axis, gps_vel[k, axis] - buf_v[idx, k, axis], r_vel)
                    for axis in range(2):
                        _fuse_state(c, dx, axis, gps_ned[k, axis] - buf_p[idx, k, axis], r_pos)
                    last_gps_s[k] = time_s
                # -- barometric height (the height reference)
                if baro_fresh[k] and np.isfinite(baro_alt[k]):
                    alt = baro_alt[k] - baro_offset_m[k]
                    z = frame_alt_m - alt + (p[k, 0] ** 2 + p[k, 1] ** 2) / (2 * EARTH_RADIUS_M)
                    _fuse_state(c, dx, 2, z - p[k, 2], tuning[T_BARO_NOISE] ** 2)
                # -- magnetometer heading
                if mag_fresh[k] and _finite3(mag_body[k]):
                    _rotation(q[k], r)
                    roll = math.atan2(r[2, 1], r[2, 2])
                    pitch = -math.asin(clip(r[2, 0], -1.0, 1.0))
                    yaw = math.atan2(r[1, 0], r[0, 0])
                    psi_m = _mag_heading(mag_body[k], roll, pitch, declination[k])
                    d = max(r[0, 0] ** 2 + r[1, 0] ** 2, 1e-6)
                    h[:] = 0.0
                    h[6] = -r[2, 0] * r[0, 0] / d
                    h[7] = -r[2, 0] * r[1, 0] / d
                    h[8] = 1.0
                    _fuse_scalar(c, dx, h, _wrap(psi_m - yaw), tuning[T_HEADING_NOISE] ** 2, ph)
                # -- true airspeed against |v − w| (fixed wings: it estimates the wind)
                if wind:
                    tas = ias[k] * math.sqrt(1.225 / maximum(air_density[k], 0.1))
                    if airspeed_fresh[k] and np.isfinite(tas) and tas > tuning[T_AIRSPEED_MIN]:
                        r0, r1, r2 = v[k, 0] - w[k, 0], v[k, 1] - w[k, 1], v[k, 2]
                        speed = max(math.sqrt(r0 * r0 + r1 * r1 + r2 * r2), 1.0)
                        h[:] = 0.0
                        h[3], h[4], h[5] = r0 / speed, r1 / speed, r2 / speed
                        h[15], h[16] = -r0 / speed, -r1 / speed
                        _fuse_scalar(c, dx, h, tas - speed, tuning[T_AIRSPEED_NOISE] ** 2, ph)
                # -- on the ground without GPS: a fake position at the last known one, zero velocity at rest
                if not on_ground[k] or time_s - last_gps_s[k] <= limits[L_GPS_AIDING_TIMEOUT_S]:
                    fake_active[k] = False
                elif time_s - last_fake_s[k] >= limits[L_GROUND_CONSTRAINT_PERIOD_S] - 1e-9:
                    if not fake_active[k]:
                        fake_active[k] = True
                        fake_anchor[k, 0] = p[k, 0] + dx[0]
                        fake_anchor[k, 1] = p[k, 1] + dx[1]
                    at_rest = rest_s[k] >= limits[L_AT_REST_S]
                    noise = tuning[T_FAKE_POS_AT_REST] if at_rest else tuning[T_FAKE_POS_ON_GROUND]
                    for axis in range(2):
                        _fuse_state(c, dx, axis, fake_anchor[k, axis] - p[k, axis], noise**2)
                    if at_rest:
                        for axis in range(3):
                            _fuse_state(c, dx, 3 + axis, -v[k, axis], tuning[T_ZERO_VEL_NOISE] ** 2)
                    last_fake_s[k] = time_s
            # -- inject the error state (every row, as the correction is zero where nothing was fused)
            for i in range(3):
                p[k, i] += dx[i]
                v[k, i] += dx[3 + i]
                ba[k, i] = clip(ba[k, i] + dx[9 + i], -1.0, 1.0)
                bg[k, i] = clip(bg[k, i] + dx[12 + i], -0.1, 0.1)
            _quat_from_rotvec(dx[6], dx[7], dx[8], dq)
            _quat_multiply_normalised(dq, q[k], q[k])
            if wind:
                w[k, 0] += dx[15]
                w[k, 1] += dx[16]
            # the buffered past moves with the correction (the next delayed innovation must not count it again)
            for j in range(depth):
                for i in range(3):
                    buf_p[j, k, i] += dx[i]
                    buf_v[j, k, i] += dx[3 + i]
    ekf_status(time_s, q, cov, aligned, aligned_s, last_gps_s, limits, euler_out, converged_out, pos_valid_out)
    return head
