"""A reset never starts the arm faster than its joints may go: `sim/reset` refuses a qdot beyond
the URDF's velocity limits (as it refuses a q beyond the position limits), and a controller that
restarts from a measured state beyond them starts its reference within them (a reset to qdot =
1e6 rad/s had the stop reference ramp down from 1e6 at 4 rad/s^2: about 69 hours)."""

from __future__ import annotations

import numpy as np
import pytest

from velkin.controller.profiles import choose_profile
from velkin.robot.catalog import RRBOT_HOME
from velkin.robot.model import load_robot
from velkin.scenarios.local_loop import control_loop

LIMITS = np.array(load_robot().velocity_limits)  # rrbot: 2 rad/s, 2 rad/s, 10 m/s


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
        loop.simulator.physics.reset(list(RRBOT_HOME), (overspeed * LIMITS * [1, -1, 0.1]).tolist())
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
