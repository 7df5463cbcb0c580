"""`velkin controller`: velocity-level control of the arm over Zenoh, for any serial arm.

Each period it reads NS/sim/joint_states, forms a joint-velocity reference from its mode, keeps it
within the joints' position, velocity and acceleration limits and away from singularities,
computes efforts and sends them as drive commands on NS/sim/drive (setpoints and gains that the
simulator's joint drives apply at every physics step; --profile original sends raw efforts on
NS/sim/effort, as the original did), with what they came from on NS/controller/reference.
Commands: NS/controller/{joint_velocity, end_effector_velocity, joint_position, stop, mode,
cancel, gains, status}.

--profile auto (the default) is the profile tuned for the robot's URDF where there is one
(velkin, on rrbot: PID on velocity error with feed-forward from the URDF, the tool mode rrbot's
closed-form inverse in this process each period), else computed_torque (any arm: effort = M(q)
(a_ref + Kv e + Ki integral e) + h(q, qdot) from the URDF's dynamics, the tool mode a QP in this
process each period that follows the named rows along their direction within every limit).

`--profile original` runs the original project's controller instead (its gains, 0.02 deadband, +-20
clamp, no feed-forward, no limiters, 100 Hz), so that both can be compared on the same run.
"""

from __future__ import annotations

import argparse
import logging
import threading
from collections.abc import Callable
from dataclasses import replace

from velkin.controller.handlers import ControllerHandlers
from velkin.controller.keep_clear import (
    CollisionSettings,
    add_collision_arguments,
    collision_settings,
)
from velkin.controller.laws import build_core, default_acceleration_limits, per_joint
from velkin.controller.loop import ControlLoop
from velkin.controller.profiles import (
    PROFILES,
    ControllerConfig,
    Profile,
    add_profile_argument,
    choose_profile,
)
from velkin.process import numbers, setup_logging, stop_event_on_signals
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import (
    RobotChoice,
    add_robot_arguments,
    robot_choice,
)
from velkin.scheduling import add_rt_priority_argument, take_realtime_priority
from velkin.schemas import controller as msg
from velkin.transport.namespaces import for_robot
from velkin.transport.rpc import Service
from velkin.transport.same_robot import check_same_robot
from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options,
)

log = logging.getLogger("velkin.controller")


def run(
    config: ControllerConfig,
    options: ZenohOptions,
    stop: threading.Event,
    *,
    robot: RobotChoice | None = None,
    collisions: CollisionSettings | None = None,
) -> None:
    """Control until `stop` is set, keeping clear of what `collisions` names."""
    choice = robot or RobotChoice()
    model = choice.model()
    options = for_robot(options, choice.name())
    namespace = options.namespace
    rt_note = take_realtime_priority(config.rt_priority, log)  # first: every thread inherits it
    with RigidBody(model) as dynamics, open_session(options) as session:
        check_same_robot(
            session,
            namespace,
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="the controller",
            wait_s=config.simulator_wait_s,
        )
        core = build_core(
            config.profile,
            model,
            dynamics,
            acceleration_limits=config.acceleration_limits,
            jerk_limits=config.jerk_limits,
            effort_valid_s=config.effort_valid_s,
            drive_valid_s=config.drive_valid_s,
        )
        core.collisions = (collisions or CollisionSettings()).model(dynamics, choice.package_path)
        loop = ControlLoop(session, namespace, core, config)
        loop.rt_note = rt_note
        handlers = ControllerHandlers(core, loop=loop)
        service = Service(session, namespace, "controller")
        service.serve(msg.JOINT_VELOCITY, handlers.joint_velocity)
        service.serve(msg.END_EFFECTOR_VELOCITY, handlers.end_effector_velocity)
        service.serve(msg.END_EFFECTOR_POSE, handlers.end_effector_pose)
        service.serve(msg.JOINT_POSITION, handlers.joint_position)
        service.serve(msg.STOP, handlers.stop)
        service.serve(msg.MODE, handlers.mode)
        service.serve(msg.CANCEL, handlers.cancel)
        service.serve(msg.GAINS, handlers.gains)
        service.serve(msg.STATUS, handlers.status)
        service.ready()
        _log_start(model, config.profile)
        loop.run(stop)
        log.info("stopped after %d updates", core.statistics.updates)


def _log_start(model: RobotModel, profile: Profile) -> None:
    log.info(
        "controlling %s (%d joints, %s to %s) with profile %s (%s law) at %.0f Hz",
        model.name,
        len(model.joints),
        model.base_link,
        model.tool_link,
        profile.name,
        profile.law,
        profile.rate_hz,
    )


def _each_profile(setting: Callable[[Profile], str]) -> str:
    """Each shipped profile's value of a setting, for a flag's help: taken from the code."""
    return ", ".join(f"{setting(make())} for {name}" for name, make in PROFILES.items())


def _acceleration_text(profile: Profile) -> str:
    return ",".join(f"{a:g}" for a in default_acceleration_limits(profile, 1))


def _add_gain_arguments(parser: argparse.ArgumentParser) -> None:
    for name in ("kp", "ki", "kd", "saturation", "deadband"):
        parser.add_argument(
            f"--{name}",
            type=numbers(),
            metavar="A,B,...",
            help=f"{name}: one for every joint, or one per joint (default: the profile's)",
        )
    parser.add_argument(
        "--derivative-cutoff-hz",
        type=float,
        help="low-pass cutoff of the derivative term, 0 = no filter (default: the profile's: "
        f"{_each_profile(lambda p: f'{p.gains.derivative_cutoff_hz:g}')})",
    )


def _add_command_arguments(parser: argparse.ArgumentParser) -> None:
    """What the controller sends the simulator, and how long each command holds."""
    parser.add_argument(
        "--effort-valid-s",
        type=float,
        default=ControllerConfig.effort_valid_s,
        help="raw efforts (the original profile): after this long a realtime simulator applies "
        "only their gravity part (default: %(default)s)",
    )
    parser.add_argument(
        "--pose-gain-per-s",
        type=float,
        metavar="K",
        help="tool modes: take the tool's deviation from its command's straight line back at "
        "K per second, 0: the velocity alone (default: the profile's: "
        f"{_each_profile(lambda p: f'{p.pose_gain_per_s:g}')})",
    )
    parser.add_argument(
        "--raw-efforts",
        action="store_true",
        help="send raw efforts on NS/sim/effort instead of drive commands, as the original "
        "profile always does (to compare the two)",
    )
    parser.add_argument(
        "--drive-valid-s",
        type=float,
        default=ControllerConfig.drive_valid_s,
        help="drive commands (every other profile): the simulator's drives follow the last one "
        "this long, then brake the arm and hold it (default: %(default)s)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_arguments(parser)
    add_profile_argument(parser)
    parser.add_argument(
        "--rate-hz",
        type=float,
        help=f"control rate (default: the profile's: {_each_profile(lambda p: f'{p.rate_hz:g}')})",
    )
    _add_gain_arguments(parser)
    parser.add_argument(
        "--no-feedforward",
        action="store_true",
        help="switch the model's inertia, Coriolis and damping feed-forward off (the velkin "
        "profile keeps its gravity term, so that the arm still holds itself up)",
    )
    parser.add_argument(
        "--acceleration-limits",
        type=numbers(),
        metavar="A[,A...]",
        help="reference acceleration limits, rad/s^2 or m/s^2: one for every joint, or one per "
        f"joint (default: the profile's: {_each_profile(_acceleration_text)})",
    )
    parser.add_argument(
        "--jerk-limits",
        type=numbers(),
        metavar="J[,J...]",
        help="reference jerk limits, rad/s^3 or m/s^3: one for every joint, or one per joint; "
        "the reference ramps to each command without a step in its acceleration (ruckig), and "
        "never past it (default: none; docs/control.md)",
    )
    _add_command_arguments(parser)
    add_collision_arguments(parser)
    add_rt_priority_argument(parser)
    add_zenoh_arguments(parser)


def profile_from_args(args: argparse.Namespace, model: RobotModel) -> Profile:
    """The chosen profile, for this robot, with any flag overrides applied."""
    profile = choose_profile(args.profile, model)
    values = {
        n: per_joint(getattr(args, n), model, f"--{n} values")
        for n in ("kp", "ki", "kd", "saturation", "deadband")
        if getattr(args, n)
    }
    gains = profile.gains.with_values(**values)
    if args.derivative_cutoff_hz is not None:
        gains = replace(gains, derivative_cutoff_hz=args.derivative_cutoff_hz)
    return replace(
        profile,
        gains=gains,
        rate_hz=args.rate_hz or profile.rate_hz,
        feedforward=profile.feedforward and not args.no_feedforward,
        drive=profile.drive and not args.raw_efforts,
        pose_gain_per_s=profile.pose_gain_per_s
        if args.pose_gain_per_s is None
        else args.pose_gain_per_s,
    )


def main(args: argparse.Namespace) -> int:
    setup_logging("controller")
    choice = robot_choice(args)
    config = ControllerConfig(
        profile=profile_from_args(args, choice.model()),
        acceleration_limits=None
        if args.acceleration_limits is None
        else tuple(args.acceleration_limits),
        jerk_limits=None
        if args.jerk_limits is None
        else per_joint(args.jerk_limits, choice.model(), "--jerk-limits values"),
        effort_valid_s=args.effort_valid_s,
        drive_valid_s=args.drive_valid_s,
        rt_priority=args.rt_priority,
    )
    collisions = collision_settings(args)
    run(config, zenoh_options(args), stop_event_on_signals(), robot=choice, collisions=collisions)
    return 0
