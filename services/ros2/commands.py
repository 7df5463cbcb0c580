"""MoveIt Servo's commands, as velkin commands: each Zenoh sample is checked (its key's type hash,
its size against the largest command for the arm: velkin.ros2.messages), decoded on Zenoh's
thread and left in a one-place mailbox; one thread sends the latest to the controller
(velkin.ros2.bridge says which topic becomes which command). A sample too large is refused
before it is copied out of Zenoh or decoded, so that it delays the next one by nothing."""

from __future__ import annotations

import enum
import logging
import threading
import time
from typing import Any

import zenoh

from velkin.process import RateLimitedLog
from velkin.robot.model import RobotModel
from velkin.ros2 import messages
from velkin.ros2.graph import matches_type
from velkin.schemas import controller
from velkin.schemas.base import Endpoint, Message
from velkin.schemas.kinematics import TWIST_AXES
from velkin.transport.rpc import call

log = logging.getLogger("velkin.ros2")

#: A command, where it goes, and when it came (time.monotonic(), s)
Pending = tuple[Endpoint[Any, controller.CommandReply], Message, float]
CALL_TIMEOUT_S = 1.0  # for the controller's reply to one command


class TwistRows(enum.Enum):
    """Which rows of a TwistStamped become the end-effector velocity command."""

    AUTO = "auto"  # all six on an arm of 6 joints or more, else the linear three
    ALL = "all"
    LINEAR = "linear"


class CommandForwarder:
    """Servo's commands to the controller under `namespace`, the latest first."""

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        model: RobotModel,
        *,
        timeout_s: float,
        rows: str = TwistRows.AUTO.value,
    ) -> None:
        self.session, self.namespace, self.model = session, namespace, model
        self.timeout_s = timeout_s
        chosen = TwistRows(rows)
        if chosen is TwistRows.AUTO:
            chosen = TwistRows.ALL if len(model.joint_names) >= 6 else TwistRows.LINEAR
        self.axes = TWIST_AXES if chosen is TwistRows.ALL else TWIST_AXES[:3]
        frame_bytes = max(
            messages.MAX_FRAME_ID_BYTES,
            len(model.base_link.encode()),
            len(model.tool_link.encode()),
        )
        self.max_bytes = {
            messages.TWIST_STAMPED: messages.max_twist_bytes(frame_bytes),
            messages.JOINT_JOG: messages.max_jog_bytes(model.joint_names, frame_bytes),
        }
        messages.prepare_commands()
        self.received = self.sent = 0
        self.refused = RateLimitedLog(log, "Servo commands refused")
        self._pending: Pending | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()

    def _leave(self, endpoint: Endpoint[Any, controller.CommandReply], command: Message) -> None:
        pending = (endpoint, command, time.monotonic())
        with self._lock:
            self._pending = pending
            self.received += 1
        self._wake.set()

    def on_twist(self, sample: zenoh.Sample) -> None:
        """A geometry_msgs/msg/TwistStamped sample, on Zenoh's thread."""
        if self._typed(sample, messages.TWIST_STAMPED):
            self.take_twist(sample.payload)

    def on_jog(self, sample: zenoh.Sample) -> None:
        """A control_msgs/msg/JointJog sample, on Zenoh's thread."""
        if self._typed(sample, messages.JOINT_JOG):
            self.take_jog(sample.payload)

    def _typed(self, sample: zenoh.Sample, ros_type: str) -> bool:
        """Whether the sample's key names `ros_type` (else it is counted as refused)."""
        key = str(sample.key_expr)
        if matches_type(key, messages.type_hash(ros_type)):
            return True
        self.refused(f"{ros_type}: on {key[:300]!r}, whose type hash is not {ros_type}'s")
        return False

    def _payload(self, data: bytes | zenoh.ZBytes, ros_type: str) -> bytes:
        """The bytes of a `ros_type`, if no larger than the largest for this arm: checked before
        they are copied out of Zenoh."""
        messages.check_size(len(data), self.max_bytes[ros_type])
        return data if isinstance(data, bytes) else data.to_bytes()

    def take_twist(self, data: bytes | zenoh.ZBytes) -> None:
        """A TwistStamped (CDR) into the mailbox, or counted as refused."""
        try:
            twist = messages.twist(self._payload(data, messages.TWIST_STAMPED))
            frame = self._frame(twist.frame_id)
            rows = dict(zip(TWIST_AXES, twist.twist, strict=True))
            command = controller.EndEffectorVelocityCommand(
                **{axis: rows[axis] for axis in self.axes},
                frame=frame,
                timeout_s=self.timeout_s,
            )
        except (messages.CommandError, ValueError) as error:
            self.refused(f"{messages.TWIST_STAMPED}: {error}")
            return
        self._leave(controller.END_EFFECTOR_VELOCITY, command)

    def take_jog(self, data: bytes | zenoh.ZBytes) -> None:
        """A JointJog (CDR) into the mailbox, or counted as refused."""
        try:
            payload = self._payload(data, messages.JOINT_JOG)
            velocity = messages.jog(payload, self.model.joint_names)
            command = controller.JointVelocityCommand(velocity=velocity, timeout_s=self.timeout_s)
        except (messages.CommandError, ValueError) as error:
            self.refused(f"{messages.JOINT_JOG}: {error}")
            return
        self._leave(controller.JOINT_VELOCITY, command)

    def _frame(self, frame_id: str) -> controller.Frame:
        if frame_id in ("", self.model.base_link):
            return "world"
        if frame_id == self.model.tool_link:
            return "tool"
        raise messages.CommandError(
            f"frame_id {frame_id!r}: velkin takes twists in the base link "
            f"{self.model.base_link!r} (or empty) or the tool link {self.model.tool_link!r}"
        )

    def take(self) -> Pending | None:
        """The latest command, if one waits (the mailbox is then empty)."""
        with self._lock:
            pending, self._pending = self._pending, None
            self._wake.clear()
        return pending

    def run(self, stop: threading.Event) -> None:
        """Until `stop`: send each latest command, and log what the controller refuses."""
        while not stop.is_set():
            if not self._wake.wait(0.1):
                continue
            pending = self.take()
            if pending is None:
                continue
            endpoint, command, came_s = pending
            if time.monotonic() - came_s > self.timeout_s:  # it waited behind a slow reply
                self.refused(f"{endpoint.key}: older than its {self.timeout_s} s timeout")
                continue
            try:
                call(self.session, self.namespace, endpoint, command, timeout_s=CALL_TIMEOUT_S)
                self.sent += 1
            except Exception as error:  # any reply at all (or none): counted, and on to the next
                self.refused(f"{endpoint.key}: {type(error).__name__}: {error}")

    def summary(self) -> str:
        return (
            f"{self.received} Servo commands received, {self.sent} sent, "
            f"{self.refused.count} refused"
        )
