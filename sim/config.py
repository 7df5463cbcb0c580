"""How the simulator runs: its clock, period, watchdog and start, each default stated once here,
and the flags that set them, declared once for `velkin sim`, `velkin up` and `velkin demo`.

Pure (no pybullet), so that `velkin up` and the demo can read the defaults without loading physics.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from velkin.robot.catalog import RRBOT_HOME
from velkin.schemas.sim import CLOCKS, Clock

PHYSICS_STEP_S = 0.001


@dataclass(frozen=True)
class SimConfig:
    """How the simulator runs."""

    clock: Clock = "realtime"
    period_s: float = 0.001  # the control period: a whole number of physics steps
    hold_after_s: float = 0.1  # realtime: hold the arm when no usable effort came for this long
    initial_q: tuple[float, ...] = RRBOT_HOME
    subscriber_wait_s: float = 5.0  # the first state waits this long for someone to listen
    rt_priority: int = 0  # realtime: SCHED_FIFO priority of the loop thread (0: normal)
    #: lockstep: the most simulated seconds per wall second (None: as fast as the commands come).
    #: An idle lockstep stack otherwise races ahead (1.3 cores, 44 MB of MCAP in 5 idle minutes).
    max_rtf: float | None = None
    #: lockstep: stand at this simulation time until sim/run moves the bound on (None: no
    #: bound). 0 starts the run standing at its first state, for a script to drive.
    until_s: float | None = None
    #: lockstep: at most this many periods ahead of the last joint state every live recorder has
    #: written (sim.pacing.RecorderPace): ~0.5 MB of messages in flight for a 7-joint arm, well
    #: within what a link's sockets hold, so that none is dropped on the way to a slow recorder
    recorder_window: int = 100
    #: lockstep: a recorder that wrote nothing for this long while waited for is given up until it
    #: has caught up again (0: never wait for a recorder)
    recorder_wait_s: float = 2.0

    def __post_init__(self) -> None:
        steps = self.period_s / PHYSICS_STEP_S
        if self.period_s <= 0 or abs(steps - round(steps)) > 1e-9:
            raise ValueError(
                f"period_s = {self.period_s} is not a positive multiple of the {PHYSICS_STEP_S} s "
                "physics step"
            )
        if self.hold_after_s <= 0:
            raise ValueError(f"hold_after_s = {self.hold_after_s} must be > 0")
        if self.max_rtf is not None and not self.max_rtf > 0:
            raise ValueError(f"max_rtf = {self.max_rtf} must be > 0")
        if self.until_s is not None and (self.clock != "lockstep" or self.until_s < 0):
            raise ValueError(f"until_s = {self.until_s} needs the lockstep clock and >= 0")
        if self.recorder_window < 1:
            raise ValueError(f"recorder_window = {self.recorder_window} must be >= 1")
        if not 0 <= self.recorder_wait_s < float("inf"):
            raise ValueError(f"recorder_wait_s = {self.recorder_wait_s} must be >= 0 and finite")
        if self.subscriber_wait_s < 0:
            raise ValueError(f"subscriber_wait_s = {self.subscriber_wait_s} must be >= 0")

    @property
    def steps_per_period(self) -> int:
        return round(self.period_s / PHYSICS_STEP_S)


def add_clock_argument(
    parser: argparse.ArgumentParser, *, default: Clock = SimConfig.clock
) -> None:
    """--clock: the simulator's clock (`velkin demo` defaults to lockstep)."""
    parser.add_argument(
        "--clock",
        choices=CLOCKS,
        default=default,
        help="the simulator's clock: realtime paces it to the wall clock; lockstep steps it when "
        "each effort arrives, the same run on any machine (default: %(default)s)",
    )


def add_period_argument(parser: argparse.ArgumentParser) -> None:
    """--period-s: the control period."""
    parser.add_argument(
        "--period-s",
        type=float,
        default=SimConfig.period_s,
        help=f"control period, a multiple of the {PHYSICS_STEP_S} s physics step "
        "(default: %(default)s)",
    )


def add_lockstep_arguments(parser: argparse.ArgumentParser) -> None:
    """--max-rtf, --until-s and --recorder-wait-s: how fast a lockstep run may go, where it
    stands, and how long it waits for a recorder."""
    parser.add_argument(
        "--max-rtf",
        type=float,
        default=SimConfig.max_rtf,
        metavar="FACTOR",
        help="lockstep: at most FACTOR simulated seconds per wall second (1: no faster than "
        "real time, for interactive use; default: as fast as the controller answers, so an "
        "idle stack races ahead, recording as it goes)",
    )
    parser.add_argument(
        "--until-s",
        type=float,
        default=SimConfig.until_s,
        metavar="T",
        help="lockstep: stand at simulation time T until sim/run moves the bound on (0: start "
        "standing at the first state, for a script to drive each step; default: no bound)",
    )
    parser.add_argument(
        "--recorder-wait-s",
        type=float,
        default=SimConfig.recorder_wait_s,
        metavar="S",
        help=f"lockstep: run at most {SimConfig.recorder_window} periods ahead of what each "
        "recorder has written, so that a recording keeps every message however starved its "
        "recorder; one that writes nothing for S seconds (frozen) is no longer waited for until "
        "it has caught up again (0: never wait for a recorder; default: %(default)s)",
    )
