"""The container files, checked by what runs here (Docker does not): the compose file parses,
each velkin service's command is a velkin command line that parses, docs/operations.md documents
it, and the image stops its processes with SIGINT."""

from __future__ import annotations

import re
from importlib.metadata import version
from typing import Any

import pytest
import yaml
from paths import REPO

from velkin.cli import build_parser
from velkin.transport.session import ZenohOptions

ROOT = REPO
COMPOSE = ROOT / "docker" / "compose.yaml"


def compose() -> dict[str, Any]:
    parsed: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return parsed


def velkin_services() -> list[tuple[str, list[str]]]:
    return [
        (name, s["command"])
        for name, s in compose()["services"].items()
        if s.get("image", "").startswith("velkin")
    ]


def test_the_compose_file_has_the_router_and_every_process() -> None:
    services = compose()["services"]
    assert set(services) == {"zenohd", "sim", "kinematics", "controller", "recorder"}
    zenohd = services["zenohd"]
    assert zenohd["image"].startswith("eclipse/zenoh:")
    major_minor = ".".join(version("eclipse-zenoh").split(".")[:2])
    assert zenohd["image"].split(":")[1].startswith(major_minor), "the router speaks our Zenoh"
    assert all(port.startswith("127.0.0.1:") for port in zenohd["ports"]), (
        "published on loopback only"
    )


@pytest.mark.parametrize(
    "command", [c for _, c in velkin_services()], ids=[n for n, _ in velkin_services()]
)
def test_each_service_runs_a_velkin_command_that_parses(command: list[str]) -> None:
    args = build_parser(command).parse_args(command)
    assert args.command == command[0]
    assert args.mode == "client"
    assert args.connect == ["tcp/zenohd:7447"]


def test_the_recorder_writes_to_a_volume() -> None:
    recorder = compose()["services"]["recorder"]
    output = recorder["command"][recorder["command"].index("--output") + 1]
    mounts = [v.split(":")[1] for v in recorder["volumes"]]
    assert any(output.startswith(mount + "/") for mount in mounts)


def test_the_manual_documents_each_service_command() -> None:
    manual = (ROOT / "docs" / "operations.md").read_text()
    for name, command in velkin_services():
        assert f"velkin {' '.join(command)}" in manual, (
            f"docs/operations.md does not show how {name} runs"
        )


def test_the_image_stops_its_process_with_sigint_and_runs_velkin() -> None:
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert re.search(r"^STOPSIGNAL SIGINT$", dockerfile, re.MULTILINE)
    assert re.search(r'^ENTRYPOINT \["velkin"\]$', dockerfile, re.MULTILINE)
    assert re.search(r"^FROM python:3\.11", dockerfile, re.MULTILINE)
    for folder in ("services", "schemas", "sim"):
        assert f"COPY {folder} {folder}" in dockerfile


def test_the_zenohd_config_is_a_zenoh_config_that_listens_on_loopback() -> None:
    config = ZenohOptions(config_file=ROOT / "docker" / "zenoh" / "zenohd.json5").config()
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("mode") == '"router"'
