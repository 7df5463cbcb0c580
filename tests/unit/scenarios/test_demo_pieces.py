"""The demo's pieces that need no stack: its table of what it recorded, from the file's own
statistics (a channel declared with no message in it is a row of 0, not a crash: `velkin demo
--part 1` raised KeyError on the /tf channel its short run left empty), and the namespace it
runs under, the robot's name."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import Writer

from velkin.scenarios.demo import channel_counts


def test_a_channel_without_messages_counts_zero(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(name="x", encoding="jsonschema", data=b"{}")
        written = writer.register_channel(
            topic="/written", message_encoding="json", schema_id=schema
        )
        writer.register_channel(topic="/tf", message_encoding="json", schema_id=schema)
        for seq in range(3):
            writer.add_message(written, log_time=seq, data=b"{}", publish_time=seq, sequence=seq)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
    assert channel_counts(path) == {"/written": 3, "/tf": 0}


def test_a_demos_namespace_is_its_robots_name_as_one_key_chunk(tmp_path: Path) -> None:
    from velkin.robot.selection import RobotChoice
    from velkin.scenarios.demo import robot_namespace

    assert robot_namespace(RobotChoice()) == "rrbot"
    assert robot_namespace(RobotChoice(robot="panda")) == "panda"
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        '<robot name="My Arm 2!"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
    )
    assert robot_namespace(RobotChoice(robot=str(urdf))) == "my_arm_2"
