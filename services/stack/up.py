"""`velkin up`: router, simulator, kinematics and controller, started together on one machine.

The router listens on --listen (default tcp/127.0.0.1:7447) and every process it starts connects
there, so that two stacks can run side by side on different ports. Ctrl-C stops them all.
With --record, --rrd or --foxglove an observer starts first; with --ros2 the ROS 2 bridge starts
once the stack is ready. Any of them that exits is restarted like the services (supervise.py), a
recorder or viewer onto a new file.
"""

# Long because `velkin up`'s flags mirror UpConfig's fields one by one, read side by side.

from __future__ import annotations

import argparse
import logging
import shlex
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

import zenoh

from velkin.controller.profiles import DEFAULT_PROFILE, add_profile_argument
from velkin.process import require_extra, setup_logging, stop_event_on_signals
from velkin.robot.selection import (
    RobotChoice,
    add_robot_arguments,
    add_scene_argument,
    robot_choice,
)
from velkin.ros2.graph import check_domain_id, default_domain_id
from velkin.scheduling import SUGGESTED_RT_PRIORITY, add_rt_priority_argument, cpu_list
from velkin.schemas.base import DEFAULT_NAMESPACE
from velkin.schemas.lifecycle import DOWN, DownReply, DownRequest
from velkin.schemas.scene import load_scene
from velkin.schemas.sim import Clock
from velkin.sim.config import (
    SimConfig,
    add_clock_argument,
    add_lockstep_arguments,
    add_period_argument,
)
from velkin.stack.launch import Stack, connect_endpoint_for
from velkin.stack.supervise import Supervisor
from velkin.transport.namespaces import robot_namespace
from velkin.transport.rpc import Service
from velkin.transport.session import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohOptions,
    add_namespace_argument,
    add_router_security_arguments,
    add_user_arguments,
    check_namespace,
)
from velkin.transport.session import open_session as open_zenoh_session

log = logging.getLogger("velkin.up")
SERVICES = ("sim", "kinematics", "controller")
#: The flag naming the file each observer writes: started again, it writes a new one.
OBSERVER_FILE_FLAGS = {"recorder": "--output", "viewer": "--save"}


@dataclass(frozen=True)
class UpConfig:
    """What `velkin up` starts, and how."""

    namespace: str = DEFAULT_NAMESPACE
    listen: str = DEFAULT_ROUTER_ENDPOINT
    robot: RobotChoice = field(default_factory=RobotChoice)
    clock: Clock = SimConfig.clock
    profile: str = DEFAULT_PROFILE
    period_s: float = SimConfig.period_s
    max_rtf: float | None = SimConfig.max_rtf  # lockstep: the simulator's speed cap
    until_s: float | None = SimConfig.until_s  # lockstep: where the simulator stands (sim/run)
    recorder_wait_s: float = SimConfig.recorder_wait_s  # lockstep: how long it waits for one
    rt_priority: int = 0  # the simulator's and controller's loop threads, SCHED_FIFO (0: off)
    loop_cpu: int | None = None  # the one CPU simulator, kinematics and controller run on
    controller_arguments: tuple[str, ...] = ()  # more `velkin controller` flags
    scene: Path | None = None  # obstacles in the physics, kept clear of by the controller
    log_dir: Path | None = None
    record: Path | None = None  # also run a recorder writing here
    recorder_rt_priority: int = 0  # ...under SCHED_FIFO at this priority (0: niced)
    rrd: Path | None = None  # also run a viewer saving here
    spawn_viewer: bool = False  # and have that viewer open a Rerun window
    foxglove_port: int | None = None  # also run `velkin foxglove` on this port (127.0.0.1)
    foxglove_control: bool = False  # ...serving what actuates too (--foxglove-control)
    foxglove_user: str = "foxglove"  # ...as its own Zenoh user, given its password file
    foxglove_password_file: Path | None = None  # (needed under access control)
    ros2_domain_id: int | None = None  # also run `velkin ros2` in this ROS domain

    user: str | None = None  # with credentials: every process authenticates...
    password_file: Path | None = None
    credentials: Path | None = None  # ...to a router that requires it
    access_control: Path | None = None

    @property
    def robot_arguments(self) -> list[str]:
        """The robot flags every process but the router and the recorder takes (none for the
        default robot, so that its command lines stay as they were)."""
        return [] if self.robot == RobotChoice() else self.robot.as_args()

    @property
    def observers(self) -> list[tuple[str, list[str]]]:
        """The recorder and viewer to start before the stack, as (name, velkin words)."""
        spawn = ["--spawn"] if self.spawn_viewer else []
        priority = self.recorder_rt_priority
        rt = ["--rt-priority", str(priority)] if priority else []
        recorder = (
            [("recorder", ["record", "--output", str(self.record), *rt])] if self.record else []
        )
        viewer = (
            [("viewer", ["view", "--save", str(self.rrd), *spawn, *self.robot_arguments])]
            if self.rrd
            else []
        )
        port, control = self.foxglove_port, ["--foxglove-control"] if self.foxglove_control else []
        foxglove = (
            [("foxglove", ["foxglove", "--port", str(port), *control])] if port is not None else []
        )
        return recorder + viewer + foxglove

    def options_of(self, name: str) -> ZenohOptions:
        """The Zenoh options of the process `name`: the Foxglove server's own user, if given
        (under access control it must be: its rules, not the velkin processes', apply)."""
        if name != "foxglove" or self.foxglove_password_file is None:
            return self.options
        return replace(
            self.options, user=self.foxglove_user, password_file=self.foxglove_password_file
        )

    @property
    def bridges(self) -> list[tuple[str, list[str]]]:
        """What to start once the stack is ready (it waits for the simulator's robot)."""
        domain = self.ros2_domain_id
        return [] if domain is None else [("ros2", ["ros2", "--domain-id", str(domain)])]

    @property
    def options(self) -> ZenohOptions:
        """The Zenoh options of every process but the router: behind access control, clients,
        so that all their traffic passes the router's rules."""
        protocol = self.listen.partition("/")[0]
        return ZenohOptions(
            namespace=self.namespace,
            mode="client" if self.access_control else None,
            connect=(connect_endpoint_for(self.listen),),
            # the peers speak the router's protocol among themselves too (udp: the streams'
            # best-effort path); over tcp each listens on a free port of its own, as by default
            listen=() if protocol == "tcp" or self.access_control else (f"{protocol}/127.0.0.1:0",),
            user=self.user,
            password_file=self.password_file,
        )

    @property
    def router_arguments(self) -> list[str]:
        return [
            *(["--credentials", str(self.credentials)] if self.credentials else []),
            *(["--access-control", str(self.access_control)] if self.access_control else []),
        ]


def start_stack(config: UpConfig, stack: Stack) -> None:
    """Start the router, the observers (so that they see the first message on), then the
    services, and return once all of them are ready."""
    stack.start_router(config.listen, *config.router_arguments)
    with open_zenoh_session(config.options) as session:
        for name, words in config.observers:
            stack.start(name, *words, *config.options_of(name).to_flags(), zenoh_flags=False)
        stack.wait_ready(session, [name for name, _ in config.observers])
        robot = config.robot_arguments
        # realtime only: a lockstep loop has no time to keep, and runs as fast as the cores allow
        # (under SCHED_FIFO it would take them from everything at normal priority)
        realtime = config.clock == "realtime"
        rt = ["--rt-priority", str(config.rt_priority)] if config.rt_priority and realtime else []
        cpus = [] if config.loop_cpu is None else ["--cpus", str(config.loop_cpu)]
        loop = rt + cpus  # how the loop's processes take the CPU
        scene = [] if config.scene is None else ["--scene", str(config.scene.resolve())]
        stack.start(
            "sim",
            "sim",
            "--clock",
            config.clock,
            "--period-s",
            str(config.period_s),
            *([] if config.max_rtf is None else ["--max-rtf", str(config.max_rtf)]),
            *([] if config.until_s is None else ["--until-s", repr(config.until_s)]),
            "--recorder-wait-s",
            repr(config.recorder_wait_s),
            *robot,
            *loop,
            *scene,
        )
        stack.start("kinematics", "kinematics", *robot, *loop)  # on the tool mode's path
        stack.start(
            "controller",
            "controller",
            "--profile",
            config.profile,
            *robot,
            *loop,
            *scene,
            *config.controller_arguments,
        )
        stack.wait_ready(session, list(SERVICES))
        for name, words in config.bridges:
            stack.start(name, *words)
        stack.wait_ready(session, [name for name, _ in config.bridges])


def status_hint(config: UpConfig) -> list[str]:
    """The `velkin call` that asks this stack's controller for its status, as a user types it
    (with the stack's namespace: without it the hint asked another namespace and failed)."""
    words = ["velkin", "call", "controller/status"]
    words += ["--connect", connect_endpoint_for(config.listen)]
    if config.namespace != DEFAULT_NAMESPACE:
        words += ["--namespace", config.namespace]
    return words


def run(config: UpConfig, stop: threading.Event) -> int:
    """Run the stack until `stop` is set: a service or observer that exits starts again
    (supervise.py)."""
    with Stack(config.options, log_dir=config.log_dir) as stack:
        start_stack(config, stack)
        with open_zenoh_session(config.options) as session:
            serve_down(session, config.namespace, stack, stop)
            code = supervise(config, stack, stop)
            # up's token goes with this session: `velkin down` waits for it, so the stack's
            # processes stop first (all but the router, which carries the token's going)
            stack.stop(keep=("router",))
        return code


def serve_down(
    session: zenoh.Session, namespace: str, stack: Stack, stop: threading.Event
) -> Service:
    """`NS/up/down` (velkin down) stops this stack; `NS/up/process` says which process it is."""
    service = Service(session, namespace, "up", run=stack.run_id)

    def down(_: DownRequest) -> DownReply:
        log.info("asked to stop (velkin down)")
        stop.set()
        return DownReply(stopping=[child.name for child in reversed(stack.children)])

    service.serve(DOWN, down)
    service.ready()
    return service


def supervise(config: UpConfig, stack: Stack, stop: threading.Event) -> int:
    """Say the stack is ready, then keep it running until `stop` (supervise.py)."""
    log.info(
        "stack ready under %s/ (router %s, clock %s, profile %s); try: %s",
        config.namespace,
        config.listen,
        config.clock,
        config.profile,
        " ".join(status_hint(config)),
    )
    bridges = [name for name, _ in config.bridges]
    observers = {name: OBSERVER_FILE_FLAGS.get(name) for name, _ in config.observers}
    code = Supervisor(stack, ("router", *SERVICES, *bridges), observers=observers).run(stop)
    if code == 0:
        log.info("stopping the stack")
    return code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_namespace_argument(parser)
    add_robot_arguments(parser)
    parser.add_argument(
        "--listen",
        default=DEFAULT_ROUTER_ENDPOINT,
        metavar="ENDPOINT",
        help="where the router listens; every process connects there (default: %(default)s)",
    )
    add_clock_argument(parser, default=UpConfig.clock)
    add_profile_argument(parser, default=UpConfig.profile)
    add_period_argument(parser)
    add_lockstep_arguments(parser)
    add_rt_priority_argument(
        parser, default=SUGGESTED_RT_PRIORITY, what="the simulator, kinematics and controller"
    )
    add_loop_cpu_argument(parser)
    add_scene_argument(parser, "the simulator's physics holds it, the controller keeps clear of it")
    parser.add_argument(
        "--controller-flags",
        type=shlex.split,
        default=[],
        metavar="'FLAGS'",
        help="more flags for the controller, as one quoted string, e.g. '--jerk-limits 50 "
        "--collision-margin 0.02 --srdf arm.srdf' (velkin controller --help lists them)",
    )
    parser.add_argument("--log-dir", type=Path, help="write each process's log to DIR/NAME.log")
    add_user_arguments(parser)
    add_router_security_arguments(parser)
    add_observer_arguments(parser)


def add_loop_cpu_argument(parser: argparse.ArgumentParser) -> None:
    """--loop-cpu: the one CPU the loop's processes share."""
    parser.add_argument(
        "--loop-cpu",
        type=one_cpu,
        metavar="N",
        help="run the simulator, kinematics and controller, every thread of each, on CPU N "
        "(their --cpus): a lockstep loop is serial, so on one CPU it loses no parallelism and "
        "each message is handed over without waking another core; the other CPUs are left to "
        "the observers and the rest (docs/benchmarks.md: what it gives). Measured on the "
        "lockstep clock only: on the realtime clock their SCHED_FIFO threads would share the "
        "CPU. Default: wherever the OS schedules them",
    )


def one_cpu(text: str) -> int:
    """argparse type of --loop-cpu: one CPU this process may run on."""
    cpus = cpu_list(text)
    if len(cpus) != 1:
        raise argparse.ArgumentTypeError(f"{text!r} names {len(cpus)} CPUs: give one")
    return next(iter(cpus))


def add_observer_arguments(parser: argparse.ArgumentParser) -> None:
    """The observers `velkin up` may start before the stack (recorder, viewer, Foxglove), and
    the ROS 2 bridge it starts after."""
    parser.add_argument("--record", type=Path, metavar="FILE.mcap", help="also record everything")
    add_recorder_priority_argument(parser)
    parser.add_argument("--rrd", type=Path, metavar="FILE.rrd", help="also save a Rerun view")
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="also serve the stack to Foxglove (velkin foxglove) on ws://127.0.0.1:PORT",
    )
    parser.add_argument(
        "--foxglove-port", type=int, default=8765, metavar="PORT", help="(default: %(default)s)"
    )
    parser.add_argument(
        "--foxglove-control",
        action="store_true",
        help="and let Foxglove command the arm, set gains, reset, run and stop the stack",
    )
    parser.add_argument(
        "--foxglove-user",
        default=UpConfig.foxglove_user,
        metavar="NAME",
        help="the Foxglove server's own Zenoh user (default: %(default)s, read-only in "
        "docker/zenoh/access-control.json5; operator for --foxglove-control)",
    )
    parser.add_argument(
        "--foxglove-password-file",
        type=Path,
        metavar="FILE",
        help="its password (needed with --foxglove under --access-control)",
    )
    parser.add_argument(
        "--ros2",
        action="store_true",
        help="also appear to ROS 2 on rmw_zenoh (velkin ros2): /joint_states, /tf, Servo's "
        "commands",
    )
    parser.add_argument(
        "--ros2-domain-id",
        type=int,
        default=default_domain_id(),
        metavar="ID",
        help="its ROS domain (default: ROS_DOMAIN_ID, else 0)",
    )


def add_recorder_priority_argument(parser: argparse.ArgumentParser) -> None:
    """--recorder-rt-priority: the recorder's SCHED_FIFO priority, for a machine with other
    real-time work (docs/recordings.md: where the line is)."""
    parser.add_argument(
        "--recorder-rt-priority",
        type=int,
        default=UpConfig.recorder_rt_priority,
        metavar="N",
        help="run that recorder under SCHED_FIFO at priority N, below the loop's --rt-priority "
        "and above any other real-time work on the machine, which a recorder at normal "
        "priority cannot keep up beside (velkin record --rt-priority; default: %(default)s, "
        "the recorder niced)",
    )


def check_foxglove_user(config: UpConfig) -> None:
    """Under access control the Foxglove server needs a user of its own: as `velkin` it could
    do everything the velkin processes do, whatever its clients may."""
    foxglove = config.foxglove_port is not None
    if config.access_control and foxglove and config.foxglove_password_file is None:
        raise ValueError(
            "--foxglove under --access-control needs --foxglove-password-file (the password of "
            f"--foxglove-user, default {UpConfig.foxglove_user})"
        )


def checked_domain_id(domain_id: int) -> int:
    check_domain_id(domain_id)
    return domain_id


def main(args: argparse.Namespace) -> int:
    setup_logging("up")
    choice = robot_choice(args)
    choice.model()  # a URDF that does not load: one line here, not one from each process
    if args.scene is not None:
        load_scene(args.scene)  # and a scene
    config = UpConfig(
        namespace=check_namespace(args.namespace or robot_namespace(choice.name())),
        listen=args.listen,
        robot=choice,
        clock=args.clock,
        profile=args.profile,
        period_s=args.period_s,
        max_rtf=args.max_rtf,
        until_s=args.until_s,
        recorder_wait_s=args.recorder_wait_s,
        rt_priority=args.rt_priority,
        loop_cpu=args.loop_cpu,
        scene=args.scene,
        controller_arguments=tuple(args.controller_flags),
        log_dir=args.log_dir,
        record=args.record,
        recorder_rt_priority=args.recorder_rt_priority,
        rrd=args.rrd,
        foxglove_port=args.foxglove_port if args.foxglove else None,
        foxglove_control=args.foxglove_control,
        foxglove_user=args.foxglove_user,
        foxglove_password_file=args.foxglove_password_file,
        ros2_domain_id=checked_domain_id(args.ros2_domain_id) if args.ros2 else None,
        user=args.user,
        password_file=args.password_file,
        credentials=args.credentials,
        access_control=args.access_control,
    )
    return run(checked(config), stop_event_on_signals())


def checked(config: UpConfig) -> UpConfig:
    """The configuration, once the Foxglove user and the extras the faces need are checked (one
    line each, before anything starts)."""
    check_foxglove_user(config)
    if config.foxglove_port is not None:
        require_extra("foxglove", needed_by="--foxglove")
    if config.ros2_domain_id is not None:
        require_extra("rosbags", needed_by="--ros2")
    return config
