"""Which namespace a process works in where none is given: a process that runs an arm takes
the robot's name, a client the one stack it finds (velkin.transport.namespaces)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pytest
import zenoh

from velkin.robot.selection import RobotChoice
from velkin.schemas.base import alive_key
from velkin.transport.namespaces import follow_the_stack, for_robot, robot_namespace
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, zenoh_options
from velkin.transport.streams import stack_namespaces


def parse(*flags: str) -> ZenohOptions:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return zenoh_options(parser.parse_args(list(flags)))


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
    assert for_robot(free, "panda").namespace == "panda"
    assert for_robot(free, "panda").to_flags()[:2] == ["--namespace", "panda"]
    given = parse("--namespace", "lab1")
    assert for_robot(given, "panda").namespace == "lab1"
    monkeypatch.setenv("VELKIN_NAMESPACE", "lab2")
    from_env = parse()
    assert (from_env.namespace, from_env.namespace_given) == ("lab2", True)
    assert for_robot(from_env, "panda").namespace == "lab2"


def test_a_client_without_a_namespace_follows_the_one_stack_it_finds(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    server, client = session_pair

    def seen(*namespaces: str) -> None:  # a token reaches the client a moment after it is made
        deadline = time.monotonic() + 10.0
        while stack_namespaces(client) != sorted(namespaces):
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
