"""Camps and engagements: who shoots whom, judged in simulated time, and the scoreboard.

The referee's model of a fight between camps (``scenario.engagement``,
``schema.swarm.EngagementSpec``). Every camp is hostile to every other. A node's weapon
is a cone about its nose (the body x axis, from its attitude) with a half-angle and a
range (and a minimum range). A live, armed node with ammunition left *tracks* every live
enemy inside its cone; once an enemy has stayed inside it without a break for the
weapon's dwell time, the node fires one shot at it (one shot per node per step, at the
enemy it has tracked longest, the first by id among equals), which kills with the weapon's probability of kill. A
shot uses one round and starts that pair's dwell over. A killed node is out: it can no
longer shoot or be shot, and what it does next (land, or freeze and be removed) is the
scenario's ``on_hit``, carried out by the simulation (phase B).

**Simultaneous and deterministic.** All the shots of one step are judged together:
a node killed in a step still fires its own shot of that step, and several shooters can
kill the same target (each is credited). The kill draw of a shot is a counter-based
draw (``datalink/randomness.py``) of the seed, the shooter's and the target's ids and
the shooter's round number, so the outcome does not depend on the order of nodes, on
shards, or on anything else that happens in the run. The dwell is counted in steps of
the caller's clock: a pair enters the cone at the first step it is seen inside it, and
the shot comes at the first step at least ``dwell_s`` later.

Vectorised over shooter × target pairs (``(n, n)`` arrays of plain ufuncs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.datalink import randomness
from imflysim.schema.swarm import EngagementEnd, EngagementSpec, OnHit

_STREAM = randomness.key_of("swarm.engagement")
_EPS_S = 1e-9


@dataclass(frozen=True)
class Shot:
    """Event: ``shooter`` fired at ``target`` (``killed``: the target is out)."""

    time_s: float
    shooter: str
    shooter_camp: str
    target: str
    target_camp: str
    range_m: float
    off_axis_deg: float
    """The target's angle off the shooter's nose."""
    round: int
    """The shooter's round number (1 for its first shot)."""
    killed: bool


@dataclass(frozen=True)
class NodeOut:
    """Event: ``node`` is out (hit by ``by``); the simulation lands it or freezes and removes it (``on_hit``)."""

    time_s: float
    node: str
    camp: str
    by: tuple[str, ...]
    on_hit: OnHit


@dataclass(frozen=True)
class EngagementOver:
    """Event: the engagement ended (at most one camp left, or its time limit)."""

    time_s: float
    winner: str | None
    reason: str


EngagementEvent = Shot | NodeOut | EngagementOver


@dataclass(frozen=True)
class CampScore:
    camp: str
    nodes: int
    survivors: int
    shots: int
    kills: int
    """Enemies this camp's shots killed (a target killed by two shots at once counts for both)."""
    losses: int
    rounds_left: int


@dataclass(frozen=True)
class EngagementResult:
    """The summary of a run's engagement (``imflysim run``, ``GET /api/referee/score`` in phase B)."""

    time_s: float
    """When it ended (or the last step judged, if it has not)."""
    over: bool
    winner: str | None
    """The only camp with nodes left; ``None`` for a draw or while undecided."""
    reason: str
    survivors: dict[str, tuple[str, ...]]
    camps: tuple[CampScore, ...]
    shots: int
    kills: int


class Engagements:
    """The engagement state of one run: who is alive, rounds left, dwell clocks, the event log."""

    def __init__(self, spec: EngagementSpec, node_ids, node_camps, seed: int):
        node_ids = list(node_ids)
        node_camps = list(node_camps)
        if len(node_ids) != len(node_camps):
            raise ValueError(f"{len(node_ids)} node ids, {len(node_camps)} camps")
        if len(set(node_ids)) != len(node_ids):
            raise ValueError("node ids must be distinct")
        self.spec = spec
        self.node_ids = node_ids
        self.node_camps = node_camps
        self.index = {n: k for k, n in enumerate(node_ids)}
        self.camps = list(dict.fromkeys(node_camps))
        self.seed = int(seed)
        n = len(node_ids)
        weapons = [spec.weapon_of(c) for c in node_camps]
        self.armed = np.array([w is not None for w in weapons], dtype=bool)
        self.cos_half = np.array([math.cos(math.radians(w.half_angle_deg)) if w else 2.0 for w in weapons])
        self.range_m = np.array([w.range_m if w else 0.0 for w in weapons])
        self.min_range_m = np.array([w.min_range_m if w else 0.0 for w in weapons])
        self.dwell_s = np.array([w.dwell_s if w else math.inf for w in weapons])
        self.pk = np.array([w.pk if w else 0.0 for w in weapons])
        self.rounds_left = np.array([w.ammunition if w else 0 for w in weapons], dtype=np.int64)
        self.rounds_fired = np.zeros(n, dtype=np.int64)
        self.kills = np.zeros(n, dtype=np.int64)
        self.alive = np.ones(n, dtype=bool)
        camp_index = np.array([self.camps.index(c) for c in node_camps], dtype=np.int64)
        self.hostile = camp_index[:, None] != camp_index[None, :]
        self.in_cone_since_s = np.full((n, n), np.nan)
        """``[shooter, target]``: when the target entered the shooter's cone (NaN: not inside)."""
        self.id_rank = np.argsort(np.argsort(np.array(node_ids, dtype=object)))
        """Each node's place in the sorted node ids (the order-free tie-break)."""
        self.keys = np.array([randomness.key_of(i) for i in node_ids], dtype=np.uint64)
        self.events: list[EngagementEvent] = []
        self.over = False
        self.winner: str | None = None
        self.reason = ""
        self.time_s = 0.0

    def remove(self, node_id: str) -> None:
        """Take ``node_id`` out of the engagement for another reason (a crash, an operator)."""
        k = self.index[node_id]
        self.alive[k] = False
        self.in_cone_since_s[k, :] = np.nan
        self.in_cone_since_s[:, k] = np.nan

    def step(self, time_s: float, positions_ned_m: np.ndarray, quat_wxyz: np.ndarray) -> tuple[EngagementEvent, ...]:
        """Judge the engagement at ``time_s`` from every node's position (n, 3) and attitude (n, 4, body FRD →
        NED), rows in ``node_ids`` order; returns this step's events (also kept in :attr:`events`)."""
        pos = np.asarray(positions_ned_m, dtype=float)
        quat = np.asarray(quat_wxyz, dtype=float)
        n = len(self.node_ids)
        if pos.shape != (n, 3) or quat.shape != (n, 4):
            raise ValueError(f"positions (n, 3) and quaternions (n, 4) for {n} nodes, not {pos.shape}, {quat.shape}")
        if time_s < self.time_s - _EPS_S:
            raise ValueError(f"time goes forward: {time_s} s after {self.time_s} s")
        self.time_s = float(time_s)
        if self.over:
            return ()
        out: list[EngagementEvent] = []
        w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
        nose = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=1)  # body x in NED
        d = pos[None, :, :] - pos[:, None, :]  # [shooter, target]
        rng = np.sqrt((d * d).sum(axis=2))
        along = (d * nose[:, None, :]).sum(axis=2)
        cos_off = np.divide(along, rng, out=np.full_like(rng, -1.0), where=rng > 0)
        can_shoot = self.alive & self.armed & (self.rounds_left > 0)
        inside = (
            can_shoot[:, None]
            & self.alive[None, :]
            & self.hostile
            & (rng > 0)
            & (rng <= self.range_m[:, None])
            & (rng >= self.min_range_m[:, None])
            & (cos_off >= self.cos_half[:, None])
        )
        since = self.in_cone_since_s
        since[~inside] = np.nan
        since[inside & np.isnan(since)] = time_s
        tracked_s = np.where(inside, time_s - since, -np.inf)
        ready = inside & (tracked_s >= self.dwell_s[:, None] - _EPS_S)
        shooters = np.nonzero(ready.any(axis=1))[0]
        if len(shooters):
            # each shooter fires at the target it has tracked longest (among equals, the first by node id, so the
            # choice does not depend on the order of the nodes)
            tracked = np.where(ready, tracked_s, -np.inf)[shooters]
            longest = ready[shooters] & (tracked == tracked.max(axis=1)[:, None])
            targets = np.argmin(np.where(longest, self.id_rank[None, :], len(self.node_ids)), axis=1)
            rounds = self.rounds_fired[shooters] + 1
            draw = randomness.uniform_array(
                randomness.combine_array(
                    randomness.combine(self.seed, _STREAM),
                    self.keys[shooters],
                    self.keys[targets],
                    rounds.astype(np.uint64),
                )
            )
            killed = draw < self.pk[shooters]
            self.rounds_fired[shooters] = rounds
            self.rounds_left[shooters] -= 1
            since[shooters, targets] = time_s  # the next shot at it needs a new dwell
            killers: dict[int, list[str]] = {}
            for s, t, r, k in zip(shooters.tolist(), targets.tolist(), rounds.tolist(), killed.tolist()):
                off = math.degrees(math.acos(max(-1.0, min(1.0, float(cos_off[s, t])))))
                out.append(
                    Shot(
                        self.time_s,
                        self.node_ids[s],
                        self.node_camps[s],
                        self.node_ids[t],
                        self.node_camps[t],
                        float(rng[s, t]),
                        off,
                        r,
                        k,
                    )
                )
                if k:
                    self.kills[s] += 1
                    killers.setdefault(t, []).append(self.node_ids[s])
            for t in sorted(killers):
                self.remove(self.node_ids[t])
                out.append(
                    NodeOut(self.time_s, self.node_ids[t], self.node_camps[t], tuple(killers[t]), self.spec.on_hit)
                )
        out += self._check_end()
        self.events += out
        return tuple(out)

    def finish(self, time_s: float) -> tuple[EngagementEvent, ...]:
        """End the engagement at the end of the run (if it has not ended), judging by survivors."""
        if self.over:
            return ()
        self.time_s = max(self.time_s, float(time_s))
        event = self._end("end of the run")
        self.events.append(event)
        return (event,)

    def _check_end(self) -> list[EngagementEvent]:
        if self.spec.time_limit_s is not None and self.time_s >= self.spec.time_limit_s - _EPS_S:
            return [self._end(f"time limit {self.spec.time_limit_s:g} s")]
        if self.spec.end is EngagementEnd.LAST_CAMP and len(self.camps) > 1:
            left = [c for c in self.camps if self._survivors(c)]
            if len(left) <= 1:
                return [self._end("one camp left" if left else "no camp left")]
        return []

    def _end(self, reason: str) -> EngagementOver:
        counts = {c: len(self._survivors(c)) for c in self.camps}
        best = max(counts.values(), default=0)
        leaders = [c for c, k in counts.items() if k == best and k > 0]
        self.over = True
        self.winner = leaders[0] if len(leaders) == 1 else None
        self.reason = reason
        return EngagementOver(self.time_s, self.winner, reason)

    def _survivors(self, camp: str) -> tuple[str, ...]:
        return tuple(n for n, c, a in zip(self.node_ids, self.node_camps, self.alive) if c == camp and a)

    def scoreboard(self) -> tuple[CampScore, ...]:
        out = []
        for camp in self.camps:
            members = np.array([c == camp for c in self.node_camps])
            out.append(
                CampScore(
                    camp,
                    int(members.sum()),
                    int((members & self.alive).sum()),
                    int(self.rounds_fired[members].sum()),
                    int(self.kills[members].sum()),
                    int((members & ~self.alive).sum()),
                    int(self.rounds_left[members].sum()),
                )
            )
        return tuple(out)

    def result(self) -> EngagementResult:
        shots = [e for e in self.events if isinstance(e, Shot)]
        return EngagementResult(
            self.time_s,
            self.over,
            self.winner,
            self.reason,
            {c: self._survivors(c) for c in self.camps},
            self.scoreboard(),
            len(shots),
            sum(1 for s in shots if s.killed),
        )
