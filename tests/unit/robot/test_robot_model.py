"""The one URDF: what it says, and that everything reads its facts from it."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import pytest

from velkin.robot.kinematics import default_kinematics
from velkin.robot.model import load_robot, parse_urdf, urdf_path


def test_joints_limits_and_masses_come_from_the_urdf() -> None:
    model = load_robot()
    assert model.joint_names == ["joint1", "joint2", "joint3"]
    assert [j.type for j in model.joints] == ["continuous", "continuous", "prismatic"]
    assert model.position_lower[2] == 0.0
    assert model.position_upper[2] == 2.1
    assert model.effort_limits[2] == 50.0
    assert model.damping == (0.7, 0.7, 0.7)
    assert math.isinf(model.position_lower[0])
    assert math.isinf(model.position_upper[1])
    assert {name: link.mass_kg for name, link in model.links.items() if link.mass_kg >= 0.5} == {
        "base_link": 1.0,
        "link1": 1.0,
        "link2": 1.0,
        "link3": 1.0,
    }
    assert 0.0 < model.links["tool"].mass_kg < 1e-3, (
        "the tool link needs a tiny inertial of its own"
    )
    assert model.tool_link == "tool"


def test_link_lengths_of_the_closed_form_are_read_off_the_urdf() -> None:
    scara = default_kinematics().scara
    assert scara.a1_m == pytest.approx(0.9, abs=1e-12)
    assert scara.a2_m == pytest.approx(1.0, abs=1e-12)
    assert scara.z0_m == pytest.approx(0.0, abs=1e-12)


def test_pi_is_written_in_full_precision() -> None:
    root = ET.parse(urdf_path()).getroot()
    angles = [abs(float(v)) for e in root.iter("origin") for v in e.get("rpy", "0 0 0").split()]
    rotations = [a for a in angles if a > 0.0]
    assert rotations, "the URDF rotates link frames by pi and pi/2"
    assert all(a in (math.pi, math.pi / 2) for a in rotations), rotations


def test_a_changed_urdf_changes_the_kinematics() -> None:
    text = urdf_path().read_text().replace('<origin xyz="0.9 0 0.1"', '<origin xyz="0.7 0 0.1"')
    from velkin.robot.kinematics import Kinematics

    assert Kinematics(parse_urdf(text)).scara.a1_m == pytest.approx(0.7)


def test_a_fixed_side_branch_is_passed_by_and_two_leaves_are_ambiguous() -> None:
    """A link hung off the chain (a camera, a marker) leaves the chain and the tool as they were;
    a second leaf at the chain's end makes the tool ambiguous, and the error lists both."""
    branched = (
        urdf_path()
        .read_text()
        .replace(
            "</robot>",
            '<link name="extra"/><joint name="branch" type="fixed"><parent link="link1"/>'
            '<child link="extra"/></joint></robot>',
        )
    )
    model = parse_urdf(branched)
    assert model.tool_link == "tool"
    assert model.joint_names == ["joint1", "joint2", "joint3"]
    two_tips = (
        urdf_path()
        .read_text()
        .replace(
            "</robot>",
            '<link name="camera"/><joint name="camera_mount" type="fixed"><parent link="link3"/>'
            '<child link="camera"/></joint></robot>',
        )
    )
    with pytest.raises(ValueError, match="camera") as refused:
        parse_urdf(two_tips)
    assert "tool" in str(refused.value)
