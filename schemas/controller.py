"""Messages of the controller (`velkin controller`), under `NS/controller/`.

The first two commands keep the original project's field names (vq1.., vx..).
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from velkin.schemas.base import Endpoint, Message, Number, PositiveSeconds, Request, Topic, Vector3

#: The names of the limiters a reference can pass through, as the status and references list them.
SINGULARITY = "singularity"
POSITION_LIMIT = "position_limit"
VELOCITY_LIMIT = "velocity_limit"
ACCELERATION_LIMIT = "acceleration_limit"
LIMITERS = (SINGULARITY, POSITION_LIMIT, VELOCITY_LIMIT, ACCELERATION_LIMIT)

Mode = Literal["joint_velocity", "end_effector_velocity", "joint_position", "stop"]


class JointVelocityCommand(Request, kw_only=True):
    """Joint velocities (rad/s, rad/s, m/s); without timeout_s it persists until replaced."""

    vq1: Number
    vq2: Number
    vq3: Number
    timeout_s: PositiveSeconds | None = None


class EndEffectorVelocityCommand(Request, kw_only=True):
    """Tool linear velocity in the world frame (m/s); without timeout_s it persists."""

    vx: Number
    vy: Number
    vz: Number
    timeout_s: PositiveSeconds | None = None


class JointPositionCommand(Request, kw_only=True):
    """Joint positions to go to and hold (rad, rad, m)."""

    q1: Number
    q2: Number
    q3: Number


class ModeRequest(Request, kw_only=True):
    """Switch mode (the original's switch_eff): velocity modes start at 0, joint_position holds."""

    mode: Mode


class StopRequest(Request, kw_only=True):
    """Bring the arm to rest and hold it there."""


class CommandReply(Message, kw_only=True):
    """What the controller took on."""

    accepted: bool
    mode: Mode
    command: list[float]
    timeout_s: float | None = None


#: A gain as any robot may take it: finite and not negative. How large it may be on this robot,
#: at this control rate, is the controller's to say (velkin.controller.profiles.GainBounds).
Gain = Annotated[float, msgspec.Meta(ge=0.0, le=1e6)]
Gains3 = Annotated[list[Gain], msgspec.Meta(min_length=3, max_length=3)]
#: An output limit: finite and above zero (a zero one would leave the joint uncontrolled).
Saturations3 = Annotated[
    list[Annotated[float, msgspec.Meta(gt=0.0, le=1e6)]], msgspec.Meta(min_length=3, max_length=3)
]


class GainsRequest(Request, kw_only=True):
    """Read the gains ({}), or set any subset of them: all within the robot's bounds, or none."""

    kp: Gains3 | None = None
    ki: Gains3 | None = None
    kd: Gains3 | None = None
    saturation: Saturations3 | None = None
    deadband: Gains3 | None = None
    feedforward: (
        Annotated[
            bool,
            msgspec.Meta(
                description="false drops the model's inertia, Coriolis and damping terms; "
                "velkin's profile keeps its gravity term, which holds joint 3 up"
            ),
        ]
        | None
    ) = None


class GainsReply(Message, kw_only=True):
    """The gains in force."""

    profile: str
    kp: Vector3
    ki: Vector3
    kd: Vector3
    saturation: Vector3
    deadband: Vector3
    derivative_cutoff_hz: float
    feedforward: bool
    rate_hz: float


class StatusRequest(Request, kw_only=True):
    """Ask for the controller's status."""


class LoopStatistics(Message, kw_only=True):
    """How the control loop has been running."""

    updates: int
    states_received: int
    states_skipped: int  # passed over to answer a newer one (the loop fell behind)
    states_rejected: int  # ignored: undecodable, or not from the live simulator
    rate_hz: float  # control updates per second of wall time, over the last second
    compute_median_us: float
    compute_max_us: float
    kinematics_failures: int
    nonfinite_efforts: int  # periods whose law gave NaN or inf: the previous effort was kept


class StatusReply(Message, kw_only=True):
    """Mode, references, measured state, active limiters and loop statistics."""

    profile: str
    mode: Mode
    command: list[float]
    command_timeout_s: float | None
    state_fresh: bool
    kinematics_available: bool
    seq: int | None
    sim_time_s: float | None
    position: Vector3 | None
    velocity: Vector3 | None
    reference_joint_velocity: Vector3
    reference_end_effector_velocity: Vector3 | None
    effort: Vector3
    manipulability: float | None
    singular: bool
    limiters: list[str]
    halted_because: str | None
    loop: LoopStatistics


class ControllerReference(Message, kw_only=True):
    """Each control period: what the controller asked for and what it sent."""

    seq: int  # the joint state it answers
    stamp_ns: int
    sim_time_s: float
    mode: Mode
    command: list[float]  # the mode's command: joint or tool velocity, or joint positions
    joint_velocity: Vector3  # the joint-velocity reference, after every limiter
    end_effector_velocity: Vector3 | None  # the tool velocity that reference gives (tool modes)
    effort: Vector3
    manipulability: float
    limiters: list[str]
    halted_because: str | None = None  # why the mode's target is zero (a timeout, no kinematics)


JOINT_VELOCITY = Endpoint(
    "controller/joint_velocity", JointVelocityCommand, CommandReply, actuates=True
)
END_EFFECTOR_VELOCITY = Endpoint(
    "controller/end_effector_velocity", EndEffectorVelocityCommand, CommandReply, actuates=True
)
JOINT_POSITION = Endpoint(
    "controller/joint_position", JointPositionCommand, CommandReply, actuates=True
)
STOP = Endpoint("controller/stop", StopRequest, CommandReply, actuates=True)
MODE = Endpoint("controller/mode", ModeRequest, CommandReply, actuates=True)
GAINS = Endpoint("controller/gains", GainsRequest, GainsReply, actuates=True)
STATUS = Endpoint("controller/status", StatusRequest, StatusReply)
REFERENCE = Topic("controller/reference", ControllerReference)

ENDPOINTS = (JOINT_VELOCITY, END_EFFECTOR_VELOCITY, JOINT_POSITION, STOP, MODE, GAINS, STATUS)
TOPICS = (REFERENCE,)
