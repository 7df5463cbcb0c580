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
from dataclasses import asdict, dataclass, field
from typing import Any

import msgspec
import numpy as np
import zenoh

from velkin.controller.limits import Limits
from velkin.process import numbers
from velkin.robot.kinematics import Kinematics, default_kinematics
from velkin.robot.model import START_POSITION
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import Message, decode
from velkin.transport.rpc import call, wait_for_services
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ScenarioConfig:
    """The Task 3 run."""

    start_q: tuple[float, float, float] = START_POSITION
    velocity: tuple[float, float, float] = (0.0, 0.2, 0.0)
    rest_before_s: float = 1.0  # at rest before the command (simulation time)
    settle_s: float = 0.5  # the RMS window starts this long after the command
    max_run_s: float = 8.0  # give up waiting for rest this long after the command
    rest_speed: float = 1e-3  # rad/s or m/s: below this on every joint the arm is at rest...
    rest_hold_s: float = 0.2  # ...for this long
    wall_timeout_s: float = 300.0  # a stack that stops answering fails the run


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
                except (msgspec.ValidationError, msgspec.DecodeError):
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


@dataclass(frozen=True)
class Task3Figures:
    """What the run measured (mm/s and mm for readability; the window in simulation seconds)."""

    profile: str
    command_time_s: float
    window_start_s: float
    window_end_s: float
    rms_error_x_mm_s: float
    rms_error_y_mm_s: float
    rms_error_mm_s: float  # of the whole tracking error vector (x, y, z)
    rest_max_speed_mm_s: float  # tool speed at rest before the command
    joint3_max_deviation_mm: float  # from its height at the command, over the whole run
    max_joint_speed_ratio: float  # max |qdot_i| / velocity limit_i over the run
    came_to_rest: bool
    final_manipulability: float
    final_joint_speeds: list[float]
    reported_singular: bool
    final_limiters: list[str]
    states: int
    seq_gaps: int
    run_s: float = field(default=0.0)

    def table(self) -> str:
        """The figures as aligned lines."""
        rows = [
            ("profile", self.profile),
            ("window (s after start)", f"{self.window_start_s:.3f} .. {self.window_end_s:.3f}"),
            ("vx RMS error (mm/s)", f"{self.rms_error_x_mm_s:.3f}"),
            ("vy RMS error (mm/s)", f"{self.rms_error_y_mm_s:.3f}"),
            ("speed at rest before command (mm/s)", f"{self.rest_max_speed_mm_s:.4f}"),
            ("joint 3 max deviation (mm)", f"{self.joint3_max_deviation_mm:.4f}"),
            ("max |qdot| / limit", f"{self.max_joint_speed_ratio:.3f}"),
            ("came to rest", str(self.came_to_rest)),
            ("final manipulability", f"{self.final_manipulability:.4f}"),
            ("status singular / limiters", f"{self.reported_singular} {self.final_limiters}"),
            ("joint states (seq gaps)", f"{self.states} ({self.seq_gaps})"),
        ]
        width = max(len(name) for name, _ in rows)
        return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def task3_figures(
    states: list[sim.JointState],
    references: list[control.ControllerReference],
    *,
    config: ScenarioConfig,
    limits: Limits,
    profile: str,
    status: control.StatusReply | None = None,
    kinematics: Kinematics | None = None,
) -> Task3Figures:
    """The figures of a run, from the messages it published (a pure function: tests call it)."""
    kinematics = kinematics or default_kinematics()
    command_time = next(r.sim_time_s for r in references if r.mode == "end_effector_velocity")
    t = np.array([s.sim_time_s for s in states])
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    tool = kinematics.forward_velocity(q, qdot)[:, :3]
    w = kinematics.manipulability(q)
    after = t >= command_time
    slow = np.flatnonzero(after & (w < limits.slowdown_manipulability))
    window_end = float(t[slow[0]]) if slow.size else float(t[-1])
    window = (t >= command_time + config.settle_s) & (t < window_end)
    error = tool[window] - np.array(config.velocity)
    rest = (t >= command_time - config.rest_before_s + 0.2) & (t < command_time)
    at_command = q[np.searchsorted(t, command_time)]
    seqs = np.array([s.seq for s in states])
    final_speeds = np.abs(qdot[-1])
    return Task3Figures(
        profile=profile,
        command_time_s=float(command_time),
        window_start_s=float(command_time + config.settle_s - t[0]),
        window_end_s=float(window_end - t[0]),
        rms_error_x_mm_s=float(np.sqrt(np.mean(error[:, 0] ** 2)) * 1e3)
        if error.size
        else math.nan,
        rms_error_y_mm_s=float(np.sqrt(np.mean(error[:, 1] ** 2)) * 1e3)
        if error.size
        else math.nan,
        rms_error_mm_s=float(np.sqrt(np.mean(np.sum(error**2, axis=1))) * 1e3)
        if error.size
        else math.nan,
        rest_max_speed_mm_s=float(np.max(np.linalg.norm(tool[rest], axis=1)) * 1e3)
        if rest.any()
        else math.nan,
        joint3_max_deviation_mm=float(np.max(np.abs(q[:, 2] - at_command[2])) * 1e3),
        max_joint_speed_ratio=float(np.max(np.abs(qdot) / np.array(limits.velocity))),
        came_to_rest=bool(np.all(final_speeds < config.rest_speed)),
        final_manipulability=float(w[-1]),
        final_joint_speeds=final_speeds.tolist(),
        reported_singular=bool(status.singular) if status else False,
        final_limiters=list(status.limiters) if status else [],
        states=len(states),
        seq_gaps=int(np.sum(np.diff(seqs) != 1)),
        run_s=float(t[-1] - command_time),
    )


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


def run_task3(
    session: zenoh.Session,
    namespace: str,
    config: ScenarioConfig,
    *,
    progress: Progress | None = None,
) -> Task3Figures:
    """Run Task 3 on the stack under `namespace` and measure it."""
    say = progress or (lambda text: None)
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
    vx, vy, vz = config.velocity
    call(
        session,
        namespace,
        control.END_EFFECTOR_VELOCITY,
        control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz),
    )
    commanded = collector.sim_time_s
    say(f"commanded v = {list(config.velocity)} m/s at t = {commanded:.3f} s")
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
