"""What `velkin kinematics` serves: the robot, and how inverse velocity damps near singularities."""

from __future__ import annotations

from dataclasses import dataclass, field

from velkin.robot.elementwise import DAMPING_THRESHOLD, MAX_DAMPING_M
from velkin.robot.selection import RobotChoice


@dataclass(frozen=True)
class KinematicsConfig:
    """The robot, and the damping of inverse velocity near singularities.

    rrbot's closed form (a `velocity` on the linear rows, exact or damped) damps by its
    manipulability, as it always has; every other request, on any chain, damps by the smallest
    singular value of the controlled rows. Both reach max_damping_m at the singularity itself.
    """

    damping_threshold: float = DAMPING_THRESHOLD  # closed form: where damping starts
    max_damping_m: float = MAX_DAMPING_M  # damping at the singularity itself
    singular_threshold: float = 0.05  # any chain: smallest singular value below which it damps
    robot: RobotChoice = field(default_factory=RobotChoice)
    rt_priority: int = 0  # SCHED_FIFO priority of the whole process (0: normal scheduling)
