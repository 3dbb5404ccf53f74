"""The data link in the running simulation: shard outboxes routed by the coordinator, inboxes handed back.

A node sends (a ``SendMessage`` command at a boundary); its shard hands the message over in its
sample's outbox; the coordinator routes every shard's outbox at the stepping boundary and each
shard gets its nodes' deliveries with its next step. Without a data-link model delivery is
ideal; with one the radio decides (range, the link budget). What crosses the boundary pickles.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from imflysim.datalink.messages import Deliveries, MessageKind
from imflysim.sim.boundary import SendMessage
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

WIFI = {"inter_uav": {"radio": {"preset": "wifi_mesh_2g4"}, "channels": "shared"}}
WIFI_PER_CAMP = {"inter_uav": {"radio": {"preset": "wifi_mesh_2g4"}}}


def _scenario(datalink=None, far_north_m: float = 200.0):
    """Two red wings 60 m apart and two blue quads ``far_north_m`` north of them, all on ground truth."""
    return make_scenario(
        groups=[
            {
                "name": "wing",
                "count": 2,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 120,
                "layout": {"type": "line", "spacing_m": 60},
                "estimator": "truth",
            },
            {
                "name": "quad",
                "count": 2,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": far_north_m}},
                "estimator": "truth",
            },
        ],
        datalink=datalink,
    )


def _received(sim: Simulation) -> dict[str, list]:
    """Each node's inbox as its shard holds it: node id → [(sender, payload)]."""
    out: dict[str, list] = {}
    for shard in sim.shards:
        for row, node in enumerate(shard.nodes):
            got = shard.deliveries_for(row)
            out[node.spec.info.node_id] = [(d.sender, d.payload) for d in got]
    return out


SHARED_IDEAL = {"enabled": False, "inter_uav": {"channels": "shared"}}


@pytest.mark.parametrize("shard_size", [10_000, 1])
def test_ideal_broadcast_reaches_every_other_node_of_the_camp_at_the_next_step(shard_size):
    sim = Simulation(_scenario(), shard_size=shard_size)
    sim.submit(0, SendMessage(b"hello"))
    sim.step()  # sent at this boundary, routed at its end
    assert all(not got for got in _received(sim).values()), "nothing is in an inbox before the next step"
    sim.step()  # the shards get their deliveries with this step
    got = _received(sim)
    assert got["wing-1"] == []
    assert got["wing-2"] == [("wing-1", b"hello")]
    # camps are on channels of their own (``channels: per_camp``, the default), with the radio model or without
    assert got["quad-1"] == got["quad-2"] == []
    sim.step()  # a boundary's deliveries are that boundary's only
    assert all(not v for v in _received(sim).values())


@pytest.mark.parametrize("datalink", [None, {"enabled": False}, SHARED_IDEAL, WIFI_PER_CAMP, WIFI])
def test_the_ideal_link_and_the_radio_agree_on_which_camps_a_broadcast_and_a_unicast_reach(datalink):
    # the nodes are well within the Wi-Fi's range of each other (200 m): only the channel plan decides
    sim = Simulation(_scenario(datalink))
    sim.submit(0, SendMessage(b"to all"))
    heard: dict[str, list[bytes]] = {}
    for k in range(6):
        if k == 3:  # a period apart: on the radio, two transmissions at once may collide
            sim.submit(3, SendMessage(b"to a wing", MessageKind.UNICAST, "wing-2"))
        sim.step()
        for node_id, got in _received(sim).items():
            heard.setdefault(node_id, []).extend(p for _, p in got)
    shared = datalink is not None and datalink.get("inter_uav", {}).get("channels") == "shared"
    assert sorted(heard["wing-2"]) == ([b"to a wing", b"to all"] if shared else [b"to all"])
    assert heard["quad-1"] == heard["quad-2"] == ([b"to all"] if shared else [])
    stats = sim.datalink.read(lambda link: link.link_stats(node_id="quad-2"))
    to_wing = [row for row in stats if row["src"] == "quad-2" and row["dst"] == "wing-2"]
    if shared:
        assert to_wing[0]["delivered"] == 1
    else:  # a unicast to another camp's channel: a ``channel`` drop, as the radio model counts it
        assert to_wing[0]["delivered"] == 0 and to_wing[0]["dropped"] == {"channel": 1}


def test_deliveries_carry_times_and_the_last_step_result():
    sim = Simulation(_scenario(), shard_size=1)
    sim.step()
    sent_at = sim.time_s
    sim.submit(2, SendMessage(b"x" * 40, MessageKind.UNICAST, "quad-2"))
    sim.step()
    result = sim.datalink.last
    assert result is not None and len(result.deliveries) == 1
    d = result.deliveries[0]
    assert (d.sender, d.receiver, d.payload) == ("quad-1", "quad-2", b"x" * 40)
    assert d.send_time_s == pytest.approx(sent_at)
    sim.step()
    got = _received(sim)
    assert got["quad-2"] == [("quad-1", b"x" * 40)]
    assert got["wing-1"] == got["wing-2"] == got["quad-1"] == []


def test_camp_multicast_reaches_only_that_camp():
    sim = Simulation(_scenario())
    sim.submit(0, SendMessage(b"red only", MessageKind.CAMP, "red"))
    sim.submit(3, SendMessage(b"to blue", MessageKind.CAMP, "blue"))
    sim.step()
    sim.step()
    got = _received(sim)
    assert got["wing-2"] == [("wing-1", b"red only")]
    assert got["quad-1"] == [("quad-2", b"to blue")]
    assert got["quad-2"] == [] and got["wing-1"] == []


def test_messages_sent_while_paused_go_out_with_the_next_step():
    sim = Simulation(_scenario())
    sim.submit(1, SendMessage(b"paused"))
    sim.apply_pending()  # applied at once, without stepping: the message waits for a step
    assert sim.datalink.last is None
    sim.step()
    sim.step()
    assert _received(sim)["wing-1"] == [("wing-2", b"paused")]


@pytest.mark.parametrize(
    "message, words",
    [
        (SendMessage(b"x", MessageKind.UNICAST, "nobody"), ["nobody", "not a node"]),
        (SendMessage(b"x", MessageKind.CAMP, "green"), ["green", "does not exist"]),
        (SendMessage(b"x", MessageKind.BROADCAST, "wing-2"), ["broadcast has no destination"]),
        (SendMessage(b"x", size_bytes=-1), ["negative"]),
        (SendMessage("text"), ["bytes"]),  # type: ignore[arg-type]
    ],
)
def test_a_bad_message_is_refused_at_submit_and_nothing_is_queued(message, words):
    sim = Simulation(_scenario())
    with pytest.raises(ValueError) as err:
        sim.submit(0, message)
    for word in words:
        assert word in str(err.value)
    assert len(sim.commands) == 0
    sim.step()
    assert sim.datalink.last is not None and len(sim.datalink.last.deliveries) == 0


def test_the_radio_decides_when_modelled_near_nodes_hear_far_ones_do_not():
    """Wi-Fi mesh (hard range 5 km): the wings hear each other 60 m apart; the quads 20 km north do not."""
    sim = Simulation(_scenario(WIFI, far_north_m=20_000.0))
    assert not sim.datalink.router.ideal
    sim.submit(0, SendMessage(b"beacon" * 10))
    for _ in range(3):  # airtime and latency: arrival within a snapshot period or two
        sim.step()
        if len(_received(sim)["wing-2"]):
            break
    got = _received(sim)
    assert [s for s, _ in got["wing-2"]] == ["wing-1"]
    delivered = sim.datalink.read(lambda link: link.link_stats("wing-1"))
    assert {(r["src"], r["dst"]) for r in delivered} == {("wing-1", "wing-2")}
    row = delivered[0]
    assert row["delivered"] == 1 and np.isfinite(row["rssi_dbm"]) and 50 < row["distance_m"] < 70
    assert got["quad-1"] == got["quad-2"] == []


def test_what_crosses_the_shard_boundary_pickles():
    sim = Simulation(_scenario(), shard_size=1)
    sim.submit(0, SendMessage(b"p", MessageKind.GROUP, "wing"))
    shard = sim.shards[0]
    sample = shard.step(1, [sim.commands.take()[0]])
    assert len(sample.outbox) == 1
    again = pickle.loads(pickle.dumps(sample))
    assert again.outbox == sample.outbox
    sim.datalink.collect([sample.outbox])
    sim.datalink.route(shard.time_s, sim.latest)
    inbox = sim.datalink.inboxes[1]
    assert isinstance(inbox, Deliveries) and len(inbox) == 1
    copied = pickle.loads(pickle.dumps(inbox))
    a, b = copied[0], inbox[0]
    assert (a.sender, a.receiver, a.payload, a.send_time_s) == (b.sender, b.receiver, b.payload, b.send_time_s)
    assert a.receiver == "wing-2"


def _delivered_run(shard_size: int) -> tuple[list, list]:
    """Every node broadcasts every boundary for a second; each boundary's deliveries as plain rows."""
    sim = Simulation(_scenario(WIFI), shard_size=shard_size)  # WIFI: camps share one channel
    seen, stats = [], []
    for step in range(30):
        for i in range(len(sim.nodes)):
            sim.submit(i, SendMessage(bytes([i, step]) * 20))
        sim.step()
        result = sim.datalink.last
        seen.append(sorted((d.sender, d.receiver, d.payload, d.receive_time_s, d.rssi_dbm) for d in result.deliveries))
        stats.append(sorted((d.sender, d.receiver, d.cause) for d in result.drops))
    return seen, stats


def test_same_seed_same_deliveries_whatever_the_sharding():
    one, one_drops = _delivered_run(10_000)
    again, again_drops = _delivered_run(10_000)
    split, split_drops = _delivered_run(1)  # every node in its own shard: outboxes arrive shard by shard
    assert one == again == split and one_drops == again_drops == split_drops
    assert sum(len(s) for s in one) > 100  # they did hear each other
