"""How a script gets to a simulation time, the same way in every run.

On a lockstep stack the script bounds the run (`sim/run {"until_s": t}`) and waits until the
simulator stands there: the state at t published and answered, nothing stepping further. A
command sent then takes effect at the next control update, t plus one period, in every run
however loaded the machine; so two runs of the same script give the same recording, and a
recording's commands can be re-run at the periods they took effect (velkin resim). On a
realtime stack the script waits for the joint states to get to t, and the periods commands
take effect at are the wall clock's.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

import zenoh

from velkin.scenarios.collect import Collector
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.transport.rpc import call
from velkin.transport.streams import wait_for_services

log = logging.getLogger("velkin.scenario")
POLL_S = 0.001  # between looks at the joint states while waiting to stand
STATUS_EVERY_S = 0.1  # the status is asked at least this often meanwhile
STEP_S = 0.1  # how far a script runs the simulation between looks at the run
COLLECT_WAIT_S = 10.0  # for the last state before a stand to reach the collector
TOLERANCE_S = 1e-9


class SimClock:
    """The simulation time of the stack under `namespace`, advanced by a script."""

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        collector: Collector,
        *,
        timeout_s: float = 300.0,
    ) -> None:
        self.session, self.namespace, self.collector = session, namespace, collector
        self.timeout_s = timeout_s  # of wall time for any one move: a stack that stops fails
        status = self._status()
        self.lockstep = status.clock == "lockstep"
        self.period_s = status.period_s
        self._bound_before = status.until_s  # given back by release()
        self._published_before = status.seq  # states the collector may have come too late for

    def _status(self) -> sim.SimStatus:
        return call(self.session, self.namespace, sim.STATUS, sim.SimStatusRequest())

    @property
    def now_s(self) -> float:
        """The simulation time of the latest state published."""
        return self._status().sim_time_s

    def stand(self) -> float:
        """Lockstep: stand where the simulation is now. The simulation time."""
        if not self.lockstep:
            return self.collector.sim_time_s
        return self.advance_to(self.now_s)

    def advance_to(self, sim_time_s: float) -> float:
        """Run to the first period boundary at or after sim_time_s and, in lockstep, stand there
        (the collector holding every state up to it). The simulation time reached."""
        if not self.lockstep:
            self.collector.wait_for(
                lambda: self.collector.sim_time_s >= sim_time_s - TOLERANCE_S,
                timeout_s=self.timeout_s,
            )
            return self.collector.sim_time_s
        call(self.session, self.namespace, sim.RUN, sim.RunRequest(until_s=sim_time_s))
        return self._wait_standing(sim_time_s)

    def reset(self, request: sim.ResetRequest) -> sim.JointState:
        """Reset now and, in lockstep, stand at the state after it; that state."""
        reply = call(self.session, self.namespace, sim.RESET, request)
        if reply.state is None:
            raise ValueError("SimClock.reset resets now: give no at_sim_time_s")
        if self.lockstep:
            self._wait_standing(reply.state.sim_time_s)
        return reply.state

    def release(self) -> None:
        """Lockstep: give the run back its bound from before (none: it runs on freely)."""
        if self.lockstep:
            request = sim.RunRequest(until_s=self._bound_before)
            call(self.session, self.namespace, sim.RUN, request)

    def _wait_standing(self, sim_time_s: float) -> float:
        """Until the simulator stands at sim_time_s: watched on the joint states as they come
        (no query), and confirmed by its status (each query is a traced call), which is also
        asked every STATUS_EVERY_S in case the state that gets there is lost on the way."""
        deadline = asked = time.monotonic()
        deadline += self.timeout_s
        collector = self.collector
        while True:
            collector.collect()
            now = time.monotonic()
            if collector.sim_time_s >= sim_time_s - 1e-6 or now - asked >= STATUS_EVERY_S:
                status, asked = self._status(), now
                if status.standing and status.sim_time_s >= sim_time_s - 1e-6:
                    break
                if now > deadline:
                    raise TimeoutError(
                        f"the simulation did not get to t = {sim_time_s:.3f} s within "
                        f"{self.timeout_s:.0f} s (it is at {status.sim_time_s:.3f} s)"
                    )
            time.sleep(POLL_S)
        seq, collector = status.seq, self.collector
        if seq <= self._published_before:
            return status.sim_time_s
        try:  # the states are best effort: one lost on the way is not waited for long
            collector.wait_for(
                lambda: bool(collector.states) and collector.states[-1].seq >= seq,
                timeout_s=COLLECT_WAIT_S,
            )
        except TimeoutError:
            log.warning("state %d did not reach this client within %.0f s", seq, COLLECT_WAIT_S)
        return status.sim_time_s


def start_at_rest(
    session: zenoh.Session, namespace: str, home: Sequence[float], *, timeout_s: float
) -> tuple[Collector, SimClock, sim.JointState]:
    """What every scenario begins with: the stack's services up, a collector listening, the
    simulation standing (lockstep), the arm stopped and reset to `home` at rest. The collector,
    the clock, and the state after the reset."""
    wait_for_services(session, namespace, ["sim", "kinematics", "controller"], timeout_s=30.0)
    collector = Collector(session, namespace)
    clock = SimClock(session, namespace, collector, timeout_s=timeout_s)
    clock.stand()
    try:
        call(session, namespace, control.STOP, control.StopRequest())
        reset = clock.reset(sim.ResetRequest(q=list(home), qdot=[0.0] * len(home)))
    except BaseException:  # a refused reset (a home of another arm): the stack runs on as it was
        clock.release()
        raise
    return collector, clock, reset
