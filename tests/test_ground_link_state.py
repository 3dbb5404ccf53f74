"""One ground-link state: the coordinator updates it, the snapshot carries it, both MAVLink gates decide by it.

Before, the coordinator and the two gates (the MAVLink I/O thread's and the streamer's) each kept and
updated their own copy of every node's ground link, on their own 0.1 s schedules and with a jammer
switch reaching each by another path: a link the coordinator had lost was still passed by a gate for
up to a tenth of a second, and the other way round."""

from __future__ import annotations

import pickle

import pytest

from imflysim.datalink.ground import Direction, GroundLinkState, LinkState
from imflysim.mavlink.ground import STATE_PART_NODES, GroundGate, GroundSetup, RadioReport
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

DATALINK = {
    "ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}}],
    "jammers": [  # around the quads only: their receivers drown, the station's and the wings' do not
        {"name": "noise", "position": {"north_m": 200, "east_m": 0}, "radius_m": 150, "noise_rise_db": 60}
        | {"start_s": 1e6}
    ],
}


def _scenario():
    """Two wings at the station at 120 m, two quads on the ground 200 m north of it (in the jammer's zone)."""
    return make_scenario(
        groups=[
            {"name": "wing", "count": 2, "model": "imfly_fw", "camp": "red", "altitude_m": 120}
            | {"layout": {"type": "line", "spacing_m": 60}, "estimator": "truth"},
            {"name": "quad", "count": 2, "model": "imfly_quad", "camp": "red", "altitude_m": 0}
            | {"layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}}, "estimator": "truth"},
        ],
        datalink=DATALINK,
    )


class _Gates:
    """The two gates wired as the MAVLink service wires them: the I/O thread's follows the snapshot's
    state, the streamer's gets it in parts over a (pickling) control channel."""

    def __init__(self, setup: GroundSetup):
        self.up, self.down = GroundGate(setup, Direction.UP), GroundGate(setup, Direction.DOWN)

    def feed(self, snap) -> None:
        self.up.tick(snap.time_s)
        self.up.follow(snap.ground_link)
        state = snap.ground_link
        for lo in range(0, len(state), STATE_PART_NODES):
            self.down.follow_part(pickle.loads(pickle.dumps(state.part(lo, lo + STATE_PART_NODES))))
        self.down.tick(snap.time_s)


def _same(a: GroundLinkState, b: GroundLinkState) -> bool:
    return pickle.dumps(a) == pickle.dumps(b)  # (NaN levels compare unequal; their bytes do not)


def test_the_gates_decide_by_the_coordinators_state_at_every_snapshot_and_a_jammer_cuts_all_sides_at_once():
    scenario = _scenario()
    sim = Simulation(scenario)
    link = sim.datalink
    setup = GroundSetup.of(scenario)
    assert link is not None and setup is not None
    gates = _Gates(setup)
    quads = [sim.nodes.index(n) for n in sim.nodes if n.node_id.startswith("quad")]
    wings = [sim.nodes.index(n) for n in sim.nodes if n.node_id.startswith("wing")]
    seen = 0
    switched_at = None
    lost_snapshots = 0
    for step in range(90):  # 3 s at 30 snapshots a second; the jammer on after 1 s, off after 2 s
        if step == 30:
            link.switch_jammer("noise", True, sim.latest.time_s)
            switched_at = sim.latest.time_s
        if step == 60:
            link.switch_jammer("noise", None, sim.latest.time_s)
        snap = sim.step()
        gates.feed(snap)
        owner = link.read_ground(lambda g: g.state)
        assert snap.ground_link is owner  # the snapshot carries the coordinator's one state
        assert gates.up.state is owner and _same(gates.down.state, owner)
        seen = max(seen, owner.sequence)
        for i in quads + wings:
            connected = owner.connected[i]
            assert gates.up.connected(i) == gates.down.connected(i) == connected
            if not connected:  # a 60 dB noise rise at the quads: nothing the station sends them gets through
                assert gates.up.send(i, 21) is None and i in quads and step >= 30
        if 30 <= step < 60 and not any(owner.connected[i] for i in quads):
            lost_snapshots += 1
    assert seen >= 20  # an update about every 0.1 s of simulated time (28 here: 3 or 4 boundaries apart)
    # the quads were lost from the first boundary after the switch until it was undone, on every side
    assert lost_snapshots == 30 and switched_at is not None
    assert all(owner.connected[i] for i in quads + wings)
    events = [e for e in link.events_after(0)[1] if getattr(e, "state", None) is not None]
    lost = [e for e in events if e.state == LinkState.LOST]
    assert sorted(e.node_id for e in lost) == sorted(sim.nodes[i].node_id for i in quads)
    assert all(e.time_s == pytest.approx(switched_at + 1 / 30) for e in lost)


def test_a_gate_refuses_a_state_that_is_not_its_links_and_keeps_its_own():
    scenario = _scenario()
    sim = Simulation(scenario)
    setup = GroundSetup.of(scenario)
    assert setup is not None
    gate = GroundGate(setup, Direction.UP)
    snap = sim.step()
    state = snap.ground_link
    assert state is not None and len(state) == 4
    before = gate.state
    with pytest.raises(ValueError, match=r"nodes 0…2, this ground link has 4"):
        gate.link.follow(state.part(0, 3))
    later = state
    while later.sequence == state.sequence:
        later = sim.step().ground_link
    with pytest.raises(ValueError, match="from one update"):
        GroundLinkState.join([state.part(0, 2), later.part(2, 4)])
    with pytest.raises(ValueError, match="part at node 2, expected 0"):
        GroundLinkState.join([state.part(2, 4)])
    assert gate.state is before
    assert _same(GroundLinkState.join([state.part(0, 1), state.part(1, 4)]), state)


def test_each_directions_queue_and_receive_errors_have_one_owner_the_other_gate_mirrors_them():
    scenario = _scenario()
    sim = Simulation(scenario)
    setup = GroundSetup.of(scenario)
    assert setup is not None
    gates = _Gates(setup)
    snap = sim.step()
    gates.feed(snap)
    node = 0  # a wing at the station: in range both ways
    for _ in range(40):  # a burst the ground station sends: the ground radio's queue (the UP gate's) fills
        gates.up.send(node, 120)
    for _ in range(5):
        gates.down.send(node, 40)
    up_own = gates.up.radio_status(node)
    assert up_own["ground"]["txbuf"] < 50  # 40 × 120 bytes against the 1850-byte serial buffer
    assert gates.down.radio_status(node)["ground"]["txbuf"] == 100  # not mirrored yet: the streamer's copy is empty
    [report] = gates.up.reports()
    gates.down.mirror(pickle.loads(pickle.dumps(report)))  # over the control channel
    assert gates.down.radio_status(node)["ground"] == up_own["ground"]
    for report in gates.down.reports():  # and back: the node radio's queue is the streamer's
        gates.up.mirror(report)
    assert gates.up.radio_status(node)["air"]["txbuf"] == gates.down.radio_status(node)["air"]["txbuf"] < 100
    assert gates.up.reports() == []  # nothing changed since
    with pytest.raises(ValueError, match="not its own"):
        gates.up.mirror(RadioReport(Direction.UP, (), ()))  # a gate's own radios are not mirrored


def test_the_recorder_leaves_the_ground_links_working_state_out():
    from imflysim.recording import columns

    snap = Simulation(_scenario()).step()
    assert snap.ground_link is not None
    layouts = columns.describe(snap)
    assert [t.name for t in layouts.tables] == ["truth", "autopilot", "sensors.0", "sensors.1", "estimates"]
    assert not layouts.unrecorded and "ground_link" not in layouts.pending
