"""A URDF's values, sizes and structure are checked at load, where every process reads it: a bad
one is refused in one line naming the element (exit 2 for a process), and every real arm still
loads."""

from __future__ import annotations

from pathlib import Path

import pytest
from hostile_urdfs import (
    STRUCTURES,
    Case,
    arm,
    error_lines,
    inertial,
    joint,
    link,
    load,
    refusal,
    run_one,
    value_cases,
)

from velkin.robot.catalog import robot_names
from velkin.robot.selection import RobotChoice


def test_the_valid_arm_loads(tmp_path: Path) -> None:
    model = load(tmp_path, arm()).model()
    assert model.joint_names == ["j1", "j2", "j3"]


@pytest.mark.parametrize("name", robot_names())
def test_every_real_arm_still_loads(name: str) -> None:
    model = RobotChoice(robot=name).model()
    assert model.joints


CASES = [*value_cases(), *(Case(label, make) for label, make in STRUCTURES)]


@pytest.mark.parametrize("case", CASES, ids=[c.label[:60] for c in CASES])
def test_a_hostile_urdf_is_refused_at_load_in_one_line(case: Case, tmp_path: Path) -> None:
    refusal(load(tmp_path / "urdf", case.text(tmp_path / "sentinel.stl")))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            arm(joints={"j3": joint("j3", "l2", "l3", limit='lower="-1" upper="1" effort="-100"')}),
            "joint 'j3': <limit effort=\"-100\"> must be > 0",
        ),
        (
            arm(joints={"j1": joint("j1", "base", "l1", limit='lower="1" upper="-1"')}),
            'joint \'j1\': <limit lower="1" upper="-1">: lower must be <= upper',
        ),
        (
            arm(joints={"j2": joint("j2", "l1", "l2", xyz="0 nan 0.1")}),
            "joint 'j2': <origin xyz=\"0 nan 0.1\">",
        ),
        (arm(joints={"j2": joint("j2", "l1", "l2", axis="0 1")}), "joint 'j2': <axis xyz=\"0 1\">"),
        (arm(links={"l2": link("l2", body=inertial(mass="0"))}), "link 'l2': <mass value=\"0\">"),
        (
            arm(links={"l3": link("l3", body=inertial(inertia="0.05 0 0 0.01 0 0.01"))}),
            "link 'l3': <inertia",
        ),
        (
            arm().replace('damping="0.1"', 'damping="-1"', 1),
            "joint 'j1': <dynamics damping=\"-1\">",
        ),
    ],
)
def test_the_refusal_names_the_element(text: str, expected: str, tmp_path: Path) -> None:
    assert expected in refusal(load(tmp_path, text))


def test_a_massless_frame_on_a_fixed_joint_is_fine(tmp_path: Path) -> None:
    """As the panda's panda_link8 (mass 0 on a fixed joint) and the iiwa's base (mass 0)."""
    tool = '<link name="tool">' + inertial(mass="0", inertia="0 0 0 0 0 0") + "</link>"
    base = link("base", body=inertial(mass="0"))
    assert load(tmp_path, arm(links={"tool": tool, "base": base})).model().joints


def test_a_chain_of_64_movable_joints_loads_and_65_do_not(tmp_path: Path) -> None:
    def chain(count: int) -> str:
        links = "".join(f'<link name="c{i}"/>' for i in range(1, count + 1))
        joints = "".join(
            joint(f"q{i}", "base" if i == 1 else f"c{i - 1}", f"c{i}") for i in range(1, count + 1)
        )
        return f'<robot name="long"><link name="base"/>{links}{joints}</robot>'

    assert len(load(tmp_path / "a", chain(64)).model().joints) == 64
    assert "65 movable joints" in refusal(load(tmp_path / "b", chain(65)))


PROCESS_CASES = {
    "negative effort": arm(
        joints={"j3": joint("j3", "l2", "l3", limit='lower="-1" upper="1" effort="-100"')}
    ),
    "zero mass": arm(links={"l2": link("l2", body=inertial(mass="0"))}),
    "NaN origin": arm(joints={"j2": joint("j2", "l1", "l2", xyz="0 nan 0.1")}),
}


@pytest.mark.parametrize("reader", ["sim", "kinematics", "controller"])
@pytest.mark.parametrize("case", list(PROCESS_CASES))
def test_every_process_refuses_it_with_exit_2_and_one_line(
    reader: str, case: str, tmp_path: Path
) -> None:
    choice = load(tmp_path, PROCESS_CASES[case])
    result = run_one(reader, "--robot", choice.robot, "--namespace", f"urdf_{reader}", timeout_s=20)
    lines = error_lines(result.stderr)
    assert result.returncode == 2, result.stderr[-2000:]
    assert len(lines) == 1, result.stderr[-2000:]
    assert lines[0].startswith(f"velkin {reader}: ")
