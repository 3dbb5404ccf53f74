"""Shard hosts (sim/hosting.py): shards in worker processes give the same run bit for bit, and a worker
that dies or stalls is seen at once, its nodes lost, the rest flying on, and it comes back on restart."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

from imflysim.autopilot.commands import ArmWhenReady, Hold, Takeoff
from imflysim.sim.hosting import FaultKind, HostError, HostState, WorkerHost, host_factory, place
from imflysim.sim.node import NodeStatus
from imflysim.sim.simulation import Simulation, build_node_specs
from scenario_factory import make_scenario


def _commanded_run(sim: Simulation, periods: int):
    """A fixed command schedule: quads take off at period 5, the wings hold at 12; every snapshot kept."""
    snaps = []
    quads = [n.index for n in sim.nodes if n.group == "quad"]
    wings = [n.index for n in sim.nodes if n.group == "wing"]
    for k in range(periods):
        if k == 5:
            for i in quads:
                sim.submit(i, ArmWhenReady())
                sim.submit(i, Takeoff(20.0))
        if k == 12:
            for i in wings:
                sim.submit(i, Hold())
        snaps.append(sim.step())
    return snaps


def test_two_workers_fly_the_run_of_one_process_bit_for_bit():
    """Sensors and the EKF on (they draw random numbers), commands on a schedule: the recorded states,
    estimates and autopilot tables are equal bit for bit, in-process and with two worker processes."""
    scenario = make_scenario()
    local = Simulation(scenario)
    workers = Simulation(scenario, workers=2)
    try:
        assert [h.kind for h in workers.hosts] == ["worker", "worker"]
        assert {h.pid for h in workers.hosts}.isdisjoint({os.getpid()})
        a, b = _commanded_run(local, 40), _commanded_run(workers, 40)
    finally:
        workers.close()
        local.close()
    for sa, sb in zip(a, b):
        assert sa.frame == sb.frame
        assert np.array_equal(sa.states, sb.states)
        assert np.array_equal(sa.status, sb.status)
        assert np.array_equal(sa.estimates.lat_deg, sb.estimates.lat_deg)
        assert np.array_equal(sa.estimates.euler_rad, sb.estimates.euler_rad)
        assert np.array_equal(sa.autopilot.mode, sb.autopilot.mode)
    final_a, final_b = a[-1], b[-1]
    for i in range(len(final_a.nodes)):
        assert final_a.node_sensors(i) == final_b.node_sensors(i)
    assert final_a.states[:, 2].max() != a[0].states[:, 2].max(), "the run moved"


def test_a_killed_worker_is_lost_at_once_and_the_rest_flies_on():
    sim = Simulation(make_scenario(), workers=2)
    seen = threading.Event()
    sim.on_fault = lambda fault: seen.set()
    try:
        for _ in range(3):
            sim.step()
        victim = sim.hosts[1]
        lost_nodes = [int(i) for i in victim.indices]
        os.kill(victim.pid, signal.SIGKILL)
        assert seen.wait(5.0), "the watcher saw the death (process sentinel)"
        assert victim.state is HostState.LOST
        assert sim.faults[-1].kind is FaultKind.DIED and sim.faults[-1].host_id == 1
        snap = sim.refresh()  # paused: the snapshot shows it at once
        assert all(snap.status[i] == NodeStatus.LOST for i in lost_nodes)
        assert "died" in snap.crash_reasons[lost_nodes[0]]
        frozen = snap.states[lost_nodes].copy()
        flying = [int(i) for i in sim.hosts[0].indices]
        before = snap.states[flying].copy()
        for _ in range(3):
            snap = sim.step()
        assert np.array_equal(snap.states[lost_nodes], frozen), "lost nodes keep their last state"
        assert not np.array_equal(snap.states[flying], before), "the other worker flies on"
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in flying)
        result = sim.command(lost_nodes[0], Hold())
        assert result.result.name == "FAILED" and "died" in result.reason
        info = {h.id: h for h in sim.host_infos()}
        assert not info[1].alive and info[0].alive and info[1].nodes == tuple(lost_nodes)

        snap = sim.restart_host(1)
        assert sim.hosts[1].alive and sim.faults[-1].kind is FaultKind.RESTARTED
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in lost_nodes)
        frame = snap.frame
        snap = sim.step()
        assert snap.frame == frame + sim.frames_per_snapshot
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in lost_nodes)
    finally:
        sim.close()


def test_a_stalled_worker_holds_the_barrier_only_up_to_the_timeout():
    sim = Simulation(make_scenario(), workers=2, barrier_timeout_s=0.5)
    try:
        sim.step()
        victim = sim.hosts[0]
        os.kill(victim.pid, signal.SIGSTOP)  # alive, but answers nothing
        snap = sim.step()
        assert victim.state is HostState.LOST
        assert sim.faults[-1].kind is FaultKind.SLOW and "no answer within 0.5 s" in sim.faults[-1].detail
        assert all(snap.status[int(i)] == NodeStatus.LOST for i in victim.indices)
        assert all(snap.status[int(i)] == NodeStatus.ACTIVE for i in sim.hosts[1].indices)
    finally:
        sim.close()


def test_placement_keeps_groups_together_and_balances():
    scenario = make_scenario(
        groups=[
            {"name": "a", "count": 3, "model": "imfly_quad", "camp": "red", "altitude_m": 30},
            {
                "name": "b",
                "count": 3,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 30,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 300}},
            },
            {
                "name": "c",
                "count": 5,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 30,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 600}},
            },
        ]
    )
    specs = build_node_specs(scenario)
    parts = place(specs, 2)
    groups = [{s.info.group for s in p} for p in parts]
    assert sorted(len(p) for p in parts) == [5, 6]
    assert {"c"} in groups and {"a", "b"} in groups, groups
    three = place(specs, 3)
    assert sorted(len(p) for p in three) == [3, 4, 4] and sum(len(p) for p in three) == len(specs)
    assert sorted(s.info.index for p in three for s in p) == list(range(len(specs)))


def test_unknown_host_kind_is_a_clear_error():
    with pytest.raises(HostError, match="unknown shard host kind 'nope'"):
        host_factory("nope")
    with pytest.raises(HostError, match="unknown shard host kind"):
        Simulation(make_scenario(), workers=2, host_kind="nope")
    assert host_factory("worker") is WorkerHost


def test_the_referee_shows_lost_nodes_as_lost():
    """A worker's nodes lost: the referee's labels say so, rank them first, and the scoreboard counts them out."""
    import dataclasses

    from imflysim.referee.labels import Priority, label_text, priorities
    from imflysim.referee.overlays import scoreboard_html

    scenario = make_scenario()
    sim = Simulation(scenario)
    snap = sim.latest
    status = np.array(snap.status)
    quad = next(n.index for n in snap.nodes if n.group == "quad")
    status[quad] = NodeStatus.LOST
    lost = dataclasses.replace(snap, status=status)
    assert label_text(lost, quad).endswith(" (lost)") and "(lost)" not in label_text(snap, quad)
    assert priorities(lost, None)[quad] == Priority.CRASHED
    board = scoreboard_html(lost, scenario, ())
    blue = board[board.index(">blue<") :]
    assert blue.startswith(">blue</td><td style='padding:0 6px'>1</td><td style='padding:0 6px'>1</td>"), blue[:120]


def test_imflysim_run_records_the_same_states_with_two_workers(tmp_path, capsys):
    """``imflysim run --workers 2``: the recorded truth (sensors, EKF on) is the in-process run's, bit for bit."""
    import pyarrow.parquet as pq
    import yaml

    from imflysim.cli import main
    from scenario_factory import scenario_dict

    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump(scenario_dict()))
    tables = {}
    for workers in ("1", "2"):
        root = tmp_path / f"rec{workers}"
        args = ["run", str(path), "--duration", "3", "--record", str(root), "--quiet", "--workers", workers]
        assert main(args) == 0, capsys.readouterr().err
        (run_dir,) = root.iterdir()
        tables[workers] = pq.read_table(run_dir / "truth.parquet")
    assert tables["1"].num_rows == 4 * (3 * 30 + 1)  # four nodes, 30 snapshots a second
    assert tables["1"].equals(tables["2"])


def test_bad_workers_and_an_unknown_host_kind_are_clear_errors(tmp_path, capsys, monkeypatch):
    from imflysim.cli import main
    from imflysim.sim import hosting

    scenario = str(Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml")
    with pytest.raises(SystemExit) as exit_:
        main(["run", scenario, "--duration", "1", "--workers", "0"])
    assert exit_.value.code == 2 and "--workers must be 1 or more, not 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", scenario, "--duration", "1", "--workers", "many"])
    assert "--workers takes a count or 'auto', not 'many'" in capsys.readouterr().err
    # a host kind whose module cannot load (ray without the [ray] extra) is one clear error
    monkeypatch.delitem(hosting.HOST_KINDS, "ray", raising=False)
    monkeypatch.setitem(hosting.HOST_KIND_MODULES, "ray", "imflysim.sim.no_such_host_module")
    assert main(["run", scenario, "--duration", "1", "--ray", "auto", "--no-record", "--quiet"]) == 2
    assert "shard host kind 'ray' needs" in capsys.readouterr().err


def test_a_shard_the_worker_cannot_build_is_a_clear_error(tmp_path):
    """The worker builds its shard from the specs; when it cannot, the host says why (the worker's traceback)."""
    import dataclasses

    from imflysim.sim.hosting import ShardSetup

    spec = build_node_specs(make_scenario())[0]
    broken = dataclasses.replace(spec, aircraft_dir=tmp_path / "no-aircraft-here")
    message = r"shard 0: the worker could not build its shard: ModelError: unknown aircraft model 'imfly_fw'"
    with pytest.raises(HostError, match=message):
        WorkerHost(0, ShardSetup((broken,), 1 / 120)).sample()


def test_a_terrain_scenario_in_two_workers_is_the_in_process_run():
    """The heightmap travels to the workers with the shard's setup; the nodes fly over it the same."""
    north, east = np.meshgrid(-300.0 + 20.0 * np.arange(41), -300.0 + 20.0 * np.arange(31), indexing="ij")
    hill = (40.0 * np.exp(-((north - 100.0) ** 2 + east**2) / (2 * 80.0**2))).round(3).tolist()  # under the quads
    terrain = {"grid": hill, "resolution_m": 20.0, "south_west": {"north_m": -300, "east_m": -300}}
    scenario = make_scenario(environment={"terrain": terrain})
    local, workers = Simulation(scenario), Simulation(scenario, workers=2)
    try:
        for _ in range(20):
            a, b = local.step(), workers.step()
        assert np.array_equal(a.states, b.states) and np.array_equal(a.status, b.status)
    finally:
        workers.close()
        local.close()
