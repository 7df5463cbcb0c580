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
once a second; the bridge goes on. Commands are forwarded by one thread, the latest first: a
burst never queues behind a slow reply.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import threading
import time
from typing import Any

import numpy as np
import zenoh

from velkin.process import (
    RateLimitedLog,
    add_nice_argument,
    lower_priority,
    setup_logging,
    stop_event_on_signals,
)
from velkin.robot.model import RobotModel
from velkin.robot.selection import described_model
from velkin.robot.tree_poses import TreePoses
from velkin.ros2 import messages
from velkin.ros2.commands import CommandForwarder, TwistRows
from velkin.ros2.graph import Node, attachment, new_gid, subscription_key, topic_key
from velkin.schemas import sim
from velkin.schemas.base import decode
from velkin.transport.rpc import Service, call
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import wait_for_services

log = logging.getLogger("velkin.ros2")

JOINT_STATES_TOPIC = "/joint_states"
TF_TOPIC = "/tf"
TWIST_TOPIC = "/servo_node/delta_twist_cmds"
JOG_TOPIC = "/servo_node/delta_joint_cmds"
SERVO_TIMEOUT_S = 0.1  # MoveIt Servo's incoming_command_timeout default
#: /tf's rate: a TFMessage costs 10 to 30 times a joint state (benchmarks/transforms.py), and
#: ROS 2's robot_state_publisher sends the moving joints' at 20 Hz by default
TF_RATE_HZ = 50.0


class RosPublisher:
    """One ROS 2 topic published on Zenoh, with its attachment and its graph token."""

    def __init__(
        self, session: zenoh.Session, node: Node, entity_id: int, topic: str, ros_type: str
    ) -> None:
        type_hash = messages.type_hash(ros_type)
        self.publisher = session.declare_publisher(
            topic_key(node.domain_id, topic, ros_type, type_hash),
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self.token = session.liveliness().declare_token(
            node.endpoint_token(
                entity_id, "MP", topic=topic, ros_type=ros_type, type_hash=type_hash
            )
        )
        self.gid, self.sequence = new_gid(), 0

    def put(self, data: bytes, stamp_ns: int) -> None:
        self.sequence += 1
        self.publisher.put(data, attachment=attachment(self.sequence, stamp_ns, self.gid))


class StateRelay:
    """velkin's joint states out as /joint_states and /tf (on Zenoh's callback thread)."""

    def __init__(
        self, session: zenoh.Session, node: Node, model: RobotModel, *, tf_rate_hz: float
    ) -> None:
        self.model, self.tree = model, TreePoses(model)
        self.tf_interval_s = 1.0 / tf_rate_hz if tf_rate_hz > 0 else 0.0
        self._tf_due_s = -math.inf  # simulation time of the next /tf
        self.joint_states = RosPublisher(session, node, 1, JOINT_STATES_TOPIC, messages.JOINT_STATE)
        self.tf = RosPublisher(session, node, 2, TF_TOPIC, messages.TF_MESSAGE)
        self.relayed = 0
        self.closing = False  # set before its publishers go
        self.bad = RateLimitedLog(log, "joint states not relayed")

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            state = decode(sample.payload.to_bytes(), sim.JointState)
        except ValueError as error:  # msgspec's DecodeError and ValidationError
            self.bad(f"undecodable: {error}")
            return
        try:
            self._relay(state)
        except zenoh.ZError:
            if not self.closing:  # a callback still running while the bridge shuts down
                raise

    def _relay(self, state: sim.JointState) -> None:
        self.joint_states.put(messages.joint_state(state), state.stamp_ns)
        if state.name != self.model.joint_names:
            self.bad(f"joints {state.name}, not the robot's {self.model.joint_names}: no /tf")
            return
        self.relayed += 1
        if self._tf_due_s - self.tf_interval_s <= state.sim_time_s < self._tf_due_s:
            return  # not due yet (a reset, back in time, is)
        self._tf_due_s = state.sim_time_s + self.tf_interval_s
        poses = self.tree.poses(np.asarray([state.position], dtype=np.float64))
        self.tf.put(messages.tf_message(self.tree.joints, poses, 0, state.stamp_ns), state.stamp_ns)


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


def run(args: argparse.Namespace, options: ZenohOptions, stop: threading.Event) -> int:
    namespace = options.namespace
    with open_session(options) as session:
        wait_for_services(session, namespace, ["sim", "controller"], timeout_s=args.wait_s)
        model, _ = described_model(call(session, namespace, sim.ROBOT, sim.RobotRequest()))
        service = Service(session, namespace, "ros2")  # one bridge per namespace
        node = Node(args.domain_id, str(session.info.zid()), args.node_name)
        relay = StateRelay(session, node, model, tf_rate_hz=args.tf_rate_hz)
        forwarder = CommandForwarder(
            session, namespace, model, timeout_s=args.command_timeout_s, rows=args.twist_rows
        )
        declared: list[Any] = [
            session.liveliness().declare_token(node.token()),
            relay.joint_states.publisher,
            relay.joint_states.token,
            relay.tf.publisher,
            relay.tf.token,
            session.declare_subscriber(sim.JOINT_STATES.key_in(namespace), relay.on_sample),
            *declare_subscriptions(session, node, forwarder),
        ]
        commands = threading.Thread(target=forwarder.run, args=(stop,), name="ros2-commands")
        commands.start()
        service.ready()  # `velkin ps` lists it; a stack waits for it
        try:
            serve(args, node, relay, forwarder, stop)
        finally:  # the session's close undeclares them all: a callback may still be running
            relay.closing = True
            commands.join()
            del declared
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
            log.info("relayed %d joint states; %s", relay.relayed, forwarder.summary())
            next_progress += args.progress_interval_s
    log.info("relayed %d joint states; %s", relay.relayed, forwarder.summary())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--domain-id",
        type=int,
        default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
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
    if not 0 <= args.domain_id <= 232:
        raise ValueError("--domain-id must be 0 to 232 (ROS 2's range)")
    if not 0 <= args.tf_rate_hz < math.inf:
        raise ValueError("--tf-rate-hz must be a number >= 0")
    if not args.command_timeout_s > 0:
        raise ValueError("--command-timeout-s must be > 0")
    lower_priority(args.nice)
    return run(args, zenoh_options(args), stop_event_on_signals())
