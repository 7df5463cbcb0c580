"""Jerk limits (velkin.controller.jerk_limits): under `--jerk-limits`, the reference's jerk (its
joint velocities' second difference over a period squared) never exceeds them, through tool
twists from rest, a reversal that turns, a joint jog, a joint position goal and a stop; every
command is still reached, the tool and the joints never faster than commanded, and a joint jogged
into its limit stops short of it within the same jerk. The real law cores on pybullet's physics,
in lockstep, in this process; the tool's speed from Pinocchio's Jacobian and pybullet's measured
joint velocities, each command's from its own values."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest

from velkin.controller.profiles import choose_profile
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas.controller import JERK_LIMIT, limiter_kind

JERK = 50.0  # rad/s^3 or m/s^3, every joint: well below what the acceleration limits alone give
SEGMENT_S = 0.6  # each command held this long: a ramp under JERK settles within it
TOOL = ((0.0, 0.05, 0.0), (0.0, -0.05, 0.02))  # from rest, then back and up (a turn of 158 deg)


def jerk_of(loop: Loop) -> np.ndarray:
    """The reference's jerk each update (rad/s^3), from its joint velocities."""
    velocity = np.array([r.joint_velocity for r in loop.references])
    dt_s = loop.simulator.config.period_s
    return np.diff(velocity, 2, axis=0) / dt_s**2


class Run(NamedTuple):
    loop: Loop
    segments: list[slice]  # each command's updates
    goal: list[float]  # the joint position goal's


def run_sequence(robot: str, jerk: float | None) -> Run:
    """The commands in turn, each SEGMENT_S (the goal three times that): the two tool twists,
    a jog of the last joint, a goal 0.1 rad or m back from where the jog left it, a stop."""
    model = RobotChoice(robot).model()
    profile = choose_profile("auto", model)
    if jerk is not None:
        profile = dataclasses.replace(profile, jerk_limits=(jerk,))
    count, segments, goal = len(model.joints), [], []
    with control_loop(profile, model=model) as loop:
        jog = [0.0] * (count - 1) + [0.2]

        def to_goal() -> None:
            goal.extend(loop.states[-1].position)
            goal[-1] -= 0.1
            loop.core.set_command("joint_position", goal, None)

        commands: list[tuple[Callable[[], object], float]] = [
            (lambda: loop.command_tool(*TOOL[0]), SEGMENT_S),
            (lambda: loop.command_tool(*TOOL[1]), SEGMENT_S),
            (lambda: loop.core.set_command("joint_velocity", jog, None), SEGMENT_S),
            (to_goal, 3 * SEGMENT_S),
            (lambda: loop.core.set_command("stop", [0.0] * count, None), SEGMENT_S),
        ]
        for give, seconds in commands:
            start = len(loop.references)
            give()
            loop.run(seconds)
            segments.append(slice(start, len(loop.references)))
    return Run(loop, segments, goal)


@pytest.fixture(scope="module", params=["rrbot", "panda"])
def runs(request: pytest.FixtureRequest) -> tuple[str, Run, Run]:
    """Each arm's sequence under JERK, and without jerk limits."""
    robot = request.param
    return robot, run_sequence(robot, JERK), run_sequence(robot, None)


def test_the_references_jerk_never_exceeds_the_limit(runs: tuple[str, Run, Run]) -> None:
    robot, limited, free = runs
    worst = float(np.abs(jerk_of(limited.loop)).max())
    without = float(np.abs(jerk_of(free.loop)).max())
    names = {limiter_kind(n) for r in limited.loop.references for n in r.limiters}
    print(f"\n{robot}: the reference's jerk at most {worst:.3f} (limit {JERK}); {without:.0f} "
          f"without jerk limits; limiters {sorted(names)}")  # fmt: skip
    assert worst <= JERK * (1.0 + 1e-6)
    assert without > 20 * JERK, "the acceleration limits alone step the acceleration"
    assert JERK_LIMIT in names
    assert "collision" not in names


def test_every_command_is_reached_under_jerk_limits(runs: tuple[str, Run, Run]) -> None:
    robot, (loop, segments, goal), _ = runs
    body = RigidBody(RobotChoice(robot).model())
    references = loop.references
    for twist, segment in zip(TOOL, segments[:2], strict=True):
        last = references[segment.stop - 1]
        assert last.end_effector_velocity is not None
        assert np.allclose(last.end_effector_velocity, twist, atol=1e-4), last
    jogged = references[segments[2].stop - 1].joint_velocity
    assert jogged[-1] == pytest.approx(0.2, abs=1e-9)
    assert np.allclose(jogged[:-1], 0.0, atol=1e-9)
    reached = loop.states[segments[3].stop - 1].position
    assert reached[-1] == pytest.approx(goal[-1], abs=2e-3)
    stopped = loop.states[segments[4].stop - 1]
    assert np.abs(references[segments[4].stop - 1].joint_velocity).max() < 1e-9
    tool = body.jacobian(np.array(stopped.position))[:3] @ stopped.velocity
    assert float(np.linalg.norm(tool)) < 1e-4


def test_the_tool_and_the_joints_are_never_faster_than_commanded(
    runs: tuple[str, Run, Run],
) -> None:
    """Under jerk limits, from rest and through the reversal (the tool's target moves as the
    tool does while the ramp shapes it). The acceleration limits' ramp from rest too, and the
    PID's reversal (its line waits for a tool behind it); in its reversal the computed-torque
    law takes the turn's deviation back to the line (tests/support/any_arm_figures.py), a few
    per cent faster for a moment (printed)."""
    robot, limited, free = runs
    body = RigidBody(RobotChoice(robot).model())
    for name, run in (("jerk-limited", limited), ("acceleration-limited", free)):
        shares = []
        for twist, segment in zip(TOOL, run.segments[:2], strict=True):
            fastest = max(
                float(np.linalg.norm(body.jacobian(np.array(s.position))[:3] @ s.velocity))
                for s in run.loop.states[segment]
            )
            shares.append(fastest / float(np.linalg.norm(twist)))
        print(f"\n{robot}, {name}: the tool at most {shares[0]:.4f} x its command from rest, "
              f"{shares[1]:.4f} x through the reversal")  # fmt: skip
        assert shares[0] <= 1.01
        if name == "jerk-limited" or robot == "rrbot":
            assert shares[1] <= 1.01
        jog = max(abs(s.velocity[-1]) for s in run.loop.states[run.segments[2]])
        assert jog <= 0.2 * 1.001


def test_a_joint_jogged_into_its_limit_stops_short_within_the_jerk_limit() -> None:
    model = RobotChoice("panda").model()
    profile = dataclasses.replace(choose_profile("auto", model), jerk_limits=(JERK,))
    with control_loop(profile, model=model) as loop:  # joint 4 toward its upper limit, 0
        loop.core.set_command("joint_velocity", [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], None)
        loop.run(3.0)
    reached, margin = max(s.position[3] for s in loop.states), loop.core.limits.position_margin
    speed = loop.states[-1].velocity[3]
    print(f"\njoint 4 at most {-reached * 1e3:.3f} mrad short of its limit (margin "
          f"{margin * 1e3:g}), at {speed * 1e3:.2f} mrad/s at the end")  # fmt: skip
    assert -margin - 0.5e-3 <= reached <= -margin  # it eases onto the margin, never past
    assert float(np.abs(jerk_of(loop)).max()) <= JERK * (1.0 + 1e-6)
    assert 0.0 <= loop.states[-1].velocity[3] < 5e-3
