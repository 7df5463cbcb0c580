"""The latest joint state of the live simulator, for requests that leave out `q`."""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from typing import Any

import msgspec
import zenoh

from velkin.process import RateLimitedLog
from velkin.schemas.base import decode
from velkin.schemas.sim import JOINT_STATES, LATEST_STATE, JointState
from velkin.transport.streams import LiveSources, reply_source, sample_source

log = logging.getLogger("velkin.kinematics")


class LatestJointState:
    """The latest joint state, followed only from the first time somebody needs it.

    Most callers give q; following the simulator's 1 kHz stream for
    them would cost this process a wake-up every period. The first call without q asks the
    simulator for its latest state and from then on follows NS/sim/joint_states. A state of
    another chain (its `name` is not this chain's joint names) is refused, counted and logged.
    """

    def __init__(
        self, session: zenoh.Session | None, namespace: str, joint_names: Sequence[str]
    ) -> None:
        self.session, self.namespace = session, namespace
        self.joint_names = list(joint_names)
        self.position: list[float] | None = None
        self._subscriber: Any = None
        self._simulators: LiveSources | None = None  # states come from the live one alone
        self.rejected = RateLimitedLog(log, "ignoring joint states")
        self.other_chain = RateLimitedLog(log, "ignoring joint states of another chain")
        self._lock = threading.Lock()

    def on_joint_state(self, data: bytes, source: str | None) -> None:
        """Keep the state's configuration (one reference assignment: thread-safe)."""
        if self._simulators is None or not self._simulators.admit(source, self.rejected):
            return
        try:
            state = decode(data, JointState)
        except msgspec.DecodeError as error:
            self.rejected(f"one that does not decode: {error}")
            return
        if state.name != self.joint_names or len(state.position) != len(self.joint_names):
            self.other_chain(
                f"joints {state.name} ({len(state.position)} positions), but this service "
                f"serves {self.joint_names}: start it with the simulator's --robot/--base/--tool"
            )
            return
        self.position = state.position

    def __call__(self) -> list[float] | None:
        if self._subscriber is None and self.session is not None:
            with self._lock:
                if self._subscriber is None:
                    self._follow(self.session)
        return self.position

    def _follow(self, session: zenoh.Session) -> None:
        self._simulators = LiveSources(session, self.namespace, "sim")
        self._simulators.wait_for_one(timeout_s=0.5)  # its token, before its state
        self._subscriber = session.declare_subscriber(
            JOINT_STATES.key_in(self.namespace),
            lambda s: self.on_joint_state(s.payload.to_bytes(), sample_source(s)),
        )
        for reply in session.get(LATEST_STATE.key_in(self.namespace), timeout=0.5):
            if reply.ok is not None:
                self.on_joint_state(reply.ok.payload.to_bytes(), reply_source(reply))
