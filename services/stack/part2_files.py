"""Part 2's files: the response every 0.01 s as a CSV (the assignment's text file), and a plot of
each joint's reference against its actual position."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from velkin.robot.model import RobotModel
from velkin.viewing.plot_style import Marks, draw_marks, legend_beside, reference_over_actual

Array = NDArray[np.float64]
SAMPLE_S = 0.01  # the assignment's sampling of the response


def reference_at(t: Array, commanded: list[tuple[float, list[float]]], first: list[float]) -> Array:
    """The reference in force at each time (M, N): `first` before the first command."""
    out = np.tile(np.array(first, dtype=float), (len(t), 1))
    for at, reference in commanded:
        out[t >= at - 1e-9] = reference
    return out


def _unit(model: RobotModel, k: int) -> str:
    return "m" if model.joints[k].type == "prismatic" else "rad"


def sampled(t: Array, q: Array) -> tuple[Array, Array]:
    """The states every SAMPLE_S of simulation time from the first: (times, positions)."""
    grid = np.arange(t[0], t[-1] + 1e-9, SAMPLE_S)
    index = np.clip(np.searchsorted(t, grid - 1e-9), 0, len(t) - 1)
    return t[index], q[index]


def write_csv(
    path: Path, model: RobotModel, t: Array, q: Array, commanded: list[tuple[float, list[float]]]
) -> Path:
    """time_s, then per joint its reference and its actual position (rad or m)."""
    times, positions = sampled(t, q)
    reference = reference_at(times, commanded, q[0].tolist())
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        header = ["time_s"]
        for k, name in enumerate(model.joint_names):
            header += [f"{name}_reference_{_unit(model, k)}", f"{name}_{_unit(model, k)}"]
        writer.writerow(header)
        for i, time_s in enumerate(times):
            row = [f"{time_s - times[0]:.3f}"]
            for k in range(len(model.joints)):
                row += [repr(float(reference[i, k])), repr(float(positions[i, k]))]
            writer.writerow(row)
    return path


def plot_positions(
    path: Path, model: RobotModel, t: Array, q: Array, commanded: list[tuple[float, list[float]]]
) -> Path:
    """A panel per joint: the reference (dashed) over the actual position."""
    reference = reference_at(t, commanded, q[0].tolist())
    count = len(model.joints)
    figure, axes = plt.subplots(
        count, 1, figsize=(11, 2.6 * count), sharex=True, squeeze=False, layout="constrained"
    )
    figure.suptitle("Joint positions: reference (dashed) against actual")
    marks = Marks(commands=[(at, "joint_position") for at, _ in commanded])
    for k, axis in enumerate(axes[:, 0]):
        reference_over_actual(axis, (t, reference[:, k]), (t, q[:, k]), k)
        axis.set_ylabel(f"{model.joint_names[k]} ({_unit(model, k)})")
        draw_marks(axis, marks)
        axis.grid(True, alpha=0.3)
        legend_beside(axis)
    axes[-1, 0].set_xlabel("simulation time (s)")
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
