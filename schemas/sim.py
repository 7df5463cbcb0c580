"""Messages of the simulator (`velkin sim`), under `NS/sim/`."""

from __future__ import annotations

from typing import Annotated, Literal, get_args

import msgspec

from velkin.schemas.base import (
    LARGEST_NUMBER,
    MAX_JOINTS,
    Endpoint,
    JointVector,
    Message,
    NonNegativeSeconds,
    PositiveSeconds,
    Request,
    Scheduled,
    StampNs,
    Topic,
)

Clock = Literal["realtime", "lockstep"]
CLOCKS: tuple[Clock, ...] = get_args(Clock)


class JointState(Message, kw_only=True):
    """The arm's state after each control period, one entry per chain joint in `name`'s order,
    as sensor_msgs/JointState (rad or m; rad/s or m/s; N m or N)."""

    seq: int
    stamp_ns: StampNs  # wall clock (Unix epoch) when the state was taken
    sim_time_s: float
    name: list[str] = msgspec.field(default_factory=list)  # the chain's joints, base to tool
    position: JointVector
    velocity: JointVector
    effort: JointVector  # what was applied over the period that ended here
    held: bool = False  # the simulator's own brake holds the arm: no effort command arrived in time
    #: Resets since the simulator started: every state from a reset on carries the next one. A
    #: reset does not move sim_time_s, so the state before it and the one after it share a time;
    #: a consumer measuring from a reset keeps the states of its epoch (its seq on).
    epoch: int = 0
    #: the scene in force at this state: its version (NS/sim/scene; 0 as the simulator started,
    #: one more at each change), so that a controller keeps clear of the world this state is in
    scene: int = 0


class EffortCommand(Message, kw_only=True):
    """Joint efforts for the period that begins with joint state `seq` (N m or N, per joint).

    An effort is computed for one state. A realtime simulator that has moved on by more than
    `valid_s` since that state applies `static_effort` instead (what may go on being applied
    safely: the model's gravity, no acceleration), until a newer effort comes or its own brake
    takes over.
    """

    seq: int
    stamp_ns: StampNs
    effort: JointVector
    static_effort: JointVector | None = None
    valid_s: PositiveSeconds | None = None


#: A drive gain: finite and not negative (N m/rad or N/m; N m s/rad or N s/m).
DriveGains = Annotated[
    list[Annotated[float, msgspec.Meta(ge=0.0, le=LARGEST_NUMBER)]],
    msgspec.Meta(min_length=1, max_length=MAX_JOINTS, description="one entry per chain joint"),
]


class DriveCommand(Message, kw_only=True):
    """Setpoints and gains for the joint drives, from joint state `seq` on: what a real arm's
    drives take (the MIT Cheetah and Unitree motor command, Franka's joint impedance). At every
    physics step the simulator applies, per joint,

        effort = tau_ff + kp (q_ref + qd_ref T + qdd_ref T^2 / 2 - q) + kd (qd_ref + qdd_ref T - qd)

    clipped at the URDF's effort limits, T = t - t_seq, t_seq the simulation time of state `seq`:
    the reference moves on at qd_ref, accelerating at qdd_ref (zero when left out), between
    commands, so that a late or lost command leaves the arm following the last reference under
    the drive's own feedback. A controller whose tau_ff holds the reference's acceleration
    (M qdd_ref) sends qdd_ref too: with a constant qd_ref, that force applied past its period ran
    the arm ahead of the reference (a tool commanded at 50 mm/s reached 113 mm/s while each
    command lived 16 ms). The acceleration lasts `qdd_for_s` (velkin's controller: four control
    periods from the update that set it, or less, until a ramp's target; the whole command when
    left out; within the physics step where it ends, tau_acc applies for its share): past it, with
    Ta = qdd_for_s,

        effort = tau_ff - tau_acc + kp (q_ref + qd_ref T + qdd_ref (Ta^2 / 2 + Ta (T - Ta)) - q)
                 + kd (qd_ref + qdd_ref Ta - qd)

    the reference going on at the velocity it reached, and tau_ff without `tau_acc`, the part of
    it that held the acceleration (M qdd_ref). Extrapolated for its whole valid_s, a command
    computed as the arm started from a hold (qdd_ref at the 4 rad/s^2 limit) ran joint 1 to 0.39
    rad/s, 7 times its command, while 20 ms of delay and 10 % loss kept it the newest for 90 ms.
    Once the command is older than `valid_s`
    (or than the simulator's --hold-after-s, whichever is shorter) the simulator brakes the arm to
    rest and holds it, until a newer command comes.

    Units per joint: rad or m (q_ref), rad/s or m/s (qd_ref), rad/s^2 or m/s^2 (qdd_ref), N m or
    N (tau_ff, tau_acc), N m/rad or N/m (kp), N m s/rad or N s/m (kd); qdd_for_s in s. kp = kd
    = 0 makes it a raw effort, as EffortCommand.
    """

    seq: int
    stamp_ns: StampNs
    q_ref: JointVector
    qd_ref: JointVector
    tau_ff: JointVector
    kp: DriveGains
    kd: DriveGains
    valid_s: PositiveSeconds
    qdd_ref: JointVector | None = None
    qdd_for_s: NonNegativeSeconds | None = None
    tau_acc: JointVector | None = None


class LatestStateRequest(Request, kw_only=True):
    """Ask for the latest joint state."""


class ResetRequest(Scheduled, kw_only=True):
    """Teleport the arm; a field left out keeps its current value. q must lie within the joints'
    position limits and qdot within their velocity limits (the URDF's), or the reply is an error
    naming the joint and its limit. With at_sim_time_s ahead of the simulation, the reset
    replaces the state at the first period boundary at or after it. The controller stops at the
    reset's state (a new epoch) until it is commanded again."""

    q: JointVector | None = None
    qdot: JointVector | None = None


class ResetReply(Message, kw_only=True):
    """The state right after the reset (None for one scheduled ahead: at_sim_time_s says when)."""

    state: JointState | None
    at_sim_time_s: float | None = None


class RunRequest(Request, kw_only=True):
    """Lockstep: run until the simulation reaches until_s and stand there (the state at that
    time published and answered, no step further); null runs on without a bound."""

    until_s: (
        Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="simulation time, s")] | None
    ) = None


class RunReply(Message, kw_only=True):
    """Where the simulation is, and the bound it now runs to."""

    sim_time_s: float
    until_s: float | None
    standing: bool  # at the bound, its last state answered: nothing moves until the next run


class RobotRequest(Request, kw_only=True):
    """Ask for the robot's description."""


JointKind = Literal["revolute", "continuous", "prismatic"]


class JointInfo(Message, kw_only=True):
    """One actuated joint as the URDF describes it; null where the URDF sets no limit."""

    name: str
    type: JointKind
    lower: float | None
    upper: float | None
    velocity_limit: float | None
    effort_limit: float | None
    damping: float


class LockedJointInfo(Message, kw_only=True):
    """A movable joint the simulator holds still: off the base-tool chain, or a mimic joint."""

    name: str
    type: JointKind
    position: float
    reason: str


class RobotReply(Message, kw_only=True):
    """The robot the simulator runs, and how it runs it. Every other process compares
    `urdf_sha256` with its own URDF's and refuses to start on another."""

    name: str
    joints: list[JointInfo]  # the chain's movable joints, base to tool
    base_link: str
    tool_link: str
    locked: list[LockedJointInfo]
    urdf_sha256: str
    #: the flags that choose this robot in any velkin process (--robot, and --base, --tool,
    #: --package-path where given): recordings keep them, so that a view needs none
    robot_flags: list[str] = msgspec.field(default_factory=list)
    clock: Clock
    period_s: float
    physics_step_s: float
    urdf: str


class SimStatusRequest(Request, kw_only=True):
    """Ask how the simulator is running."""


class SimStatus(Message, kw_only=True):
    """How the simulator has been running: its clock, where it is, how well it keeps time."""

    clock: Clock
    period_s: float
    seq: int
    sim_time_s: float
    held: bool
    periods: int
    effort_commands: int
    late_periods: int  # realtime: periods that began more than one period late
    jitter_p50_us: float  # realtime: lateness of period starts, over the last 10,000 periods
    jitter_p99_us: float
    holds: int  # how often the watchdog braked the arm once commands had come (not the start)
    efforts_rejected: int  # effort or drive commands: undecodable, not from the live controller,
    # for a future state, or of the wrong length
    drive_commands: int = 0
    rt_priority: int = 0  # the realtime loop's SCHED_FIFO priority; 0: normal scheduling
    rt_note: str | None = None  # why not, where it was asked for and refused (or not asked)
    until_s: float | None = None  # lockstep: the bound it runs to (sim/run), None for none
    standing: bool = False  # lockstep: at that bound, its last state answered
    recorder_waits: int = 0  # lockstep: times a period stood for a recorder behind (sim.pacing)
    recorder_timeouts: int = 0  # lockstep: times a recorder that wrote nothing was given up
    #: with a scene (--scene): physics steps at which the arm touched an obstacle, and how many
    #: per obstacle (pybullet's contacts: the simulator's own judge of a collision)
    obstacles: int = 0
    contact_steps: int = 0
    contacts: dict[str, int] = msgspec.field(default_factory=dict)


JOINT_STATES = Topic("sim/joint_states", JointState)
EFFORT = Topic("sim/effort", EffortCommand)
DRIVE = Topic("sim/drive", DriveCommand)
LATEST_STATE = Endpoint("sim/joint_states", LatestStateRequest, JointState)
RESET = Endpoint("sim/reset", ResetRequest, ResetReply, actuates=True)
ROBOT = Endpoint("sim/robot", RobotRequest, RobotReply)
STATUS = Endpoint("sim/status", SimStatusRequest, SimStatus)
RUN = Endpoint("sim/run", RunRequest, RunReply, actuates=True)

ENDPOINTS = (LATEST_STATE, RESET, ROBOT, STATUS, RUN)
TOPICS = (JOINT_STATES, EFFORT, DRIVE)
