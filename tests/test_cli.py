"""The ``imflysim`` command line: serve's start-up checks and shutdown."""

import os
import socket
from pathlib import Path

import pytest

from imflysim.cli import main


def test_serve_refuses_a_taken_referee_port_with_one_clear_line(capsys):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        assert main(["serve", "--port", "1", "--referee-port", str(port)]) == 1
    err = capsys.readouterr().err
    assert f"referee port {port}" in err and "already in use" in err and "--referee-port" in err


def test_serve_rejects_a_bad_scenario_before_starting(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    assert main(["serve", str(bad), "--referee-port", "0", "--port", "1"]) == 2
    assert "YAML syntax error" in capsys.readouterr().err


def test_serve_refuses_a_network_bind_without_console_tokens(capsys, monkeypatch):
    monkeypatch.delenv("IMFLYSIM_ADMIN_TOKEN", raising=False)
    monkeypatch.delenv("IMFLYSIM_OPERATOR_TOKENS", raising=False)
    assert main(["serve", "--host", "0.0.0.0", "--port", "1", "--referee-port", "0"]) == 2
    assert "refusing to bind 0.0.0.0" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("to", ["server", "group"])
def test_serve_closes_everything_on_sigterm(tmp_path, to):
    """docker stop sends SIGTERM: the server shuts down and closes the runtime (MAVLink
    endpoints, the telemetry streamer and its shared memory, the console process) before
    it exits. ``timeout`` and systemd send it to the whole process group: the children
    leave the shutdown to the server."""
    import signal
    import subprocess
    import sys
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    scenario = Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml"
    env = dict(os.environ, IMFLYSIM_MAVLINK_PORT_OFFSET="3700")
    proc = subprocess.Popen(
        [sys.executable, "-m", "imflysim.cli", "serve", str(scenario), "--port", str(port), "--referee-port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=1)
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, (
                    proc.stderr.read() if proc.poll() else "timeout"
                )
                time.sleep(0.2)
        if to == "group":
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "leaked" not in err and "Traceback" not in err and "ERROR" not in err, err


def test_bench_api_load_refuses_bad_arguments(capsys):
    assert main(["bench", "--api-load", "--ws-clients", "0"]) == 2
    assert "must be positive" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_api_load_runs_its_three_phases_small(capsys):
    """The load benchmark end to end on a tiny load (its figures are docs/benchmarks.md's, not a test's)."""
    import json

    args = [
        "bench",
        "--api-load",
        "--vehicles",
        "2",
        "--ws-clients",
        "3",
        "--rest-rps",
        "10",
        "--seconds",
        "1",
        "--slow-seconds",
        "2",
        "--churn-clients",
        "5",
        "--churn-rounds",
        "2",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    report = json.loads(out[out.index("{") :])
    assert set(report) >= {"load", "slow", "churn", "targets"}
    assert report["load"]["rest"]["statuses"] == {"200": report["load"]["rest"]["statuses"]["200"]}
    assert report["load"]["ws_frames_per_s"]["clients"] == 3 and report["load"]["ws_errors"] == 0
    assert [r["failures"] for r in report["churn"]["rounds"]] == [0, 0]
    assert report["churn"]["rounds"][-1]["subscribers"] == 0
