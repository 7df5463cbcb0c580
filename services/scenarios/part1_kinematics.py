"""Part 1 of the original project, on the kinematics service of a running stack (any arm):
three forward-kinematics poses and three inverse-kinematics calls, each IK solution put back
through FK and its position error measured; a target out of reach is reported as such (the
service's own error), not as a failure of the run.

The configurations are the robot's home and two more inside its joint limits (30 % and 70 % of
each joint's range; a joint without limits over -pi..pi); the IK targets are the tool positions
of those two, and one far out of any arm's reach.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np
import zenoh

from velkin.robot.model import RobotModel
from velkin.schemas import kinematics as kin
from velkin.schemas.base import Vectors, Vectors3
from velkin.transport.rpc import RemoteError, call
from velkin.transport.streams import wait_for_services

FRACTIONS = (0.3, 0.7)  # of each joint's range, for the two configurations besides home
UNREACHABLE_M = 100.0  # the third IK target's distance from the base, along x
UNLIMITED_RAD = np.pi


@dataclass(frozen=True)
class Pose:
    q: list[float]
    position: list[float]  # m
    orientation: list[float]  # quaternion x, y, z, w


@dataclass(frozen=True)
class InverseCall:
    target: list[float]  # m
    solutions: list[list[float]] = field(default_factory=list)
    errors_m: list[float] = field(default_factory=list)  # |FK(solution) - target| each
    unreachable: str | None = None  # the service's reason, when it found none


@dataclass(frozen=True)
class Part1Figures:
    robot: str
    poses: list[Pose]
    inverse: list[InverseCall]

    @property
    def max_error_m(self) -> float:
        """The largest position error of any IK solution put back through FK."""
        return max((e for call in self.inverse for e in call.errors_m), default=0.0)

    def table(self) -> str:
        lines = [f"Part 1 on {self.robot}: forward kinematics"]
        for pose in self.poses:
            lines.append(
                f"  q = {_fmt(pose.q)} -> position {_fmt(pose.position)} m, "
                f"orientation (x, y, z, w) {_fmt(pose.orientation)}"
            )
        lines.append("inverse kinematics, each solution put back through forward kinematics")
        for item in self.inverse:
            if item.unreachable is not None:
                lines.append(f"  {_fmt(item.target)} m: unreachable ({item.unreachable})")
                continue
            lines.append(f"  {_fmt(item.target)} m: {len(item.solutions)} solution(s)")
            for solution, error in zip(item.solutions, item.errors_m, strict=True):
                lines.append(f"    q = {_fmt(solution)}  position error {error * 1e3:.2e} mm")
        lines.append(f"largest position error: {self.max_error_m * 1e3:.2e} mm")
        return "\n".join(lines)


def _fmt(values: list[float]) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"


def configurations(model: RobotModel, home: tuple[float, ...]) -> list[list[float]]:
    """Home, and FRACTIONS of each joint's range."""
    lower = np.maximum(np.array(model.position_lower), -UNLIMITED_RAD)
    upper = np.minimum(np.array(model.position_upper), UNLIMITED_RAD)
    return [list(home), *[(lower + f * (upper - lower)).tolist() for f in FRACTIONS]]


def run_part1(
    session: zenoh.Session, namespace: str, model: RobotModel, home: tuple[float, ...]
) -> Part1Figures:
    """Ask the kinematics service under `namespace`, and check what it says."""
    wait_for_services(session, namespace, ["kinematics"], timeout_s=30.0)
    poses = []
    for q in configurations(model, home):
        request = kin.ForwardPositionRequest(q=cast(Vectors, q))
        reply = call(session, namespace, kin.FORWARD_POSITION, request)
        poses.append(Pose(q, list(reply.position), list(reply.orientation)))
    targets = [pose.position for pose in poses[1:]] + [[UNREACHABLE_M, 0.0, 0.0]]
    return Part1Figures(model.name, poses, [_inverse(session, namespace, t) for t in targets])


def _inverse(session: zenoh.Session, namespace: str, target: list[float]) -> InverseCall:
    try:
        asked = kin.InversePositionRequest(position=cast(Vectors3, target))
        reply = call(session, namespace, kin.INVERSE_POSITION, asked)
    except RemoteError as error:
        return InverseCall(target, unreachable=str(error))
    solutions = [list(s) for s in reply.solutions]
    request = kin.ForwardPositionRequest(q=cast(Vectors, solutions))
    back = call(session, namespace, kin.FORWARD_POSITION, request)
    errors = np.linalg.norm(np.array(back.position) - np.array(target), axis=1)
    return InverseCall(target, solutions, errors.tolist())
