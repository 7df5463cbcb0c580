"""`velkin ros2`: velkin as a ROS 2 node on rmw_zenoh, for ROS 2 nodes and tools, with no ROS 2
installed here (the key format: velkin.ros2.graph).

The node (`velkin` under `/`, in ROS_DOMAIN_ID or --domain-id) publishes
- `/joint_states` (sensor_msgs/msg/JointState), one per velkin joint state, stamped with it;
- `/tf` (tf2_msgs/msg/TFMessage), every URDF joint parent to child (velkin.robot.tree_poses;
  the fixed joints too, on /tf rather than a latched /tf_static), at --tf-rate-hz (50) of
  simulation time;
and subscribes to MoveIt Servo's command topics, turning each message into a velkin command
with Servo's incoming-command timeout (--command-timeout-s, 0.1 s of simulation time) so that
the arm stops when they stop:
- `/servo_node/delta_twist_cmds` (geometry_msgs/msg/TwistStamped) -> controller/
  end_effector_velocity, in the base frame (header.frame_id empty or the base link) or the
  tool's (the tool link). An arm of fewer than 6 joints is given the linear rows only, its
  orientation left free (--twist-rows all sends the six, for the controller to weigh);
- `/servo_node/delta_joint_cmds` (control_msgs/msg/JointJog, velocities by joint name) ->
  controller/joint_velocity, the joints it leaves out at 0.

A command the controller refuses, or one that is not what it claims, is counted and logged at most
once a second; the bridge goes on. One larger than the largest such command for the arm is
refused before it is read (velkin.ros2.messages), and so is a sample on a key that names another
type's hash. Commands are forwarded by one thread, the latest first: a burst never queues behind
a slow reply. Only the live simulator's joint states are relayed, as the controller takes them.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from typing import Any

import zenoh

from velkin.process import StartupError, setup_logging, stop_event_on_signals
from velkin.robot.selection import described_model
from velkin.ros2 import messages
from velkin.ros2.commands import CommandForwarder, TwistRows
from velkin.ros2.graph import (
    Node,
    check_domain_id,
    default_domain_id,
    subscription_key,
)
from velkin.ros2.relay import JOINT_STATES_TOPIC, TF_TOPIC, StateRelay
from velkin.scheduling import add_nice_argument, lower_priority
from velkin.schemas import sim
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.rpc import Service, call
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import wait_for_services

log = logging.getLogger("velkin.ros2")

TWIST_TOPIC = "/servo_node/delta_twist_cmds"
JOG_TOPIC = "/servo_node/delta_joint_cmds"
SERVO_TIMEOUT_S = 0.1  # MoveIt Servo's incoming_command_timeout default
#: /tf's rate: a TFMessage costs 10 to 30 times a joint state (benchmarks/transforms.py), and
#: ROS 2's robot_state_publisher sends the moving joints' at 20 Hz by default
TF_RATE_HZ = 50.0


def declare_subscriptions(
    session: zenoh.Session, node: Node, forwarder: CommandForwarder
) -> list[Any]:
    """Servo's two command topics: their subscribers and graph tokens."""
    declared: list[Any] = []
    for entity_id, topic, ros_type, handler in (
        (3, TWIST_TOPIC, messages.TWIST_STAMPED, forwarder.on_twist),
        (4, JOG_TOPIC, messages.JOINT_JOG, forwarder.on_jog),
    ):
        key = subscription_key(node.domain_id, topic, ros_type)
        declared.append(session.declare_subscriber(key, handler))
        type_hash = messages.type_hash(ros_type)
        token = node.endpoint_token(
            entity_id, "MS", topic=topic, ros_type=ros_type, type_hash=type_hash
        )
        declared.append(session.liveliness().declare_token(token))
    return declared


def refuse_a_second_node(session: zenoh.Session, node: Node) -> None:
    """Two nodes of one name in a domain would both take Servo's commands: refuse to start."""
    replies = session.liveliness().get(node.same_name_pattern(), timeout=1.0)
    if others := [str(r.ok.key_expr) for r in replies if r.ok is not None]:
        raise StartupError(
            f"a ROS 2 node {node.name!r} already runs in domain {node.domain_id} ({others[0]}): "
            "give this one another --node-name or --domain-id"
        )


def run(args: argparse.Namespace, options: ZenohOptions, stop: threading.Event) -> int:
    with open_session(options) as session:
        namespace = follow_the_stack(session, options).namespace
        wait_for_services(session, namespace, ["sim", "controller"], timeout_s=args.wait_s)
        model, _ = described_model(call(session, namespace, sim.ROBOT, sim.RobotRequest()))
        service = Service(session, namespace, "ros2")  # one bridge per namespace
        node = Node(args.domain_id, str(session.info.zid()), args.node_name)
        refuse_a_second_node(session, node)
        relay = StateRelay(session, node, model, namespace=namespace, tf_rate_hz=args.tf_rate_hz)
        forwarder = CommandForwarder(
            session, namespace, model, timeout_s=args.command_timeout_s, rows=args.twist_rows
        )
        for entity in [  # kept by the service until the session's close undeclares them
            session.liveliness().declare_token(node.token()),
            relay.joint_states.publisher,
            relay.joint_states.token,
            relay.tf.publisher,
            relay.tf.token,
            session.declare_subscriber(sim.JOINT_STATES.key_in(namespace), relay.on_sample),
            *declare_subscriptions(session, node, forwarder),
        ]:
            service.keep(entity)
        commands = threading.Thread(target=forwarder.run, args=(stop,), name="ros2-commands")
        commands.start()
        service.ready()  # `velkin ps` lists it; a stack waits for it
        try:
            serve(args, node, relay, forwarder, stop)
        finally:
            relay.closing = True
            stop.set()
            commands.join()
    return 0


def serve(
    args: argparse.Namespace,
    node: Node,
    relay: StateRelay,
    forwarder: CommandForwarder,
    stop: threading.Event,
) -> None:
    """Say what is served, then progress every --progress-interval-s until `stop`."""
    log.info(
        "ROS 2 node %s in domain %d: publishing %s and %s, taking %s and %s (%s)",
        node.name,
        node.domain_id,
        JOINT_STATES_TOPIC,
        TF_TOPIC,
        TWIST_TOPIC,
        JOG_TOPIC,
        relay.model.name,
    )
    next_progress = time.monotonic() + args.progress_interval_s
    while not stop.wait(0.2):
        if time.monotonic() >= next_progress:
            log.info("%s; %s", relay.summary(), forwarder.summary())
            next_progress += args.progress_interval_s
    log.info("%s; %s", relay.summary(), forwarder.summary())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--domain-id",
        type=int,
        default=default_domain_id(),
        help="the ROS domain id (default: ROS_DOMAIN_ID, else 0)",
    )
    parser.add_argument(
        "--node-name", default="velkin", help="the ROS 2 node's name (default: %(default)s)"
    )
    parser.add_argument(
        "--command-timeout-s",
        type=float,
        default=SERVO_TIMEOUT_S,
        help="each Servo command's timeout_s: the arm stops this long (simulation time) after "
        "the last one (default: %(default)s, Servo's incoming_command_timeout)",
    )
    parser.add_argument(
        "--twist-rows",
        choices=[r.value for r in TwistRows],
        default=TwistRows.AUTO.value,
        help="which rows of a TwistStamped to command: all six, the linear three, or auto (six "
        "for an arm of 6 joints or more, else the linear ones; default)",
    )
    parser.add_argument(
        "--tf-rate-hz",
        type=float,
        default=TF_RATE_HZ,
        help="/tf at most this often, in simulation time (default: %(default)s, as "
        "robot_state_publisher's publish_frequency; 0: with every joint state)",
    )
    parser.add_argument(
        "--wait-s",
        type=float,
        default=30.0,
        help="how long to wait for the stack's simulator and controller (default: %(default)s)",
    )
    parser.add_argument("--progress-interval-s", type=float, default=10.0, help=argparse.SUPPRESS)
    add_nice_argument(parser, default=5)
    add_zenoh_arguments(parser, observer=True)


def main(args: argparse.Namespace) -> int:
    setup_logging("ros2")
    check_domain_id(args.domain_id)
    if not 0 <= args.tf_rate_hz < math.inf:
        raise ValueError("--tf-rate-hz must be a number >= 0")
    if not args.command_timeout_s > 0:
        raise ValueError("--command-timeout-s must be > 0")
    lower_priority(args.nice)
    return run(args, zenoh_options(args), stop_event_on_signals())
