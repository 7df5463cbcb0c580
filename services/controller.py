"""`velkin controller`: per-joint velocity control of the arm over Zenoh.

Each period it reads NS/sim/joint_states, forms a joint-velocity reference from its mode, limits it
(singularity, joint limits, velocity and acceleration), computes efforts (PID on velocity error with
feed-forward from the URDF) and publishes them on NS/sim/effort, with what they came from on
NS/controller/reference. In end_effector_velocity mode the reference comes from the kinematics
service every period. Commands: NS/controller/{joint_velocity, end_effector_velocity,
joint_position, stop, mode, gains, status}.

`--profile original` runs the original project's controller instead (its gains, 0.02 deadband, +-20
clamp, no feed-forward, no limiters, 100 Hz), so that both can be compared on the same run.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import dataclass, replace
from typing import cast

import msgspec
import numpy as np
import zenoh

from velkin.control_law import Gains
from velkin.controller_core import (
    DEFAULT_ACCELERATION_LIMITS,
    PROFILES,
    ZERO,
    ControllerCore,
    KinematicsUnavailable,
    Profile,
)
from velkin.process import setup_logging, stop_event_on_signals, triple
from velkin.rpc import Service, ServiceError, alive_key, error_text
from velkin.schemas import controller as msg
from velkin.schemas.base import Vectors3, decode, encode
from velkin.schemas.kinematics import INVERSE_VELOCITY, InverseVelocityReply, InverseVelocityRequest
from velkin.schemas.sim import EFFORT, JOINT_STATES, LATEST_STATE, JointState
from velkin.session import (
    ZenohOptions,
    add_zenoh_arguments,
    declare_stream_publisher,
    open_session,
    wait_for_subscribers,
    zenoh_options,
)
from velkin.sim.kinematics import InverseMethod, default_kinematics
from velkin.sim.physics import Dynamics

log = logging.getLogger("velkin.controller")
JSON = zenoh.Encoding.APPLICATION_JSON


@dataclass(frozen=True)
class ControllerConfig:
    """How the controller runs."""

    profile: Profile
    kinematics_timeout_s: float = 0.1
    stale_after_s: float = 0.1
    simulator_wait_s: float = 2.0  # the loop waits this long for the simulator to hear it
    acceleration_limits: tuple[float, ...] = DEFAULT_ACCELERATION_LIMITS
    effort_valid_s: float = 0.01


class KinematicsClient:
    """Inverse velocity through the kinematics service, failing fast while that service is gone."""

    def __init__(self, session: zenoh.Session, namespace: str, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.available = False  # from the service's liveliness token
        self.querier = session.declare_querier(
            INVERSE_VELOCITY.key_in(namespace), timeout=timeout_s
        )
        self.token_subscriber = session.liveliness().declare_subscriber(
            alive_key(namespace, "kinematics"), self._on_liveliness, history=True
        )

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self.available = sample.kind == zenoh.SampleKind.PUT
        log.info("kinematics service %s", "available" if self.available else "gone")

    def __call__(self, q: list[float], velocity: list[float], method: InverseMethod) -> list[float]:
        if not self.available:
            raise KinematicsUnavailable("the kinematics service is not running")
        request = InverseVelocityRequest(
            q=cast(Vectors3, q), velocity=cast(Vectors3, velocity), method=method
        )
        for reply in self.querier.get(payload=encode(request), encoding=JSON):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), InverseVelocityReply).qdot
            if reply.err is not None:
                raise KinematicsUnavailable(error_text(reply.err.payload.to_bytes()))
        raise KinematicsUnavailable(f"no reply within {self.timeout_s} s")


class ControllerHandlers:
    """The command queryables; each validates, then replaces the command or gains atomically."""

    def __init__(self, core: ControllerCore, kinematics: KinematicsClient | None = None) -> None:
        self.core = core
        self.kinematics = kinematics

    def _reply(self) -> msg.CommandReply:
        command = self.core.command
        return msg.CommandReply(
            accepted=True,
            mode=command.mode,
            command=list(command.values),
            timeout_s=command.timeout_s,
        )

    def joint_velocity(self, request: msg.JointVelocityCommand) -> msg.CommandReply:
        self.core.set_command(
            "joint_velocity", (request.vq1, request.vq2, request.vq3), request.timeout_s
        )
        return self._reply()

    def end_effector_velocity(self, request: msg.EndEffectorVelocityCommand) -> msg.CommandReply:
        self.core.set_command(
            "end_effector_velocity", (request.vx, request.vy, request.vz), request.timeout_s
        )
        return self._reply()

    def joint_position(self, request: msg.JointPositionCommand) -> msg.CommandReply:
        target = (request.q1, request.q2, request.q3)
        self._check_reachable(target)
        self.core.set_command("joint_position", target, None)
        return self._reply()

    def _check_reachable(self, target: tuple[float, float, float]) -> None:
        limits = self.core.limits
        for i, value in enumerate(target):
            if not limits.lower[i] <= value <= limits.upper[i]:
                name = self.core.kinematics.model.joint_names[i]
                raise ServiceError(
                    f"q{i + 1} = {value} is outside {name}'s limits "
                    f"[{limits.lower[i]}, {limits.upper[i]}]"
                )

    def stop(self, request: msg.StopRequest) -> msg.CommandReply:
        self.core.set_command("stop", ZERO, None)
        return self._reply()

    def mode(self, request: msg.ModeRequest) -> msg.CommandReply:
        if request.mode == "joint_position":
            here = self.core.measured_position()
            if here is None:
                raise ServiceError("no joint state yet: cannot hold a position that is not known")
            self.core.set_command("joint_position", here, None)
        else:
            self.core.set_command(request.mode, ZERO, None)
        return self._reply()

    def gains(self, request: msg.GainsRequest) -> msg.GainsReply:
        values = {
            name: cast(list[float], getattr(request, name))
            for name in ("kp", "ki", "kd", "saturation", "deadband")
            if getattr(request, name) is not None
        }
        for name, vector in values.items():
            assert vector is not None
            if any(v < 0 for v in vector) or (name == "saturation" and any(v == 0 for v in vector)):
                bound = "> 0" if name == "saturation" else ">= 0"
                raise ServiceError(f"`{name}` must be {bound} for every joint, got {vector}")
        if values:
            self.core.gains = self.core.gains.with_values(**values)
        if request.feedforward is not None:
            self.core.feedforward = request.feedforward
        return gains_reply(self.core)

    def status(self, request: msg.StatusRequest) -> msg.StatusReply:
        available = self.kinematics is not None and self.kinematics.available
        return status_reply(self.core, fresh=self.fresh, kinematics_available=available)

    fresh = False  # set by the loop: a joint state arrived within stale_after_s


def gains_reply(core: ControllerCore) -> msg.GainsReply:
    gains: Gains = core.gains
    return msg.GainsReply(
        profile=core.profile.name,
        kp=list(gains.kp),
        ki=list(gains.ki),
        kd=list(gains.kd),
        saturation=list(gains.saturation),
        deadband=list(gains.deadband),
        derivative_cutoff_hz=gains.derivative_cutoff_hz,
        feedforward=core.feedforward,
        rate_hz=core.profile.rate_hz,
    )


def status_reply(
    core: ControllerCore, *, fresh: bool, kinematics_available: bool
) -> msg.StatusReply:
    snap, command, statistics = core.snapshot, core.command, core.statistics
    state = snap.state
    compute = np.array(statistics.compute_s) if statistics.compute_s else np.zeros(1)
    return msg.StatusReply(
        profile=core.profile.name,
        mode=command.mode,
        command=list(command.values),
        command_timeout_s=command.timeout_s,
        state_fresh=fresh,
        kinematics_available=kinematics_available,
        seq=None if state is None else state.seq,
        sim_time_s=None if state is None else state.sim_time_s,
        position=None if state is None else state.position,
        velocity=None if state is None else state.velocity,
        reference_joint_velocity=list(snap.reference),
        reference_end_effector_velocity=None
        if snap.tool_reference is None
        else list(snap.tool_reference),
        effort=list(snap.effort),
        manipulability=snap.manipulability,
        singular=snap.manipulability is not None
        and snap.manipulability < core.limits.slowdown_manipulability,
        limiters=list(snap.limiters),
        halted_because=snap.halted_because,
        loop=msg.LoopStatistics(
            updates=statistics.updates,
            states_received=statistics.states_received,
            rate_hz=statistics.rate_hz(),
            compute_median_us=float(np.median(compute) * 1e6),
            compute_max_us=float(compute.max() * 1e6),
            kinematics_failures=statistics.kinematics_failures,
        ),
    )


class ControlLoop:
    """Each joint state in, one effort command out, on a thread of its own.

    The states wait in a Zenoh FIFO channel; the loop takes the newest one and answers it, so that
    a controller that falls behind (a busy machine, a slow link) skips to the present instead of
    answering the past. In lockstep there is only ever one state waiting: the simulator waits for
    its answer. When no state has come for stale_after_s the loop says so in the status and asks
    the simulator for its latest state (a lockstep simulator waits for the effort that answers it,
    so a controller that starts or restarts late picks the run up).
    """

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        core: ControllerCore,
        handlers: ControllerHandlers,
        config: ControllerConfig,
    ) -> None:
        self.session, self.namespace, self.core, self.handlers = session, namespace, core, handlers
        self.config = config
        self._last: JointState | None = None
        self._last_effort: bytes | None = None
        self._last_arrival = -float("inf")
        self.lock = threading.Lock()  # the loop thread and the watchdog both answer states
        self.skipped = 0
        self.effort_publisher = declare_stream_publisher(session, EFFORT.key_in(namespace))
        self.reference_publisher = declare_stream_publisher(
            session, msg.REFERENCE.key_in(namespace)
        )
        self.states = session.declare_subscriber(
            JOINT_STATES.key_in(namespace), zenoh.handlers.FifoChannel(10_000)
        )

    def _newest(self) -> bytes:
        """Wait for a joint state (the channel blocks without the GIL), then skip to the newest."""
        sample = self.states.recv()
        while (newer := self.states.try_recv()) is not None:
            sample = newer
            self.skipped += 1
        return bytes(sample.payload.to_bytes())

    def handle(self, data: bytes) -> None:
        """One joint state: decode, control, publish the effort (and the reference)."""
        try:
            state = decode(data, JointState)
        except (msgspec.ValidationError, msgspec.DecodeError) as error:
            log.warning("ignoring a joint state that does not decode: %s", error)
            return
        self.handlers.fresh = True
        last = self._last
        if last is not None and state.seq == last.seq and state.sim_time_s == last.sim_time_s:
            if self._last_effort is not None:  # asked again: the simulator may still wait for it
                self.effort_publisher.put(self._last_effort)
            return
        if last is not None and state.seq < last.seq and state.stamp_ns <= last.stamp_ns:
            return  # the watchdog's reply, overtaken by the stream: the past, answered already
        self._last = state
        effort, reference = self.core.update(state)
        self._last_effort = encode(effort)
        self.effort_publisher.put(self._last_effort)
        if reference is not None:
            self.reference_publisher.put(encode(reference))

    def _answer_states(self, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                data = self._newest()
                with self.lock:
                    if stop.is_set():
                        return
                    self._last_arrival = time.monotonic()
                    self.handle(data)
        except zenoh.ZError:  # the session closed under the loop: it is over
            return

    def run(self, stop: threading.Event) -> None:
        """Answer states on a thread of its own; watch for silence here until `stop` is set.

        The loop thread blocks in the channel's recv, which nothing can interrupt (undeclaring
        the subscriber under it fails): it is a daemon, told to stop by `stop` and, at the latest,
        by the session closing under it.
        """
        if not wait_for_subscribers([self.effort_publisher], self.config.simulator_wait_s):
            log.warning("no simulator subscribes to %s yet", EFFORT.key_in(self.namespace))
        threading.Thread(
            target=self._answer_states, args=(stop,), name="control-loop", daemon=True
        ).start()
        self._watch(stop)
        with self.lock:  # the loop thread sends nothing more once it has seen `stop`
            pass

    def _watch(self, stop: threading.Event) -> None:
        while not stop.wait(self.config.stale_after_s / 2):
            if time.monotonic() - self._last_arrival < self.config.stale_after_s:
                continue
            self.handlers.fresh = False
            for reply in self.session.get(LATEST_STATE.key_in(self.namespace), timeout=0.05):
                if reply.ok is not None:
                    with self.lock:
                        self.handle(reply.ok.payload.to_bytes())


def run(config: ControllerConfig, options: ZenohOptions, stop: threading.Event) -> None:
    """Control until `stop` is set."""
    namespace = options.namespace
    with Dynamics() as dynamics, open_session(options) as session:
        kinematics = KinematicsClient(session, namespace, config.kinematics_timeout_s)
        core = ControllerCore(
            config.profile,
            default_kinematics(),
            dynamics,
            kinematics,
            acceleration_limits=config.acceleration_limits,
            effort_valid_s=config.effort_valid_s,
        )
        handlers = ControllerHandlers(core, kinematics)
        service = Service(session, namespace, "controller")
        service.serve(msg.JOINT_VELOCITY, handlers.joint_velocity)
        service.serve(msg.END_EFFECTOR_VELOCITY, handlers.end_effector_velocity)
        service.serve(msg.JOINT_POSITION, handlers.joint_position)
        service.serve(msg.STOP, handlers.stop)
        service.serve(msg.MODE, handlers.mode)
        service.serve(msg.GAINS, handlers.gains)
        service.serve(msg.STATUS, handlers.status)
        loop = ControlLoop(session, namespace, core, handlers, config)
        service.ready()
        log.info(
            "controlling with profile %s at %.0f Hz", config.profile.name, config.profile.rate_hz
        )
        loop.run(stop)
        log.info("stopped after %d updates", core.statistics.updates)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default="velkin",
        help="velkin (default) or the original project's controller",
    )
    parser.add_argument(
        "--rate-hz", type=float, help="control rate (default: the profile's, 1000 or 100)"
    )
    for name in ("kp", "ki", "kd", "saturation", "deadband"):
        parser.add_argument(
            f"--{name}",
            type=triple,
            metavar="A,B,C",
            help=f"{name} per joint (default: the profile's)",
        )
    parser.add_argument(
        "--derivative-cutoff-hz",
        type=float,
        help="low-pass cutoff of the derivative term (default: 50; 0 = no filter)",
    )
    parser.add_argument(
        "--no-feedforward",
        action="store_true",
        help="switch the model feed-forward off (gravity, damping, inertia)",
    )
    parser.add_argument(
        "--acceleration-limits",
        type=triple,
        default=DEFAULT_ACCELERATION_LIMITS,
        metavar="A1,A2,A3",
        help="reference acceleration limits per joint, rad/s^2 and m/s^2 (default: 4,8,8)",
    )
    parser.add_argument(
        "--effort-valid-s",
        type=float,
        default=0.01,
        help="after this long a realtime simulator applies only gravity from an effort "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--kinematics-timeout-s",
        type=float,
        default=0.1,
        help="how long to wait for the kinematics service each period (default: %(default)s)",
    )
    add_zenoh_arguments(parser)


def profile_from_args(args: argparse.Namespace) -> Profile:
    """The chosen profile with any flag overrides applied."""
    profile = PROFILES[args.profile]()
    values = {
        n: getattr(args, n)
        for n in ("kp", "ki", "kd", "saturation", "deadband")
        if getattr(args, n)
    }
    gains = profile.gains.with_values(**values)
    if args.derivative_cutoff_hz is not None:
        gains = replace(gains, derivative_cutoff_hz=args.derivative_cutoff_hz)
    return replace(
        profile,
        gains=gains,
        rate_hz=args.rate_hz or profile.rate_hz,
        feedforward=profile.feedforward and not args.no_feedforward,
    )


def main(args: argparse.Namespace) -> int:
    setup_logging("controller")
    config = ControllerConfig(
        profile=profile_from_args(args),
        kinematics_timeout_s=args.kinematics_timeout_s,
        acceleration_limits=tuple(args.acceleration_limits),
        effort_valid_s=args.effort_valid_s,
    )
    run(config, zenoh_options(args), stop_event_on_signals())
    return 0
