"""Two runs of the same inputs side by side (`velkin resim --profile ...`): the scenario's table of
figures for each, and overlay plots (the reference of run A, the actual of A and of B).

The figures are those of the scenario the recording's controller ran: Task 3's for a PID profile
on rrbot (the first tool-velocity command's RMS error, joint 3's deviation, ...), the arm
scenario's for computed torque; each measured from the last reset on, as the scenario does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import itertools

import matplotlib.pyplot as plt
import numpy as np

from velkin.recording.mcap_io import Run, load_run
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.arm_figures import ARM_SEGMENTS, arm_figures
from velkin.stack.figures import ScenarioConfig, columns, task3_figures
from velkin.stack.part2 import step_figures
from velkin.viewing.colours import actual_rgb, reference_rgb, unit
from velkin.viewing.recorded import recorded_choice


def since_last_reset(run: Run) -> tuple[list[sim.JointState], list[control.ControllerReference]]:
    """The states of the run's last epoch, and the references that answer them."""
    states = sorted(run.states, key=lambda s: s.seq)
    last = [s for s in states if s.epoch == states[-1].epoch]
    first = last[0].seq
    return last, [r for r in sorted(run.references, key=lambda r: r.seq) if r.seq >= first]


def position_steps(
    states: list[sim.JointState], references: list[control.ControllerReference], model: RobotModel
) -> list[tuple[str, str]]:
    """Part 2's figures (velkin.stack.part2): each joint-position command's most-moved joint."""
    t = np.array([s.sim_time_s for s in states])
    q = np.array([s.position for s in states])
    taken = [
        (after.sim_time_s, after.command)
        for before, after in itertools.pairwise(references)
        if after.mode == "joint_position" and after.command_id != before.command_id
    ]
    rows = []
    for i, (at, target) in enumerate(taken):
        end = taken[i + 1][0] if i + 1 < len(taken) else float(t[-1])
        start = q[np.searchsorted(t, at)]
        k = int(np.argmax(np.abs(np.array(target) - start)))
        _, rise, overshoot, settling, steady = step_figures(t, q[:, k], at, end, target[k])
        unit = "mm" if model.joints[k].type == "prismatic" else "mrad"
        rows.append(
            (
                f"step {i + 1}: {model.joint_names[k]} rise / overshoot / settling / error",
                f"{rise:.3f} s / {overshoot:.2f} % / {settling:.3f} s / {steady * 1e3:.4f} {unit}",
            )
        )
    return rows


def _table(run: Run, model: RobotModel) -> list[tuple[str, str]]:
    """The scenario's figures of one run, as (name, value) rows: Part 2's where it commanded
    joint positions, else Task 3's or the arm scenario's."""
    states, references = since_last_reset(run)
    profile = run.metadata.get("profile", "?")
    law = msgspec_law(run)
    if any(r.mode == "joint_position" for r in references) and not any(
        r.mode == "end_effector_velocity" for r in references
    ):
        return [("profile", profile), *position_steps(states, references, model)]
    if law == "computed_torque":
        figures: Any = arm_figures(
            states,
            references,
            model=model,
            profile=profile,
            settle_s=0.1,
            names=[s.name for s in ARM_SEGMENTS],
        )
    else:
        tool = next((r for r in references if r.mode == "end_effector_velocity"), None)
        if tool is None:
            return [("figures", "no tool-velocity command to measure")]
        vx, vy, vz = tool.command[:3]
        config = ScenarioConfig(velocity=(vx, vy, vz))
        figures = task3_figures(states, references, config=config, profile=profile)
    rows: list[tuple[str, str]] = figures.rows()
    return rows


def msgspec_law(run: Run) -> str:
    """The recorded controller's law (pid, computed_torque), from its gains."""
    import msgspec

    return str(msgspec.json.decode(run.metadata.get("gains", "{}")).get("law", "pid"))


def overlay(a: Run, b: Run, model: RobotModel, path: Path) -> Path:
    """Joint and tool velocities: run A's reference, A's actual and B's actual, a panel each."""
    runs = [since_last_reset(a), since_last_reset(b)]
    kinematics = ChainKinematics(model)
    rows = [*model.joint_names, "tool vx", "tool vy", "tool vz"]
    figure, axes = plt.subplots(
        len(rows), 1, figsize=(11, 2.2 * len(rows)), sharex=True, layout="constrained"
    )
    figure.suptitle(
        f"{a.metadata.get('profile', 'A')} (A) against {b.metadata.get('profile', 'B')} (B)"
    )
    for label, (states, references), colour in (("A", runs[0], 0), ("B", runs[1], 3)):
        t = np.array([s.sim_time_s for s in states])
        q, qdot = np.array([s.position for s in states]), np.array([s.velocity for s in states])
        values = np.hstack([qdot, np.einsum("mij,mj->mi", kinematics.jacobian(q), qdot)[:, :3]])
        for i, axis in enumerate(axes):
            axis.plot(t, values[:, i], color=unit(actual_rgb(colour)), linewidth=1.0, label=label)
        if label == "A":
            tr = np.array([r.sim_time_s for r in references])
            ref = np.array([r.joint_velocity for r in references])
            for i, axis in enumerate(axes[: len(model.joints)]):
                axis.plot(
                    tr, ref[:, i], color=unit(reference_rgb(0)), linestyle="--", linewidth=2.0,
                    label="reference (A)", zorder=3,
                )  # fmt: skip
    for axis, row in zip(axes, rows, strict=True):
        axis.set_ylabel(row)
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("simulation time (s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def side_by_side(recording_a: Path, recording_b: Path, output_dir: Path) -> str:
    """Both runs' figures in two columns, and where the overlay plot went."""
    a, b = load_run(recording_a), load_run(recording_b)
    rows_a = _table(a, recorded_choice(a.metadata, None).model())
    rows_b = _table(b, recorded_choice(b.metadata, None).model())
    table = columns(["A (recorded)", "B (re-run)"], [rows_a, rows_b])
    plot = overlay(a, b, recorded_choice(a.metadata, None).model(), output_dir / "overlay.png")
    return "\n".join([table, "", f"overlay plot: {plot}"])
