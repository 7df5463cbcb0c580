"""rrbot with a mimic joint: a locked joint on the chain's path, for the kinematics and the
rigid-body tests (tests/unit/robot/)."""

from __future__ import annotations

from velkin.robot.model import RobotModel, load_robot, parse_urdf


def mimic_rrbot() -> RobotModel:
    """rrbot with joint 2 a revolute mimic of joint 1, limited to [0.3, 1]: a locked joint on the
    path, in a chain with a continuous joint (two entries of Pinocchio's configuration)."""
    text = load_robot().urdf_text
    joint2 = text[text.index('<joint name="joint2"') : text.index("</joint>", text.index("joint2"))]
    mimic = (
        joint2.replace('type="continuous"', 'type="revolute"')
        .replace('<limit effort="100"', '<limit lower="0.3" upper="1" effort="100"')
        .replace("<axis", '<mimic joint="joint1"/><axis')
    )
    assert mimic.count("0.3") == 1, "joint 2's limit was written once"
    return parse_urdf(text.replace(joint2, mimic))
