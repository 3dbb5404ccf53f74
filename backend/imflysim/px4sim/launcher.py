"""Starting PX4 SITL instances for the ``px4`` groups whose scenario names a PX4 build.

As PX4's own ``Tools/simulation/sitl_multiple_run.sh`` does: node ``i`` runs
``<build_dir>/bin/px4 -i i -d <build_dir>/etc`` in its own working directory
``<build_dir>/instance_i`` (PX4 keeps its parameters, logs and dataman there), with
``PX4_SIM_MODEL`` (the airframe's name, which PX4's rcS resolves to the airframe file)
and ``PX4_SYS_AUTOSTART`` (its number) in the environment, output in ``out.log`` /
``err.log`` there. PX4 instance ``i`` then connects to the simulator on TCP 4560 + i,
and its MAVLink links are PX4 SITL's usual ports (UDP 14540 + i, 14550).

A group without ``build_dir`` is left to the user, who starts the instances; the
simulator waits for them. The launcher stops only the processes it started.
"""

from __future__ import annotations

import logging
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

from imflysim.px4sim.airframes import airframe
from imflysim.schema.px4 import AutopilotKind, Px4Spec

log = logging.getLogger(__name__)

PX4_DEFAULT_TCP_PORT = 4560
STOP_GRACE_S = 5.0


def px4_executable(build_dir: str | Path) -> Path:
    """``<build_dir>/bin/px4`` (FileNotFoundError that says what is missing where)."""
    root = Path(build_dir).expanduser()
    exe = root / "bin" / "px4"
    if not root.is_dir():
        raise FileNotFoundError(
            f"PX4 build folder {root} does not exist (build PX4 with `make px4_sitl_default` "
            f"and name PX4-Autopilot/build/px4_sitl_default)"
        )
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise FileNotFoundError(f"{exe} is missing or not executable: {root} is not a PX4 SITL build folder")
    return exe


@dataclass(frozen=True)
class Px4Instance:
    """One PX4 process the launcher started."""

    node_id: str
    instance: int
    argv: tuple[str, ...]
    cwd: Path
    process: subprocess.Popen


class Px4Launcher:
    """Starts and stops the PX4 instances of a scenario's PX4 groups that name a build."""

    def __init__(self) -> None:
        self.instances: list[Px4Instance] = []

    def launch(self, scenario) -> list[Px4Instance]:
        """Start one PX4 per node of every PX4 group with a ``build_dir`` (node index = PX4 instance)."""
        index = 0
        started = []
        try:
            for group in scenario.groups:
                ids = group.node_ids()
                spec = group.px4 or Px4Spec()
                if group.autopilot is AutopilotKind.PX4 and spec.build_dir is not None:
                    for k, node_id in enumerate(ids):
                        started.append(self._start(spec, node_id, index + k))
                index += len(ids)
        except BaseException:
            for inst in started:
                _stop(inst)
            raise
        self.instances.extend(started)
        return started

    def _start(self, spec: Px4Spec, node_id: str, instance: int) -> Px4Instance:
        assert spec.build_dir is not None, "launch() starts only the groups that name a build"
        exe = px4_executable(spec.build_dir)
        root = exe.parent.parent
        frame = airframe(spec.airframe, f"node {node_id}")
        cwd = root / f"instance_{instance}"
        cwd.mkdir(parents=True, exist_ok=True)
        argv = (str(exe), "-i", str(instance), "-d", str(root / "etc"))
        env = dict(
            os.environ,
            PX4_SIM_MODEL=frame.name,
            PX4_SYS_AUTOSTART=str(frame.airframe_id),
            IMFLYSIM_PX4_TCP_PORT=str(spec.tcp_port_base + instance),
        )
        if spec.tcp_port_base != PX4_DEFAULT_TCP_PORT:
            log.warning(
                "node %s: the simulator listens on TCP %d, but PX4 instance %d connects to %d "
                "(tcp_port_base other than 4560 is for stand-ins of PX4)",
                node_id,
                spec.tcp_port_base + instance,
                instance,
                PX4_DEFAULT_TCP_PORT + instance,
            )
        with open(cwd / "out.log", "ab") as out, open(cwd / "err.log", "ab") as err:
            process = subprocess.Popen(
                argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err, start_new_session=True
            )
        log.info("node %s: started PX4 instance %d (pid %d) in %s", node_id, instance, process.pid, cwd)
        return Px4Instance(node_id, instance, argv, cwd, process)

    def close(self) -> None:
        """Stop every instance this launcher started (SIGTERM, then SIGKILL after a grace period); one that
        does not exit in time is logged and the others are stopped all the same."""
        for inst in self.instances:
            _stop(inst)
        self.instances = []

    def relaunch(self, scenario) -> None:
        """After a reset: PX4's clock cannot run backwards, so its instances start again."""
        self.close()
        self.launch(scenario)


def _stop(inst: Px4Instance) -> None:
    process = inst.process
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        try:
            process.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:  # seen with 4 real PX4 at a load average of 127: killed, not yet reaped
            log.error(
                "node %s: PX4 instance %d (pid %d) killed but not gone after %g s; stopping the others",
                inst.node_id,
                inst.instance,
                process.pid,
                2 * STOP_GRACE_S,
            )
            return
    log.info("node %s: stopped PX4 instance %d", inst.node_id, inst.instance)
