"""A reset never starts the arm faster than its joints may go: `sim/reset` refuses a qdot beyond
the URDF's velocity limits (as it refuses a q beyond the position limits), and a controller that
restarts from a measured state beyond them starts its reference within them (a reset to qdot =
1e6 rad/s had the stop reference ramp down from 1e6 at 4 rad/s^2: about 69 hours)."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh
from stacks import ask

from velkin.controller.profiles import choose_profile
from velkin.robot.model import load_robot
from velkin.scenarios.local_loop import control_loop
from velkin.schemas import sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call

START = [0.0, 1.5707963267948966, 1.0]
LIMITS = np.array(load_robot().velocity_limits)  # rrbot: 2 rad/s, 2 rad/s, 10 m/s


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
    ok, reply = ask(stack_session, ns, "sim/reset", {"q": START, "qdot": qdot})
    assert not ok
    assert reply["error"].startswith(said), reply
    after = call(stack_session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
    assert after.epoch == before.epoch, "no reset took place"
    assert call(stack_session, ns, sim.STATUS, sim.SimStatusRequest()).seq >= before.seq


def test_a_reset_at_the_velocity_limits_is_taken(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ns = lockstep_stack.namespace
    ok, reply = ask(stack_session, ns, "sim/reset", {"q": START, "qdot": [2.0, -2.0, 10.0]})
    assert ok, reply
    assert reply["state"]["velocity"] == pytest.approx([2.0, -2.0, 10.0])
    ok, reply = ask(stack_session, ns, "sim/reset", {"q": START, "qdot": [0.0, 0.0, 0.0]})
    assert ok, reply


@pytest.mark.parametrize("law", ["velkin", "computed_torque"])
@pytest.mark.parametrize("overspeed", [2.5, 50.0])
def test_a_restart_from_beyond_the_velocity_limits_starts_the_reference_within_them(
    overspeed: float, law: str
) -> None:
    """However the arm got too fast (here the physics is set so directly, as a blow would), the
    controller's restarted reference, and so its stop ramp, begins within the velocity limits,
    and the real physics is brought back within them. (The PID law's reference ramped down from
    the measured speed; computed torque's joint bounds already put velocity over acceleration,
    and the test keeps it so.)"""
    with control_loop(choose_profile(law, load_robot())) as loop:
        loop.run(0.1)
        loop.simulator.physics.reset(START, (overspeed * LIMITS * [1, -1, 0.1]).tolist())
        loop.simulator.epoch += 1  # what a reset does, without its check
        loop.simulator.state = loop.simulator._measure()
        first = len(loop.references)
        loop.run(1.0)
        references = loop.references[first:]
        speeds = np.abs([s.velocity for s in loop.states[-100:]])  # the last 0.1 s
    reference = np.abs([r.joint_velocity for r in references])
    print(f"\nfirst reference after the restart: {references[0].joint_velocity} (limits {LIMITS})")
    assert np.all(reference <= LIMITS + 1e-9), "every reference within the velocity limits"
    assert references[0].mode == "stop"
    assert np.max(speeds[-1] / LIMITS) < overspeed, "braking toward the limits"
    if overspeed < 3.0:  # from far beyond, the effort limits take longer than a second
        assert np.all(speeds <= LIMITS), "the arm is back within its limits a second later"
