"""Task 3 of the original project on a running stack (rrbot): from rest at the start
configuration, command a tool velocity and keep it until the arm comes to rest at full stretch;
every joint state and reference collected and measured (task3_figures.py)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import zenoh

from velkin.scenarios.collect import Collector, Progress, at_rest, since_reset
from velkin.scenarios.sim_clock import STEP_S, start_at_rest
from velkin.scenarios.task3_figures import ScenarioConfig, Task3Figures, task3_figures
from velkin.schemas import controller as control
from velkin.transport.rpc import call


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
            moving_for > config.settle_s
            and at_rest(collector.states, config.rest_speed, config.rest_hold_s, since_s=commanded)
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
    collector, clock, reset = start_at_rest(
        session, namespace, config.start_q, timeout_s=config.wall_timeout_s
    )
    start = reset.sim_time_s
    say(
        f"reset to q = {list(config.start_q)} at t = {start:.3f} s, "
        f"resting {config.rest_before_s} s"
    )
    commanded = clock.advance_to(start + config.rest_before_s)
    vx, vy, vz = config.velocity
    command = control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz)
    call(session, namespace, control.END_EFFECTOR_VELOCITY, command)
    say(f"commanded v = {list(config.velocity)} m/s at t = {commanded:.3f} s")
    finished = _finished_after(commanded, collector, config, say)
    while not finished():
        clock.advance_to(clock.now_s + STEP_S)
    status = call(session, namespace, control.STATUS, control.StatusRequest())
    gains = call(session, namespace, control.GAINS, control.GainsRequest())
    call(session, namespace, control.STOP, control.StopRequest())
    clock.release()
    collector.collect()
    states, references = since_reset(collector, reset)
    return task3_figures(states, references, config=config, profile=gains.profile, status=status)


def add_max_run_argument(parser: argparse.ArgumentParser) -> None:
    """--max-run-s (`velkin scenario`, `velkin demo`): how long Task 3 waits for rest."""
    parser.add_argument(
        "--max-run-s",
        type=float,
        default=ScenarioConfig.max_run_s,
        help="task3: stop waiting for rest this long after the command (default: %(default)s)",
    )
