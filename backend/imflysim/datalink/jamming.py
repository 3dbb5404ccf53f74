"""Jammers and interferers: extra noise at a receiver, by position, band and time.

Two kinds (``schema.datalink.JammerSpec``):
- a **transmitter** of peak EIRP ``eirp_dbm`` with an antenna pattern: its power at a
  receiver follows the air-to-ground path loss (no shadowing), the line of sight (a hill
  shields), the pattern towards the receiver and the receiver's antenna towards it;
- a **zone**: inside ``radius_m`` of the position (a sphere) the noise floor rises by
  ``noise_rise_db`` — a quick way to say "no link in this valley".

A jammer with a band spreads its power evenly over it; a receiver gets the share that
falls inside its own bandwidth. Without a band it hits every radio in full. A jammer is
on during ``[start_s, end_s)`` unless switched: :meth:`JammingField.switch` forces it on
or off (``None`` returns it to its schedule), the call REST and the referee make.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.datalink.propagation import antenna_gain_dbi, dbm_to_mw, path_loss_db
from imflysim.datalink.radio import Radio
from imflysim.datalink.sites import SitePosition, site_position
from imflysim.datalink.terrain import LineOfSight
from imflysim.schema.datalink import AntennaSpec, JammerSpec, LineOfSightMode, PropagationSpec


@dataclass(frozen=True)
class Jammer:
    name: str
    site: SitePosition
    eirp_dbm: float | None
    antenna: AntennaSpec
    radius_m: float | None
    noise_rise_db: float | None
    frequency_hz: float | None
    bandwidth_hz: float | None
    start_s: float
    end_s: float | None

    def scheduled(self, time_s: float) -> bool:
        return self.start_s <= time_s and (self.end_s is None or time_s < self.end_s)

    def band_share(self, radio: Radio) -> float:
        """The share of the jammer's power inside the receiver's bandwidth."""
        if self.frequency_hz is None or self.bandwidth_hz is None:
            return 1.0
        lo = max(self.frequency_hz - self.bandwidth_hz / 2, radio.frequency_hz - radio.bandwidth_hz / 2)
        hi = min(self.frequency_hz + self.bandwidth_hz / 2, radio.frequency_hz + radio.bandwidth_hz / 2)
        return max(hi - lo, 0.0) / self.bandwidth_hz


class JammingField:
    """The scenario's jammers about its origin, with their run-time switches."""

    def __init__(
        self,
        specs: Sequence[JammerSpec],
        origin: tuple[float, float, float],
        line_of_sight: LineOfSight,
        propagation: PropagationSpec,
    ):
        self.origin = origin
        self.line_of_sight = line_of_sight
        self.propagation = propagation
        jammers = []
        for spec in specs:
            site = site_position(spec.position, spec.height_m, origin, line_of_sight.ground)
            jammers.append(
                Jammer(
                    spec.name,
                    site,
                    spec.eirp_dbm,
                    spec.antenna,
                    spec.radius_m,
                    spec.noise_rise_db,
                    spec.frequency_hz,
                    spec.bandwidth_hz,
                    spec.start_s,
                    spec.end_s,
                )
            )
        self.jammers: tuple[Jammer, ...] = tuple(jammers)
        self.overrides: dict[str, bool | None] = {j.name: None for j in self.jammers}

    def __bool__(self) -> bool:
        return bool(self.jammers)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.jammers]

    def switch(self, name: str, active: bool | None) -> None:
        """Force jammer ``name`` on (True) or off (False), or back to its schedule (None)."""
        if name not in self.overrides:
            raise KeyError(f"no jammer {name!r} (jammers: {', '.join(self.names) or 'none'})")
        self.overrides[name] = active

    def active(self, time_s: float) -> np.ndarray:
        """Which jammers are on at ``time_s`` (one flag per jammer)."""
        return np.array(
            [
                self.overrides[j.name] if self.overrides[j.name] is not None else j.scheduled(time_s)
                for j in self.jammers
            ],
            dtype=bool,
        )

    def power_mw(
        self,
        radio: Radio,
        north_m: np.ndarray,
        east_m: np.ndarray,
        down_m: np.ndarray,
        lat_deg: np.ndarray,
        lon_deg: np.ndarray,
        alt_amsl_m: np.ndarray,
        height_agl_m: np.ndarray,
    ) -> np.ndarray:
        """Jamming power (mW) each jammer puts into ``radio`` at each position: ``(jammers, points)``,
        whether or not the jammer is on (see :meth:`active`)."""
        out = np.zeros((len(self.jammers), np.size(north_m)))
        for k, j in enumerate(self.jammers):
            share = j.band_share(radio)
            if share == 0.0:
                continue
            site = j.site
            dn, de, dd = north_m - site.north_m, east_m - site.east_m, down_m - site.down_m
            distance = np.sqrt(dn * dn + de * de + dd * dd)
            if j.radius_m is not None and j.noise_rise_db is not None:  # a zone (the schema gives both or neither)
                inside = distance <= j.radius_m
                out[k] = np.where(inside, radio.noise_mw * (10.0 ** (j.noise_rise_db / 10.0) - 1.0) * share, 0.0)
                continue
            loss = path_loss_db(
                self.propagation,
                radio.frequency_hz,
                distance,
                np.hypot(dn, de),
                np.full(distance.shape, site.height_agl_m),
                height_agl_m,
            )
            obstruction = self.line_of_sight.obstruction(
                np.full(distance.shape, site.north_m),
                np.full(distance.shape, site.east_m),
                np.full(distance.shape, site.alt_amsl_m),
                north_m,
                east_m,
                alt_amsl_m,
                distance,
                radio.frequency_hz,
            )
            assert j.eirp_dbm is not None, "a jammer is a zone or a transmitter (schema)"
            pattern = antenna_gain_dbi(j.antenna, dn, de, dd) - j.antenna.gain_dbi
            receive = antenna_gain_dbi(radio.spec.antenna, -dn, -de, -dd)
            level = j.eirp_dbm + pattern + receive - loss - obstruction.loss_db
            if self.line_of_sight.spec.mode == LineOfSightMode.BLOCK:
                level = np.where(obstruction.blocked, -np.inf, level)
            out[k] = dbm_to_mw(level) * share
        return out
