"""The model of any serial arm: choosing the robot, the chain from base to tool (branches, locked
and mimic joints, the default tool), its limits, and where its meshes are."""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import pybullet
import pybullet_data
import pytest

from velkin.robot.catalog import load_model, loadable_urdf, resolve_robot, robot_names
from velkin.robot.chain import ChainError
from velkin.robot.kinematics import default_kinematics
from velkin.robot.meshes import MeshNotFound, absolute_mesh_urdf, mesh_filenames, package_dirs
from velkin.robot.model import load_robot, parse_urdf, urdf_path

PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]
PANDA_FINGERS = {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
IIWA_ARM = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]


def joint(
    name: str,
    parent: str,
    child: str,
    kind: str = "revolute",
    *,
    limits: tuple[float, float] | None = (-1.0, 1.0),
    extra: str = "",
) -> str:
    """One URDF joint, 0.1 m along z from its parent, about z."""
    limit = "" if limits is None else f'<limit lower="{limits[0]}" upper="{limits[1]}"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>{limit}{extra}</joint>'
    )


def robot(*joints: str) -> str:
    """A URDF of these joints, with every link they name."""
    names = [part.split('"')[1] for j in joints for part in j.split("link=")[1:]]
    links = "".join(f'<link name="{n}"/>' for n in dict.fromkeys(names))
    return f'<robot name="test">{links}{"".join(joints)}</robot>'


def arm(extra: str = "") -> str:
    """Three revolute joints, base -> a -> b -> c, a fixed tool after them, and `extra`."""
    return robot(
        joint("j1", "base", "a"),
        joint("j2", "a", "b"),
        joint("j3", "b", "c"),
        joint("tip", "c", "tool", "fixed", limits=None),
        *([extra] if extra else []),
    )


# -- choosing the robot ------------------------------------------------------------------------


def test_names_resolve_to_urdf_files_and_rrbot_is_the_default() -> None:
    assert robot_names() == ("rrbot", "panda", "iiwa", "xarm6")
    assert resolve_robot() == resolve_robot("rrbot") == resolve_robot("") == urdf_path()
    data = Path(pybullet_data.getDataPath())
    assert resolve_robot("panda") == data / "franka_panda" / "panda.urdf"
    assert resolve_robot("iiwa") == data / "kuka_iiwa" / "model.urdf"
    assert resolve_robot("xarm6") == data / "xarm" / "xarm6_robot.urdf"
    assert all(resolve_robot(name).is_file() for name in robot_names())


def test_a_urdf_path_resolves_to_that_file(tmp_path: Path) -> None:
    path = tmp_path / "mine.urdf"
    path.write_text(arm())
    assert resolve_robot(str(path)) == path.resolve()
    assert load_model(path).joint_names == ["j1", "j2", "j3"]
    assert load_model(path).source == path.resolve()


@pytest.mark.parametrize("wrong", ["ur5", "./nowhere.urdf"])
def test_unknown_robots_list_the_known_names(wrong: str) -> None:
    with pytest.raises(ValueError, match=r"known names are: rrbot, panda, iiwa, xarm6"):
        resolve_robot(wrong)


def test_a_folder_is_not_a_robot(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a file"):
        resolve_robot(tmp_path)


# -- the default chains of the arms velkin knows -----------------------------------------------


@pytest.mark.parametrize(
    ("name", "base", "tool", "joints", "locked"),
    [
        ("rrbot", "world", "tool", ["joint1", "joint2", "joint3"], {}),
        ("panda", "panda_link0", "panda_hand", PANDA_ARM, PANDA_FINGERS),
        ("iiwa", "lbr_iiwa_link_0", "lbr_iiwa_link_7", IIWA_ARM, {}),
        ("xarm6", "world", "link6", [f"joint{i}" for i in range(1, 7)], {}),
    ],
)
def test_each_arm_gets_its_base_tool_chain_and_locked_joints(
    name: str, base: str, tool: str, joints: list[str], locked: dict[str, float]
) -> None:
    model = load_model(name)
    assert (model.base_link, model.tool_link, model.joint_names) == (base, tool, joints)
    assert model.locked_positions == locked
    assert len(model.position_lower) == len(model.velocity_limits) == len(joints)


def test_rrbot_is_unchanged() -> None:
    model = load_model()
    assert model is load_robot()
    assert [j.name for j in model.chain] == ["fixed", "joint1", "joint2", "joint3", "tool_joint"]
    assert model.joint_types == ("continuous", "continuous", "prismatic")
    assert model.locked == ()
    assert model.position_lower == (-math.inf, -math.inf, 0.0)
    assert model.position_upper == (math.inf, math.inf, 2.1)
    assert model.velocity_limits == (2.0, 2.0, 10.0)
    assert model.effort_limits == (100.0, 100.0, 50.0)
    assert model.damping == (0.7, 0.7, 0.7)
    assert default_kinematics().model is model
    assert model.outside_limits([0.0, 0.0, 2.2]) == "joint3 = 2.2 is outside its limits [0.0, 2.1]"


def test_the_urdf_text_and_its_sha256_are_of_the_file_as_read(tmp_path: Path) -> None:
    for name in robot_names():
        model = load_model(name)
        assert model.urdf_text == resolve_robot(name).read_text(encoding="utf-8")
        assert model.urdf_sha256 == hashlib.sha256(resolve_robot(name).read_bytes()).hexdigest()
    windows = tmp_path / "crlf.urdf"
    windows.write_bytes(arm().replace("><", ">\r\n<").encode())
    model = load_model(windows)
    assert "\r\n" in model.urdf_text
    assert model.urdf_sha256 == hashlib.sha256(windows.read_bytes()).hexdigest()


def test_the_pandas_limits_come_from_its_urdf() -> None:
    model = load_model("panda")
    assert model.position_lower[3] == -3.1416
    assert model.position_upper[3] == 0.0
    assert model.position_lower[5] == -0.0873
    assert model.velocity_limits[0] == 2.1750
    assert model.effort_limits[6] == 12.0
    assert model.damping == (0.0,) * 7


def test_the_pandas_tool_can_be_any_of_its_links() -> None:
    grasp = load_model("panda", tool="panda_grasptarget")
    assert (grasp.joint_names, grasp.tool_link) == (PANDA_ARM, "panda_grasptarget")
    assert [j.name for j in grasp.chain[-3:]] == [
        "panda_joint8",
        "panda_hand_joint",
        "panda_grasptarget_hand",
    ]
    finger = load_model("panda", tool="panda_leftfinger")
    assert finger.joint_names == [*PANDA_ARM, "panda_finger_joint1"]
    assert finger.locked_positions == {"panda_finger_joint2": 0.0}  # the mimic one
    assert finger.locked[0].reason == "mimic"


def test_the_base_can_be_any_link_above_the_tool() -> None:
    model = load_model("panda", base="panda_link3")
    assert model.base_link == "panda_link3"
    assert model.joint_names == PANDA_ARM[3:]
    locked = {j.name: j.reason for j in model.locked}
    assert locked == {
        "panda_joint1": "off the chain",
        "panda_joint2": "off the chain",
        "panda_joint3": "off the chain",
        "panda_finger_joint1": "off the chain",
        "panda_finger_joint2": "mimic",
    }


# -- the chain of any tree ---------------------------------------------------------------------


def test_fixed_side_branches_are_passed_by() -> None:
    """A sensor's link off the arm does not make the tool ambiguous (and rrbot's refusal of any
    branch is gone)."""
    model = parse_urdf(arm(joint("camera_mount", "a", "camera", "fixed", limits=None)))
    assert (model.tool_link, model.joint_names, model.locked) == ("tool", ["j1", "j2", "j3"], ())


def test_movable_joints_off_the_chain_are_locked_at_zero_clamped_into_their_limits() -> None:
    text = robot(
        joint("j1", "base", "a"),
        joint("j2", "a", "b"),
        joint("j3", "b", "tool"),
        joint("above", "a", "x", limits=(0.5, 1.0)),
        joint("below", "a", "y", limits=(-1.0, -0.2)),
        joint("spin", "a", "z", "continuous", limits=None),
        joint("slide", "a", "w", "prismatic", limits=(-0.1, 0.1)),
    )
    model = parse_urdf(text, tool="tool")
    assert model.joint_names == ["j1", "j2", "j3"]
    assert model.locked_positions == {"above": 0.5, "below": -0.2, "spin": 0.0, "slide": 0.0}
    assert {j.reason for j in model.locked} == {"off the chain"}
    assert [j.type for j in model.locked] == ["revolute", "revolute", "continuous", "prismatic"]


def test_a_gripper_stops_the_default_tool_at_the_hand() -> None:
    fingers = [
        joint("left", "c", "left_finger", "prismatic", limits=(0.0, 0.04)),
        joint("right", "c", "right_finger", "prismatic", limits=(0.0, 0.04)),
    ]
    model = parse_urdf(arm("".join(fingers)))
    assert model.tool_link == "c"
    assert model.joint_names == ["j1", "j2", "j3"]
    assert set(model.locked_positions) == {"left", "right"}


def test_a_one_jaw_gripper_is_the_end_effector_not_a_joint_of_the_arm() -> None:
    """As the Unitree Z1's: the flange, a fixed stator, one revolute jaw. The default tool is the
    stator (the hand), the jaw locked; the same joint named as an arm joint would be one."""
    jaw = [
        joint("stator_mount", "c", "gripperStator", "fixed", limits=None),
        joint("jointGripper", "gripperStator", "gripperMover", limits=(-1.57, 0.0)),
    ]
    model = parse_urdf(
        robot(joint("j1", "base", "a"), joint("j2", "a", "b"), joint("j3", "b", "c"), *jaw)
    )
    assert (model.tool_link, model.joint_names) == ("gripperStator", ["j1", "j2", "j3"])
    assert model.locked_positions == {"jointGripper": 0.0}
    plain = robot(
        joint("j1", "base", "a"),
        joint("j2", "a", "b"),
        joint("j3", "b", "c"),
        joint("j4", "c", "d"),
    )
    assert parse_urdf(plain).tool_link == "d", "a joint not named an end effector's is the arm's"
    assert parse_urdf(robot(*jaw[1:])).joint_names == ["jointGripper"], "no arm joint before it"
    chosen = parse_urdf(
        robot(joint("j1", "base", "a"), joint("j2", "a", "b"), joint("j3", "b", "c"), *jaw),
        tool="gripperMover",
    )
    assert chosen.joint_names == ["j1", "j2", "j3", "jointGripper"], "--tool chooses any link"


def test_a_real_arm_with_a_one_jaw_gripper_ends_at_the_gripper() -> None:
    """The xArm 6 of pybullet_data with a Z1-like jaw on its flange: six arm joints, the jaw
    locked, the tool the gripper's stator (before, a seventh joint and the jaw as the tool)."""
    text = resolve_robot("xarm6").read_text(encoding="utf-8")
    inertia = '<inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/>'
    inertial = f'<inertial><mass value="0.2"/>{inertia}</inertial>'
    gripper = (
        f'<link name="gripperStator">{inertial}</link><link name="gripperMover">{inertial}</link>'
        '<joint name="gripper_mount" type="fixed"><parent link="link6"/>'
        '<child link="gripperStator"/></joint>'
        '<joint name="jointGripper" type="revolute"><parent link="gripperStator"/>'
        '<child link="gripperMover"/><origin xyz="0.049 0 0"/><axis xyz="0 1 0"/>'
        '<limit effort="30" velocity="3.14" lower="-1.57" upper="0"/></joint>'
    )
    model = parse_urdf(text.replace("</robot>", gripper + "</robot>"))
    assert model.tool_link == "gripperStator"
    assert model.joint_names == load_model("xarm6").joint_names
    assert model.locked_positions == {"jointGripper": 0.0}


def test_a_mimic_joint_is_locked_even_on_the_chain() -> None:
    text = robot(
        joint("j1", "base", "a"),
        joint("j2", "a", "b", limits=(0.25, 1.0), extra='<mimic joint="j1" multiplier="2"/>'),
        joint("j3", "b", "tool"),
    )
    model = parse_urdf(text)
    assert model.joint_names == ["j1", "j3"]
    assert [j.name for j in model.chain] == ["j1", "j2", "j3"]
    assert model.locked_positions == {"j2": 0.25}
    assert model.locked[0].reason == "mimic"


@pytest.mark.parametrize(
    ("text", "candidates"),
    [
        (arm(joint("cam", "c", "camera", "fixed", limits=None)), "tool, camera"),
        (
            robot(
                joint("l1", "base", "l_upper"),
                joint("l2", "l_upper", "left_hand"),
                joint("r1", "base", "r_upper"),
                joint("r2", "r_upper", "right_hand"),
            ),
            "left_hand, right_hand",
        ),
        (
            robot(
                joint("torso", "base", "chest"),
                joint("l1", "chest", "left_hand"),
                joint("r1", "chest", "right_hand"),
            ),
            "left_hand, right_hand",
        ),
    ],
    ids=["two fixed leaves", "two arms on one base", "arms as long as the chain to them"],
)
def test_an_ambiguous_tool_lists_the_candidates(text: str, candidates: str) -> None:
    with pytest.raises(ChainError, match=f"ambiguous.*candidates: {candidates}$"):
        parse_urdf(text)
    assert parse_urdf(text, tool=candidates.split(", ")[1]).tool_link == candidates.split(", ")[1]


@pytest.mark.parametrize(
    ("base", "tool", "message"),
    [
        ("b", "a", "base link 'b' is not above tool link 'a'"),
        ("nowhere", None, "base link 'nowhere' is not in the URDF"),
        (None, "nowhere", "tool link 'nowhere' is not in the URDF"),
        ("c", "tool", "no movable joint between base 'c' and tool 'tool'"),
    ],
)
def test_impossible_chains_say_why(base: str | None, tool: str | None, message: str) -> None:
    with pytest.raises(ChainError, match=message):
        parse_urdf(arm(), base=base, tool=tool)


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_floating_and_planar_joints_are_refused(kind: str) -> None:
    with pytest.raises(ValueError, match=f"joint 'free' is {kind}: velkin models fixed-base arms"):
        parse_urdf(arm(joint("free", "c", "thing", kind, limits=None)))


def test_a_urdf_with_two_roots_is_refused() -> None:
    with pytest.raises(ChainError, match="one root link"):
        parse_urdf(arm(joint("other", "elsewhere", "thing")))


def test_continuous_joints_have_no_position_limits() -> None:
    text = arm().replace('type="revolute"', 'type="continuous"', 1)
    model = parse_urdf(text)
    assert model.joint_types == ("continuous", "revolute", "revolute")
    assert (model.position_lower[0], model.position_upper[0]) == (-math.inf, math.inf)


# -- meshes --------------------------------------------------------------------------------------


def mesh_robot(*filenames: str) -> str:
    visuals = "".join(
        f'<link name="l{i}"><visual><geometry><mesh filename="{f}" scale="1 1 1"/></geometry>'
        f"</visual></link>"
        for i, f in enumerate(filenames)
    )
    joints = "".join(joint(f"j{i}", f"l{i}", f"l{i + 1}") for i in range(len(filenames) - 1))
    gazebo = '<gazebo><plugin filename="libgazebo_ros_control.so" name="control"/></gazebo>'
    return f'<?xml version="1.0"?>\n<robot name="meshy">{visuals}{joints}{gazebo}</robot>\n'


@pytest.fixture
def packages(tmp_path: Path) -> Path:
    """tmp/ws/src/my_arm/meshes/{base,link}.stl, tmp/ws/src/my_arm/urdf/arm.urdf."""
    meshes = tmp_path / "ws" / "src" / "my_arm" / "meshes"
    meshes.mkdir(parents=True)
    for name in ("base.stl", "link.stl"):
        (meshes / name).write_text("solid x\nendsolid x\n")
    (meshes.parent / "urdf").mkdir()
    return tmp_path


def test_package_meshes_resolve_through_the_package_path(packages: Path) -> None:
    text = mesh_robot("package://my_arm/meshes/base.stl", "package://my_arm/meshes/link.stl")
    elsewhere = packages / "elsewhere"
    elsewhere.mkdir()
    src = packages / "ws" / "src"
    rewritten = absolute_mesh_urdf(text, elsewhere, f"/nonexistent:{src}", environ={})
    assert mesh_filenames(rewritten) == [
        str(src / "my_arm" / "meshes" / "base.stl"),
        str(src / "my_arm" / "meshes" / "link.stl"),
    ]
    assert rewritten.replace(str(src), "package:/") == text  # nothing else changed
    environ = {"ROS_PACKAGE_PATH": f"{src}{os.pathsep}/opt"}
    assert absolute_mesh_urdf(text, elsewhere, environ=environ) == rewritten


def test_the_given_package_path_comes_before_ros_package_path(packages: Path) -> None:
    copy = packages / "copy" / "my_arm" / "meshes"
    copy.mkdir(parents=True)
    (copy / "base.stl").write_text("solid y\nendsolid y\n")
    text = mesh_robot("package://my_arm/meshes/base.stl")
    environ = {"ROS_PACKAGE_PATH": str(packages / "ws" / "src")}
    assert package_dirs([packages / "copy"], environ=environ) == (
        packages / "copy",
        packages / "ws" / "src",
    )
    rewritten = absolute_mesh_urdf(text, packages, [packages / "copy"], environ=environ)
    assert mesh_filenames(rewritten) == [str(copy / "base.stl")]


def test_package_meshes_fall_back_to_the_urdfs_folder_and_those_above(
    packages: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A package's urdf/arm.urdf finds its package:// meshes with no package path at all."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    urdf = packages / "ws" / "src" / "my_arm" / "urdf" / "arm.urdf"
    urdf.write_text(
        mesh_robot("package://my_arm/meshes/base.stl", "package://my_arm/meshes/link.stl")
    )
    rewritten = loadable_urdf(load_robot(urdf))
    meshes = packages / "ws" / "src" / "my_arm" / "meshes"
    assert mesh_filenames(rewritten) == [str(meshes / "base.stl"), str(meshes / "link.stl")]


def test_relative_and_file_meshes_resolve_beside_the_urdf(packages: Path) -> None:
    folder = packages / "ws" / "src" / "my_arm"
    absolute = str(folder / "meshes" / "link.stl")
    text = mesh_robot("meshes/base.stl", "file://meshes/link.stl", f"file://{absolute}", absolute)
    assert mesh_filenames(absolute_mesh_urdf(text, folder, environ={})) == [
        str(folder / "meshes" / "base.stl"),
        absolute,
        absolute,
        absolute,
    ]


@pytest.mark.parametrize(
    "filename", ["package://my_arm/meshes/gone.stl", "meshes/gone.stl", "package://my_arm"]
)
def test_a_missing_mesh_is_named(packages: Path, filename: str) -> None:
    text = mesh_robot("package://my_arm/meshes/base.stl", filename)
    with pytest.raises(MeshNotFound, match=f"mesh '{filename}'"):
        absolute_mesh_urdf(text, packages / "ws" / "src" / "my_arm", environ={})


@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_the_shipped_arms_load_in_pybullet_from_anywhere(name: str, tmp_path: Path) -> None:
    model = load_model(name)
    text = loadable_urdf(model)
    assert all(Path(f).is_absolute() and Path(f).is_file() for f in mesh_filenames(text))
    assert len(mesh_filenames(text)) == model.urdf_text.count("<mesh")
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
        shapes = pybullet.getVisualShapeData(body, physicsClientId=client)
        assert shapes
        assert {s[2] for s in shapes} == {pybullet.GEOM_MESH}
        assert {s[4].decode() for s in shapes} <= set(mesh_filenames(text))
    finally:
        pybullet.disconnect(physicsClientId=client)
