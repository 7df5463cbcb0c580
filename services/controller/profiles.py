"""Profiles (the ways of controlling the arm: velkin's and the original's) and the controller's
run configuration. The bounds their gains must keep are in gain_bounds.py."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

from velkin.controller.gains import Gains, Vector
from velkin.controller.pid_law import position_pd_effort
from velkin.robot.catalog import load_model
from velkin.robot.model import RobotModel
from velkin.schemas.base import LARGEST_NUMBER
from velkin.schemas.sim import JointState

#: 1/s: how fast a tool mode takes a pose error back (a 0.1 s time constant, well inside the
#: loop's; velkin.controller.tool_tracking). Here, not there: `velkin up` reads the profiles
#: without loading the controller's Pinocchio.
POSE_GAIN_PER_S = 10.0

Law = Literal["pid", "computed_torque"]
#: Where a URDF sets no effort limit, the computed-torque law's saturation: the largest effort a
#: message carries.
UNLIMITED_EFFORT = LARGEST_NUMBER
#: rad/s^2 or m/s^2 per joint: the computed-torque profile's reference acceleration limit where
#: none is given (URDFs carry none). What the arm can give is the effort limits' to say: a
#: saturated joint holds its integral (anti-windup) and lags.
DEFAULT_TORQUE_ACCELERATION = 10.0

#: rad/s^2, rad/s^2, m/s^2: about what the +-20 saturation can give joint 1 half stretched, joint 2
#: with joint 1's coupling, and joint 3 on top of its weight. Stretched, joint 1 weighs 5.8 kg m^2
#: (23 N m at 4 rad/s^2): the effort budget (reference_limits.py) then takes the acceleration down.
DEFAULT_ACCELERATION_LIMITS: Vector = (4.0, 8.0, 8.0)


@dataclass(frozen=True)
class Profile:
    """Everything that distinguishes one way of controlling the arm from another."""

    name: str
    gains: Gains
    rate_hz: float
    feedforward: bool  # the model's inertia, Coriolis and damping terms (and its gravity)
    limiters: bool  # singularity, position, velocity and acceleration limits on the reference
    inverse_method: Literal["exact", "damped", "qp"]
    position_gain: float = 3.0  # 1/s: joint_position mode's velocity = gain * position error
    direct_position_pd: bool = False  # the original's Part 2: PD on position straight to effort
    position_kp: Vector = (15.0, 9.5, 491.0)
    position_kd: Vector = (17.0, 9.5, 60.0)
    position_deadband: float = 1e-4
    #: The model's gravity term even with the feed-forward switched off: without it joint 3
    #: falls to its stop (the original had none).
    gravity_compensation: bool = True
    #: pid: per-joint PID on velocity error with feed-forward, references from rrbot's
    #: closed-form inverse (pid.py); computed_torque: effort = M(q) (a_ref + Kv e + Ki
    #: integral e) + h(q, qdot), references from the QP each period (computed_torque.py).
    law: Law = "pid"
    #: The robot (a velkin.robot.catalog name) whose URDF its per-joint gains were tuned for;
    #: None: gains in 1/s that suit every arm.
    tuned_for: str | None = None
    #: Send drive commands (setpoints and gains the simulator's drives apply at every physics
    #: step, controller/drive.py); False: raw efforts, as the original did.
    drive: bool = True
    #: 1/s: tool modes take a tool's deviation from the path its command integrates to back at
    #: this rate (velkin.controller.tool_tracking), so that it follows the straight line it was
    #: told to and not only its speed; 0: velocity alone (the original)
    pose_gain_per_s: float = POSE_GAIN_PER_S
    #: Tool modes invert the kinematics halfway through the period a reference is for
    #: (CoreBase.midway); False: where the arm is (the original)
    invert_midway: bool = True
    #: The reference's jerk limits (rad/s^3 or m/s^3: one for every joint, or one each;
    #: velkin.controller.jerk_limits), on unless `--jerk-limits` says otherwise; None: off
    jerk_limits: tuple[float, ...] | None = None


def velkin_profile() -> Profile:
    """The default: the original's gains with feed-forward from the URDF and every limiter."""
    return Profile(
        name="velkin",
        gains=Gains.make(kp=[50, 20, 10], ki=[0, 0, 0], kd=[0.15, 0, 0], saturation=[20, 20, 20]),
        rate_hz=1000.0,
        feedforward=True,
        limiters=True,
        inverse_method="damped",
        tuned_for="rrbot",
    )


def original_profile() -> Profile:
    """The original's Part 2/3 controllers as they were: 100 Hz, deadband, clamp, no model."""
    return Profile(
        name="original",
        gains=Gains.make(
            kp=[50, 20, 10],
            ki=[0, 0, 0],
            kd=[0.15, 0, 0],
            saturation=[20, 20, 20],
            deadband=[0.02, 0.02, 0.02],
            derivative_cutoff_hz=0.0,
            end_stop_effort_n=9.8,
        ),
        rate_hz=100.0,
        feedforward=False,
        limiters=False,
        inverse_method="exact",
        direct_position_pd=True,
        gravity_compensation=False,
        tuned_for="rrbot",
        drive=False,
        pose_gain_per_s=0.0,
        invert_midway=False,
    )


def computed_torque_profile() -> Profile:
    """Any arm: computed torque from the URDF's dynamics, gains in 1/s alike for every joint (kp
    is Kv, ki is Ki; one entry, sized to the arm by `sized_for`), the QP each period."""
    return Profile(
        name="computed_torque",
        gains=Gains.make(kp=[50.0], ki=[0.0], kd=[0.0], saturation=[UNLIMITED_EFFORT]),
        rate_hz=1000.0,
        feedforward=True,
        limiters=True,
        inverse_method="qp",
        law="computed_torque",
    )


def position_mode(
    profile: Profile, goal: Sequence[float], state: JointState
) -> tuple[Vector, Vector | None]:
    """joint_position mode's velocity target, and the effort of the original's direct PD (which
    overrides the velocity loop) where the profile has it."""
    if profile.direct_position_pd:
        effort = position_pd_effort(
            kp=profile.position_kp,
            kd=profile.position_kd,
            position=state.position,
            velocity=state.velocity,
            target=goal,
            deadband=profile.position_deadband,
        )
        return (0.0,) * len(goal), effort
    gain = profile.position_gain
    return tuple(gain * (g - q) for g, q in zip(goal, state.position, strict=True)), None


AUTO = "auto"
DEFAULT_PROFILE = AUTO
PROFILES: dict[str, Callable[[], Profile]] = {
    "velkin": velkin_profile,
    "original": original_profile,
    "computed_torque": computed_torque_profile,
}


def tuned_for_model(profile: Profile, model: RobotModel) -> bool:
    """Whether the profile's gains suit the model: gains in 1/s suit any arm, per-joint gains the
    URDF (and chain) they were tuned for."""
    if profile.tuned_for is None:
        return True
    tuned = load_model(profile.tuned_for)
    return (tuned.urdf_sha256, tuned.joint_names) == (model.urdf_sha256, model.joint_names)


def sized_for(profile: Profile, model: RobotModel) -> Profile:
    """The profile for this arm: one-entry gains repeated for each joint, the computed-torque
    saturation at the URDF's effort limits."""
    count, gains = len(model.joints), profile.gains
    if profile.law != "computed_torque" or len(gains.kp) == count:
        return profile
    limits = [min(limit, UNLIMITED_EFFORT) for limit in model.effort_limits]
    sized = Gains.make(
        kp=gains.kp * count,
        ki=gains.ki * count,
        kd=gains.kd * count,
        saturation=limits,
        derivative_cutoff_hz=gains.derivative_cutoff_hz,
    )
    return replace(profile, gains=sized)


def choose_profile(name: str, model: RobotModel) -> Profile:
    """The profile `--profile NAME` means on this robot: `auto` is the first profile tuned for
    it (velkin on rrbot), else computed_torque; a profile tuned for another robot is refused."""
    if name == AUTO:
        shipped = [make() for make in PROFILES.values()]
        fits = [p for p in shipped if p.tuned_for is not None and tuned_for_model(p, model)]
        return sized_for(fits[0] if fits else computed_torque_profile(), model)
    profile = PROFILES[name]()
    if not tuned_for_model(profile, model):
        raise ValueError(
            f"profile {name}'s gains are tuned for {profile.tuned_for}, not for {model.name!r} "
            f"({len(model.joints)} joints): use --profile computed_torque (or auto)"
        )
    return sized_for(profile, model)


def add_profile_argument(
    parser: argparse.ArgumentParser, *, default: str | None = DEFAULT_PROFILE, default_is: str = ""
) -> None:
    """--profile: which controller runs (`velkin controller`, `up`, `demo`, `resim`). `default_is`
    says what a default of None means."""
    parser.add_argument(
        "--profile",
        choices=[AUTO, *PROFILES],
        default=default,
        help=f"{AUTO}: the profile tuned for this robot (velkin, on rrbot), else computed_torque "
        "(any arm, gains in 1/s); original: the original project's controller "
        f"(default: {default_is or '%(default)s'})",
    )


@dataclass(frozen=True)
class ControllerConfig:
    """How the controller runs."""

    profile: Profile
    stale_after_s: float = 0.1
    simulator_wait_s: float = 2.0  # the loop waits this long for the simulator to hear it
    #: None: the profile's (velkin.controller.laws.acceleration_limits_for)
    acceleration_limits: tuple[float, ...] | None = None
    #: None: the profile's (Profile.jerk_limits); () switches a profile's off
    jerk_limits: tuple[float, ...] | None = None
    effort_valid_s: float = 0.01  # a realtime simulator applies only static_effort after this
    #: a drive command's valid_s: past it a realtime simulator brakes the arm and holds it
    drive_valid_s: float = 0.1
    rt_priority: int = 0  # SCHED_FIFO priority of the loop thread (0: normal scheduling)

    def __post_init__(self) -> None:
        for name in ("stale_after_s", "effort_valid_s", "drive_valid_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)} must be > 0")
        if self.acceleration_limits is not None and not all(
            a > 0 for a in self.acceleration_limits
        ):
            raise ValueError(f"acceleration limits {self.acceleration_limits} must all be > 0")
        if self.jerk_limits and not all(j > 0 for j in self.jerk_limits):
            raise ValueError(f"jerk limits {self.jerk_limits} must all be > 0")
        if not self.profile.rate_hz > 0:
            raise ValueError(f"the control rate {self.profile.rate_hz} Hz must be > 0")
