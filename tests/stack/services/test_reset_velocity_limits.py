"""`sim/reset` on a real lockstep stack refuses a qdot beyond the URDF's velocity limits, as it
refuses a q beyond the position limits, and moves nothing; a qdot at the limits is taken."""

from __future__ import annotations

import pytest
import zenoh
from stacks import ask

from velkin.robot.catalog import RRBOT_HOME
from velkin.schemas import sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call


@pytest.mark.parametrize(
    ("qdot", "said"),
    [
        ([1e6, -1e6, 1e6], "qdot: joint1 = 1000000.0 rad/s is beyond its velocity limit 2.0"),
        ([0.0, -2.5, 0.0], "qdot: joint2 = -2.5 rad/s is beyond its velocity limit 2.0"),
        ([0.0, 0.0, 10.01], "qdot: joint3 = 10.01 m/s is beyond its velocity limit 10.0"),
    ],
)
def test_a_reset_beyond_the_velocity_limits_is_refused_and_moves_nothing(
    stack_session: zenoh.Session, lockstep_stack: UpConfig, qdot: list[float], said: str
) -> None:
    ns = lockstep_stack.namespace
    before = call(stack_session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
    ok, reply = ask(stack_session, ns, "sim/reset", {"q": list(RRBOT_HOME), "qdot": qdot})
    assert not ok
    assert reply["error"].startswith(said), reply
    after = call(stack_session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
    assert after.epoch == before.epoch, "no reset took place"
    assert call(stack_session, ns, sim.STATUS, sim.SimStatusRequest()).seq >= before.seq


def test_a_reset_at_the_velocity_limits_is_taken(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ns = lockstep_stack.namespace
    ok, reply = ask(
        stack_session, ns, "sim/reset", {"q": list(RRBOT_HOME), "qdot": [2.0, -2.0, 10.0]}
    )
    assert ok, reply
    assert reply["state"]["velocity"] == pytest.approx([2.0, -2.0, 10.0])
    ok, reply = ask(
        stack_session, ns, "sim/reset", {"q": list(RRBOT_HOME), "qdot": [0.0, 0.0, 0.0]}
    )
    assert ok, reply
