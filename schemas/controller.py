"""Messages of the controller (`velkin controller`), under `NS/controller/`.

Long because it is the controller's whole wire contract, one place to read it: each query's
request and reply, and the reference it publishes.

Joint vectors have one entry per chain joint, in the order of the robot's joint names
(NS/sim/robot); for a 3-joint arm the commands also take the original project's field names
(vq1.., q1..), and vx, vy, vz are the original's tool velocity.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from velkin.schemas.base import (
    LARGEST_NUMBER,
    MAX_JOINTS,
    Endpoint,
    JointVector,
    Message,
    Number,
    PositiveSeconds,
    Request,
    Scheduled,
    StampNs,
    Topic,
    Vector3,
    Vector4,
    Vector6,
)
from velkin.schemas.kinematics import TWIST_AXES
from velkin.schemas.tool import TOOL

#: The names of the limiters a reference can pass through, as the status and references list them.
SINGULARITY = "singularity"
POSITION_LIMIT = "position_limit"
VELOCITY_LIMIT = "velocity_limit"
ACCELERATION_LIMIT = "acceleration_limit"
JERK_LIMIT = "jerk_limit"  # a jerk-limited ramp (--jerk-limits) shaped the step
SCALING = "scaling"  # the twist is followed slower, along its direction
OFF_DIRECTION = "off_direction"  # no speed along the direction met the limits: it gave way
COLLISION = "collision"  # "collision:A:B": a distance's damper slowed the approach of A and B
LIMITERS = (
    SINGULARITY,
    POSITION_LIMIT,
    VELOCITY_LIMIT,
    ACCELERATION_LIMIT,
    JERK_LIMIT,
    SCALING,
    OFF_DIRECTION,
    COLLISION,
)


def limiter_kind(name: str) -> str:
    """The limiter a status entry names: "position_limit:panda_joint4" -> "position_limit"."""
    return name.split(":", 1)[0]


Mode = Literal["joint_velocity", "end_effector_velocity", "joint_position", "stop"]


def _one_form(field: str, named: dict[str, float | None], vector: list[float] | None) -> None:
    """Raise ValueError unless exactly one of the two forms of a joint command is given whole."""
    given = [name for name, value in named.items() if value is not None]
    names = ", ".join(named)
    if vector is not None and given:
        raise ValueError(f"give either `{field}` or {names}, not both")
    if vector is None and len(given) != len(named):
        missing = ", ".join(name for name in named if name not in given)
        raise ValueError(
            f"give `{field}` (one entry per joint), or all of {names} (missing: {missing})"
        )


class JointVelocityCommand(Scheduled, kw_only=True):
    """Joint velocities (rad/s or m/s): `velocity`, one per joint in the robot's joint order, or
    for a 3-joint arm the original's vq1, vq2, vq3. Without timeout_s it persists until replaced.
    """

    velocity: JointVector | None = None
    vq1: Number | None = None
    vq2: Number | None = None
    vq3: Number | None = None
    timeout_s: PositiveSeconds | None = None

    def __post_init__(self) -> None:
        _one_form("velocity", {"vq1": self.vq1, "vq2": self.vq2, "vq3": self.vq3}, self.velocity)

    def values(self) -> list[float]:
        return list(self.velocity or (self.vq1, self.vq2, self.vq3))  # type: ignore[arg-type]


class JointPositionCommand(Scheduled, kw_only=True):
    """Joint positions to go to and hold (rad or m): `position`, or for a 3-joint arm q1, q2, q3."""

    position: JointVector | None = None
    q1: Number | None = None
    q2: Number | None = None
    q3: Number | None = None

    def __post_init__(self) -> None:
        _one_form("position", {"q1": self.q1, "q2": self.q2, "q3": self.q3}, self.position)

    def values(self) -> list[float]:
        return list(self.position or (self.q1, self.q2, self.q3))  # type: ignore[arg-type]


Frame = Literal["world", "tool"]


class EndEffectorVelocityCommand(Scheduled, kw_only=True):
    """Tool velocity: the rows named are controlled, the rows left out are free (so {vx, vy, vz}
    leaves the orientation free, and wx = wy = wz = 0 holds it). Linear rows in m/s, angular in
    rad/s, about the tool frame's origin, in the world frame's axes or the tool's own. Without
    timeout_s it persists until replaced. Any set of rows under the computed-torque law; rrbot's
    PID profiles take vx, vy, vz together in the world frame (and refuse other sets, saying so)."""

    vx: Number | None = None
    vy: Number | None = None
    vz: Number | None = None
    wx: Number | None = None
    wy: Number | None = None
    wz: Number | None = None
    frame: Frame = "world"
    timeout_s: PositiveSeconds | None = None

    def __post_init__(self) -> None:
        if not self.axes():
            raise ValueError(f"end_effector_velocity: name at least one of {', '.join(TWIST_AXES)}")

    def axes(self) -> list[str]:
        """The rows named, in TWIST_AXES order."""
        return [axis for axis in TWIST_AXES if getattr(self, axis) is not None]

    def twist(self) -> list[float]:
        """All six rows, 0 where free."""
        return [float(getattr(self, axis) or 0.0) for axis in TWIST_AXES]


class EndEffectorPoseCommand(Scheduled, kw_only=True):
    """Go to a tool position (and, on the computed-torque law, an orientation, quaternion x, y,
    z, w) along the straight line from where the tool is, at `speed` m/s, then hold it there.
    Without an orientation, computed torque holds the one the tool has."""

    position: Vector3
    orientation: Vector4 | None = None
    speed: Annotated[float, msgspec.Meta(gt=0.0, le=10.0, description="m/s")] = 0.05


class ModeRequest(Scheduled, kw_only=True):
    """Switch mode (the original's switch_eff): velocity modes start at 0, joint_position holds."""

    mode: Mode


class StopRequest(Scheduled, kw_only=True):
    """Bring the arm to rest and hold it there. A stop for now (no at_sim_time_s) is never
    refused, and cancels every pending command and gains change that names an at_sim_time_s
    (the reply lists them); one scheduled ahead waits like any command."""


#: The most commands and gains changes that may wait for their at_sim_time_s at once; beyond it
#: a command gets an error reply that says so (velkin.controller.schedule).
MAX_PENDING = 1_000


class CancelRequest(Request, kw_only=True):
    """Cancel pending commands and gains changes (not yet in force): those numbered (their
    CommandReply.command_id), or every one when command_ids is left out."""

    command_ids: Annotated[list[int], msgspec.Meta(max_length=MAX_PENDING)] | None = None


class CancelReply(Message, kw_only=True):
    """What was cancelled (numbers not pending are left out), and what still waits."""

    cancelled: list[int]
    pending_commands: int


class CommandReply(Message, kw_only=True):
    """What the controller took on."""

    accepted: bool
    mode: Mode
    command: list[float]  # joint velocities or positions; a tool mode's six rows (0 where free)
    axes: list[str] | None = None  # a tool mode's controlled rows
    frame: Frame | None = None  # a tool mode's frame
    timeout_s: float | None = None
    #: this command's number (commands and gains changes count alike): each reference carries
    #: the number of the last one in force, so that when it took effect can be read there
    command_id: int = 0
    at_sim_time_s: float | None = None  # when it was asked to take effect (None: the next period)
    cancelled: list[int] = msgspec.field(default_factory=list)  # a stop now: what it cancelled


#: A gain as any robot may take it: finite and not negative. How large it may be on this robot,
#: at this control rate, is the controller's to say (velkin.controller.gain_bounds).
Gain = Annotated[float, msgspec.Meta(ge=0.0, le=LARGEST_NUMBER)]
Gains = Annotated[list[Gain], msgspec.Meta(min_length=1, max_length=MAX_JOINTS)]
#: An output limit: finite and above zero (a zero one would leave the joint uncontrolled).
Saturations = Annotated[
    list[Annotated[float, msgspec.Meta(gt=0.0, le=LARGEST_NUMBER)]],
    msgspec.Meta(min_length=1, max_length=MAX_JOINTS),
]


class GainsRequest(Scheduled, kw_only=True):
    """Read the gains ({}), or set any subset of them: all within the robot's bounds, or none."""

    kp: Gains | None = None
    ki: Gains | None = None
    kd: Gains | None = None
    saturation: Saturations | None = None
    deadband: Gains | None = None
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


class ReferenceLimits(Message, kw_only=True):
    """What bounds the references besides the URDF's limits, as the controller's flags set it:
    in a recording's metadata (the gains), so that `velkin resim` runs with the same."""

    acceleration: JointVector  # rad/s^2 or m/s^2 (--acceleration-limits, or the profile's)
    jerk: JointVector | None = None  # rad/s^3 or m/s^3 (--jerk-limits; None: none)
    collision_margin_m: float | None = None  # None: no distances kept (no scene, no self)
    collision_influence_m: float | None = None
    self_collision: bool = False  # the arm's own pairs are kept apart too
    #: link pairs of its own not checked, as told (an SRDF's, --no-collision-pair): [A, B] each
    disabled_pairs: list[tuple[str, str]] = msgspec.field(default_factory=list)


class GainsReply(Message, kw_only=True):
    """The gains in force (after a change: the gains it puts in force, from its period on)."""

    profile: str
    law: Literal["pid", "computed_torque"]  # computed_torque: kp in 1/s, ki in 1/s^2, per joint
    kp: JointVector
    ki: JointVector
    kd: JointVector
    saturation: JointVector
    deadband: JointVector
    derivative_cutoff_hz: float
    feedforward: bool
    rate_hz: float
    command_id: int | None = None  # a change's number, as a command's (None: a read)
    limits: ReferenceLimits | None = None  # None: not said (a controller before it)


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
    rt_priority: int = 0  # the loop thread's SCHED_FIFO priority; 0: normal scheduling
    rt_note: str | None = None  # why not, where it was asked for and refused (or not asked)


class StatusReply(Message, kw_only=True):
    """Mode, references, measured state, active limiters and loop statistics."""

    profile: str
    mode: Mode
    command: list[float]
    command_timeout_s: float | None
    state_fresh: bool
    seq: int | None
    sim_time_s: float | None
    joint_names: list[str]
    position: JointVector | None
    velocity: JointVector | None
    reference_joint_velocity: JointVector
    reference_end_effector_velocity: Vector3 | None
    reference_end_effector_angular_velocity: Vector3 | None
    effort: JointVector
    manipulability: float | None
    singular: bool
    limiters: list[str]
    halted_because: str | None
    loop: LoopStatistics
    command_id: int = 0  # the last command or gains change in force
    command_since_s: float | None = None  # the simulation time it took effect
    pending_commands: int = 0  # taken, waiting for their at_sim_time_s
    #: distances kept (--scene, --self-collision): the pairs checked, and the nearest one the
    #: last update measured ("panda_hand:table") with its distance (m; < 0: they overlap)
    collision_pairs: int = 0
    nearest_pair: str | None = None
    nearest_distance_m: float | None = None


class PidTerms(Message, kw_only=True):
    """What the PID's output was made of, per joint (N m or N): the proportional, integral and
    derivative terms on the velocity error, and the model's feed-forward (the effort is their
    sum, saturated; inside the deadband the previous effort is held instead)."""

    p: JointVector
    i: JointVector
    d: JointVector
    feedforward: JointVector


class NearestPair(Message, kw_only=True):
    """The nearest pair the controller measured (--scene, --self-collision), what the Rerun view
    and Foxglove draw: its witness points in the base link's frame."""

    pair: str  # `A:B`: A a link of the arm, B a link or an obstacle
    distance_m: float  # < 0: overlapping
    first: Vector3  # the witness point on A, m
    second: Vector3  # the witness point on B, m


class ControllerReference(Message, kw_only=True):
    """Each control period: what the controller asked for and what it sent."""

    seq: int  # the joint state it answers
    stamp_ns: StampNs
    sim_time_s: float
    mode: Mode
    command: list[float]  # the mode's command: joint or tool velocity, or joint positions
    joint_velocity: JointVector  # the joint-velocity reference, after every limiter
    #: the tool velocity that reference gives (tool modes), world axes: m/s and rad/s
    end_effector_velocity: Vector3 | None
    end_effector_angular_velocity: Vector3 | None = None
    scale: float | None = None  # computed_torque tool modes: the share of the twist followed
    #: computed_torque tool modes: what of the scaled twist the joints cannot give (more rows
    #: than the arm can follow: least squares), rows vx..wz in the command's frame, 0 where free
    unfollowed_twist: Vector6 | None = None
    effort: JointVector
    manipulability: float
    #: every active constraint: a limit (with ":" and the joint, where it names one), singularity,
    #: scaling
    limiters: list[str]
    halted_because: str | None = None  # why the mode's target is zero (a timeout, no kinematics)
    #: near a singularity, as the law judges it (the PID: manipulability under its slowdown
    #: threshold; computed torque: the QP's singularity limiter active): status' `singular`
    singular: bool = False
    command_id: int = 0  # the last command or gains change in force (CommandReply.command_id)
    #: the PID profiles: what the effort was made of (None where a position PD or the
    #: computed-torque law gave it): the tuning bench's view (velkin scenario step)
    terms: PidTerms | None = None
    #: the nearest pair, as last measured (at most 100 periods before); None: no distances
    #: kept, or no pair within the influence distance and its broad phase's slack
    nearest: NearestPair | None = None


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
END_EFFECTOR_POSE = Endpoint(
    "controller/end_effector_pose", EndEffectorPoseCommand, CommandReply, actuates=True
)
MODE = Endpoint("controller/mode", ModeRequest, CommandReply, actuates=True)
CANCEL = Endpoint("controller/cancel", CancelRequest, CancelReply, actuates=True)
GAINS = Endpoint("controller/gains", GainsRequest, GainsReply, actuates=True)
STATUS = Endpoint("controller/status", StatusRequest, StatusReply)
REFERENCE = Topic("controller/reference", ControllerReference)

ENDPOINTS = (
    JOINT_VELOCITY,
    END_EFFECTOR_VELOCITY,
    END_EFFECTOR_POSE,
    JOINT_POSITION,
    STOP,
    MODE,
    CANCEL,
    GAINS,
    STATUS,
)
TOPICS = (REFERENCE, TOOL)
