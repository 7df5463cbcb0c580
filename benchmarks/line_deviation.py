"""How far Task 3's tool strays from its commanded line, and why: the real simulator and the PID
core in one process (velkin.scenarios.local_loop), in lockstep, for a sweep of pose gains.

    python benchmarks/line_deviation.py [--gains K ...] [--seconds S]

For each line gain K (1/s; 10 is the velkin profile's default, 0 none): the largest and RMS
distance (mm) of the tool from the line through where it was at the command (vy = 0.2 m/s from
rest), when the largest came, and the largest after the first 0.5 s, over --seconds (3.2: Task
3's window, from the command to the slowdown near full stretch). Then, without the gain, what
the start does: each joint's velocity against its reference, in per cent, at 8 ms and 40 ms
into the acceleration ramp (the PID once pushed them 3.7 and 4.9 % ahead, unequally), and the
tool's lateral velocity (mm/s), measured against the reference's own. Last, any arm: each of
--arms under computed torque, its tool at 0.1 m/s along +y from its home holding its
orientation for 2 s, with the Jacobian taken halfway through each period (velkin's) and, beside
it in the same run, at its start.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from velkin.controller.profiles import computed_torque_profile, sized_for, velkin_profile
from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.scenarios.task3_figures import distance_from_line

K = default_kinematics()
VELOCITY = (0.0, 0.2, 0.0)
REST_S = 0.5


def run(gain_per_s: float, seconds: float) -> tuple[Loop, int, int]:
    """The loop after Task 3's command, and where the command's states and references begin."""
    with control_loop(replace(velkin_profile(), pose_gain_per_s=gain_per_s)) as loop:
        loop.run(REST_S)
        states, references = len(loop.states), len(loop.references)
        loop.core.set_command("end_effector_velocity", VELOCITY, None)
        loop.run(seconds)
    return loop, states, references


def off_the_line_mm(loop: Loop, since: int) -> np.ndarray:
    q = np.array([s.position for s in loop.states[since - 1 :]])
    positions = K.forward_position(q)[0]
    return 1e3 * distance_from_line(positions, positions[0], VELOCITY)


def start(loop: Loop, states: int, references: int) -> None:
    """The ramp from rest: each joint's lead on its reference, the tool's lateral velocity."""
    for step in (8, 40):
        state, reference = loop.states[states + step], loop.references[references + step]
        lead = [
            f"{100 * (v / r - 1):+.1f} %"
            for v, r in zip(state.velocity, reference.joint_velocity, strict=True)
            if abs(r) > 1e-9
        ]
        actual = K.forward_velocity(state.position, state.velocity)[:3]
        wanted = K.forward_velocity(state.position, reference.joint_velocity)[:3]
        print(
            f"  {step} ms into the ramp: joints ahead of their reference by {', '.join(lead)}; "
            f"tool vx {1e3 * actual[0]:+.3f} mm/s (the reference's own {1e3 * wanted[0]:+.3f})"
        )


def any_arm(robot: str, *, midway: bool) -> np.ndarray:
    """The distance (mm) of `robot`'s tool from its line at 0.1 m/s under computed torque."""
    model = load_model(robot)
    profile = replace(sized_for(computed_torque_profile(), model), invert_midway=midway)
    with control_loop(profile, model=model) as loop:
        loop.run(0.3)
        since = len(loop.states)
        twist, axes = (0.0, 0.1, 0.0, 0.0, 0.0, 0.0), ("vx", "vy", "vz", "wx", "wy", "wz")
        loop.core.set_command("end_effector_velocity", twist, None, axes=axes)
        loop.run(2.0)
    q = np.array([s.position for s in loop.states[since - 1 :]])
    positions = ChainKinematics(model).tool_pose(q)[:, :3, 3]
    return 1e3 * distance_from_line(positions, positions[0], (0.0, 0.1, 0.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", type=float, nargs="+", default=[0.0, 10.0, 20.0, 40.0])
    parser.add_argument("--seconds", type=float, default=3.2)
    parser.add_argument("--arms", nargs="*", default=["panda", "xarm6"])
    args = parser.parse_args()
    print("line gain (1/s)  max (mm)  at (ms)  RMS (mm)  max after 0.5 s (mm)")
    for gain in args.gains:
        loop, states, _ = run(gain, args.seconds)
        distance = off_the_line_mm(loop, states)
        print(
            f"{gain:15.1f}  {distance.max():8.4f}  {int(np.argmax(distance)):7d}  "
            f"{np.sqrt(np.mean(distance**2)):8.4f}  {distance[500:].max():20.4f}"
        )
    print("the start, without the gain:")
    start(*run(0.0, 0.1))
    for robot in args.arms:
        halfway, at_start = any_arm(robot, midway=True), any_arm(robot, midway=False)
        print(
            f"{robot}, computed torque, 0.1 m/s for 2 s: max {halfway.max():.5f} mm "
            f"(Jacobian where the period starts: {at_start.max():.5f} mm)"
        )


if __name__ == "__main__":
    main()
