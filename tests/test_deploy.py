"""The deployment files parse and every hullscan command they run exists with those options."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import yaml
from typer.testing import CliRunner

from backend.cli.main import app

ROOT = Path(__file__).resolve().parents[1]


def _hullscan_commands() -> list[list[str]]:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    cmds: list[list[str]] = []
    for name, svc in compose["services"].items():
        cmd = svc.get("command")
        if cmd is None:
            assert "image" in svc, f"service {name} has neither image nor command"
            continue
        argv = shlex.split(cmd) if isinstance(cmd, str) else list(cmd)
        if argv[0] == "hullscan":
            cmds.append(argv[1:])
        health = svc.get("healthcheck", {}).get("test")
        assert health is None or health[0] in {"CMD", "CMD-SHELL"}
    docker_cmd = re.search(r"^CMD (\[.*\])$", (ROOT / "Dockerfile").read_text(), re.M)
    assert docker_cmd is not None
    argv = yaml.safe_load(docker_cmd.group(1))
    assert argv[0] == "hullscan"
    cmds.append(argv[1:])
    return cmds


def test_compose_services_and_volumes() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert {"postgres", "redis", "api", "worker"} <= set(compose["services"])
    for svc in compose["services"].values():
        for vol in svc.get("volumes", []):
            assert vol.split(":")[0] in compose["volumes"]
        for dep in svc.get("depends_on", {}):
            assert dep in compose["services"]


def test_every_hullscan_command_exists() -> None:
    runner = CliRunner()
    commands = _hullscan_commands()
    assert len(commands) >= 3
    for argv in commands:
        # Each option must be accepted: ask the command for --help with the options present.
        words = [a for a in argv if not a.startswith("-") and not a[0].isdigit()]
        sub = (
            words[:2]
            if len(words) > 1 and words[0] in {"db", "jobs", "sim", "robot"}
            else words[:1]
        )
        result = runner.invoke(app, [*sub, "--help"])
        assert result.exit_code == 0, f"hullscan {' '.join(sub)}: {result.output}"
        for opt in (a for a in argv if a.startswith("--")):
            assert opt in result.output, f"hullscan {' '.join(sub)} has no option {opt}"


def test_dockerfile_copies_existing_paths() -> None:
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            for src in line.split()[1:-1]:
                assert (ROOT / src).exists(), f"Dockerfile copies missing {src}"
