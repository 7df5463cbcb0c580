"""The joint-drive interface (velkin.schemas.sim.DriveCommand): the simulator applies the drives'
law at every physics step, follows the last reference while commands are late, holds the arm past
valid_s; the controller's drive commands give exactly the law's effort in lockstep."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import msgspec
import numpy as np
import pytest

from velkin.controller.drive import ACCELERATION_PERIODS, drive_gains
from velkin.controller.laws import build_core
from velkin.controller.profiles import (
    choose_profile,
    computed_torque_profile,
    original_profile,
    sized_for,
)
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas import sim
from velkin.sim.config import SimConfig
from velkin.sim.drive import DriveLaw
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator

KV_PER_S = 50.0


@pytest.mark.parametrize("robot", ["rrbot", "panda"])
def test_drive_commands_give_the_laws_effort_exactly_in_lockstep(robot: str) -> None:
    """The same run whether the controller sends drive commands or raw efforts."""
    model = RobotChoice(robot).model()
    base = choose_profile("auto", model)  # velkin's PID on rrbot, computed torque elsewhere
    runs = []
    for drive in (True, False):
        with control_loop(replace(base, drive=drive), model=model) as loop:
            if robot == "rrbot":
                loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
            else:
                loop.core.set_command(
                    "end_effector_velocity", (0.05, -0.05, 0.0), None, axes=("vx", "vy", "vz")
                )
            loop.run(1.0)
            kinds = {type(command) for command in loop.efforts}
            assert kinds == {sim.DriveCommand if drive else sim.EffortCommand}
            runs.append(np.array([s.position + s.velocity + s.effort for s in loop.states]))
    difference = float(np.abs(runs[0] - runs[1]).max())
    print(f"\n{robot}: drive commands against raw efforts, largest difference {difference:.2e}")
    assert difference < 1e-9


def test_the_original_profile_sends_raw_efforts() -> None:
    with control_loop(original_profile()) as loop:
        loop.run(0.05)
        assert all(isinstance(c, sim.EffortCommand) for c in loop.efforts)


def panda_simulator() -> tuple[Simulator, Physics, RigidBody]:
    """The panda's simulator on a realtime clock, its periods run by hand (simulator.period);
    the wall-clock watchdog out of the way, so that a slow machine cannot trip it."""
    choice = RobotChoice("panda")
    model = choice.model()
    physics, dynamics = Physics(model), RigidBody(model)
    config = SimConfig(clock="realtime", initial_q=choice.home(), hold_after_s=10.0)
    return Simulator(physics, config, lambda _: None), physics, dynamics


TOOL_VELOCITY = (0.1, -0.1, 0.05)  # m/s


@dataclass
class Gap:
    """What a gap in the commands did: the tool's largest speed error over it (mm/s), whether
    the arm was held by its end, and 0.2 s later."""

    error_mm_s: float
    held_at_end: bool
    held_later: bool
    speed_later: float  # the fastest joint, 0.2 s after the gap (rad/s or m/s)
    holds: int


def command_gap(*, drive: bool, gap_s: float) -> Gap:
    """The panda's tool moving at TOOL_VELOCITY under the computed-torque law for 0.5 s, then no
    command for gap_s, then 0.2 s more."""
    simulator, physics, dynamics = panda_simulator()
    model = physics.model
    kinematics = ChainKinematics(model)
    with physics, dynamics:
        profile = replace(sized_for(computed_torque_profile(), model), drive=drive)
        core = build_core(profile, model, dynamics)
        core.set_command("end_effector_velocity", TOOL_VELOCITY, None, axes=("vx", "vy", "vz"))
        for _ in range(500):
            command, _ = core.update(simulator.state)
            simulator.on_command(command)
            simulator.period()
        worst = 0.0
        for _ in range(round(gap_s / simulator.config.period_s)):
            simulator.period()
            state = simulator.state
            jacobian = kinematics.pose_and_jacobian(np.array(state.position))[1]
            twist = jacobian @ np.array(state.velocity)
            worst = max(worst, float(np.linalg.norm(twist[:3] - TOOL_VELOCITY)))
        held_at_end = simulator.state.held
        for _ in range(200):
            simulator.period()
        return Gap(
            error_mm_s=1e3 * worst,
            held_at_end=held_at_end,
            held_later=simulator.state.held,
            speed_later=float(np.abs(simulator.state.velocity).max()),
            holds=simulator.status().holds,
        )


def test_a_lost_command_leaves_the_arm_following_the_last_reference_then_held() -> None:
    """No command for 90 ms mid-motion: the drives go on following the last reference (a raw
    effort falls back to gravity alone); past valid_s (0.1 s) the arm is brought to rest."""
    drive, raw = command_gap(drive=True, gap_s=0.09), command_gap(drive=False, gap_s=0.09)
    print(
        f"\n90 ms without commands: tool speed error {drive.error_mm_s:.2f} mm/s under the "
        f"drives, {raw.error_mm_s:.2f} mm/s on the last raw effort"
    )
    assert not drive.held_at_end, "within valid_s: no hold"
    assert drive.error_mm_s < 5.0
    assert drive.error_mm_s < raw.error_mm_s
    assert drive.held_later, "past valid_s: held"
    assert drive.speed_later < 1e-3, "at rest"
    assert drive.holds == 1


def ramp_start(loop: Loop) -> sim.DriveCommand:
    """The first drive command after the tool is commanded at 0.05 m/s along y from rest."""
    loop.command_tool(0.0, 0.05, 0.0)
    command, _ = loop.core.update(loop.simulator.state)
    assert isinstance(command, sim.DriveCommand)
    return command


def joint_speeds_under(command: sim.DriveCommand, loop: Loop, seconds: float) -> list[float]:
    """Each period's largest joint speed while `command` stays the newest for `seconds` (the
    real physics, stepped as a realtime simulator steps it when no command comes)."""
    physics, start_s = loop.simulator.physics, loop.simulator.sim_time_s
    physics.apply(DriveLaw.of(command, start_s))
    speeds = []
    for period in range(round(seconds / physics.step_s)):
        physics.step(1, start_s + period * physics.step_s)
        speeds.append(float(np.max(np.abs(physics.state()[1]))))
    return speeds


@pytest.mark.parametrize("robot", ["rrbot", "panda"])
def test_a_late_command_accelerates_for_a_few_periods_alone(robot: str) -> None:
    """A drive command from the start of a ramp (the reference at the acceleration limit),
    left the newest for 90 ms, as 20 ms of delay and 10 % loss left one on a realtime stack:
    the arm accelerates for ACCELERATION_PERIODS periods and goes on at the velocity reached.
    Extrapolated at qdd_ref for the 90 ms, the same command ran rrbot's joint 1 to 0.36 rad/s
    (tests/stack/faults/test_hosts.py found it)."""
    model = RobotChoice(robot).model()
    profile = choose_profile("auto", model)
    with control_loop(profile, model=model) as loop:
        command = ramp_start(loop)
        assert command.qdd_ref is not None
        assert command.qdd_for_s == pytest.approx(
            ACCELERATION_PERIODS * loop.simulator.config.period_s
        )
        reached = np.abs(np.array(command.qd_ref) + np.array(command.qdd_ref) * command.qdd_for_s)
        limits = np.array(loop.core.limits.acceleration)
        assert np.max(np.abs(command.qdd_ref) / limits) == pytest.approx(1.0), "at the limit"
        bounded = joint_speeds_under(command, loop, 0.09)
    with control_loop(profile, model=model) as loop:
        old_law = msgspec.structs.replace(ramp_start(loop), qdd_for_s=None, tau_acc=None)
        extrapolated = joint_speeds_under(old_law, loop, 0.09)
    print(
        f"\n{robot}: 90 ms on one command from the start of a ramp: largest joint speed "
        f"{max(bounded):.4f} (its acceleration reached {np.max(reached):.4f}); extrapolated at "
        f"qdd_ref {max(extrapolated):.4f}"
    )
    assert max(bounded) <= 1.05 * np.max(reached), "no further acceleration"
    assert bounded[-1] == pytest.approx(np.max(reached), rel=0.1), "on at the reached velocity"
    assert max(extrapolated) > 5 * np.max(reached), "as the old law did: the fault was real"


def one_command(simulator: Simulator, dynamics: RigidBody) -> sim.DriveCommand:
    """A drive command holding the simulator's state: gravity fed forward, the gains of the
    computed-torque law's Kv."""
    state = simulator.state
    inertia = dynamics.joint_inertias(state.position)
    kp, kd = drive_gains(KV_PER_S * inertia, inertia)
    return sim.DriveCommand(
        seq=state.seq,
        stamp_ns=0,
        q_ref=list(state.position),
        qd_ref=[0.0] * len(state.position),
        tau_ff=list(dynamics.gravity(state.position)),
        kp=kp,
        kd=kd,
        valid_s=1.0,
    )


def test_drive_efforts_are_clipped_to_the_urdf_limits_and_bad_commands_are_refused() -> None:
    simulator, physics, dynamics = panda_simulator()
    with physics, dynamics:
        command = one_command(simulator, dynamics)
        wild = replace_fields(command, tau_ff=[1e5] * 7)
        simulator.on_drive(wild)
        simulator.period()
        assert simulator.state.effort == pytest.approx(physics.model.effort_limits)
        assert simulator.status().efforts_rejected == 0
        simulator.on_drive(replace_fields(command, kd=[1.0] * 6))
        simulator.on_drive(replace_fields(command, seq=simulator.state.seq + 5))
        assert simulator.status().efforts_rejected == 2
        assert simulator.status().drive_commands == 1, "neither replaced the command in force"


def replace_fields(command: sim.DriveCommand, **changes: object) -> sim.DriveCommand:
    return msgspec.structs.replace(command, **changes)


def test_a_law_moved_to_a_start_time_keeps_every_other_field() -> None:
    """DriveLaw.at (the simulator's, every period) is dataclasses.replace of start_s alone."""
    law = DriveLaw(
        tau_ff=(1.0, 2.0),
        kp=(3.0, 4.0),
        kd=(5.0, 6.0),
        q_ref=(7.0, 8.0),
        qd_ref=(9.0, 10.0),
        qdd_ref=(11.0, 12.0),
        start_s=13.0,
        qdd_for_s=14.0,
        tau_acc=(15.0, 16.0),
    )
    assert law.at(0.5) == replace(law, start_s=0.5)
    names = ["tau_ff", "kp", "kd", "q_ref", "qd_ref", "qdd_ref", "start_s", "qdd_for_s", "tau_acc"]
    assert [f.name for f in fields(DriveLaw)] == names, "a new field: DriveLaw.at must carry it"
