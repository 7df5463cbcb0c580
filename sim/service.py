"""`velkin sim`: the arm in pybullet (headless), stepped one control period at a time over Zenoh.

Any serial arm of a URDF (--robot, --base, --tool, --package-path): its chain's joints take the
efforts, every other movable joint (a gripper's fingers, a mimic joint) is held at its lock
position. It publishes NS/sim/joint_states after every period and takes, from the live controller,
raw efforts on NS/sim/effort or drive commands on NS/sim/drive (setpoints and gains that it
applies at every physics step, as a real arm's joint drives do: velkin.schemas.sim.DriveCommand).
  --clock realtime  periods are paced to the wall clock, and the latest command applies. If no
                    command arrives for --hold-after-s (100 ms), or the latest answers a state
                    older than that (or than a drive command's valid_s), the arm is held: every
                    chain joint braked to rest by its motor (against gravity too), and the state
                    says `held`.
  --clock lockstep  period n runs only when the command for joint state n has arrived, so that a
                    run is the same whatever the machine's load (the tests use this).
  --until-s T       (lockstep) stand at simulation time T, the state there published and
                    answered, until NS/sim/run {"until_s": T2} moves the bound on (null: none).
  --recorder-wait-s (lockstep) run at most 100 periods ahead of the last joint state each live
                    recorder has written (NS/@recorder/progress), so that a starved recorder
                    slows the run instead of losing messages; one that writes nothing for this
                    long is no longer waited for until it catches up (0: never wait).
Queryables: NS/sim/joint_states (the latest state), NS/sim/reset, NS/sim/robot, NS/sim/status,
NS/sim/run.
"""

from __future__ import annotations

import argparse
import logging
import threading
from collections.abc import Callable
from typing import TypeVar

import msgspec
import zenoh

from velkin.process import (
    RateLimitedLog,
    StartupError,
    dies_loudly,
    numbers,
    setup_logging,
    stop_event_on_signals,
)
from velkin.robot.model import RobotModel
from velkin.robot.selection import add_robot_arguments, add_scene_argument, robot_choice
from velkin.scheduling import add_rt_priority_argument, take_realtime_priority
from velkin.schemas import sim as msg
from velkin.schemas.base import decode, encode
from velkin.schemas.scene import SCENE, SCENE_CHANGE, SCENE_NOW, Scene, load_scene
from velkin.schemas.trace import RECORDER_PROGRESS, RecorderProgress
from velkin.sim.config import (
    SimConfig,
    add_clock_argument,
    add_lockstep_arguments,
    add_period_argument,
)
from velkin.sim.physics import Physics
from velkin.sim.robot_info import describe, robot_reply
from velkin.sim.simulator import Simulator
from velkin.transport.namespaces import for_robot
from velkin.transport.rpc import Service
from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options,
)
from velkin.transport.streams import (
    LiveSources,
    declare_stream_publisher,
    sample_source,
    wait_for_subscribers,
)

log = logging.getLogger("velkin.sim")
C = TypeVar("C", msg.EffortCommand, msg.DriveCommand)


def run(
    config: SimConfig,
    options: ZenohOptions,
    stop: threading.Event,
    *,
    model: RobotModel | None = None,
    package_path: str | None = None,
    robot_flags: list[str] | None = None,
    scene: Scene | None = None,
) -> None:
    """Simulate `model` (default: rrbot) until `stop` is set; package:// meshes are looked for
    in `package_path` first (velkin.robot.meshes)."""
    namespace = options.namespace
    if config.clock == "lockstep" and config.rt_priority:
        rt_note: str | None = "not taken on the lockstep clock (no time to keep; it starves others)"
        log.info("--rt-priority %d %s", config.rt_priority, rt_note)
    else:
        rt_note = take_realtime_priority(config.rt_priority, log)  # first: threads inherit it
    with Physics(model, package_path) as physics, open_session(options) as session:
        log.info("%s", describe(physics.model))
        publisher = declare_stream_publisher(session, msg.JOINT_STATES.key_in(namespace))
        recorders = LiveSources(session, namespace, "recorder")
        simulator = Simulator(
            physics,
            config,
            lambda state: publisher.put(encode(state)),
            is_recorder=recorders.accepts,
        )
        simulator.rt_note = rt_note

        service = Service(session, namespace, "sim")
        take_commands(session, namespace, service, simulator)
        follow_recorders(session, namespace, service, simulator, recorders)
        service.serve(msg.LATEST_STATE, lambda _: simulator.state)  # one reference read
        service.serve(msg.RESET, simulator.reset)
        service.serve(msg.ROBOT, lambda _: robot_reply(physics.model, config, robot_flags))
        service.serve(msg.STATUS, lambda _: simulator.status())
        service.serve(msg.RUN, simulator.run_until)
        publish_scene = put_scene(session, service, simulator, scene or Scene())
        service.ready()
        if not wait_for_subscribers([publisher], config.subscriber_wait_s):
            log.warning("nobody listens to %s after %.1f s; starting anyway",
                        msg.JOINT_STATES.key_in(namespace), config.subscriber_wait_s)  # fmt: skip
        publish_scene()  # once they listen: the recorder keeps it
        log.info("simulating, clock %s, period %.4g s", config.clock, config.period_s)
        simulator.run(stop)
        log_stop(simulator.status())


def take_commands(
    session: zenoh.Session, namespace: str, service: Service, simulator: Simulator
) -> None:
    """Subscribe the simulator to the live controller's efforts and drive commands."""
    controllers = LiveSources(session, namespace, "controller")  # commands come from it alone

    def taking(kind: type[C], take: Callable[[C], None]) -> Callable[[zenoh.Sample], None]:
        def on_command(sample: zenoh.Sample) -> None:
            if not controllers.admit(sample_source(sample), simulator.rejected):
                return
            try:
                take(decode(sample.payload.to_bytes(), kind))
            except msgspec.DecodeError as error:
                simulator.rejected(f"one that does not decode: {error}")

        return dies_loudly(f"the simulator's {kind.__name__} callback", on_command)

    efforts = taking(msg.EffortCommand, simulator.on_effort)
    drives = taking(msg.DriveCommand, simulator.on_drive)
    service.keep(session.declare_subscriber(msg.EFFORT.key_in(namespace), efforts))
    service.keep(session.declare_subscriber(msg.DRIVE.key_in(namespace), drives))


def follow_recorders(
    session: zenoh.Session,
    namespace: str,
    service: Service,
    simulator: Simulator,
    recorders: LiveSources,
) -> None:
    """Lockstep: take the live recorders' progress, so that the run never outruns them."""
    if simulator.config.clock != "lockstep" or simulator.config.recorder_wait_s == 0:
        return
    rejected = RateLimitedLog(log, "ignoring recorder progress")

    def on_progress(sample: zenoh.Sample) -> None:
        source = sample_source(sample)
        if source is None or not recorders.admit(source, rejected):
            return
        try:
            progress = decode(sample.payload.to_bytes(), RecorderProgress)
        except msgspec.DecodeError as error:
            rejected(f"one that does not decode: {error}")
            return
        simulator.on_recorder_progress(source, progress)

    key = RECORDER_PROGRESS.key_in(namespace)
    service.keep(session.declare_subscriber(key, on_progress))


def log_stop(status: msg.SimStatus) -> None:
    log.info(
        "stopped at t = %.3f s after %d periods (%d late, %d holds)",
        status.sim_time_s,
        status.periods,
        status.late_periods,
        status.holds,
    )


def put_scene(
    session: zenoh.Session, service: Service, simulator: Simulator, scene: Scene
) -> Callable[[], None]:
    """Put the scene's obstacles into the physics; answer the scene in force to whoever asks
    (sim/scene) and take changes to it (sim/scene_change), each published as it takes effect;
    return what publishes the first once (for the observers listening when the run starts: the
    recorder keeps it, the viewer draws it; velkin.schemas.scene), where it has any obstacle."""
    if scene.obstacles:
        simulator.physics.add_scene(scene.obstacles)
    simulator.scene = scene
    service.serve(SCENE_NOW, lambda _: simulator.scene)
    service.serve(SCENE_CHANGE, simulator.change_scene)
    publisher = session.declare_publisher(
        SCENE.key_in(service.namespace), encoding=zenoh.Encoding.APPLICATION_JSON
    )
    simulator.on_scene = lambda changed: publisher.put(encode(changed))
    if not scene.obstacles:  # nothing to keep or draw: nothing published
        return lambda: None
    return lambda: publisher.put(encode(scene))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_clock_argument(parser)
    add_period_argument(parser)
    parser.add_argument(
        "--hold-after-s",
        type=float,
        default=SimConfig.hold_after_s,
        help="realtime: hold the arm when no effort came for this long (default: %(default)s)",
    )
    add_lockstep_arguments(parser)
    parser.add_argument(
        "--initial-q",
        type=configuration,
        metavar="Q1,Q2,...",
        help="configuration at start, one entry per chain joint, rad or m (default: the robot's "
        "home; rrbot's is 0,pi/2,1)",
    )
    parser.add_argument(
        "--subscriber-wait-s",
        type=float,
        default=SimConfig.subscriber_wait_s,
        help="hold the first state (and a realtime clock) until someone subscribes to the joint "
        "states, at most this long, so that a recorder started first misses nothing "
        "(default: %(default)s)",
    )
    add_scene_argument(
        parser,
        "put into the physics as fixed bodies; the status counts the steps at which the arm "
        "touches one",
    )
    add_robot_arguments(parser)
    add_rt_priority_argument(parser)
    add_zenoh_arguments(parser)


def configuration(text: str) -> tuple[float, ...]:
    """An argparse type: finite numbers written a,b,c (as many as given; the robot's joint count
    is checked once the robot is loaded)."""
    return numbers(len(text.split(",")))(text)


def initial_configuration(model: RobotModel, q: tuple[float, ...]) -> tuple[float, ...]:
    """q, or StartupError when it does not fit the robot's joints or their limits."""
    if (why := model.unfit_configuration(q, "--initial-q")) is not None:
        raise StartupError(why)
    return q


def main(args: argparse.Namespace) -> int:
    setup_logging("sim")
    choice = robot_choice(args)
    model = choice.model()
    config = SimConfig(
        clock=args.clock,
        period_s=args.period_s,
        hold_after_s=args.hold_after_s,
        initial_q=initial_configuration(model, args.initial_q or choice.home()),
        subscriber_wait_s=args.subscriber_wait_s,
        rt_priority=args.rt_priority,
        max_rtf=args.max_rtf,
        until_s=args.until_s,
        recorder_wait_s=args.recorder_wait_s,
    )
    run(
        config,
        for_robot(zenoh_options(args), choice.name()),
        stop_event_on_signals(),
        model=model,
        package_path=choice.package_path,
        robot_flags=choice.as_args(),
        scene=None if args.scene is None else load_scene(args.scene),
    )
    return 0
