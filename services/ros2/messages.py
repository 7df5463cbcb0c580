"""The ROS 2 messages velkin speaks, in CDR, from rosbags' type store of ROS 2 Jazzy (its standard
message definitions, and the type hashes computed from them as rosidl does).

velkin publishes `sensor_msgs/msg/JointState` and `tf2_msgs/msg/TFMessage`, and takes MoveIt
Servo's commands, `geometry_msgs/msg/TwistStamped` and `control_msgs/msg/JointJog` (control_msgs
is not among rosbags' standard messages: its Jazzy definition is registered here).

A command is refused by its size before it is decoded: a JointJog for an arm names each of its
joints at most once, and a TwistStamped has six numbers, so that beside a header's frame_id
(at most MAX_FRAME_ID_BYTES, or the arm's longest link name) their CDR has a largest size.
Three 14.4 MB JointJogs once took the bridge 5 to 9 s to decode (and one error message 10 MB to
log), and the next command waited behind them.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from velkin.robot.joint import Joint
from velkin.robot.tree_poses import Poses
from velkin.schemas import sim

JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
JOINT_JOG = "control_msgs/msg/JointJog"

#: control_msgs/msg/JointJog (control_msgs 5, Jazzy).
JOINT_JOG_DEFINITION = """\
std_msgs/Header header
string[] joint_names
float64[] displacements
float64[] velocities
float64 duration
"""


#: The longest header.frame_id taken (bytes; or the arm's longest link name, if longer): ROS 2
#: sets no limit, and tf2's frames are link names
MAX_FRAME_ID_BYTES = 256
_ENCAPSULATION_BYTES = 4  # CDR's: byte order and options
_STAMP_BYTES = 8  # builtin_interfaces/msg/Time: int32 sec, uint32 nanosec


class CommandError(ValueError):
    """A Servo command velkin cannot take, with why."""


def _string_bytes(length: int) -> int:
    """The most a CDR string of `length` bytes takes: up to 3 bytes of padding to its uint32
    length, the length, the bytes and their NUL."""
    return 3 + 4 + length + 1


def _float64s_bytes(count: int) -> int:
    """The most a CDR float64[] of `count` values takes: padding, uint32 count, padding, values."""
    return 3 + 4 + 4 + 8 * count


def max_twist_bytes(frame_bytes: int) -> int:
    """The largest TwistStamped (CDR) with a frame_id of at most `frame_bytes` bytes."""
    return _ENCAPSULATION_BYTES + _STAMP_BYTES + _string_bytes(frame_bytes) + 7 + 6 * 8


def max_jog_bytes(joint_names: Sequence[str], frame_bytes: int) -> int:
    """The largest JointJog (CDR) for an arm of `joint_names`: each named at most once, with a
    displacement and a velocity, and a frame_id of at most `frame_bytes` bytes."""
    names = 3 + 4 + sum(_string_bytes(len(name.encode())) for name in joint_names)
    duration = 7 + 8
    return (
        _ENCAPSULATION_BYTES
        + _STAMP_BYTES
        + _string_bytes(frame_bytes)
        + names
        + 2 * _float64s_bytes(len(joint_names))
        + duration
    )


def check_size(size: int, max_bytes: int) -> None:
    """Refuse a message of `size` bytes over `max_bytes`, unread."""
    if size > max_bytes:
        raise CommandError(
            f"{size} bytes, over the {max_bytes} bytes the largest one for this arm takes "
            "(not decoded)"
        )


@functools.cache
def typestore() -> Typestore:
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(JOINT_JOG_DEFINITION, JOINT_JOG))
    return store


@functools.cache
def prepare_commands() -> None:
    """Have rosbags build its readers of the commands now: it builds each at its first use, and
    that took 50 to 110 ms on a loaded machine, which the first command would wait for."""
    types = typestore().types
    zero = types["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)
    empty = np.array([], dtype=np.float64)
    for ros_type, message in (
        (
            TWIST_STAMPED,
            types[TWIST_STAMPED](_header(0), types["geometry_msgs/msg/Twist"](zero, zero)),
        ),
        (JOINT_JOG, types[JOINT_JOG](_header(0), [], empty, empty, 0.0)),
    ):
        typestore().deserialize_cdr(typestore().serialize_cdr(message, ros_type), ros_type)


@functools.cache
def type_hash(ros_type: str) -> str:
    """The type's RIHS01 hash, as rmw_zenoh puts it in keys and tokens."""
    return typestore().hash_rihs01(ros_type)


def _header(stamp_ns: int, frame_id: str = "") -> Any:
    types = typestore().types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def joint_state(state: sim.JointState) -> bytes:
    """A velkin joint state as sensor_msgs/msg/JointState (CDR), stamped with its stamp_ns."""
    message = typestore().types[JOINT_STATE](
        header=_header(state.stamp_ns),
        name=list(state.name),
        position=np.asarray(state.position, dtype=np.float64),
        velocity=np.asarray(state.velocity, dtype=np.float64),
        effort=np.asarray(state.effort, dtype=np.float64),
    )
    return bytes(typestore().serialize_cdr(message, JOINT_STATE))


def tf_message(joints: Sequence[Joint], poses: Sequence[Poses], row: int, stamp_ns: int) -> bytes:
    """Row `row` of TreePoses.poses as tf2_msgs/msg/TFMessage (CDR): parent to child per joint."""
    types = typestore().types
    vector, quaternion = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    transforms = [
        types["geometry_msgs/msg/TransformStamped"](
            header=_header(stamp_ns, joint.parent),
            child_frame_id=joint.child,
            transform=types["geometry_msgs/msg/Transform"](
                translation=vector(*translations[row]),
                rotation=quaternion(*rotations[row]),
            ),
        )
        for joint, (translations, rotations) in zip(joints, poses, strict=True)
    ]
    message = types[TF_MESSAGE](transforms=transforms)
    return bytes(typestore().serialize_cdr(message, TF_MESSAGE))


def _finite(values: Sequence[float], what: str) -> list[float]:
    numbers = [float(v) for v in values]
    if not all(math.isfinite(v) for v in numbers):
        raise CommandError(f"{what} has a value that is not finite: {numbers}")
    return numbers


@dataclass(frozen=True)
class Twist:
    """A TwistStamped's twist (vx..wz, m/s and rad/s) and the frame it is in."""

    twist: list[float]
    frame_id: str


def twist(data: bytes) -> Twist:
    """A geometry_msgs/msg/TwistStamped (CDR)."""
    try:
        message: Any = typestore().deserialize_cdr(data, TWIST_STAMPED)
    except Exception as error:  # rosbags raises what its parser meets: any of them is bad data
        raise CommandError(f"not a {TWIST_STAMPED}: {error}") from None
    linear, angular = message.twist.linear, message.twist.angular
    values = [linear.x, linear.y, linear.z, angular.x, angular.y, angular.z]
    return Twist(_finite(values, "the twist"), message.header.frame_id)


def jog(data: bytes, joint_names: Sequence[str]) -> list[float]:
    """A control_msgs/msg/JointJog (CDR) as one velocity per joint of `joint_names` (rad/s or
    m/s), 0 for the joints it leaves out. Displacements are not taken."""
    try:
        message: Any = typestore().deserialize_cdr(data, JOINT_JOG)
    except Exception as error:  # as in twist()
        raise CommandError(f"not a {JOINT_JOG}: {error}") from None
    names, velocities = list(message.joint_names), _finite(message.velocities, "velocities")
    if len(message.displacements) and not len(velocities):
        raise CommandError("a jog by displacements: velkin takes velocities only")
    if len(names) != len(velocities):
        raise CommandError(f"{len(names)} joint names but {len(velocities)} velocities")
    if len(set(names)) < len(names):
        raise CommandError(f"a joint named twice in {names}")
    if unknown := [n for n in names if n not in joint_names]:
        raise CommandError(f"no joints {unknown} on this arm; its joints are {list(joint_names)}")
    given = dict(zip(names, velocities, strict=True))
    return [given.get(name, 0.0) for name in joint_names]
