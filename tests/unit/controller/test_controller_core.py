"""The controller's period on the real simulator, in this process: modes, switches, safety."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from velkin.controller.pid import PidCore
from velkin.controller.profiles import original_profile, velkin_profile
from velkin.controller.reference_limits import STOP_MANIPULABILITY
from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.local_loop import control_loop
from velkin.schemas.controller import SINGULARITY

K = default_kinematics()


def tool_velocity(state_position: list[float], state_velocity: list[float]) -> np.ndarray:
    return K.forward_velocity(state_position, state_velocity)[:3]


def test_joint_velocity_mode_tracks_and_stop_brings_the_arm_to_rest() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.2, -0.1, 0.05), None)
        loop.run(1.0)
        assert loop.simulator.state.velocity == pytest.approx([0.2, -0.1, 0.05], abs=1e-4)
        loop.core.set_command("stop", (0.0, 0.0, 0.0), None)
        loop.run(0.5)
        assert max(abs(v) for v in loop.simulator.state.velocity) < 1e-4
        q3 = loop.simulator.state.position[2]
        loop.run(1.0)
        assert loop.simulator.state.position[2] == pytest.approx(q3, abs=1e-6), (
            "held against gravity"
        )


def test_end_effector_mode_gets_its_joint_velocities_from_the_kinematics_every_period() -> None:
    with control_loop() as loop:
        loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
        loop.run(1.0)
        state = loop.simulator.state
        assert tool_velocity(state.position, state.velocity) == pytest.approx(
            [0.0, 0.2, 0.0], abs=1e-4
        )
        assert len(loop.references) == 1000
        assert all(r.end_effector_velocity is not None for r in loop.references), "each inverted"


def test_switching_between_equivalent_commands_is_bumpless() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.1, 0.1, 0.0), None)
        loop.run(1.0)
        state = loop.simulator.state
        before = loop.states[-1].effort  # what the last period applied
        equivalent = tool_velocity(state.position, [0.1, 0.1, 0.0])
        loop.core.set_command("end_effector_velocity", tuple(equivalent), None)
        loop.run(0.002)
        jump = np.abs(np.array(loop.states[-2].effort) - before).max()
        assert jump < 0.05, f"the effort jumped by {jump} N m on a mode switch"
        reference_jump = np.abs(
            np.array(loop.references[-2].joint_velocity) - [0.1, 0.1, 0.0]
        ).max()
        assert reference_jump < 1e-3


def test_a_command_change_moves_the_reference_by_at_most_one_acceleration_step() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (1.0, 0.0, 0.0), None)
        loop.run(0.05)
        steps = np.diff([r.joint_velocity[0] for r in loop.references])
        assert steps.max() <= 4.0 * 0.001 + 1e-12
        assert "acceleration_limit" in loop.references[-1].limiters


def test_a_command_with_timeout_brings_the_arm_to_rest_when_not_renewed() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.3, 0.0, 0.0), 0.2)
        loop.run(0.15)
        assert loop.simulator.state.velocity[0] > 0.2
        loop.run(0.5)
        assert abs(loop.simulator.state.velocity[0]) < 1e-4
        last = loop.core.last_reference
        assert last is not None
        assert "timeout_s = 0.2" in str(last.halted_because)


def test_an_inversion_that_fails_halts_the_tool_mode_and_counts_it() -> None:
    """The exact inverse at full stretch (sin q2 = 0) has no answer: the arm is brought to rest,
    the reason said and counted, and a joint command moves it out again."""
    with control_loop(
        replace(velkin_profile(), inverse_method="exact"), initial_q=(0.0, 0.0, 1.0)
    ) as loop:
        loop.core.set_command("end_effector_velocity", (0.0, 0.1, 0.0), None)
        loop.run(0.5)
        assert max(abs(v) for v in loop.simulator.state.velocity) < 1e-4
        last = loop.core.last_reference
        assert last is not None
        assert str(last.halted_because).startswith("kinematics: ")
        assert "singular" in str(last.halted_because)
        assert loop.core.statistics.kinematics_failures == 500
        loop.core.set_command("joint_velocity", (0.0, 0.3, 0.0), None)
        loop.run(0.5)
        assert loop.simulator.state.velocity[1] == pytest.approx(0.3, abs=1e-3)


def test_joint_position_mode_goes_there_and_stays() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_position", (0.5, 1.0, 1.5), None)
        loop.run(4.0)
        assert loop.simulator.state.position == pytest.approx([0.5, 1.0, 1.5], abs=1e-3)


def test_joint3_stops_short_of_its_upper_limit() -> None:
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.0, 0.0, 0.5), None)
        loop.run(3.0)
        q3 = loop.simulator.state.position[2]
        assert 2.09 < q3 < 2.1
        assert "position_limit" in loop.references[-1].limiters


def test_toward_full_stretch_the_arm_slows_and_comes_to_rest_before_the_hard_threshold() -> None:
    with control_loop() as loop:
        loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
        loop.run(6.0)
        speeds = np.abs([s.velocity for s in loop.states])
        assert np.all(speeds <= np.array(K.model.velocity_limits))
        assert max(speeds[-1]) < 5e-3
        manipulability = K.manipulability([s.position for s in loop.states])
        assert isinstance(loop.core, PidCore)
        assert manipulability.min() >= STOP_MANIPULABILITY
        assert SINGULARITY in loop.references[-1].limiters
        loop.core.set_command("end_effector_velocity", (0.0, -0.2, 0.0), None)
        loop.run(1.0)
        assert K.manipulability(loop.simulator.state.position) > 0.2, "and can always leave it"


def test_the_original_profile_runs_at_100_hz_and_sags() -> None:
    with control_loop(original_profile()) as loop:
        loop.run(2.0)
        assert len(loop.references) == 200
        assert loop.simulator.state.position[2] < 0.01, "no gravity term: joint 3 falls to its stop"
        assert loop.states[-1].effort[2] == pytest.approx(9.8), "and is held there with 9.8 N"


@pytest.mark.parametrize(
    ("rate_hz", "half_period_s"),
    [(1000.0, 0.0005), (500.0, 0.001), (2000.0, 0.0005)],  # the states come every 1 ms
)
def test_tool_modes_invert_halfway_through_the_period_the_reference_is_for(
    rate_hz: float, half_period_s: float
) -> None:
    """Half the control period, or half the states' own period where they come less often (a
    reference lasts until the next state); the original inverted where the arm is."""
    with control_loop(replace(velkin_profile(), rate_hz=rate_hz)) as loop:
        loop.core.set_command("joint_velocity", (0.3, -0.2, 0.1), None)
        loop.run(0.2)
        state = loop.simulator.state
        expected = np.add(state.position, half_period_s * np.array(state.velocity))
        assert loop.core.midway(state) == pytest.approx(expected, abs=1e-15)
        assert np.linalg.norm(np.subtract(expected, state.position)) > 1e-5
    with control_loop(original_profile()) as loop:
        loop.core.set_command("joint_velocity", (0.3, -0.2, 0.1), None)
        loop.run(0.2)
        state = loop.simulator.state
        assert loop.core.midway(state) == state.position
