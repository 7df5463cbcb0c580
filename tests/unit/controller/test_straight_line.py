"""Tool modes follow the straight line they were told to, not only its speed: the real controller
core on the real simulator (in this process), Task 3's command with the pose gain and without,
and a new command starting its line where the tool is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from velkin.controller.profiles import POSE_GAIN_PER_S, original_profile, velkin_profile
from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.scenarios.task3_figures import distance_from_line

K = default_kinematics()


def off_the_line_mm(loop: Loop, since: int, velocity: tuple[float, float, float]) -> np.ndarray:
    """Each state's distance (mm) from the line through the tool at state `since`."""
    q = np.array([s.position for s in loop.states[since:]])
    positions = K.forward_position(q)[0]
    return 1e3 * distance_from_line(positions, positions[0], velocity)


def task3(pose_gain_per_s: float) -> np.ndarray:
    with control_loop(replace(velkin_profile(), pose_gain_per_s=pose_gain_per_s)) as loop:
        loop.run(0.5)
        since = len(loop.states)
        loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
        loop.run(2.0)  # short of full stretch, where the singularity slows it down
        return off_the_line_mm(loop, since - 1, (0.0, 0.2, 0.0))


def test_the_tool_keeps_to_its_line_with_the_pose_gain_and_strays_without() -> None:
    """Within 1 um (the start's ramp) and 0.15 um at the end with the gain; without it, what
    the velocity alone leaves stays and grows, 2 to 3 um (nothing takes it back)."""
    kept, strayed = task3(POSE_GAIN_PER_S), task3(0.0)
    assert velkin_profile().pose_gain_per_s == POSE_GAIN_PER_S
    assert original_profile().pose_gain_per_s == 0  # the original followed the speed alone
    assert kept.max() < 0.003  # issue 13's target is 0.01 mm
    assert np.sqrt(np.mean(kept**2)) < 0.001
    assert kept[-500:].max() < 0.001
    assert strayed[-500:].min() > 5 * kept[-500:].max()  # without, nothing takes it back


def test_a_new_command_starts_its_line_where_the_tool_is() -> None:
    with control_loop(replace(velkin_profile(), pose_gain_per_s=POSE_GAIN_PER_S)) as loop:
        loop.run(0.2)
        loop.core.set_command("end_effector_velocity", (0.0, 0.1, 0.0), None)
        loop.run(0.6)
        since = len(loop.states)
        loop.core.set_command("end_effector_velocity", (0.1, 0.0, 0.0), None)
        loop.run(0.8)
        second = off_the_line_mm(loop, since - 1, (0.1, 0.0, 0.0))
    assert second[-200:].max() < 0.01  # on the new line, once the turn is taken back


@pytest.mark.parametrize("every", [3, 7])
def test_skipped_states_do_not_shake_the_tool_off_its_line(every: int) -> None:
    """Every 3rd (7th) period runs without a control update, as when a loaded host's controller
    misses a state: the drives follow the last command meanwhile. The line's point moves on by
    the time since the last update; moved on by the period just begun, a skipped state read as
    a jump along the line, and the tool strayed 7 mm (1 mm)."""
    with control_loop(velkin_profile()) as loop:
        # the unanswered periods are the simulator's own (its realtime path): its wall-clock
        # hold must not fall on them when this process stalls (a loaded machine held the arm
        # 0.1 s after the last command came, and the tool strayed 1 mm for it)
        loop.simulator.config = replace(loop.simulator.config, hold_after_s=3600.0)
        loop.run(0.5)
        since = len(loop.states)
        loop.core.set_command("end_effector_velocity", (0.0, 0.2, 0.0), None)
        for k in range(2000):
            if k % every == every - 1:
                loop.simulator.period()  # a period under the command in force, unanswered
            else:
                loop.run(0.001)
        strayed = off_the_line_mm(loop, since - 1, (0.0, 0.2, 0.0))
    assert loop.core.statistics.states_received < len(loop.states) - 250
    assert strayed.max() < 0.1  # 0.03 to 0.04 mm
    assert strayed[500:].max() < 0.02  # 0.006 to 0.008 mm
