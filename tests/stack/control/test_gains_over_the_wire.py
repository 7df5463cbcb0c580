"""Gains set over the wire on a real lockstep stack: absurd ones are refused and change nothing; the
smallest ones, with the feed-forward off, still hold the arm and stop it."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh
from absurd_gains import REPRODUCTIONS

from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import RemoteError, call


@pytest.mark.parametrize(("change", "complaint"), REPRODUCTIONS)
def test_over_the_wire_absurd_gains_are_refused_and_nothing_changes(
    stack_session: zenoh.Session,
    lockstep_stack: UpConfig,
    change: dict[str, list[float]],
    complaint: str,
) -> None:
    session, ns = stack_session, lockstep_stack.namespace
    before = call(session, ns, control.GAINS, control.GainsRequest())
    with pytest.raises(RemoteError) as refused:
        call(session, ns, control.GAINS, control.GainsRequest(**change))  # type: ignore[arg-type]
    assert complaint in str(refused.value)
    assert call(session, ns, control.GAINS, control.GainsRequest()) == before


def measured(session: zenoh.Session, ns: str, after_s: float) -> sim.JointState:
    """The arm's state `after_s` of simulation time from now."""
    start = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest()).sim_time_s
    while True:
        state = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        if state.sim_time_s >= start + after_s:
            return state
        time.sleep(0.01)


def test_over_the_wire_feedforward_off_and_the_smallest_gains_still_hold_and_stop(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    session, ns = stack_session, lockstep_stack.namespace
    call(session, ns, control.STOP, control.StopRequest())
    call(session, ns, sim.RESET, sim.ResetRequest(q=[0.0, 1.5707963267948966, 1.0]))
    smallest = control.GainsRequest(deadband=[0.04, 0.04, 0.2], saturation=[5.81, 2.58, 11.82])
    call(session, ns, control.GAINS, smallest)
    call(session, ns, control.GAINS, control.GainsRequest(feedforward=False))
    command = control.JointVelocityCommand(vq1=0.3, vq2=-0.3, vq3=0.2)
    call(session, ns, control.JOINT_VELOCITY, command)
    moving = measured(session, ns, 1.0)
    errors = np.abs(np.array(moving.velocity) - [0.3, -0.3, 0.2])
    assert np.all(errors <= np.array([0.04, 0.04, 0.2]) + 0.02), "moving, within its deadband"
    call(session, ns, control.STOP, control.StopRequest())
    stopped = measured(session, ns, 1.5)
    held = measured(session, ns, 1.0)
    restore = control.GainsRequest(deadband=[0.0] * 3, saturation=[20.0] * 3, feedforward=True)
    call(session, ns, control.GAINS, restore)
    drift_mm = 1e3 * abs(held.position[2] - stopped.position[2])
    speed = max(abs(v) for v in held.velocity)
    print(f"\nafter stop: |qdot| {speed:.2e}, joint 3 moved {drift_mm:.4f} mm in 1 s")
    assert speed < 1e-4
    assert drift_mm < 0.1
