"""``imflysim serve`` starts the PX4 instances a scenario names: tested with a stand-in ``bin/px4``.

The stand-in is a small script in a fake build folder: it records its argv, the
environment PX4 reads and its working directory, then runs the protocol peer
(``imflysim.px4sim.peer``) on the port the simulator listens on, as PX4 would.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from imflysim.physics.fdm import FIELD_INDEX
from imflysim.px4sim.link import LinkPhase
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from px4_helpers import free_tcp_base, px4_group, px4_scenario

STAND_IN = """#!{python}
import json, os, sys
record = {{"argv": sys.argv, "cwd": os.getcwd(),
          "env": {{k: os.environ.get(k) for k in ("PX4_SIM_MODEL", "PX4_SYS_AUTOSTART", "IMFLYSIM_PX4_TCP_PORT")}}}}
with open("stand-in.json", "w") as f:
    json.dump(record, f)
from imflysim.px4sim.peer import main
instance = int(sys.argv[sys.argv.index("-i") + 1])
sys.exit(main(["--port", os.environ["IMFLYSIM_PX4_TCP_PORT"], "--policy", "hover", "--system-id", str(instance + 1)]))
"""


def _fake_build(root: Path) -> Path:
    (root / "bin").mkdir(parents=True)
    (root / "etc").mkdir()
    exe = root / "bin" / "px4"
    exe.write_text(STAND_IN.format(python=sys.executable))
    exe.chmod(0o755)
    return root


def test_serve_starts_one_px4_per_node_in_its_own_working_dir_and_stops_them(tmp_path):
    build = _fake_build(tmp_path / "px4_sitl_default")
    base = free_tcp_base(2)
    scenario = px4_scenario(px4_group(base, count=2, altitude_m=5.0, build_dir=str(build), lost_timeout_s=5.0))
    settings = Settings(mavlink=False, referee_port=0, autostart=False)
    runtime = Runtime(settings, scenario=scenario, speed=None)
    try:
        instances = runtime.px4.instances
        assert [i.instance for i in instances] == [0, 1]
        sim = runtime.runner.simulation
        nodes = [sim.shards[0].px4.by_row[k] for k in (0, 1)]
        deadline = time.monotonic() + 60
        while any(n.link.phase is not LinkPhase.LOCKSTEP for n in nodes) and time.monotonic() < deadline:
            runtime.runner.run_until(sim.time_s + 0.02)
        assert all(n.link.phase is LinkPhase.LOCKSTEP for n in nodes)
        for k in (0, 1):
            record = json.loads((build / f"instance_{k}" / "stand-in.json").read_text())
            # as PX4's sitl_multiple_run.sh: bin/px4 -i N -d <build>/etc, in <build>/instance_N
            assert record["argv"] == [str(build / "bin" / "px4"), "-i", str(k), "-d", str(build / "etc")]
            assert Path(record["cwd"]) == build / f"instance_{k}"
            assert record["env"] == {
                "PX4_SIM_MODEL": "none_iris",
                "PX4_SYS_AUTOSTART": "10016",
                "IMFLYSIM_PX4_TCP_PORT": str(base + k),
            }
        # the stand-ins' hover answers lift both quadrotors (lockstep through real processes)
        while nodes[0].frames < 250 * 4:
            assert (runtime.runner.latest.status == 0).all(), runtime.runner.latest.crash_reasons
            runtime.runner.run_until(sim.time_s + 0.2)
        alt = runtime.runner.latest.states[:, FIELD_INDEX["alt_agl_m"]]
        assert (alt > 7.0).all()  # from 5 m towards the stand-in's 10 m above the start
    finally:
        processes = [i.process for i in runtime.px4.instances]
        runtime.close()
    assert processes and all(p.poll() is not None for p in processes)  # stopped by the launcher


def test_a_scenario_naming_a_folder_that_is_no_px4_build_is_refused(tmp_path):
    from imflysim.errors import ScenarioError
    from imflysim.sim.scenarios import validate_scenario
    from scenario_factory import scenario_dict

    (tmp_path / "bin").mkdir()
    base = free_tcp_base(1)
    with pytest.raises(ScenarioError) as err:
        validate_scenario(scenario_dict(groups=[px4_group(base, build_dir=str(tmp_path))]), "<t>")
    where, what = err.value.problems[0]
    assert where == "groups[0].px4.build_dir" and "bin/px4 is missing or not executable" in what


def test_close_stops_every_instance_when_one_is_not_gone_in_time(tmp_path, monkeypatch, caplog):
    """Seen with four real PX4 instances at a load average of 127: instance 0, killed, was not reaped within the
    grace period; the launcher raised and left instances 1-3 running. Now it logs that one and stops the others."""
    import logging
    import subprocess

    from imflysim.px4sim.launcher import Px4Launcher

    build = _fake_build(tmp_path / "px4_sitl_default")
    scenario = px4_scenario(px4_group(free_tcp_base(3), count=3, build_dir=str(build)))
    launcher = Px4Launcher()
    instances = launcher.launch(scenario)
    stuck = instances[0].process
    real_wait = subprocess.Popen.wait

    def wait(self, timeout=None):
        if self is stuck:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return real_wait(self, timeout)

    monkeypatch.setattr(subprocess.Popen, "wait", wait)
    with caplog.at_level(logging.INFO, logger="imflysim.px4sim.launcher"):
        launcher.close()
    monkeypatch.undo()
    assert [i.process.poll() is not None for i in instances[1:]] == [True, True]
    assert "PX4 instance 0" in caplog.text and "killed but not gone" in caplog.text
    assert launcher.instances == []
    stuck.wait(10)  # it was killed: reaped now
    assert stuck.returncode is not None
