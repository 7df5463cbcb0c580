"""The one helper for Zenoh flags: safe defaults, and flags that override them."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pytest
import zenoh

from velkin.robot.selection import RobotChoice
from velkin.schemas.base import alive_key
from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    check_namespace,
    robot_namespace,
    zenoh_options,
)
from velkin.transport.streams import (
    declare_stream_publisher,
    follow_the_stack,
    stack_namespaces,
    wait_for_subscribers,
)


def parse(*flags: str) -> ZenohOptions:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return zenoh_options(parser.parse_args(list(flags)))


def value(options: ZenohOptions, path: str) -> object:
    return json.loads(options.config().get_json(path))


def test_defaults_stay_on_loopback_with_multicast_off() -> None:
    options = parse()
    assert options.namespace == "rrbot"
    assert value(options, "mode") == "peer"
    assert value(options, "scouting/multicast/enabled") is False
    assert value(options, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert value(options, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


def test_a_router_listens_on_the_well_known_loopback_port() -> None:
    options = parse("--mode", "router")
    assert value(options, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert value(options, "connect/endpoints") == []


def test_flags_override_and_repeat() -> None:
    options = parse(
        "--namespace",
        "lab/arm1",
        "--mode",
        "client",
        "--connect",
        "tcp/127.0.0.1:1",
        "--connect",
        "tcp/127.0.0.1:2",
    )
    assert options.namespace == "lab/arm1"
    assert value(options, "mode") == "client"
    assert value(options, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert parse(*options.to_flags()) == options


def test_a_config_file_is_the_base_and_flags_still_win(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] }, /* a comment */ }'
    )
    assert value(parse("--config", str(path)), "mode") == "client"
    assert value(
        parse("--config", str(path), "--connect", "tcp/127.0.0.1:8"), "connect/endpoints"
    ) == ["tcp/127.0.0.1:8"]
    with pytest.raises(FileNotFoundError):
        parse("--config", str(tmp_path / "missing.json5")).config()


def test_a_robots_namespace_is_its_name_as_one_key_chunk(tmp_path: Path) -> None:
    assert robot_namespace(RobotChoice().name()) == "rrbot"
    assert robot_namespace(RobotChoice(robot="panda").name()) == "panda"
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        '<robot name="My Arm 2!"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
    )
    assert robot_namespace(RobotChoice(robot=str(urdf)).name()) == "my_arm_2"
    assert robot_namespace("!!") == "rrbot"


def test_a_namespace_not_given_follows_the_robot_and_one_given_stays(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("VELKIN_NAMESPACE", raising=False)
    free = parse()
    assert (free.namespace, free.namespace_given) == ("rrbot", False)
    assert free.for_robot("panda").namespace == "panda"
    assert free.for_robot("panda").to_flags()[:2] == ["--namespace", "panda"]
    given = parse("--namespace", "lab1")
    assert given.for_robot("panda").namespace == "lab1"
    monkeypatch.setenv("VELKIN_NAMESPACE", "lab2")
    from_env = parse()
    assert (from_env.namespace, from_env.namespace_given) == ("lab2", True)
    assert from_env.for_robot("panda").namespace == "lab2"


def test_a_client_without_a_namespace_follows_the_one_stack_it_finds(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    server, client = session_pair

    def seen(*namespaces: str) -> None:  # a token reaches the client a moment after it is made
        deadline = time.monotonic() + 10.0
        while stack_namespaces(client, timeout_s=0.5) != sorted(namespaces):
            assert time.monotonic() < deadline, f"the client sees {namespaces}"
            time.sleep(0.02)

    free = ZenohOptions(namespace_given=False)
    assert follow_the_stack(client, free, timeout_s=0.2).namespace == "rrbot", "none: the default"
    panda = server.liveliness().declare_token(alive_key("lab/panda", "sim", "s1"))
    assert follow_the_stack(client, free).namespace == "lab/panda", "it looks until it finds one"
    assert follow_the_stack(client, ZenohOptions()).namespace == "rrbot", "given: it stays"
    other = server.liveliness().declare_token(alive_key("iiwa", "sim", "s2"))
    seen("lab/panda", "iiwa")
    assert follow_the_stack(client, free).namespace == "rrbot", "several: the default"
    other.undeclare()  # type: ignore[no-untyped-call]  # zenoh leaves it unannotated
    rrbot = server.liveliness().declare_token(alive_key("rrbot", "sim", "s3"))
    seen("lab/panda", "rrbot")
    assert follow_the_stack(client, free).namespace == "rrbot", "one under the default: it"
    rrbot.undeclare()  # type: ignore[no-untyped-call]  # zenoh leaves it unannotated
    panda.undeclare()  # type: ignore[no-untyped-call]  # zenoh leaves it unannotated


@pytest.mark.parametrize("namespace", ["", "a/*", "a/**", "a//b", "a$b", "/a", "a?"])
def test_namespaces_with_wildcards_or_empty_chunks_are_refused(namespace: str) -> None:
    with pytest.raises(ValueError, match="namespace"):
        check_namespace(namespace)


def test_a_stream_waits_until_its_subscriber_is_known_and_no_longer(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    server, client = session_pair
    publisher = declare_stream_publisher(server, "waiting/states")
    started = time.monotonic()
    assert wait_for_subscribers([publisher], 0.3) == 0, "nobody subscribes yet"
    assert time.monotonic() - started >= 0.3
    got: list[bytes] = []
    client.declare_subscriber("waiting/**", lambda sample: got.append(sample.payload.to_bytes()))
    assert wait_for_subscribers([publisher], 10.0) == 1
    publisher.put(b"first")  # sent at once: the session now routes it to the subscriber
    deadline = time.monotonic() + 5.0
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    assert got == [b"first"]
