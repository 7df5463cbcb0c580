"""velkin's joint states out to ROS 2 (velkin.ros2.bridge says what and why): the publishers
with their attachments and graph tokens, and the pacing of /tf."""

from __future__ import annotations

import logging
import struct
import time

import numpy as np
import zenoh

from velkin.process import RateLimitedLog
from velkin.robot.model import RobotModel
from velkin.robot.tree_poses import TreePoses
from velkin.ros2 import messages
from velkin.ros2.graph import Node, attachment, new_gid, topic_key
from velkin.schemas import sim
from velkin.schemas.base import decode
from velkin.transport.streams import LiveSources, sample_source

log = logging.getLogger("velkin.ros2")

JOINT_STATES_TOPIC = "/joint_states"
TF_TOPIC = "/tf"
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000  # a ROS 2 Time's seconds are an int32
SIM_TOKEN_WAIT_S = 5.0  # for the simulator's liveliness token, before relaying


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


class TfPacer:
    """When /tf is due: every interval_s of simulation time (to within TOLERANCE_S, so that
    1 ms periods add up to 20 ms), never more often than twice per interval_s of wall time (a
    lockstep simulation at 20 times real time would ask 20 times as many), and at once at a
    reset (a new epoch, at the same simulation time) or when time goes back."""

    TOLERANCE_S = 1e-9

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: tuple[int, float, float] | None = None  # epoch, simulation s, wall s

    def due(self, epoch: int, sim_time_s: float, wall_s: float) -> bool:
        last = self._last
        fresh = last is None or epoch != last[0] or sim_time_s < last[1]
        if (
            not fresh
            and last is not None
            and (
                sim_time_s - last[1] < self.interval_s - self.TOLERANCE_S
                or wall_s - last[2] < 0.5 * self.interval_s
            )
        ):
            return False
        self._last = (epoch, sim_time_s, wall_s)
        return True


class StateRelay:
    """velkin's joint states out as /joint_states and /tf (on Zenoh's callback thread). A state
    not from the live simulator (as the controller takes them), one that does not decode, one of
    other joints than the robot's, or one ROS 2 cannot carry (a stamp outside int32 seconds), is
    counted and logged at most once a second, not relayed."""

    def __init__(
        self,
        session: zenoh.Session,
        node: Node,
        model: RobotModel,
        *,
        namespace: str,
        tf_rate_hz: float,
    ) -> None:
        self.model, self.tree = model, TreePoses(model)
        self.pacer = TfPacer(1.0 / tf_rate_hz if tf_rate_hz > 0 else 0.0)
        self.joint_states = RosPublisher(session, node, 1, JOINT_STATES_TOPIC, messages.JOINT_STATE)
        self.tf = RosPublisher(session, node, 2, TF_TOPIC, messages.TF_MESSAGE)
        self.relayed = 0
        self.closing = False  # set before its publishers go
        self.bad = RateLimitedLog(log, "joint states not relayed")
        self.sources = LiveSources(session, namespace, "sim")
        self.sources.wait_for_one(timeout_s=SIM_TOKEN_WAIT_S)  # up, by wait_for_services

    def on_sample(self, sample: zenoh.Sample) -> None:
        if not self.sources.admit(sample_source(sample), self.bad):
            return
        try:
            state = decode(sample.payload.to_bytes(), sim.JointState)
            if why := self._unfit(state):
                self.bad(why)
                return
            self._relay(state)
        except zenoh.ZError:
            if not self.closing:  # a callback still running while the bridge shuts down
                raise
        except (ValueError, struct.error) as error:  # msgspec's errors, CDR's
            self.bad(f"{type(error).__name__}: {error}")

    def summary(self) -> str:
        return f"relayed {self.relayed} joint states, {self.bad.count} not"

    def _unfit(self, state: sim.JointState) -> str | None:
        names = self.model.joint_names
        if state.name != names or len(state.position) != len(names):
            return f"joints {state.name}, not the robot's {names}"
        if not 0 <= state.stamp_ns < MAX_STAMP_NS:
            return f"stamp_ns {state.stamp_ns} is outside what a ROS 2 Time holds"
        return None

    def _relay(self, state: sim.JointState) -> None:
        self.joint_states.put(messages.joint_state(state), state.stamp_ns)
        self.relayed += 1
        if not self.pacer.due(state.epoch, state.sim_time_s, time.monotonic()):
            return
        poses = self.tree.poses(np.asarray([state.position], dtype=np.float64))
        self.tf.put(messages.tf_message(self.tree.joints, poses, 0, state.stamp_ns), state.stamp_ns)
