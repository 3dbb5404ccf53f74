"""A shard's sensors: its nodes' sensor models stepped on their JSBSim truth.

:class:`ShardSensors` holds one :class:`~imflysim.sensors.suite.GroupSensors` per
scenario group present in the shard (rows of the shard). The shard reads the IMU truth
(specific force, inertial rates) of every sensing node after every physics frame — six
property reads a node (``physics.fdm.JSBSimFDM.imu_getters``) — and hands the frames to
:meth:`ShardSensors.sample` once per snapshot with the state rows; the IMU model steps
through the frames in one vectorised call, the slower sensors step once per snapshot
(a sensor faster than the snapshot rate gives its latest sample per snapshot).

The result, :class:`SensorSample`, is plain data: the groups' frozen
:class:`~imflysim.sensors.suite.SensorFrame`\\ s (they travel in the snapshot: REST,
MAVLink and the recorder read them there) and the shard-wide
:class:`~imflysim.autopilot.estimator.SensorInputs` the estimators fuse.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

import numpy as np

from imflysim.autopilot.estimator import SensorInputs
from imflysim.frames import FT_TO_M
from imflysim.physics.fdm import AIR_FIELDS, AIR_SCALE, FIELD_INDEX
from imflysim.schema.sensors import GpsOutageZone
from imflysim.sensors.gps import FIX_3D_CODE, GpsSample
from imflysim.sensors.kernels import air_density, euler_quat, finite_rows, snapshot_truth
from imflysim.sensors.suite import GroupSensors, SensorFrame
from imflysim.sensors.truth import GroundTruth

_F = FIELD_INDEX
_MASS = AIR_FIELDS.index("mass_slugs")
_R_AIR = 287.05287
LBF_PER_SLUG_TO_MPS2 = FT_TO_M
"""lbf / slug = ft/s²: the specific force's factor of ``physics.fdm.imu_si``, which the sample's compiled IMU truth
(``kernels.snapshot_truth``) applies (tests/test_sensor_kernels.py compares the two bit for bit)."""
DECLINATION_LOOKUP_S = 1.0
"""The estimator's declination is looked up at a vehicle's fix at most this often (PX4's EKF2 checks its WMM
table at the GPS position once a second: ``_wmm_gps_time_last_checked``); at every fix it cost more than all the
sensor models but the IMU (docs/benchmarks.md §9)."""


@dataclass(frozen=True)
class SensorContext:
    """What every sensor group of a scenario shares (plain data)."""

    physics_rate_hz: float
    date: datetime
    origin: tuple[float, float, float]
    outage_zones: tuple[GpsOutageZone, ...] = ()


@dataclass(frozen=True)
class SensorSample:
    """A shard's sensor output at one snapshot: per group ``(shard rows, frame)`` and the fused inputs."""

    groups: tuple[tuple[np.ndarray, SensorFrame], ...]
    inputs: SensorInputs


class ShardSensors:
    """The sensor models of one shard's nodes, grouped as in the scenario."""

    def __init__(self, specs, context: SensorContext):
        self.count = len(specs)
        by_group: dict[str, list[int]] = {}
        for k, spec in enumerate(specs):
            if spec.sensors is not None:
                by_group.setdefault(spec.info.group, []).append(k)
        self.groups: list[tuple[np.ndarray, GroupSensors]] = []
        for rows in by_group.values():
            first = specs[rows[0]]
            suite = GroupSensors(
                first.sensors,
                [specs[k].info.node_id for k in rows],
                [specs[k].seed for k in rows],
                context.physics_rate_hz,
                context.date,
                context.origin,
                context.outage_zones,
                fixed_wing=first.info.vehicle_type == "fixed_wing",
            )
            self.groups.append((np.array(rows, dtype=np.intp), suite))
        self.sensing = np.zeros(self.count, dtype=bool)
        for group_rows, _ in self.groups:
            self.sensing[group_rows] = True
        self.reads_imu = any(suite.imu is not None for _, suite in self.groups)
        self._declination = np.zeros(self.count)
        self._declination_s = np.full(self.count, -np.inf)
        """When each row's declination was last looked up."""
        self._last_time_s: float | None = None
        self._whole = [bool(np.array_equal(rows, np.arange(self.count))) for rows, _ in self.groups]
        """Each group: it is every row of the shard in order (then it is read and written through views)."""
        self._blank = _Blank(self.count)
        self._all_whole = self._whole == [True]
        """One group, every row in order (the usual case): its samples become the inputs' arrays, no blank copied."""
        self._gps_columns: list[tuple[np.ndarray, np.ndarray]] = [(np.zeros((0, 3)), np.zeros(0, dtype=bool))] * len(
            self.groups
        )
        """Each group's latest fix as the estimator reads it (latitude, longitude, altitude columns; a 3D fix), made
        once per fix: a GPS sample stays the same object for several snapshots."""
        self._previous: list[SensorFrame | None] = [None] * len(self.groups)
        """Each group's previous frame: a model that has nothing new returns the same sample object
        (whose ``fresh`` rows are those of when it was made), so only a new object is fresh."""

    def __bool__(self) -> bool:
        return bool(self.groups)

    def group_of(self, row: int) -> tuple[int, GroupSensors] | None:
        """(row within the group, the group's suite) of shard row ``row``."""
        for rows, suite in self.groups:
            hit = np.nonzero(rows == row)[0]
            if hit.size:
                return int(hit[0]), suite
        return None

    def sample(
        self, time_s: float, states: np.ndarray, air_raw: np.ndarray, imu_raw: np.ndarray, frame_times_s: list[float]
    ) -> SensorSample:
        """Step every model to ``time_s``. ``states``: SI state rows of every shard node; ``air_raw``
        ``(n, len(AIR_FIELDS))`` JSBSim units; ``imu_raw`` ``(frames, n, 6)`` the IMU truth read after
        each of ``frame_times_s`` (JSBSim units)."""
        n = self.count
        air, half, quat = np.empty(air_raw.shape), np.empty((n, 3)), np.empty((n, 4))
        imu = np.empty(imu_raw.shape if len(frame_times_s) else (0, n, 6))
        # the air rows and the IMU frames in SI, the half Euler angles (frames.euler_to_quat's): one kernel
        snapshot_truth(
            air_raw, AIR_SCALE, _MASS, imu_raw[: len(imu)], LBF_PER_SLUG_TO_MPS2, states, _ROLL, air, imu, half
        )
        euler_quat(np.cos(half), np.sin(half), quat)
        dt = 0.0 if self._last_time_s is None else time_s - self._last_time_s
        self._last_time_s = time_s
        # one group of every row (the usual case): its inputs are made at once from its frame (_whole_inputs),
        # else each group writes its rows into shard-wide arrays (_Inputs, _fill)
        inputs = None if self._all_whole else _Inputs(self._blank)
        whole_inputs = None
        frames_out = []
        last_force = imu[-1, :, 0:3] if len(imu) else np.tile([0.0, 0.0, -9.80665], (n, 1))
        last_rates = imu[-1, :, 3:6] if len(imu) else states[:, _F["p_radps"] : _F["r_radps"] + 1]
        for g, (rows, suite) in enumerate(self.groups):
            # a group that is the whole shard (the usual case) is read and written through views, not row copies
            whole = self._whole[g]
            at = _EVERY if whole else rows
            st, air_at = (states, air) if whole else (states[rows], air[rows])
            truth = GroundTruth(
                time_s=time_s,
                lat_deg=st[:, _LAT],
                lon_deg=st[:, _LON],
                alt_amsl_m=st[:, _ALT],
                alt_agl_m=st[:, _AGL],
                vel_ned_mps=st[:, _VEL_N : _VEL_D + 1],
                quat_wxyz=quat if whole else quat[rows],
                rates_body_radps=last_rates if whole else last_rates[rows],
                specific_force_body_mps2=last_force if whole else last_force[rows],
                true_airspeed_mps=st[:, _TAS],
                static_pressure_pa=air_at[:, 0],
                temperature_k=air_at[:, 1],
                air_density_kgpm3=air_at[:, 2],
            )
            imu_sample = imu_parts = None
            if suite.imu is not None:
                if len(frame_times_s):
                    imu_sample, dv, dth, valid = suite.imu.step_frames(frame_times_s, imu, rows)
                else:
                    imu_sample = suite.imu.step(truth)
                    dv = imu_sample.accel_body_mps2 * dt
                    dth = imu_sample.gyro_body_radps * dt
                    valid = finite_rows(dv)
                imu_parts = (dv, dth, valid)  # (made for this sample alone: taken, not copied)
                if inputs is not None:
                    inputs.imu_dvel[at] = dv
                    inputs.imu_dtheta[at] = dth
                    inputs.imu_gyro[at] = imu_sample.gyro_body_radps
                    if dt > 0:  # (else no row is valid: the blank's)
                        inputs.imu_valid[at] = valid
            frame = SensorFrame(
                gps=None if suite.gps is None else suite.gps.step(truth),
                imu=imu_sample,
                baro=None if suite.baro is None else suite.baro.step(truth),
                mag=None if suite.mag is None else suite.mag.step(truth),
                airspeed=None if suite.airspeed is None else suite.airspeed.step(truth),
                rangefinder=None if suite.rangefinder is None else suite.rangefinder.step(truth),
            )
            frames_out.append((rows, frame))
            if inputs is None:
                whole_inputs = self._whole_inputs(rows, frame, suite, self._previous[g], imu_parts, dt)
            else:
                self._fill(g, inputs, rows, at, frame, suite, self._previous[g])
            self._previous[g] = frame
        if inputs is not None:
            whole_inputs = inputs.freeze(dt, self._declination)
        assert whole_inputs is not None
        return SensorSample(tuple(frames_out), whole_inputs)

    def _gps_fix(
        self, g: int, rows: np.ndarray, gps: GpsSample, suite: GroupSensors, gps_new: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """Group ``g``'s latest fix as the estimator reads it, ``(lla (n, 3), 3D (n,))`` (made once per fix), and the
        declination at a new fix, once a second (PX4 looks it up in its WMM table at the GPS position)."""
        if gps_new:
            self._gps_columns[g] = (
                np.stack([gps.lat_deg, gps.lon_deg, gps.alt_amsl_m], axis=1),
                gps.fix_type >= FIX_3D_CODE,
            )
        lla, fix_3d = self._gps_columns[g]
        if suite.mag is not None and gps_new and gps.fresh.any():
            due = gps.time_s - self._declination_s[rows] >= DECLINATION_LOOKUP_S
            fix = gps.fresh & fix_3d & due  # (its 3D rows, made above: comparing with the enum costs ≈ 6 µs)
            if fix.any():
                hit = np.nonzero(fix)[0]
                field = suite.mag.grid.field_ned_nt(gps.lat_deg[hit], gps.lon_deg[hit], gps.alt_amsl_m[hit])
                self._declination[rows[hit]] = np.arctan2(field[:, 1], field[:, 0])
                self._declination_s[rows[hit]] = gps.time_s[hit]
        return lla, fix_3d

    def _whole_inputs(
        self,
        rows: np.ndarray,
        frame: SensorFrame,
        suite: GroupSensors,
        previous: SensorFrame | None,
        imu_parts: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        dt: float,
    ) -> SensorInputs:
        """The inputs of a shard whose one group is every row: what :meth:`_fill` and :meth:`_Inputs.freeze` make of
        it (each array the sample's own: a copy of a sample's array, or one made for this sample), at once."""
        blank = self._blank
        if imu_parts is not None and frame.imu is not None:
            dv, dth, valid = imu_parts
            gyro = frame.imu.gyro_body_radps.copy()
            if not dt > 0:  # (no row is valid: the blank's)
                valid = blank.no.copy()
        else:
            dv, dth, gyro, valid = blank.v3.copy(), blank.v3.copy(), blank.v3.copy(), blank.no.copy()
        gps = frame.gps
        if gps is not None:
            gps_new = previous is None or previous.gps is not gps
            lla, fix_3d = self._gps_fix(0, rows, gps, suite, gps_new)
            gps_fresh = gps.fresh.copy() if gps_new else blank.no.copy()  # (a sample not new: nothing is fresh)
            gps_time, gps_lla, gps_vel = gps.time_s.copy(), lla.copy(), gps.vel_ned_mps.copy()
            gps_eph, gps_3d = gps.eph_m.copy(), fix_3d.copy()
        else:
            gps_fresh, gps_time, gps_lla, gps_vel = (
                blank.no.copy(),
                blank.nan.copy(),
                blank.nan3.copy(),
                blank.nan3.copy(),
            )
            gps_eph, gps_3d = blank.nan.copy(), blank.no.copy()
        baro = frame.baro
        if baro is not None:
            baro_fresh = baro.fresh.copy() if previous is None or previous.baro is not baro else blank.no.copy()
            baro_alt = baro.alt_m.copy()
            density = np.empty(len(baro.pressure_pa))
            air_density(baro.pressure_pa, baro.temperature_c, _R_AIR, density)
        else:
            baro_fresh, baro_alt, density = blank.no.copy(), blank.nan.copy(), blank.density.copy()
        mag = frame.mag
        if mag is not None:
            mag_fresh = mag.fresh.copy() if previous is None or previous.mag is not mag else blank.no.copy()
            mag_body = mag.field_body_gauss.copy()
        else:
            mag_fresh, mag_body = blank.no.copy(), blank.nan3.copy()
        air = frame.airspeed
        if air is not None:
            air_fresh = air.fresh.copy() if previous is None or previous.airspeed is not air else blank.no.copy()
            ias = air.indicated_airspeed_mps.copy()
        else:
            air_fresh, ias = blank.no.copy(), blank.nan.copy()
        return SensorInputs(
            imu_dtheta_rad=dth,
            imu_dvel_mps=dv,
            imu_gyro_radps=gyro,
            imu_valid=valid,
            imu_dt_s=dt,
            gps_fresh=gps_fresh,
            gps_time_s=gps_time,
            gps_lla=gps_lla,
            gps_vel_ned_mps=gps_vel,
            gps_eph_m=gps_eph,
            gps_3d=gps_3d,
            baro_fresh=baro_fresh,
            baro_alt_m=baro_alt,
            air_density_kgpm3=density,
            mag_fresh=mag_fresh,
            mag_body_gauss=mag_body,
            declination_rad=self._declination.copy(),
            airspeed_fresh=air_fresh,
            indicated_airspeed_mps=ias,
        )

    def _fill(
        self,
        g: int,
        inputs: _Inputs,
        rows: np.ndarray,
        at: np.ndarray | slice,
        frame: SensorFrame,
        suite: GroupSensors,
        previous: SensorFrame | None,
    ) -> None:
        """Write group ``g``'s samples into the shard-wide inputs (``at``: the group's rows, or every row)."""
        gps = frame.gps
        if gps is not None:
            gps_new = previous is None or previous.gps is not gps
            if gps_new:  # (else nothing is fresh: the blank's)
                inputs.gps_fresh[at] = gps.fresh
            lla, fix_3d = self._gps_fix(g, rows, gps, suite, gps_new)
            inputs.gps_time_s[at] = gps.time_s
            inputs.gps_lla[at] = lla
            inputs.gps_vel[at] = gps.vel_ned_mps
            inputs.gps_eph[at] = gps.eph_m
            inputs.gps_3d[at] = fix_3d
        # a sample that is the previous snapshot's (nothing new) leaves its fresh rows the blank's: none
        baro = frame.baro
        if baro is not None:
            if previous is None or previous.baro is not baro:
                inputs.baro_fresh[at] = baro.fresh
            inputs.baro_alt[at] = baro.alt_m
            density = np.empty(len(baro.pressure_pa))
            air_density(baro.pressure_pa, baro.temperature_c, _R_AIR, density)
            inputs.air_density[at] = density
        mag = frame.mag
        if mag is not None:
            if previous is None or previous.mag is not mag:
                inputs.mag_fresh[at] = mag.fresh
            inputs.mag_body[at] = mag.field_body_gauss
        air = frame.airspeed
        if air is not None:
            if previous is None or previous.airspeed is not air:
                inputs.airspeed_fresh[at] = air.fresh
            inputs.ias[at] = air.indicated_airspeed_mps


_EVERY = slice(None)
_LAT, _LON, _ALT, _AGL = _F["lat_deg"], _F["lon_deg"], _F["alt_amsl_m"], _F["alt_agl_m"]
_VEL_N, _VEL_D, _TAS = _F["vel_n_mps"], _F["vel_d_mps"], _F["tas_mps"]
_ROLL, _YAW = _F["roll_rad"], _F["yaw_rad"]
assert (_F["pitch_rad"], _YAW) == (_ROLL + 1, _ROLL + 2), "the Euler angles are adjacent state columns"


class _Blank:
    """The shard-wide input arrays before any group writes them (read-only: each sample's :class:`_Inputs`
    copies those it writes rows of, and those left as they are)."""

    def __init__(self, n: int):
        self.v3 = _frozen(np.zeros((n, 3)))
        self.nan = _frozen(np.full(n, np.nan))
        self.nan3 = _frozen(np.full((n, 3), np.nan))
        self.no = _frozen(np.zeros(n, dtype=bool))
        self.density = _frozen(np.full(n, 1.225))

    def __setstate__(self, state: dict) -> None:
        # a pickled array comes back writable: read-only again, or a sample would take a blank for its own array
        self.__dict__.update({name: _frozen(array) for name, array in state.items()})


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class _Inputs:
    """Mutable shard-wide arrays while the samples of several groups are assembled (frozen into
    :class:`SensorInputs`): copies of the blank's, into which the groups write their rows."""

    def __init__(self, blank: _Blank):
        take = np.copy  # (the blank is read-only and shared by every sample: copies to write rows into)
        self.imu_dvel = take(blank.v3)
        self.imu_dtheta = take(blank.v3)
        self.imu_gyro = take(blank.v3)
        self.imu_valid = take(blank.no)
        self.gps_fresh = take(blank.no)
        self.gps_time_s = take(blank.nan)
        self.gps_lla = take(blank.nan3)
        self.gps_vel = take(blank.nan3)
        self.gps_eph = take(blank.nan)
        self.gps_3d = take(blank.no)
        self.baro_fresh = take(blank.no)
        self.baro_alt = take(blank.nan)
        self.air_density = take(blank.density)
        self.mag_fresh = take(blank.no)
        self.mag_body = take(blank.nan3)
        self.airspeed_fresh = take(blank.no)
        self.ias = take(blank.nan)

    def freeze(self, imu_dt_s: float, declination: np.ndarray) -> SensorInputs:
        """The inputs (every array the sample's own and writable: the copies made above)."""
        return SensorInputs(
            imu_dtheta_rad=self.imu_dtheta,
            imu_dvel_mps=self.imu_dvel,
            imu_gyro_radps=self.imu_gyro,
            imu_valid=self.imu_valid,
            imu_dt_s=imu_dt_s,
            gps_fresh=self.gps_fresh,
            gps_time_s=self.gps_time_s,
            gps_lla=self.gps_lla,
            gps_vel_ned_mps=self.gps_vel,
            gps_eph_m=self.gps_eph,
            gps_3d=self.gps_3d,
            baro_fresh=self.baro_fresh,
            baro_alt_m=self.baro_alt,
            air_density_kgpm3=self.air_density,
            mag_fresh=self.mag_fresh,
            mag_body_gauss=self.mag_body,
            declination_rad=declination.copy(),
            airspeed_fresh=self.airspeed_fresh,
            indicated_airspeed_mps=self.ias,
        )
