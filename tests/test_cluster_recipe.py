"""The compose profile of the Ray cluster recipe (docker-compose.yml, docs/cluster.md): a head that runs the server
and two worker containers, whose command lines parse with the programs that will run them (``ray start``'s own
option parser, ``imflysim``'s). No container is started here."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from imflysim.cli import _parser

ROOT = Path(__file__).resolve().parents[1]


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _words(command) -> list[str]:
    return shlex.split(command) if isinstance(command, str) else list(command)


def _ray_start_options(words: list[str]) -> dict:
    """``ray start …`` parsed by Ray's own command (click): an unknown or malformed option fails here."""
    scripts = pytest.importorskip("ray.scripts.scripts", reason="the ray extra")
    assert words[:2] == ["ray", "start"], words
    with scripts.start.make_context("ray start", words[2:]) as context:
        return context.params


def test_the_ray_profile_runs_a_head_with_the_server_and_two_workers():
    services = _compose()["services"]
    ray_services = sorted(name for name, s in services.items() if "ray" in s.get("profiles", []))
    assert ray_services == ["ray-head", "ray-worker-1", "ray-worker-2"]
    assert "profiles" not in services["server"], "`docker compose up` must still start the plain server"
    published = [p.split(":")[0] for s in services.values() for p in s.get("ports", [])]
    assert len(published) == len(set(published)), f"two services publish the same port: {published}"

    head = services["ray-head"]
    shell = _words(head["command"])
    assert shell[:2] == ["sh", "-c"]
    ray_part, serve_part = shell[2].split("&&")
    head_options = _ray_start_options(shlex.split(ray_part))
    assert head_options["head"] and head_options["port"] == 6379 and head_options["num_cpus"] == 0
    serve = shlex.split(serve_part)
    assert serve[:2] == ["exec", "imflysim"]
    args = _parser().parse_args(serve[2:])
    assert args.command == "serve" and args.ray == "ray-head:6379" and args.workers == 2
    assert args.host == "0.0.0.0" and head["environment"]["IMFLYSIM_ADMIN_TOKEN"].startswith("${")

    for name in ("ray-worker-1", "ray-worker-2"):
        worker = services[name]
        options = _ray_start_options(_words(worker["command"]))
        assert options["address"] == "ray-head:6379" and options["num_cpus"] == 1 and options["block"]
        assert not options["head"]
        assert worker["image"] == head["image"], "every machine of the cluster runs the same image"
        # the same token on every node and the driver (Ray's token authentication)
        assert worker["environment"]["RAY_AUTH_TOKEN"] == head["environment"]["RAY_AUTH_TOKEN"]
        assert worker["depends_on"] == ["ray-head"]
    # two workers of one CPU each: as many shards as --workers asks
    assert sum(1 for n in ray_services if n.startswith("ray-worker")) == int(args.workers)


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="docker-compose is not installed")
def test_docker_compose_accepts_the_ray_profile():
    env = {"PATH": "/usr/bin:/bin:/usr/local/bin", "IMFLYSIM_ADMIN_TOKEN": "t", "RAY_AUTH_TOKEN": "r"}
    out = subprocess.run(
        ["docker-compose", "--profile", "ray", "config"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    services = yaml.safe_load(out.stdout)["services"]
    assert {"server", "ray-head", "ray-worker-1", "ray-worker-2"} <= set(services)
