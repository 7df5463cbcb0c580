"""Never faster than commanded at a ramp's end: a drive command from any update of a ramp, left the
newest while the next is late (a loop's latency, a freeze, a cut link), carries the arm to the
commanded speed and no further. The drives' acceleration lasts until the reference reaches the
ramp's target (velkin.controller.period.CoreBase._ramp_duration), and within the physics step in
which it ends only for the share of it that it lasts (velkin.sim.drive.DriveLaw.effort). Under the
old rule, four control periods of acceleration whatever the target, the same commands ran the
tool to 57-62 mm/s where 50 was commanded. Judged by the tool's speed from Pinocchio's Jacobian
and pybullet's measured joint velocities."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from velkin.controller.drive import ACCELERATION_PERIODS
from velkin.controller.profiles import choose_profile
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import control_loop
from velkin.schemas import sim
from velkin.sim.config import SimConfig
from velkin.sim.drive import DriveLaw

SPEED = 0.05  # m/s along y, from rest
HELD_S = 0.02  # how long each command stays the newest: a loop late by 20 periods


def ramp_commands(robot: str, updates: int) -> list[tuple[list[float], sim.DriveCommand]]:
    """The state and drive command of each of the first `updates` periods from rest, the tool
    commanded at SPEED (in lockstep: each command applies for one period)."""
    model = RobotChoice(robot).model()
    commands = []
    with control_loop(choose_profile("auto", model), model=model) as loop:
        loop.command_tool(0.0, SPEED, 0.0)
        for _ in range(updates):
            state = loop.simulator.state
            command, _ = loop.core.update(state)
            assert isinstance(command, sim.DriveCommand)
            commands.append((state.position, command))
            loop.simulator.on_command(command)
    return commands


def reference_speed(body: RigidBody, q: list[float], command: sim.DriveCommand) -> float:
    """The tool speed the drives' reference reaches under the command held (at q's Jacobian):
    the velocity where its acceleration ends."""
    assert command.qdd_ref is not None
    assert command.qdd_for_s is not None
    reached = np.array(command.qd_ref) + np.array(command.qdd_ref) * command.qdd_for_s
    return float(np.linalg.norm((body.jacobian(np.array(q)) @ reached)[:3]))


def with_old_rule(command: sim.DriveCommand, period_s: float) -> sim.DriveCommand:
    """The same command under the rule before: the acceleration for four control periods."""
    return msgspec.structs.replace(command, qdd_for_s=ACCELERATION_PERIODS * period_s)


def held_speed(robot: str, update: int, *, old_rule: bool) -> float:
    """The tool's fastest measured speed while update's command stays the newest for HELD_S."""
    model = RobotChoice(robot).model()
    body = RigidBody(model)
    with control_loop(choose_profile("auto", model), model=model) as loop:
        loop.command_tool(0.0, SPEED, 0.0)
        simulator = loop.simulator
        for _ in range(update):
            command, _ = loop.core.update(simulator.state)
            simulator.on_command(command)
        command, _ = loop.core.update(simulator.state)
        assert isinstance(command, sim.DriveCommand)
        if old_rule:
            command = with_old_rule(command, simulator.config.period_s)
        physics, start_s, fastest = simulator.physics, simulator.sim_time_s, 0.0
        physics.apply(DriveLaw.of(command, start_s))
        for step in range(round(HELD_S / physics.step_s)):
            physics.step(1, start_s + step * physics.step_s)
            q, qdot = physics.state()[:2]
            twist = body.jacobian(np.array(q)) @ np.array(qdot)
            fastest = max(fastest, float(np.linalg.norm(twist[:3])))
        return fastest


@pytest.mark.parametrize("robot", ["rrbot", "panda"])
def test_a_ramps_commands_held_never_take_the_tool_past_its_command(robot: str) -> None:
    body = RigidBody(RobotChoice(robot).model())
    commands = ramp_commands(robot, 40)
    period_s = SimConfig.period_s  # control_loop's simulator's
    now = [reference_speed(body, q, c) for q, c in commands]
    before = [reference_speed(body, q, with_old_rule(c, period_s)) for q, c in commands]
    worst = int(np.argmax(before))
    print(
        f"\n{robot}: the drives' reference under a held command reaches at most "
        f"{max(now) * 1e3:.3f} mm/s (the old rule {max(before) * 1e3:.2f}, at update {worst})"
    )
    assert max(now) <= SPEED * 1.0001, "the reference stops at the commanded speed"
    assert max(before) > SPEED * 1.1, "the old rule ran past it: the fault was real"
    # the arm itself, on pybullet's physics, held on the worst command and the one before it
    for update in (worst - 1, worst):
        measured, old = (
            held_speed(robot, update, old_rule=False),
            held_speed(robot, update, old_rule=True),
        )
        print(f"update {update}: measured {measured * 1e3:.3f} mm/s, old rule {old * 1e3:.2f}")
        assert measured <= SPEED * 1.001, f"update {update}: {measured * 1e3:.3f} mm/s"
        assert old > SPEED * 1.05
