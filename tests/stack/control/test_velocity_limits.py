"""Measured joint speeds stay inside the URDF's velocity limits, not only the reference.

The limiter bounds the reference; tracking must not carry the arm past it. Two things did: the
reference asked for more acceleration than the saturated output could give (joint 1 lagged, and
the feed-forward, which assumed it followed, drove joint 2 through their coupling 11 % past its
limit), and the arm runs one step ahead of a ramping reference (the feed-forward gives the last
step's acceleration over the next period), which carried it 0.2 to 0.4 % past the limit at the
end of every ramp. Each test prints the peak ratio it measured.

Tolerances. Commanded in joint space, what is left is the model's mismatch with the simulator,
0.04 % at most over 40 random directions: RAMP_TOLERANCE = 0.1 % is a quarter of one period's
step at joint 2's 8 rad/s^2, so one step of lead fails it. Commanded in tool space near the
singularity, the Coriolis terms at full speed leave up to 0.13 %: TOLERANCE = 1 % there, what a
2 rad/s joint gains in 2.5 ms at 8 rad/s^2 (a lost period of tracking, or a lagging joint, fails
it: joint 2 reached 2.3 % past its limit under vx = 3 m/s before the fix).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stacks import start_up_stack

from velkin.controller.gains import Vector
from velkin.controller.reference_limits import EffortBudget, effort_limited
from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.collect import Collector
from velkin.scenarios.local_loop import control_loop
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.controller import Mode
from velkin.transport.rpc import call
from velkin.transport.session import open_session

LIMITS = np.array(default_kinematics().model.velocity_limits)
TOLERANCE = 0.01
RAMP_TOLERANCE = 0.001


def peak_ratios(states: list[sim.JointState]) -> np.ndarray:
    """max |qdot_i| / limit_i over the states, per joint."""
    speeds = np.abs([s.velocity for s in states])
    ratios: np.ndarray = speeds.max(axis=0) / LIMITS
    return ratios


def run_command(
    command: tuple[float, float, float], seconds: float = 2.5, mode: Mode = "joint_velocity"
) -> np.ndarray:
    """Peak speed ratios of a command from the usual start, in lockstep."""
    with control_loop() as loop:
        loop.core.set_command(mode, command, None)
        loop.run(seconds)
        return peak_ratios(loop.states)


def test_the_reproduction_both_revolute_joints_at_minus_2_rad_s() -> None:
    ratios = run_command((-2.0, -2.0, 0.0))
    print(f"\npeak |qdot| / limit: {ratios.round(5).tolist()} (joint 2 was 1.113 before the fix)")
    assert ratios.max() <= 1.0 + RAMP_TOLERANCE
    assert ratios[:2].min() >= 0.999, "and both joints do reach their limit"


@pytest.mark.parametrize(
    "command",
    [
        (2.0, 2.0, 0.0),
        (2.0, -2.0, 0.0),
        (-2.0, 2.0, 0.0),
        (2.0, 0.0, 0.0),
        (0.0, 2.0, 0.0),
        (0.0, 0.0, 10.0),  # joint 3 is held far below 10 m/s by its 2.1 m range
        (0.0, 0.0, -10.0),
        (2.0, 2.0, 10.0),
        (-2.0, -2.0, -10.0),
        (1000.0, -1000.0, 0.0),  # far over: scaled down to the limit, direction kept
    ],
)
def test_commands_at_the_limits_stay_within_them(command: tuple[float, float, float]) -> None:
    ratios = run_command(command)
    print(f"\n{command}: peak |qdot| / limit {ratios.round(5).tolist()}")
    assert ratios.max() <= 1.0 + RAMP_TOLERANCE


@pytest.mark.parametrize(
    ("mode", "command"),
    [
        ("end_effector_velocity", (0.0, -3.0, 0.0)),
        ("end_effector_velocity", (3.0, 0.0, 1.0)),
        ("end_effector_velocity", (-2.0, 2.0, -3.0)),  # into the singularity at full speed
        ("joint_position", (3.0, -2.0, 0.5)),
        ("joint_position", (-3.0, 3.0, 2.0)),
    ],
)
def test_tool_and_position_commands_at_the_limits_stay_within_them(
    mode: Mode, command: tuple[float, float, float]
) -> None:
    ratios = run_command(command, mode=mode)
    print(f"\n{mode} {command}: peak |qdot| / limit {ratios.round(5).tolist()}")
    assert ratios.max() <= 1.0 + TOLERANCE


@settings(max_examples=8, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda d: max(abs(x) for x in d) > 0.1
    )
)
def test_random_directions_scaled_to_the_limit_stay_within_it(direction: list[float]) -> None:
    scale = max(abs(d) / limit for d, limit in zip(direction, LIMITS, strict=True))
    command = tuple(d / scale for d in direction)
    ratios = run_command((command[0], command[1], command[2]), seconds=1.5)
    assert ratios.max() <= 1.0 + RAMP_TOLERANCE, f"{command}: {ratios.tolist()}"


def test_the_direction_of_a_scaled_command_is_kept() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (4.0, -1.0, 0.0), None)
        loop.run(1.5)
        reference = loop.references[-1].joint_velocity
    assert reference[0] == pytest.approx(2.0)
    assert reference[1] / reference[0] == pytest.approx(-0.25)


def affine_model(base: Vector, inertia: Vector) -> EffortBudget:
    """A model whose effort is base + inertia * acceleration, ceiling 10 on every joint."""

    def effort_for(acceleration: Vector) -> Vector:
        return tuple(b + m * a for b, m, a in zip(base, inertia, acceleration, strict=True))

    return EffortBudget(effort_for, (10.0, 10.0, 10.0))


def test_the_effort_limiter_shortens_the_step_to_what_the_ceiling_allows() -> None:
    budget = affine_model((2.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    limited = effort_limited((0.02, 0.01, 0.0), (0.0, 0.0, 0.0), 0.001, budget)
    # Joint 1 needs 2 + 20 = 22 for the whole step: 8 / 20 of it fits under 10.
    assert limited == pytest.approx((0.008, 0.004, 0.0))
    assert effort_limited((0.001, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001, budget) == (0.001, 0.0, 0.0)


def test_a_joint_over_its_ceiling_at_rest_does_not_freeze_the_reference() -> None:
    budget = affine_model((12.0, 0.0, 0.0), (1.0, 1.0, 1.0))  # Coriolis alone over the ceiling
    step = effort_limited((0.0, -0.01, 0.0), (0.0, 0.0, 0.0), 0.001, budget)
    assert step == pytest.approx((0.0, -0.01, 0.0)), "what it cannot help it does not hold back"
    limited = effort_limited((-0.005, -0.02, 0.0), (0.0, 0.0, 0.0), 0.001, budget)
    assert limited == pytest.approx((-0.0025, -0.01, 0.0)), "and the others keep their budgets"


def test_over_the_real_processes_no_joint_exceeds_its_limit(tmp_path: Path) -> None:
    stack, up = start_up_stack(tmp_path)
    ns = up.namespace
    with stack, open_session(up.options) as session:
        collector = Collector(session, ns)
        call(session, ns, control.STOP, control.StopRequest())
        reset = call(session, ns, sim.RESET, sim.ResetRequest(q=[0.0, math.pi / 2, 1.0]))
        call(
            session,
            ns,
            control.JOINT_VELOCITY,
            control.JointVelocityCommand(vq1=-2.0, vq2=-2.0, vq3=0.0),
        )
        assert reset.state is not None
        start = reset.state.sim_time_s
        collector.wait_for(lambda: collector.sim_time_s > start + 2.0, timeout_s=60)
        call(session, ns, control.STOP, control.StopRequest())
    ratios = peak_ratios([s for s in collector.states if s.sim_time_s > start])
    print(f"\nlockstep stack, (-2, -2, 0) rad/s: peak |qdot| / limit {ratios.round(5).tolist()}")
    assert ratios.max() <= 1.0 + RAMP_TOLERANCE
    assert ratios[:2].min() >= 0.999
