"""The factory: the controller core a profile's law asks for, on a robot (the PID law, for the
profiles tuned for one arm, or the computed-torque law, for any arm), its acceleration limits
and its jerk limits, where there are any. A third law is a CoreBase subclass added here and to
profiles.Law; no handler changes."""

from __future__ import annotations

from collections.abc import Sequence

from velkin.controller.computed_torque import ComputedTorqueCore
from velkin.controller.jerk_limits import JerkLimiter
from velkin.controller.period import CoreBase
from velkin.controller.pid import PidCore
from velkin.controller.profiles import (
    DEFAULT_ACCELERATION_LIMITS,
    DEFAULT_TORQUE_ACCELERATION,
    ControllerConfig,
    Profile,
)
from velkin.robot.kinematics import Kinematics
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody


def default_acceleration_limits(profile: Profile, count: int) -> tuple[float, ...]:
    """The profile's reference acceleration limits for `count` joints, where none are given."""
    if profile.law == "computed_torque":
        return (DEFAULT_TORQUE_ACCELERATION,) * count
    return DEFAULT_ACCELERATION_LIMITS


def acceleration_limits_for(
    profile: Profile, model: RobotModel, given: tuple[float, ...] | None = None
) -> tuple[float, ...]:
    """The reference acceleration limits: as given (one value for every joint, or one each),
    else the profile's default. Their count is checked here, where the robot is known; their
    sign in ControllerConfig, before the controller starts (and JointLimits keeps both)."""
    if given is None:
        return default_acceleration_limits(profile, len(model.joints))
    return per_joint(given, model, "acceleration limits")


def per_joint(given: Sequence[float], model: RobotModel, what: str) -> tuple[float, ...]:
    """A flag's values for the chain's joints: one for every joint, or one each (else a
    ValueError that names the joints: a short vector crashed the gain bounds' check)."""
    count = len(model.joints)
    values = tuple(given) * count if len(given) == 1 else tuple(given)
    if len(values) != count:
        raise ValueError(
            f"{len(given)} {what} for {count} joints "
            f"({', '.join(model.joint_names)}): give one, or one per joint"
        )
    return values


def build_core(
    profile: Profile,
    model: RobotModel,
    dynamics: RigidBody,
    *,
    acceleration_limits: tuple[float, ...] | None = None,
    jerk_limits: tuple[float, ...] | None = None,
    effort_valid_s: float = ControllerConfig.effort_valid_s,
    drive_valid_s: float = ControllerConfig.drive_valid_s,
) -> CoreBase:
    """The core for the profile's law, with `jerk_limits` (None: the profile's; (): none)."""
    accelerations = acceleration_limits_for(profile, model, acceleration_limits)
    core: CoreBase
    if profile.law == "computed_torque":
        core = ComputedTorqueCore(
            profile,
            model,
            dynamics,
            acceleration_limits=accelerations,
            effort_valid_s=effort_valid_s,
            drive_valid_s=drive_valid_s,
        )
    else:
        core = PidCore(
            profile,
            Kinematics(model),
            dynamics,
            acceleration_limits=accelerations,
            effort_valid_s=effort_valid_s,
            drive_valid_s=drive_valid_s,
        )
    jerk = profile.jerk_limits if jerk_limits is None else jerk_limits
    if jerk:
        core.jerk = JerkLimiter(core.limits, per_joint(jerk, model, "jerk limits"))
    return core
