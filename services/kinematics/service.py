"""`velkin kinematics`: the kinematics library served over Zenoh under `NS/kinematics/`."""

from __future__ import annotations

import argparse
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
import zenoh

from velkin.process import RateLimitedLog, setup_logging, stop_event_on_signals
from velkin.robot.kinematics import (
    Array,
    Kinematics,
    Singular,
    condition_from_singular_values,
    configurations,
    default_kinematics,
)
from velkin.schemas import kinematics as msg
from velkin.schemas.base import decode
from velkin.schemas.sim import JOINT_STATES, LATEST_STATE, JointState
from velkin.transport.rpc import Service, ServiceError
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import LiveSources, reply_source, sample_source

log = logging.getLogger("velkin.kinematics")


@dataclass(frozen=True)
class KinematicsConfig:
    """How inverse velocity damps near singularities."""

    damping_threshold: float = 0.1  # manipulability below which damping starts
    max_damping_m: float = 0.1  # damping at the singularity itself


def _shaped(values: Any, name: str) -> Array:
    """values as a (3,) or (N, 3) array, or ServiceError."""
    try:
        return configurations(values, name)
    except ValueError as error:
        raise ServiceError(str(error)) from None


def _nullable(values: Array) -> Any:
    """Numbers as JSON, infinities as null (a singular configuration's condition number)."""
    if np.ndim(values) == 0:
        return float(values) if np.isfinite(values) else None
    return [float(v) if np.isfinite(v) else None for v in values]


class LatestJointState:
    """The latest joint state, followed only from the first time somebody needs it.

    Most callers give q (the controller always does); following the simulator's 1 kHz stream for
    them would cost this process a wake-up every period. The first call without q asks the
    simulator for its latest state and from then on follows NS/sim/joint_states.
    """

    def __init__(self, session: zenoh.Session | None, namespace: str) -> None:
        self.session, self.namespace = session, namespace
        self.position: list[float] | None = None
        self._subscriber: Any = None
        self._simulators: LiveSources | None = None  # states come from the live one alone
        self.rejected = RateLimitedLog(log, "ignoring joint states")
        self._lock = threading.Lock()

    def on_joint_state(self, data: bytes, source: str | None) -> None:
        """Keep the state's configuration (one reference assignment: thread-safe)."""
        if self._simulators is None or not self._simulators.admit(source, self.rejected):
            return
        try:
            self.position = decode(data, JointState).position
        except msgspec.DecodeError as error:
            self.rejected(f"one that does not decode: {error}")

    def __call__(self) -> list[float] | None:
        if self._subscriber is None and self.session is not None:
            with self._lock:
                if self._subscriber is None:
                    self._simulators = LiveSources(self.session, self.namespace, "sim")
                    self._simulators.wait_for_one(timeout_s=0.5)  # its token, before its state
                    self._subscriber = self.session.declare_subscriber(
                        JOINT_STATES.key_in(self.namespace),
                        lambda s: self.on_joint_state(s.payload.to_bytes(), sample_source(s)),
                    )
                    for reply in self.session.get(LATEST_STATE.key_in(self.namespace), timeout=0.5):
                        if reply.ok is not None:
                            self.on_joint_state(reply.ok.payload.to_bytes(), reply_source(reply))
        return self.position


class KinematicsHandlers:
    """The five queries, answered from the library; q defaults to the latest joint state."""

    def __init__(
        self,
        config: KinematicsConfig,
        latest: Callable[[], list[float] | None],
        kinematics: Kinematics | None = None,
    ) -> None:
        self.config = config
        self.latest = latest
        self.kinematics = kinematics or default_kinematics()

    def _q(self, q: list[Any] | None) -> Array:
        if q is None:
            q = self.latest()
            if q is None:
                raise ServiceError(
                    "no joint state yet: give `q`, or start the simulator (it publishes "
                    "sim/joint_states)"
                )
        return _shaped(q, "q")

    def forward_position(self, request: msg.ForwardPositionRequest) -> msg.ForwardPositionReply:
        q = self._q(request.q)
        position, world_from_tool = self.kinematics.forward_position(q)
        return msg.ForwardPositionReply(
            position=position.tolist(), world_from_tool=world_from_tool.tolist(), q=q.tolist()
        )

    def inverse_position(self, request: msg.InversePositionRequest) -> msg.InversePositionReply:
        position = _shaped(request.position, "position")
        solutions, count = self.kinematics.inverse_position(position)
        batch, counts = np.atleast_2d(position), np.atleast_1d(count)
        unreachable = np.flatnonzero(counts == 0)
        if unreachable.size:
            index = int(unreachable[0])
            where = f"position[{index}] " if position.ndim == 2 else "position "
            raise ServiceError(
                f"{where}{batch[index].tolist()} is {self.kinematics.reach_error(batch[index])}"
            )
        per_position = [
            s[:n].tolist() for s, n in zip(np.reshape(solutions, (-1, 2, 3)), counts, strict=True)
        ]
        return msg.InversePositionReply(
            solutions=per_position if position.ndim == 2 else per_position[0]
        )

    def jacobian(self, request: msg.JacobianRequest) -> msg.JacobianReply:
        q = self._q(request.q)
        sigma = self.kinematics.singular_values(q)
        return msg.JacobianReply(
            jacobian=self.kinematics.jacobian(q).tolist(),
            manipulability=self.kinematics.manipulability(q).tolist(),
            condition_number=_nullable(condition_from_singular_values(sigma)),
            singular_values=sigma.tolist(),
            q=q.tolist(),
        )

    def forward_velocity(self, request: msg.ForwardVelocityRequest) -> msg.ForwardVelocityReply:
        q = self._q(request.q)
        try:
            twist = self.kinematics.forward_velocity(q, _shaped(request.qdot, "qdot"))
        except ValueError as error:
            raise ServiceError(str(error)) from None
        return msg.ForwardVelocityReply(twist=twist.tolist(), q=q.tolist())

    def inverse_velocity(self, request: msg.InverseVelocityRequest) -> msg.InverseVelocityReply:
        q = self._q(request.q)
        try:
            solution = self.kinematics.inverse_velocity(
                q,
                _shaped(request.velocity, "velocity"),
                method=request.method,
                damping_threshold=self.config.damping_threshold,
                max_damping_m=self.config.max_damping_m,
            )
        except (Singular, ValueError) as error:
            raise ServiceError(str(error)) from None
        return msg.InverseVelocityReply(
            qdot=solution.qdot.tolist(),
            condition_number=_nullable(solution.condition_number),
            manipulability=solution.manipulability.tolist(),
            damped=(solution.damping_m > 0.0).tolist(),
            damping=solution.damping_m.tolist(),
            method=request.method,
            q=q.tolist(),
        )


def serve(session: zenoh.Session, namespace: str, config: KinematicsConfig) -> Service:
    """Declare the kinematics queryables on an open session."""
    handlers = KinematicsHandlers(config, LatestJointState(session, namespace))
    service = Service(session, namespace, "kinematics")
    service.serve(msg.FORWARD_POSITION, handlers.forward_position)
    service.serve(msg.INVERSE_POSITION, handlers.inverse_position)
    service.serve(msg.JACOBIAN, handlers.jacobian)
    service.serve(msg.FORWARD_VELOCITY, handlers.forward_velocity)
    service.serve(msg.INVERSE_VELOCITY, handlers.inverse_velocity)
    return service


def run(config: KinematicsConfig, options: ZenohOptions, stop: threading.Event) -> None:
    """Serve until `stop` is set."""
    with open_session(options) as session:
        service = serve(session, options.namespace, config)
        service.ready()
        stop.wait()
        log.info("stopping after %d calls", service.calls_served)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--damping-threshold",
        type=float,
        default=KinematicsConfig.damping_threshold,
        help="manipulability below which damped inversion starts damping (default: %(default)s)",
    )
    parser.add_argument(
        "--max-damping",
        type=float,
        default=KinematicsConfig.max_damping_m,
        help="damping (m) of damped inversion at a singularity (default: %(default)s)",
    )
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("kinematics")
    if args.damping_threshold <= 0 or args.max_damping < 0:
        raise SystemExit("--damping-threshold must be > 0 and --max-damping >= 0")
    config = KinematicsConfig(
        damping_threshold=args.damping_threshold, max_damping_m=args.max_damping
    )
    run(config, zenoh_options(args), stop_event_on_signals())
    return 0
