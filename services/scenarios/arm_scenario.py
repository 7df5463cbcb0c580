"""The arm scenario on a running stack, for any arm: from rest at home, each segment's twist in
turn (world frame, all six rows, so that the orientation is held where w = 0), then stop; every
joint state and reference collected and measured (arm_figures.py)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from velkin.robot.model import RobotModel
from velkin.scenarios.arm_figures import ARM_SEGMENTS, ArmFigures, Segment, arm_figures
from velkin.scenarios.collect import Progress, at_rest, since_reset
from velkin.scenarios.sim_clock import STEP_S, start_at_rest
from velkin.schemas import controller as control
from velkin.transport.rpc import call


@dataclass(frozen=True)
class ArmScenarioConfig:
    """The run."""

    home: tuple[float, ...]
    segments: Sequence[Segment] = ARM_SEGMENTS
    rest_before_s: float = 0.5
    settle_s: float = 0.1  # each segment's RMS window starts this long after its command
    stop_within_s: float = 3.0  # after the last segment, wait at most this long for rest
    rest_speed: float = 1e-3  # rad/s or m/s: below this on every joint the arm is at rest...
    rest_hold_s: float = 0.2  # ...for this long
    wall_timeout_s: float = 300.0  # a stack that stops answering fails the run


def run_arm_scenario(
    session: zenoh.Session,
    namespace: str,
    model: RobotModel,
    config: ArmScenarioConfig,
    *,
    progress: Progress | None = None,
) -> ArmFigures:
    """Run the segments on the stack under `namespace` and measure them."""
    say = progress or (lambda _text: None)
    collector, clock, reset = start_at_rest(
        session, namespace, config.home, timeout_s=config.wall_timeout_s
    )
    start = reset.sim_time_s
    say(f"reset {model.name} to its home q = {[round(v, 4) for v in config.home]}")
    commanded = clock.advance_to(start + config.rest_before_s)
    for segment in config.segments:
        vx, vy, vz, wx, wy, wz = segment.twist
        command = control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz, wx=wx, wy=wy, wz=wz)
        call(session, namespace, control.END_EFFECTOR_VELOCITY, command)
        say(f"{segment.name} for {segment.duration_s} s from t = {commanded - start:.3f} s")
        commanded = clock.advance_to(commanded + segment.duration_s)
    call(session, namespace, control.STOP, control.StopRequest())
    stopped = commanded
    while not (
        clock.now_s >= stopped + config.stop_within_s
        or at_rest(collector.states, config.rest_speed, config.rest_hold_s, since_s=stopped)
    ):
        clock.advance_to(clock.now_s + STEP_S)
    status = call(session, namespace, control.STATUS, control.StatusRequest())
    gains = call(session, namespace, control.GAINS, control.GainsRequest())
    clock.release()
    collector.collect()
    return arm_figures(
        *since_reset(collector, reset),
        model=model,
        profile=gains.profile,
        settle_s=config.settle_s,
        names=[s.name for s in config.segments],
        status=status,
        rest_speed=config.rest_speed,
    )
