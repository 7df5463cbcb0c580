"""`velkin kinematics`: the kinematics of the robot's chain served over Zenoh under
`NS/kinematics/`: forward and inverse position, the Jacobian, forward and inverse velocity.

Any serial arm from a URDF (--robot, --base, --tool); a chain of rrbot's structure keeps its
closed form. It refuses to start while a simulator under the namespace runs another URDF.
"""

from __future__ import annotations

import argparse
import logging
import threading

import zenoh

from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.handlers import KinematicsHandlers
from velkin.kinematics.latest import LatestJointState
from velkin.process import setup_logging, stop_event_on_signals, wait_until_stopped
from velkin.robot.model import RobotModel
from velkin.robot.selection import add_robot_arguments, robot_choice
from velkin.scheduling import add_rt_priority_argument, take_realtime_priority
from velkin.schemas import kinematics as msg
from velkin.transport.namespaces import for_robot
from velkin.transport.rpc import Service
from velkin.transport.same_robot import check_same_robot
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options

log = logging.getLogger("velkin.kinematics")


def declare(service: Service, handlers: KinematicsHandlers) -> None:
    """Declare the five queryables of the service."""
    service.serve(msg.FORWARD_POSITION, handlers.forward_position)
    service.serve(msg.INVERSE_POSITION, handlers.inverse_position)
    service.serve(msg.JACOBIAN, handlers.jacobian)
    service.serve(msg.FORWARD_VELOCITY, handlers.forward_velocity)
    service.serve(msg.INVERSE_VELOCITY, handlers.inverse_velocity)


def handlers_for(
    session: zenoh.Session, namespace: str, config: KinematicsConfig, model: RobotModel
) -> KinematicsHandlers:
    """The handlers of `model`'s chain, q defaulting to its latest joint state."""
    return KinematicsHandlers(
        config, LatestJointState(session, namespace, model.joint_names), model
    )


def serve(
    session: zenoh.Session,
    namespace: str,
    config: KinematicsConfig,
    *,
    model: RobotModel | None = None,
) -> Service:
    """Declare the kinematics queryables on an open session (the chain: config.robot's, unless
    a model is given)."""
    service = Service(session, namespace, "kinematics")
    declare(service, handlers_for(session, namespace, config, model or config.robot.model()))
    return service


def run(config: KinematicsConfig, options: ZenohOptions, stop: threading.Event) -> None:
    """Serve until `stop` is set; OtherRobot (exit 2) while a simulator runs another URDF."""
    model = config.robot.model()
    options = for_robot(options, config.robot.name())
    take_realtime_priority(config.rt_priority, log)  # before any thread: all inherit it
    with open_session(options) as session:
        # Made first: it looks for other instances for 0.5 s, time in which the new session
        # learns the live tokens. Asked at once after opening, a liveliness query through a
        # router found no simulator in about half the tries here.
        service = Service(session, options.namespace, "kinematics")
        check_same_robot(
            session,
            options.namespace,
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="this kinematics service",
            wait_s=0.0,
        )
        declare(service, handlers_for(session, options.namespace, config, model))
        service.ready()
        log.info("serving %s: %s", model.name, ", ".join(model.joint_names))
        wait_until_stopped(stop)
        log.info("stopping after %d calls", service.calls_served)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--damping-threshold",
        type=float,
        default=KinematicsConfig.damping_threshold,
        help="rrbot's closed form: manipulability below which damped inversion starts damping "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--singular-threshold",
        type=float,
        default=KinematicsConfig.singular_threshold,
        help="any chain: smallest singular value of the controlled rows below which damped and "
        "qp inversion damp (default: %(default)s)",
    )
    parser.add_argument(
        "--max-damping",
        type=float,
        default=KinematicsConfig.max_damping_m,
        help="damping (m) of damped inversion at a singularity (default: %(default)s)",
    )
    add_robot_arguments(parser)
    add_rt_priority_argument(parser)
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("kinematics")
    if min(args.damping_threshold, args.singular_threshold) <= 0 or args.max_damping < 0:
        raise SystemExit(
            "--damping-threshold and --singular-threshold must be > 0 and --max-damping >= 0"
        )
    config = KinematicsConfig(
        damping_threshold=args.damping_threshold,
        max_damping_m=args.max_damping,
        singular_threshold=args.singular_threshold,
        robot=robot_choice(args),
        rt_priority=args.rt_priority,
    )
    config.robot.model()  # a URDF or chain that cannot be read fails here, before Zenoh
    run(config, zenoh_options(args), stop_event_on_signals())
    return 0
