"""Every joint state and controller reference a run publishes, collected while it runs."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import Message, decode

Progress = Callable[[str], None]


class Collector:
    """Every joint state and controller reference (and command to the simulator, if asked)
    published while it listens, in order.

    The samples wait in Zenoh FIFO channels and are taken in batches while waiting, so that
    watching a run costs the run as little as possible.
    """

    def __init__(self, session: zenoh.Session, namespace: str, *, efforts: bool = False) -> None:
        self.states: list[sim.JointState] = []
        self.references: list[control.ControllerReference] = []
        #: the controller's commands: drive commands, or raw efforts (the original profile)
        self.efforts: list[sim.EffortCommand | sim.DriveCommand] = []
        streams: list[tuple[str, type[Message], list[Any]]] = [
            (sim.JOINT_STATES.key_in(namespace), sim.JointState, self.states),
            (control.REFERENCE.key_in(namespace), control.ControllerReference, self.references),
        ]
        if efforts:
            streams.append((sim.EFFORT.key_in(namespace), sim.EffortCommand, self.efforts))
            streams.append((sim.DRIVE.key_in(namespace), sim.DriveCommand, self.efforts))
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


def at_rest(
    states: list[sim.JointState], rest_speed: float, hold_s: float, *, since_s: float
) -> bool:
    """Every joint slower than rest_speed for the last hold_s, after since_s."""
    if not states or states[-1].sim_time_s < since_s + hold_s:
        return False
    horizon = states[-1].sim_time_s - hold_s
    for state in reversed(states):
        if state.sim_time_s < horizon:
            return True
        if max(abs(v) for v in state.velocity) >= rest_speed:
            return False
    return False


def since_reset(
    collector: Collector, reset: sim.JointState
) -> tuple[list[sim.JointState], list[control.ControllerReference]]:
    """The states and references from a reset on: its epoch's, from its seq. A reset leaves
    sim_time_s as it was, so cutting by time kept the state before the reset too, and `velkin
    scenario` after a joint-position command measured 700 mm of joint-3 deviation."""
    states = [s for s in collector.states if s.epoch == reset.epoch and s.seq >= reset.seq]
    references = [r for r in collector.references if r.seq >= reset.seq]
    return states, references
