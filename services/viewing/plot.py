"""`velkin plot FILE.mcap --output-dir DIR`: PNG figures of a recorded run.

joint_velocities.png  reference against actual, one panel per joint (the original's Figure 6)
tool_velocity.png     reference against actual end-effector velocity (Figure 7)
tracking_error.png    the tool's velocity error and each joint's velocity error
efforts.png           what each joint was given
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
from velkin.recording.mcap_io import Run, load_run
from velkin.robot.kinematics import default_kinematics

log = logging.getLogger("velkin.plot")
UNITS = ("rad/s", "rad/s", "m/s")


def _series(run: Run) -> dict[str, NDArray[np.float64]]:
    kinematics = default_kinematics()
    states, references = run.states, run.references
    t0 = states[0].sim_time_s
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    reference_time = np.array([r.sim_time_s for r in references]) - t0
    tool_reference = np.array(
        [
            r.end_effector_velocity if r.end_effector_velocity is not None else [np.nan] * 3
            for r in references
        ]
    )
    return {
        "t": np.array([s.sim_time_s for s in states]) - t0,
        "qdot": qdot,
        "effort": np.array([s.effort for s in states]),
        "tool": kinematics.forward_velocity(q, qdot)[:, :3],
        "ref_t": reference_time,
        "ref_qdot": np.array([r.joint_velocity for r in references]).reshape(-1, 3),
        "ref_tool": tool_reference.reshape(-1, 3),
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
    data: dict[str, NDArray[np.float64]], series: str, labels: list[str], title: str, path: Path
) -> Path:
    """One panel per component: the reference (`ref_<series>`) over the actual (`<series>`)."""
    figure, axes = _figure(len(labels), title)
    for i, axis in enumerate(axes):
        axis.plot(data["ref_t"], data[f"ref_{series}"][:, i], label="reference", linewidth=1.5)
        axis.plot(data["t"], data[series][:, i], label="actual", linewidth=0.8)
        axis.set_ylabel(labels[i])
        axis.legend(loc="upper right")
    return _save(figure, axes, path)


def plot_run(run: Run, output_dir: Path) -> list[Path]:
    """Write the four figures; their paths."""
    if not run.states:
        raise ValueError("the recording holds no joint states to plot")
    output_dir.mkdir(parents=True, exist_ok=True)
    data = _series(run)
    names = default_kinematics().model.joint_names
    written = []

    written.append(
        _reference_against_actual(
            data,
            "qdot",
            [f"{name} ({unit})" for name, unit in zip(names, UNITS, strict=True)],
            "Joint velocities: reference against actual",
            output_dir / "joint_velocities.png",
        )
    )
    written.append(
        _reference_against_actual(
            data,
            "tool",
            [f"v{axis} (m/s)" for axis in "xyz"],
            "Tool velocity: reference against actual",
            output_dir / "tool_velocity.png",
        )
    )

    figure, axes = _figure(2, "Tracking error")
    reference_at_states = np.array(
        [np.interp(data["t"], data["ref_t"], data["ref_tool"][:, i]) for i in range(3)]
    ).T
    for i in range(3):
        axes[0].plot(
            data["t"], 1e3 * (data["tool"][:, i] - reference_at_states[:, i]), label=f"v{'xyz'[i]}"
        )
        joint_reference = np.interp(data["t"], data["ref_t"], data["ref_qdot"][:, i])
        axes[1].plot(data["t"], data["qdot"][:, i] - joint_reference, label=names[i])
    axes[0].set_ylabel("tool (mm/s)")
    axes[1].set_ylabel("joints (rad/s, m/s)")
    for axis in axes:
        axis.legend(loc="upper right")
    written.append(_save(figure, axes, output_dir / "tracking_error.png"))

    figure, axes = _figure(3, "Efforts")
    for i, axis in enumerate(axes):
        axis.plot(data["t"], data["effort"][:, i], linewidth=0.8)
        axis.set_ylabel(f"{names[i]} ({'N' if i == 2 else 'N m'})")
    written.append(_save(figure, axes, output_dir / "efforts.png"))
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file of a run")
    parser.add_argument("--output-dir", type=Path, required=True, help="where the PNG files go")


def main(args: argparse.Namespace) -> int:
    setup_logging("plot")
    if not args.recording.is_file():
        raise FileNotFoundError(f"{args.recording} does not exist")
    for path in plot_run(load_run(args.recording), args.output_dir):
        log.info("wrote %s", path)
    return 0
