"""Choosing the robot: `PATH|NAME`, a URDF file's path or the name of an arm velkin knows.

The names: `rrbot` (velkin's own, the default) and real arms whose URDFs and meshes ship with
pybullet (pybullet_data): `panda` (Franka Emika Panda with its hand), `iiwa` (KUKA LBR iiwa 14)
and `xarm6` (UFACTORY xArm 6). A known name wins over a file of that name in the working folder
(write `./panda` for the file).
"""

from __future__ import annotations

import math
from pathlib import Path

from velkin.robot.home import choose_home
from velkin.robot.meshes import PackagePath, absolute_mesh_urdf
from velkin.robot.model import RobotModel, load_robot, urdf_path

DEFAULT_ROBOT = "rrbot"
#: Name -> the URDF's path inside pybullet_data ("" for velkin's own).
PYBULLET_DATA_ROBOTS = {
    "panda": "franka_panda/panda.urdf",
    "iiwa": "kuka_iiwa/model.urdf",
    "xarm6": "xarm/xarm6_robot.urdf",
}


#: Where rrbot starts (rad, rad, m): the original's Task 3 start, elbow square, joint 3 at 1 m.
RRBOT_HOME = (0.0, math.pi / 2, 1.0)
#: Name -> its home configuration where the name fixes one (rrbot: the original's Task 3 start);
#: every other robot's is chosen from its URDF (velkin.robot.home).
HOMES: dict[str, tuple[float, ...]] = {DEFAULT_ROBOT: RRBOT_HOME}


class UnknownRobot(ValueError):
    """Neither a URDF file nor a name velkin knows."""


def robot_names() -> tuple[str, ...]:
    """The names `resolve_robot` knows, the default first."""
    return (DEFAULT_ROBOT, *PYBULLET_DATA_ROBOTS)


def resolve_robot(robot: str | Path | None = None) -> Path:
    """The URDF file of `PATH|NAME` (None or "" is the default, rrbot)."""
    text = DEFAULT_ROBOT if robot is None or str(robot) == "" else str(robot)
    if text == DEFAULT_ROBOT:
        return urdf_path()
    if text in PYBULLET_DATA_ROBOTS:
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / PYBULLET_DATA_ROBOTS[text]
    path = Path(text).expanduser()
    if path.is_file():
        return path.resolve()
    names = ", ".join(robot_names())
    if path.exists():
        raise UnknownRobot(f"robot {text!r} is not a file: give a URDF file or one of: {names}")
    raise UnknownRobot(
        f"unknown robot {text!r}: no such URDF file, and the known names are: {names}"
    )


def load_model(
    robot: str | Path | None = None, *, base: str | None = None, tool: str | None = None
) -> RobotModel:
    """The model of `PATH|NAME` from `base` (default: the root link) to `tool` (default: the
    end of the chain, velkin.robot.chain); loaded once per choice."""
    return load_robot(resolve_robot(robot), base=base, tool=tool)


def loadable_urdf(model: RobotModel, package_path: PackagePath = None) -> str:
    """The model's URDF text with every mesh at its absolute path, for pybullet and Rerun (the
    meshes resolve beside model.source, or the working folder for a model parsed from text, and
    stay inside their folders or model.mesh_allowed: velkin.robot.meshes)."""
    folder = Path.cwd() if model.source is None else model.source.parent
    return absolute_mesh_urdf(model.urdf_text, folder, package_path, allowed=model.mesh_allowed)


def home_position(model: RobotModel) -> tuple[float, ...]:
    """Where the arm starts unless told: the home of the known robot with this URDF and chain,
    else velkin.robot.home's choice."""
    for name, home in HOMES.items():
        known = load_model(name)
        if (known.urdf_sha256, known.joint_names) == (model.urdf_sha256, model.joint_names):
            return home
    return choose_home(model)
