"""The figures of an arm scenario run (any arm), from the messages it published: a pure function
that the scenario, the demo and the tests share.

The run: from rest at the home configuration, a sequence of tool twists (world frame, all six
rows named), each for a few seconds, then stop. Measured, from the joint states (the tool twist is
J(q) qdot of the measured state):
- linear and angular RMS error of the tool twist against the command, over each segment from
  `settle_s` after the controller took the command on (the reference ramps at the acceleration
  limits before that) to the next command;
- orientation and position drift: how far the measured tool pose strays from the pose the
  commands integrate to, each period advanced by the share of the command the controller
  followed (the reference's `scale`; 1 once a ramp is over), so that the acceleration ramps are
  not counted as drift: the largest over the whole run, and (position) at its end. A sharp turn
  under the acceleration limits takes the tool off its path for a moment; the controller then
  takes that back, which shows as the largest drift and not at the end;
- the smallest distance of any joint from a position limit, and which joint;
- how the run ended: at rest or not, and the limiters active at the end.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from velkin.controller.tool_tracking import axis_angle_rotation
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.inverse_position import rotation_vector
from velkin.robot.model import RobotModel
from velkin.scenarios.tables import columns
from velkin.schemas import controller as control
from velkin.schemas import sim

Array = NDArray[np.float64]
TOOL_MODE = "end_effector_velocity"


@dataclass(frozen=True)
class Segment:
    """One commanded twist (world frame: vx, vy, vz m/s, wx, wy, wz rad/s) and how long."""

    name: str
    twist: tuple[float, float, float, float, float, float]
    duration_s: float


#: The issue's scenario: +y, then -z, holding the orientation; then a turn about z in place.
ARM_SEGMENTS = (
    Segment("+y 0.05 m/s", (0.0, 0.05, 0.0, 0.0, 0.0, 0.0), 2.0),
    Segment("-z 0.05 m/s", (0.0, 0.0, -0.05, 0.0, 0.0, 0.0), 2.0),
    Segment("wz 0.3 rad/s", (0.0, 0.0, 0.0, 0.0, 0.0, 0.3), 2.0),
)


@dataclass(frozen=True)
class SegmentFigures:
    name: str
    window_s: tuple[float, float]  # simulation time
    linear_rms_mm_s: float
    angular_rms_mrad_s: float


@dataclass(frozen=True)
class ArmFigures:
    """What an arm scenario run measured."""

    robot: str
    joints: list[str]
    profile: str
    home: list[float]
    segments: list[SegmentFigures]
    linear_rms_mm_s: float  # over every segment's window
    angular_rms_mrad_s: float
    orientation_drift_mrad: float
    position_drift_mm: float  # the largest over the run (a sharp turn leaves some, taken back)
    final_position_drift_mm: float  # at the end of the last command
    min_limit_margin: float  # rad or m
    min_limit_margin_joint: str
    min_scale: float  # the least share of a command the controller followed, after the ramps
    came_to_rest: bool
    final_limiters: list[str]
    states: int
    limiters_seen: list[str] = field(default_factory=list)

    def rms_windows_s(self) -> list[tuple[float, float]]:
        """Each segment's RMS window, in simulation seconds (for the plots)."""
        return [segment.window_s for segment in self.segments]

    def table(self) -> str:
        """The figures as aligned lines."""
        return columns([], [self.rows()])

    def rows(self) -> list[tuple[str, str]]:
        """The figures as (name, value) rows, in the table's order."""
        return [
            ("robot (profile)", f"{self.robot} ({self.profile}), {len(self.joints)} joints"),
            *(
                (
                    f"  {s.name}: linear / angular RMS",
                    f"{s.linear_rms_mm_s:.4f} mm/s, {s.angular_rms_mrad_s:.4f} mrad/s",
                )
                for s in self.segments
            ),
            ("linear RMS error (mm/s)", f"{self.linear_rms_mm_s:.4f}"),
            ("angular RMS error (mrad/s)", f"{self.angular_rms_mrad_s:.4f}"),
            ("orientation drift (mrad)", f"{self.orientation_drift_mrad:.4f}"),
            (
                "position drift (mm): largest / at the end",
                f"{self.position_drift_mm:.4f} / {self.final_position_drift_mm:.4f}",
            ),
            (
                "smallest joint-limit margin",
                f"{self.min_limit_margin:.4f} ({self.min_limit_margin_joint})",
            ),
            ("least share of a command followed", f"{self.min_scale:.4f}"),
            ("came to rest / final limiters", f"{self.came_to_rest} {self.final_limiters}"),
            ("joint states", str(self.states)),
        ]


def _rms(values: Array) -> float:
    return float(np.sqrt(np.mean(np.sum(values**2, axis=1)))) if values.size else float("nan")


def _command_starts(references: list[control.ControllerReference]) -> list[tuple[float, Array]]:
    """(sim time, 6-row world twist) of each tool command as the controller took it on."""
    starts: list[tuple[float, Array]] = []
    for reference in references:
        if reference.mode != TOOL_MODE or len(reference.command) != 6:
            continue
        twist = np.array(reference.command)
        if not starts or not np.array_equal(starts[-1][1], twist):
            starts.append((reference.sim_time_s, twist))
    return starts


def _drift(
    kinematics: ChainKinematics,
    states: list[sim.JointState],
    references: list[control.ControllerReference],
) -> tuple[float, float, float]:
    """The largest orientation (rad) and position (m) drift from the followed commands'
    integral over the run, and the position drift at its end (m)."""
    tool = [r for r in references if r.mode == TOOL_MODE and len(r.command) == 6]
    if not tool:
        return 0.0, 0.0, 0.0
    by_time = {s.sim_time_s: s for s in states}
    first = by_time.get(tool[0].sim_time_s, states[0])
    pose = kinematics.tool_pose(np.array(first.position))
    position, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
    worst_angle, worst_distance, distance = 0.0, 0.0, 0.0
    for this, after in itertools.pairwise(tool):
        dt = after.sim_time_s - this.sim_time_s
        twist = (this.scale if this.scale is not None else 1.0) * np.array(this.command)
        position = position + twist[:3] * dt
        rotation = axis_angle_rotation(twist[3:] * dt) @ rotation
        state = by_time.get(after.sim_time_s)
        if state is None:
            continue
        measured = kinematics.tool_pose(np.array(state.position))
        angle = float(np.linalg.norm(rotation_vector((rotation @ measured[:3, :3].T)[None])[0]))
        distance = float(np.linalg.norm(position - measured[:3, 3]))
        worst_angle, worst_distance = max(worst_angle, angle), max(worst_distance, distance)
    return worst_angle, worst_distance, distance


def _segments(
    states: list[sim.JointState],
    references: list[control.ControllerReference],
    twist: Array,
    settle_s: float,
    names: list[str],
) -> tuple[list[SegmentFigures], Array, list[tuple[float, float]]]:
    """Each segment's figures, every settled error (M, 6), and the settled windows."""
    t = np.array([s.sim_time_s for s in states])
    starts = _command_starts(references)
    last = starts[-1][0] if starts else t[-1]
    stops = [r.sim_time_s for r in references if r.mode != TOOL_MODE and r.sim_time_s > last]
    ends = [start for start, _ in starts[1:]] + [min(stops, default=float(t[-1]))]
    segments, errors, windows = [], [], []
    for (start, command), end, name in zip(starts, ends, names, strict=False):
        window = (t >= start + settle_s) & (t < end)
        error = twist[window] - command
        errors.append(error)
        windows.append((start + settle_s, end))
        segments.append(
            SegmentFigures(name, windows[-1], _rms(error[:, :3]) * 1e3, _rms(error[:, 3:]) * 1e3)
        )
    return segments, np.concatenate(errors) if errors else np.zeros((0, 6)), windows


def arm_figures(
    states: list[sim.JointState],
    references: list[control.ControllerReference],
    *,
    model: RobotModel,
    profile: str,
    settle_s: float,
    names: list[str],
    status: control.StatusReply | None = None,
    rest_speed: float = 1e-3,
) -> ArmFigures:
    """The figures of a run (see the module's docstring)."""
    kinematics = ChainKinematics(model)
    q, qdot = np.array([s.position for s in states]), np.array([s.velocity for s in states])
    twist = np.einsum("mij,mj->mi", kinematics.jacobian(q), qdot)
    segments, every, windows = _segments(states, references, twist, settle_s, names)
    angle, distance, final = _drift(kinematics, states, references)
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    margins = np.minimum(q - lower, upper - q).min(axis=0)
    worst = int(np.argmin(margins))
    settled = [
        r.scale
        for r in references
        if r.scale is not None and any(a <= r.sim_time_s < b for a, b in windows)
    ]
    seen = sorted({name for r in references for name in r.limiters})
    return ArmFigures(
        robot=model.name,
        joints=model.joint_names,
        profile=profile,
        home=q[0].tolist(),
        segments=segments,
        linear_rms_mm_s=_rms(every[:, :3]) * 1e3,
        angular_rms_mrad_s=_rms(every[:, 3:]) * 1e3,
        orientation_drift_mrad=angle * 1e3,
        position_drift_mm=distance * 1e3,
        final_position_drift_mm=final * 1e3,
        min_limit_margin=float(margins[worst]),
        min_limit_margin_joint=model.joint_names[worst],
        min_scale=min(settled, default=1.0),
        came_to_rest=bool(np.all(np.abs(qdot[-1]) < rest_speed)),
        final_limiters=list(status.limiters if status else references[-1].limiters),
        states=len(states),
        limiters_seen=seen,
    )
