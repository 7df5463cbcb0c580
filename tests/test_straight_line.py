"""Tool modes follow the straight line they were told to, not only its speed: the real controller
core on the real simulator (in this process), Task 3's command with the pose gain and without,
and a new command starting its line where the tool is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from velkin.controller.profiles import original_profile, velkin_profile
from velkin.controller.tool_tracking import POSE_GAIN_PER_S
from velkin.robot.kinematics import default_kinematics
from velkin.stack.figures import distance_from_line
from velkin.stack.local_loop import Loop, control_loop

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
