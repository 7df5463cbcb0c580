"""`velkin plot FILE.mcap --output-dir DIR`: PNG figures of a recorded run, for any arm.

joint_velocities.png  reference against actual, one panel per joint (the original's Figure 6)
tool_velocity.png     reference against actual tool velocity (Figure 7): vx, vy, vz, and wx, wy,
                      wz too when the controller gave an angular reference
tracking_error.png    actual minus reference: the tool's (mm/s, mrad/s) and each joint's, revolute
                      (mrad/s) and prismatic (mm/s) joints in panels of their own
efforts.png           what each joint was given
manipulability.png    the controller's manipulability measure of each period
limiters.png          which limiters were active, and the share of a tool command followed

Every panel marks each command the controller took on (dotted), each reset of the simulation
(red) and, when a scenario gives them, the windows its RMS figures were taken over (green). The
time axis is simulation time, as in the Rerun view. velkin.viewing.plot_style draws the panels.

The arm is the one --robot/--base/--tool choose, else the one the recording was made of (its
metadata keeps the simulator's robot flags), else rrbot; a recording whose metadata
names other joints is refused, and joint states of another chain are left out. The tool's actual
velocity is J(q) qdot of each joint state.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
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
from velkin.schemas.controller import LIMITERS, ControllerReference, limiter_kind
from velkin.viewing.colours import actual_rgb, unit
from velkin.viewing.plot_style import (
    Marks,
    at_least_span,
    draw_marks,
    legend_beside,
    marks_of,
    reference_over_actual,
    series,
)
from velkin.viewing.recorded import (
    check_recorded_robot,
    recorded_choice,
    reference_of_chain,
    state_of_chain,
)

log = logging.getLogger("velkin.plot")
Array = NDArray[np.float64]
#: Least spans of a panel's y axis, in the panel's units: a still series shows as a flat line.
VELOCITY_SPAN = 0.01  # m/s, rad/s
ERROR_SPAN = 0.01  # mm/s, mrad/s
EFFORT_SPAN = 0.1  # N, N m
MANIPULABILITY_SPAN = 1e-3
LIMITER_COLOUR = unit(actual_rgb(4))
TOOL_LABELS = [f"v{a} (m/s)" for a in "xyz"] + [f"w{a} (rad/s)" for a in "xyz"]


def _vectors(vectors: list[list[float] | None]) -> Array:
    """(M, 3) rows, NaN where a vector is missing (outside tool modes: a gap in the line)."""
    return np.array([v if v is not None else [np.nan] * 3 for v in vectors]).reshape(-1, 3)


def _series(run: Run, model: RobotModel) -> dict[str, Array]:
    states = [s for s in run.states if state_of_chain(s, model)]
    references = [r for r in run.references if reference_of_chain(r, model)]
    dof = len(model.joints)
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    jacobian = ChainKinematics(model).jacobian(q)
    return {
        "t": np.array([s.sim_time_s for s in states]),
        "qdot": qdot,
        "effort": np.array([s.effort for s in states]),
        "tool": np.einsum("mij,mj->mi", jacobian, qdot),
        "ref_t": np.array([r.sim_time_s for r in references]),
        "ref_qdot": np.array([r.joint_velocity for r in references]).reshape(-1, dof),
        "ref_tool": np.concatenate(
            [
                _vectors([r.end_effector_velocity for r in references]),
                _vectors([r.end_effector_angular_velocity for r in references]),
            ],
            axis=1,
        ),
        "manipulability": np.array([r.manipulability for r in references]),
        "scale": np.array([np.nan if r.scale is None else r.scale for r in references]),
        "limiters": _limiter_rows(references),
    }


def _limiter_rows(references: list[ControllerReference]) -> Array:
    """(M, len(LIMITERS)): 1 where a limiter of that kind was active (for any joint), else 0."""
    rows = [[limiter_kind(n) for n in r.limiters] for r in references]
    return np.array([[float(kind in row) for kind in LIMITERS] for row in rows]).reshape(
        -1, len(LIMITERS)
    )


def _figure(rows: int, title: str) -> tuple[Figure, list[Axes]]:
    figure, axes = plt.subplots(
        rows, 1, figsize=(11, 2.6 * rows), sharex=True, squeeze=False, layout="constrained"
    )
    figure.suptitle(title)
    return figure, list(axes[:, 0])


def _finish(axes: list[Axes], marks: Marks, span: float) -> None:
    """Marks, least span, grid and legend on every panel; the time axis named once."""
    axes[-1].set_xlabel("simulation time (s)")
    for i, axis in enumerate(axes):
        draw_marks(axis, marks, name_commands=i == 0)
        at_least_span(axis, span)
        axis.grid(True, alpha=0.3)
        legend_beside(axis)


def _reference_against_actual(
    data: dict[str, Array], name: str, labels: list[str], title: str, marks: Marks
) -> Figure:
    """One panel per label: the reference (`ref_<name>`) over the actual (`<name>`)."""
    figure, axes = _figure(len(labels), title)
    for i, axis in enumerate(axes):
        reference_over_actual(
            axis, (data["ref_t"], data[f"ref_{name}"][:, i]), (data["t"], data[name][:, i]), i
        )
        axis.set_ylabel(labels[i])
    _finish(axes, marks, VELOCITY_SPAN)
    return figure


def _tracking_error(data: dict[str, Array], model: RobotModel, rows: int, marks: Marks) -> Figure:
    """Actual minus reference at the states: the tool's first `rows` rows of vx..wz, then the
    joints, revolute and prismatic apart (each panel in one unit)."""
    tool = [(i, f"v{'xyz'[i]}" if i < 3 else f"w{'xyz'[i - 3]}") for i in range(rows)]
    panels = [
        ("tool (mm/s)", "tool", [(i, n) for i, n in tool if i < 3]),
        ("tool (mrad/s)", "tool", [(i, n) for i, n in tool if i >= 3]),
        *(
            (unit, "qdot", [(i, j.name) for i, j in enumerate(model.joints) if j.type in types])
            for unit, types in (
                ("joints (mrad/s)", ("revolute", "continuous")),
                ("joints (mm/s)", ("prismatic",)),
            )
        ),
    ]
    panels = [panel for panel in panels if panel[2]]
    figure, axes = _figure(len(panels), "Tracking error: actual - reference")
    for axis, (label, name, members) in zip(axes, panels, strict=True):
        for i, member in members:
            reference = np.interp(data["t"], data["ref_t"], data[f"ref_{name}"][:, i])
            series(axis, data["t"], 1e3 * (data[name][:, i] - reference), i, member)
        axis.set_ylabel(label)
    _finish(axes, marks, ERROR_SPAN)
    return figure


def _efforts(data: dict[str, Array], model: RobotModel, marks: Marks) -> Figure:
    figure, axes = _figure(len(model.joints), "Efforts")
    for i, (axis, joint) in enumerate(zip(axes, model.joints, strict=True)):
        series(axis, data["t"], data["effort"][:, i], i)
        axis.set_ylabel(f"{joint.name} ({'N' if joint.type == 'prismatic' else 'N m'})")
    _finish(axes, marks, EFFORT_SPAN)
    return figure


def _manipulability(data: dict[str, Array], marks: Marks) -> Figure:
    figure, axes = _figure(1, "Manipulability (the controller's, each period)")
    series(axes[0], data["ref_t"], data["manipulability"], 0)
    axes[0].set_ylabel("manipulability")
    _finish(axes, marks, MANIPULABILITY_SPAN)
    return figure


def _limiters(data: dict[str, Array], marks: Marks) -> Figure:
    """A band per limiter kind where it was active; the share of a tool command followed."""
    figure, axes = _figure(2, "Limiters")
    for k, _kind in enumerate(LIMITERS):
        active = data["limiters"][:, k] > 0
        axes[0].fill_between(
            data["ref_t"], k - 0.4, k + 0.4, where=active, step="post", color=LIMITER_COLOUR
        )
    axes[0].set_yticks(range(len(LIMITERS)), list(LIMITERS))
    axes[0].set_ylim(-0.6, len(LIMITERS) - 0.4)
    axes[0].set_ylabel("active")
    axes[0].set_xlim(data["ref_t"][0], data["ref_t"][-1])
    series(axes[1], data["ref_t"], data["scale"], 0)
    axes[1].set_ylabel("share of the tool\ncommand followed")
    axes[1].set_ylim(-0.05, 1.05)
    _finish(axes, marks, 0.0)
    return figure


def figures(
    run: Run,
    model: RobotModel | None = None,
    *,
    windows: Sequence[tuple[float, float]] = (),
) -> dict[str, Figure]:
    """The figures of a run of `model` (rrbot unless given), by file name; `windows` are the
    RMS windows (simulation seconds) a scenario measured over."""
    model = model or load_robot()
    if not any(state_of_chain(s, model) for s in run.states):
        raise ValueError(f"the recording holds no joint states of {model.name}'s chain to plot")
    if not any(reference_of_chain(r, model) for r in run.references):
        raise ValueError(f"the recording holds no controller references of {model.name}'s chain")
    data = _series(run, model)
    marks = marks_of(
        [s for s in run.states if state_of_chain(s, model)],
        [r for r in run.references if reference_of_chain(r, model)],
        windows,
    )
    units = ["m/s" if j.type == "prismatic" else "rad/s" for j in model.joints]
    rows = 6 if bool(np.isfinite(data["ref_tool"][:, 3:]).any()) else 3
    return {
        "joint_velocities.png": _reference_against_actual(
            data,
            "qdot",
            [f"{j} ({u})" for j, u in zip(model.joint_names, units, strict=True)],
            "Joint velocities: reference (dashed) against actual",
            marks,
        ),
        "tool_velocity.png": _reference_against_actual(
            data,
            "tool",
            TOOL_LABELS[:rows],
            "Tool velocity: reference (dashed) against actual",
            marks,
        ),
        "tracking_error.png": _tracking_error(data, model, rows, marks),
        "efforts.png": _efforts(data, model, marks),
        "manipulability.png": _manipulability(data, marks),
        "limiters.png": _limiters(data, marks),
    }


def plot_run(
    run: Run,
    output_dir: Path,
    *,
    model: RobotModel | None = None,
    windows: Sequence[tuple[float, float]] = (),
) -> list[Path]:
    """Write the figures of a run (velkin.viewing.plot.figures) as PNGs; their paths."""
    drawn = figures(run, model, windows=windows)
    output_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, figure in drawn.items():
        figure.savefig(output_dir / name, dpi=110)
        plt.close(figure)
        written.append(output_dir / name)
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
