"""What a reset may ask for: a configuration of the chain within its position limits, and joint
velocities within its velocity limits (the URDF's). A reset to qdot = 1e6 rad/s ran joint 1 at
full effort to 90 rad/s, its limit 2, and left joint 3 past its 2.1 m stop."""

from __future__ import annotations

from collections.abc import Sequence

from velkin.robot.model import RobotModel


def reset_problem(model: RobotModel, q: Sequence[float], qdot: Sequence[float]) -> str | None:
    """Why the arm cannot be reset to (q, qdot), or None when it can."""
    return (
        model.unfit_configuration(q, "q")
        or model.wrong_length(qdot, "qdot")
        or beyond_velocity_limits(model, qdot, "qdot")
    )


def beyond_velocity_limits(model: RobotModel, qdot: Sequence[float], what: str) -> str | None:
    """Why joint velocities exceed the chain's velocity limits, naming the first joint that
    does and its limit, or None when none does."""
    for joint, value, limit in zip(model.joints, qdot, model.velocity_limits, strict=True):
        if abs(value) > limit:
            unit = "m/s" if joint.type == "prismatic" else "rad/s"
            return (
                f"{what}: {joint.name} = {value} {unit} is beyond its velocity limit {limit} "
                f"{unit} (the URDF's)"
            )
    return None
