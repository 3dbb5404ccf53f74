"""The swarm layer in the referee: formation slots and the scoreboard fed to the overlays.

:class:`SwarmFeed` reads the live simulation's swarm coordinator (``sim/swarm.py``) and hands the
referee's typed overlay inputs (``overlays.py``) what it shows: a :class:`~imflysim.referee.overlays.FormationSlot`
for every follower of every formation (its slot now, placed from the leader's true position and
heading, in the referee's ENU frame), drawn by the formation layer as a ring with a line from the
vehicle (its slot error), and a :class:`~imflysim.referee.overlays.ScoreRow` per camp of the
engagement (its kills; the note: survivors, shots, rounds left) for the scoreboard. At most every
``period_s`` of simulated time, and only while the referee shows the live moment (a timeline scrubbed
into the past shows no slots of now). A replay server has no coordinator: nothing is fed.
"""

from __future__ import annotations

import logging

import numpy as np

from imflysim.referee.overlays import FormationSlot, Overlays, ScoreRow

log = logging.getLogger(__name__)

FEED_PERIOD_S = 0.2


class SwarmFeed:
    def __init__(self, overlays: Overlays, period_s: float = FEED_PERIOD_S):
        self.overlays = overlays
        self.period_s = period_s
        self._last_time_s: float | None = None
        self._fed_slots = False

    def update(self, runtime, shown, latest) -> None:
        """Feed the overlays for ``shown`` when it is the ``latest`` snapshot (see the module docstring)."""
        swarm = getattr(getattr(runtime.runner, "simulation", None), "swarm", None)
        if swarm is None or shown.frame != latest.frame:
            return
        if self._last_time_s is not None and 0.0 <= shown.time_s - self._last_time_s < self.period_s - 1e-9:
            return
        self._last_time_s = shown.time_s
        try:
            self._feed(swarm, shown)
        except Exception:  # the referee draws on whatever the feed does
            log.exception("referee: the swarm feed failed")

    def _feed(self, swarm, snapshot) -> None:
        slots: list[FormationSlot] = []
        for track in swarm.formations.values():
            followers, ned = track.slot_positions_ned(snapshot)
            for node_id, (n, e, d) in zip(followers, np.asarray(ned).tolist()):
                slots.append(FormationSlot(node_id, (e, n, -d)))
        if slots or self._fed_slots:
            self.overlays.set_formation_slots(slots)
            self._fed_slots = bool(slots)
        if swarm.engagements is not None:
            rows = [
                ScoreRow(
                    c.camp,
                    float(c.kills),
                    f"{c.survivors}/{c.nodes} left, {c.shots} shots, {c.rounds_left} rounds",
                )
                for c in swarm.engagements.scoreboard()
            ]
            if tuple(rows) != self.overlays.scores:
                self.overlays.set_scores(rows)
