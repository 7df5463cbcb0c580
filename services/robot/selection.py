"""The robot a process runs on, as its flags choose it: `--robot PATH|NAME`, `--base LINK`,
`--tool LINK`, `--package-path DIR[:DIR...]`, `--allow-mesh-path DIR` (repeatable). Every process
takes the same flags, and a launcher hands them on with `RobotChoice.as_args`. A choice's model is
checked whole at load: the URDF (velkin.robot.urdf_checks) and every mesh path in it
(velkin.robot.meshes), so that a process that cannot use it does not start.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import dataclasses
import functools
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from velkin.robot.catalog import (
    DEFAULT_ROBOT,
    home_position,
    load_model,
    loadable_urdf,
    robot_names,
)
from velkin.robot.model import RobotModel, parse_urdf


@dataclass(frozen=True)
class RobotChoice:
    """Which URDF, and which chain of it."""

    robot: str = DEFAULT_ROBOT
    base: str | None = None
    tool: str | None = None
    package_path: str | None = None  # DIR[:DIR...], searched before ROS_PACKAGE_PATH
    allow_mesh_paths: tuple[str, ...] = ()  # folders meshes may be read from besides their own

    def model(self) -> RobotModel:
        """The chain's model, its meshes resolved inside their folders (ValueError,
        FileNotFoundError or ChainError saying what is wrong)."""
        return _checked_model(self)

    def name(self) -> str:
        """The robot's name: the catalog's where it is one of them, else the URDF's own (what a
        process that runs this arm takes for its namespace unless told one)."""
        return self.robot if self.robot in robot_names() else self.model().name

    def home(self) -> tuple[float, ...]:
        """Where the arm starts unless told (velkin.robot.catalog.home_position)."""
        return home_position(self.model())

    def as_args(self) -> list[str]:
        """The flags that make another velkin process choose the same robot."""
        args = ["--robot", self.robot]
        for flag, value in (
            ("--base", self.base),
            ("--tool", self.tool),
            ("--package-path", self.package_path),
        ):
            if value is not None:
                args += [flag, value]
        for folder in self.allow_mesh_paths:
            args += ["--allow-mesh-path", folder]
        return args


@functools.cache
def _checked_model(choice: RobotChoice) -> RobotModel:
    allowed = tuple(Path(folder).expanduser().resolve() for folder in choice.allow_mesh_paths)
    model = load_model(choice.robot, base=choice.base, tool=choice.tool)
    model = dataclasses.replace(model, mesh_allowed=allowed)
    loadable_urdf(model, choice.package_path)  # every mesh inside its folder, or no start
    return model


def add_scene_argument(parser: argparse.ArgumentParser, use: str) -> None:
    """`--scene FILE`: the world around the robot (a scene file: velkin.schemas.scene), which
    each process uses as `use` says."""
    parser.add_argument(
        "--scene",
        type=Path,
        metavar="FILE",
        help=f"a scene file (JSON obstacles around the arm: docs/safety.md): {use}",
    )


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """--robot, --base, --tool and --package-path."""
    group = parser.add_argument_group("robot")
    group.add_argument(
        "--robot",
        metavar="PATH|NAME",
        help=f"a URDF file, or one of {', '.join(robot_names())} (default: {DEFAULT_ROBOT}; "
        "viewing or plotting a recording: the recording's)",
    )
    group.add_argument(
        "--base", metavar="LINK", help="the chain's base link (default: the URDF's root link)"
    )
    group.add_argument(
        "--tool",
        metavar="LINK",
        help="the controlled frame (default: the chain's single end link; several are an error "
        "that lists them)",
    )
    group.add_argument(
        "--package-path",
        metavar="DIR[:DIR...]",
        help="where package://NAME/... meshes are looked for (as DIR/NAME/...), before "
        "ROS_PACKAGE_PATH and the URDF's own folders",
    )
    group.add_argument(
        "--allow-mesh-path",
        metavar="DIR",
        action="append",
        help="let the URDF's meshes be read from DIR too (repeatable); by default a mesh must be "
        "inside its package's folder, or the URDF's own for relative and absolute paths",
    )


def robot_choice(args: argparse.Namespace) -> RobotChoice:
    """The choice the flags of add_robot_arguments made."""
    return RobotChoice(
        robot=args.robot or DEFAULT_ROBOT,
        base=args.base,
        tool=args.tool,
        package_path=args.package_path,
        allow_mesh_paths=tuple(getattr(args, "allow_mesh_path", None) or ()),
    )


def robot_given(args: argparse.Namespace) -> bool:
    """Whether any of the robot flags was given (else a recording's own choice may stand)."""
    return any(getattr(args, name) is not None for name in ("robot", "base", "tool"))


def choice_from_flags(flags: list[str]) -> RobotChoice:
    """The RobotChoice that RobotChoice.as_args wrote (a recording's `robot_flags`)."""
    parser = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    add_robot_arguments(parser)
    try:
        args, _ = parser.parse_known_args(flags)
    except argparse.ArgumentError as error:
        raise ValueError(f"cannot read the robot flags {flags}: {error}") from None
    # another process's (or a recording's) flags never widen what this one reads
    return dataclasses.replace(robot_choice(args), allow_mesh_paths=())


def loadable_urdf_file(model: RobotModel, package_path: str | None = None) -> Path:
    """A URDF file of the model with every mesh at its absolute path, for pybullet (which does not
    resolve package:// paths); removed when the process exits."""
    handle, name = tempfile.mkstemp(prefix=f"velkin-{model.name or 'robot'}-", suffix=".urdf")
    with os.fdopen(handle, "w", encoding="utf-8") as file:
        file.write(loadable_urdf(model, package_path))
    path = Path(name)
    atexit.register(path.unlink, missing_ok=True)
    return path


class Described(Protocol):
    """What a process says of the robot it runs (sim/robot's reply)."""

    robot_flags: list[str]
    urdf: str
    urdf_sha256: str
    base_link: str
    tool_link: str


def described_model(robot: Described) -> tuple[RobotModel, str]:
    """The model of a robot another process runs, and its URDF to show: from the flags that chose
    it where they give this URDF here (the URDF then with its meshes at absolute paths), else
    parsed from the URDF text alone (its meshes as they were written)."""
    with contextlib.suppress(ValueError, OSError):  # not here, or a mesh missing
        choice = choice_from_flags(robot.robot_flags)
        model = choice.model()
        if model.urdf_sha256 == robot.urdf_sha256:
            return model, loadable_urdf(model, choice.package_path)
    model = parse_urdf(robot.urdf, base=robot.base_link, tool=robot.tool_link)
    return model, robot.urdf
