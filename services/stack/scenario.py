"""`velkin scenario`: the original project's Task 3 against a running stack, and its figures.

From rest at --start-q, command the tool to move at --velocity (default vy = 0.2 m/s) and keep it
until the arm comes to rest at full stretch (or --max-run-s passes). Every joint state and every
controller reference is collected, and the figures computed from them: end-effector velocity RMS
error over the window from --settle-s after the command until the manipulability falls below the
controller's slowdown threshold, speed at rest before the command, how far joint 3 strayed,
and how the arm ended.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import msgspec
import zenoh

from velkin.controller.limits import Limits
from velkin.process import numbers
from velkin.robot.kinematics import default_kinematics
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import Message, decode
from velkin.stack.figures import ScenarioConfig, Task3Figures, task3_figures
from velkin.transport.rpc import call, wait_for_services
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options

Progress = Callable[[str], None]


class Collector:
    """Every joint state and controller reference (and effort, if asked) published while it
    listens, in order.

    The samples wait in Zenoh FIFO channels and are taken in batches while waiting, so that
    watching a run costs the run as little as possible.
    """

    def __init__(self, session: zenoh.Session, namespace: str, *, efforts: bool = False) -> None:
        self.states: list[sim.JointState] = []
        self.references: list[control.ControllerReference] = []
        self.efforts: list[sim.EffortCommand] = []
        streams: list[tuple[str, type[Message], list[Any]]] = [
            (sim.JOINT_STATES.key_in(namespace), sim.JointState, self.states),
            (control.REFERENCE.key_in(namespace), control.ControllerReference, self.references),
        ]
        if efforts:
            streams.append((sim.EFFORT.key_in(namespace), sim.EffortCommand, self.efforts))
        self._streams = [
            (session.declare_subscriber(key, zenoh.handlers.FifoChannel(1_000_000)), kind, into)
            for key, kind, into in streams
        ]

    def collect(self) -> None:
        """Take what has arrived."""
        for subscriber, kind, into in self._streams:
            while (sample := subscriber.try_recv()) is not None:
                try:
                    into.append(decode(sample.payload.to_bytes(), kind))
                except msgspec.DecodeError:
                    continue

    def wait_for(self, done: Callable[[], bool], *, timeout_s: float) -> None:
        """Collect until done() holds, or raise TimeoutError when the stack stops publishing."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.collect()
            if done():
                return
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"the stack stopped publishing ({len(self.states)} states so far)"
                )
            time.sleep(0.01)

    @property
    def sim_time_s(self) -> float:
        return self.states[-1].sim_time_s if self.states else -math.inf


def _at_rest(collector: Collector, config: ScenarioConfig, since_s: float) -> bool:
    """Every joint slower than rest_speed for the last rest_hold_s, after since_s."""
    states = collector.states
    if not states or states[-1].sim_time_s < since_s + config.rest_hold_s:
        return False
    horizon = states[-1].sim_time_s - config.rest_hold_s
    for state in reversed(states):
        if state.sim_time_s < horizon:
            return True
        if max(abs(v) for v in state.velocity) >= config.rest_speed:
            return False
    return False


def _command_velocity(
    session: zenoh.Session,
    namespace: str,
    velocity: tuple[float, ...],
    collector: Collector,
) -> float:
    """Command the tool's velocity; the simulation time it was commanded at."""
    vx, vy, vz = velocity
    call(
        session,
        namespace,
        control.END_EFFECTOR_VELOCITY,
        control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz),
    )
    return collector.sim_time_s


def _finished_after(
    commanded: float, collector: Collector, config: ScenarioConfig, say: Progress
) -> Callable[[], bool]:
    """Whether the run is over (at rest, or out of time), saying how far it is each second."""
    last_report = [commanded]

    def finished() -> bool:
        now = collector.sim_time_s
        if now - last_report[0] >= 1.0:
            last_report[0] = now
            say(f"t = {now - commanded:.1f} s after the command")
        moving_for = now - commanded
        return moving_for >= config.max_run_s or (
            moving_for > config.settle_s and _at_rest(collector, config, commanded)
        )

    return finished


def run_task3(
    session: zenoh.Session,
    namespace: str,
    config: ScenarioConfig,
    *,
    progress: Progress | None = None,
) -> Task3Figures:
    """Run Task 3 on the stack under `namespace` and measure it."""
    say = progress or (lambda _text: None)
    wait_for_services(session, namespace, ["sim", "kinematics", "controller"], timeout_s=30.0)
    collector = Collector(session, namespace)
    call(session, namespace, control.STOP, control.StopRequest())
    reset = call(
        session, namespace, sim.RESET, sim.ResetRequest(q=list(config.start_q), qdot=[0.0] * 3)
    )
    start = reset.state.sim_time_s
    say(
        f"reset to q = {list(config.start_q)} at t = {start:.3f} s, "
        f"resting {config.rest_before_s} s"
    )
    collector.wait_for(
        lambda: collector.sim_time_s >= start + config.rest_before_s,
        timeout_s=config.wall_timeout_s,
    )
    commanded = _command_velocity(session, namespace, config.velocity, collector)
    say(f"commanded v = {list(config.velocity)} m/s at t = {commanded:.3f} s")
    finished = _finished_after(commanded, collector, config, say)
    collector.wait_for(finished, timeout_s=config.wall_timeout_s)
    status = call(session, namespace, control.STATUS, control.StatusRequest())
    gains = call(session, namespace, control.GAINS, control.GainsRequest())
    call(session, namespace, control.STOP, control.StopRequest())
    collector.collect()
    states = [s for s in collector.states if s.sim_time_s >= start]
    references = [r for r in collector.references if r.sim_time_s >= start]
    model = default_kinematics().model
    limits = Limits(
        lower=model.position_lower,
        upper=model.position_upper,
        velocity=model.velocity_limits,
        acceleration=(0.0,) * 3,
    )
    return task3_figures(
        states, references, config=config, limits=limits, profile=gains.profile, status=status
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--velocity",
        type=numbers(3),
        default=ScenarioConfig.velocity,
        metavar="VX,VY,VZ",
        help="tool velocity to command, m/s (default: 0,0.2,0)",
    )
    parser.add_argument(
        "--start-q",
        type=numbers(3),
        default=ScenarioConfig.start_q,
        metavar="Q1,Q2,Q3",
        help="configuration to start from (default: 0,pi/2,1)",
    )
    parser.add_argument(
        "--max-run-s",
        type=float,
        default=ScenarioConfig.max_run_s,
        help="stop waiting for rest after this long (default: %(default)s)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    options: ZenohOptions = zenoh_options(args)
    config = ScenarioConfig(start_q=args.start_q, velocity=args.velocity, max_run_s=args.max_run_s)
    with open_session(options) as session:
        figures = run_task3(session, options.namespace, config, progress=print)
    print(json.dumps(asdict(figures), indent=2) if args.json else figures.table())
    return 0
