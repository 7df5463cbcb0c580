"""`velkin plot FILE.mcap --output-dir DIR`: PNG figures of a recorded run, for any arm.

joint_velocities.png  reference against actual, one panel per joint (the original's Figure 6)
tool_velocity.png     reference against actual tool velocity (Figure 7): vx, vy, vz, and wx, wy,
                      wz too when the controller gave an angular reference
tracking_error.png    the tool's velocity error and each joint's velocity error
efforts.png           what each joint was given

The arm is the one --robot/--base/--tool choose, else the one the recording was made of (its
metadata keeps the simulator's robot flags), else rrbot; a recording whose metadata
names other joints is refused, and joint states of another chain are left out. The tool's actual
velocity is J(q) qdot of each joint state.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from velkin.process import setup_logging
from velkin.recording.mcap_io import Run, load_run, run_metadata
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel, load_robot
from velkin.robot.selection import add_robot_arguments, robot_choice, robot_given
from velkin.viewing.recorded import (
    check_recorded_robot,
    recorded_choice,
    reference_of_chain,
    state_of_chain,
)

log = logging.getLogger("velkin.plot")
Array = NDArray[np.float64]


def _vectors(vectors: list[list[float] | None]) -> Array:
    """(M, 3) rows, NaN where a vector is missing (outside tool modes: a gap in the line)."""
    return np.array([v if v is not None else [np.nan] * 3 for v in vectors]).reshape(-1, 3)


def _series(run: Run, model: RobotModel) -> dict[str, Array]:
    states = [s for s in run.states if state_of_chain(s, model)]
    references = [r for r in run.references if reference_of_chain(r, model)]
    dof = len(model.joints)
    t0 = states[0].sim_time_s
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    jacobian = ChainKinematics(model).jacobian(q)
    return {
        "t": np.array([s.sim_time_s for s in states]) - t0,
        "qdot": qdot,
        "effort": np.array([s.effort for s in states]),
        "tool": np.einsum("mij,mj->mi", jacobian, qdot),
        "ref_t": np.array([r.sim_time_s for r in references]) - t0,
        "ref_qdot": np.array([r.joint_velocity for r in references]).reshape(-1, dof),
        "ref_tool": np.concatenate(
            [
                _vectors([r.end_effector_velocity for r in references]),
                _vectors([r.end_effector_angular_velocity for r in references]),
            ],
            axis=1,
        ),
    }


def _figure(rows: int, title: str) -> tuple[Figure, list[Axes]]:
    figure, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), sharex=True, squeeze=False)
    figure.suptitle(title)
    return figure, list(axes[:, 0])


def _save(figure: Figure, axes: list[Axes], path: Path) -> Path:
    axes[-1].set_xlabel("simulation time (s)")
    for axis in axes:
        axis.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _reference_against_actual(
    data: dict[str, Array], series: str, labels: list[str], title: str, path: Path
) -> Path:
    """One panel per label: the reference (`ref_<series>`) over the actual (`<series>`)."""
    figure, axes = _figure(len(labels), title)
    for i, axis in enumerate(axes):
        axis.plot(data["ref_t"], data[f"ref_{series}"][:, i], label="reference", linewidth=1.5)
        axis.plot(data["t"], data[series][:, i], label="actual", linewidth=0.8)
        axis.set_ylabel(labels[i])
        axis.legend(loc="upper right")
    return _save(figure, axes, path)


def _tracking_error(data: dict[str, Array], names: list[str], rows: int, path: Path) -> Path:
    """The tool's error (its first `rows` rows of vx..wz) and each joint's, at the states."""
    figure, axes = _figure(2 + (rows > 3), "Tracking error")
    for i in range(rows):
        reference = np.interp(data["t"], data["ref_t"], data["ref_tool"][:, i])
        axis, label = (axes[0], f"v{'xyz'[i]}") if i < 3 else (axes[2], f"w{'xyz'[i - 3]}")
        axis.plot(data["t"], 1e3 * (data["tool"][:, i] - reference), label=label)
    for i, name in enumerate(names):
        reference = np.interp(data["t"], data["ref_t"], data["ref_qdot"][:, i])
        axes[1].plot(data["t"], data["qdot"][:, i] - reference, label=name)
    axes[0].set_ylabel("tool (mm/s)")
    axes[1].set_ylabel("joints (rad/s, m/s)")
    if rows > 3:
        axes[2].set_ylabel("tool (mrad/s)")
    for axis in axes:
        axis.legend(loc="upper right")
    return _save(figure, axes, path)


def plot_run(run: Run, output_dir: Path, *, model: RobotModel | None = None) -> list[Path]:
    """Write the four figures of a run of `model` (rrbot unless given); their paths."""
    model = model or load_robot()
    if not any(state_of_chain(s, model) for s in run.states):
        raise ValueError(f"the recording holds no joint states of {model.name}'s chain to plot")
    output_dir.mkdir(parents=True, exist_ok=True)
    data = _series(run, model)
    names = model.joint_names
    prismatic = [j.type == "prismatic" for j in model.joints]
    angular = bool(np.isfinite(data["ref_tool"][:, 3:]).any())
    tool_rows = 6 if angular else 3
    tool_labels = [f"v{a} (m/s)" for a in "xyz"] + [f"w{a} (rad/s)" for a in "xyz"]
    written = [
        _reference_against_actual(
            data,
            "qdot",
            [f"{n} ({'m/s' if p else 'rad/s'})" for n, p in zip(names, prismatic, strict=True)],
            "Joint velocities: reference against actual",
            output_dir / "joint_velocities.png",
        ),
        _reference_against_actual(
            data,
            "tool",
            tool_labels[:tool_rows],
            "Tool velocity: reference against actual",
            output_dir / "tool_velocity.png",
        ),
        _tracking_error(data, names, tool_rows, output_dir / "tracking_error.png"),
    ]
    figure, axes = _figure(len(names), "Efforts")
    for i, axis in enumerate(axes):
        axis.plot(data["t"], data["effort"][:, i], linewidth=0.8)
        axis.set_ylabel(f"{names[i]} ({'N' if prismatic[i] else 'N m'})")
    written.append(_save(figure, axes, output_dir / "efforts.png"))
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file of a run")
    parser.add_argument("--output-dir", type=Path, required=True, help="where the PNG files go")
    add_robot_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("plot")
    if not args.recording.is_file():
        raise FileNotFoundError(f"{args.recording} does not exist")
    given = robot_choice(args) if robot_given(args) else None
    model = recorded_choice(run_metadata(args.recording), given).model()
    run = load_run(args.recording)
    check_recorded_robot(run, model)
    for path in plot_run(run, args.output_dir, model=model):
        log.info("wrote %s", path)
    return 0
