"""velkin's Rerun view: what a run looks like on a Rerun timeline, logged in columns.

The same code serves the live viewer and the offline conversion of a recording: both hand it
batches of decoded messages. Timelines: `sim_time` (simulation time) and `wall_time`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from velkin.robot.kinematics import Kinematics, default_kinematics
from velkin.robot.model import urdf_path
from velkin.schemas.controller import LIMITERS, ControllerReference
from velkin.schemas.sim import JointState
from velkin.schemas.trace import ServiceCall

APPLICATION_ID = "velkin"
AXES = ("x", "y", "z")
PATH_STEP_S = 0.01
PATH_POINTS = 3000
TEXT_CHARS = 120  # of each request and reply in the text log


def blueprint(robot: str) -> rrb.Blueprint:
    """The first view worth having: the arm, and reference against actual beside it."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="arm",
                    origin="/",
                    contents=["/**", "- /plots/**", "- /services/**"],
                    overrides={f"/{robot}/collision_geometries": rrb.EntityBehavior(visible=False)},
                ),
                rrb.TextLogView(name="service calls", origin="/services"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    name="joint velocity: reference vs actual (Fig. 6)",
                    origin="/plots/joint_velocity",
                ),
                rrb.TimeSeriesView(
                    name="tool velocity: reference vs actual (Fig. 7)",
                    origin="/plots/tool_velocity",
                ),
                rrb.TimeSeriesView(name="effort", origin="/plots/effort"),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name="manipulability", origin="/plots/manipulability"),
                    rrb.TimeSeriesView(name="active limiters", origin="/plots/limiters"),
                ),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def _times(
    messages: Sequence[JointState | ControllerReference | ServiceCall],
) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(
            "wall_time", timestamp=np.array([m.stamp_ns for m in messages], dtype="datetime64[ns]")
        ),
    ]


def _sim_times(messages: Sequence[JointState | ControllerReference]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("sim_time", duration=[m.sim_time_s for m in messages]),
        *_times(messages),
    ]


class RerunLogger:
    """Logs velkin's messages to one RecordingStream, in batches, from one thread."""

    def __init__(self, recording: rr.RecordingStream, kinematics: Kinematics | None = None) -> None:
        self.recording = recording
        self.kinematics = kinematics or default_kinematics()
        self.tree = rr.urdf.UrdfTree.from_file_path(str(urdf_path()))
        self.joints = [j for j in self.tree.joints() if j.joint_type != "fixed"]
        self._path: list[list[float]] = []
        self._next_path_s = -float("inf")
        self.states_logged = self.references_logged = self.calls_logged = 0

    def log_static(self) -> None:
        """The arm from its URDF, the tool's frames, the series' names and the blueprint."""
        self.recording.send_blueprint(blueprint(self.tree.name))
        self.tree.log_urdf_to_recording(self.recording)
        root = self.tree.root_link().name
        for entity in ("world/tool_path", "world/commanded_velocity"):
            self.recording.log(entity, rr.CoordinateFrame(root), static=True)
        joints = self.kinematics.model.joint_names
        for series, names in (
            ("joint_velocity/actual", [f"{j} actual" for j in joints]),
            ("joint_velocity/reference", [f"{j} reference" for j in joints]),
            ("tool_velocity/actual", [f"v{a} actual" for a in AXES]),
            ("tool_velocity/reference", [f"v{a} reference" for a in AXES]),
            ("effort", list(joints)),
            ("manipulability", ["w"]),
            ("limiters", list(LIMITERS)),
        ):
            self.recording.log(f"plots/{series}", rr.SeriesLines(names=names), static=True)

    def log_states(self, states: Sequence[JointState]) -> None:
        """Joint transforms, the tool's path, actual joint and tool velocities, efforts."""
        if not states:
            return
        times = _sim_times(states)
        q = np.array([s.position for s in states])
        qdot = np.array([s.velocity for s in states])
        for i, joint in enumerate(self.joints):
            self.recording.send_columns(
                f"transforms/{joint.name}",
                indexes=times,
                columns=joint.compute_transform_columns(q[:, i].tolist()),
            )
        position, _ = self.kinematics.forward_position(q)
        self._scalars("plots/joint_velocity/actual", times, qdot)
        self._scalars(
            "plots/tool_velocity/actual", times, self.kinematics.forward_velocity(q, qdot)[:, :3]
        )
        self._scalars("plots/effort", times, np.array([s.effort for s in states]))
        self._scalars("plots/manipulability", times, self.kinematics.manipulability(q)[:, None])
        # The path, a point every PATH_STEP_S of simulation time and the last PATH_POINTS of them.
        for state, point in zip(states, position.tolist(), strict=True):
            if state.sim_time_s >= self._next_path_s:
                self._path.append(point)
                self._next_path_s = state.sim_time_s + PATH_STEP_S
        del self._path[:-PATH_POINTS]
        self.recording.set_time("sim_time", duration=states[-1].sim_time_s)
        self.recording.set_time("wall_time", timestamp=np.datetime64(states[-1].stamp_ns, "ns"))
        self.recording.log("world/tool_path", rr.LineStrips3D([self._path], radii=0.01))
        self.states_logged += len(states)

    def log_references(
        self, references: Sequence[ControllerReference], tool_at: Sequence[float] | None
    ) -> None:
        """Reference joint and tool velocities, the commanded tool velocity (an arrow), limiters."""
        if not references:
            return
        times = _sim_times(references)
        self._scalars(
            "plots/joint_velocity/reference",
            times,
            np.array([r.joint_velocity for r in references]),
        )
        no_tool = [np.nan] * 3  # outside tool mode there is no tool reference: a gap in the line
        tool = np.array([r.end_effector_velocity or no_tool for r in references])
        self._scalars("plots/tool_velocity/reference", times, tool)
        active = np.array(
            [[1.0 if name in r.limiters else 0.0 for name in LIMITERS] for r in references]
        )
        self._scalars("plots/limiters", times, active)
        last = references[-1]
        if tool_at is not None:
            self.recording.set_time("sim_time", duration=last.sim_time_s)
            vector = last.command if last.mode == "end_effector_velocity" else [0.0, 0.0, 0.0]
            self.recording.log(
                "world/commanded_velocity", rr.Arrows3D(origins=[tool_at], vectors=[vector])
            )
        self.references_logged += len(references)

    def log_calls(self, calls: Sequence[ServiceCall]) -> None:
        """Each answered service call as a line of the text log."""
        if not calls:
            return
        text = [
            f"{c.service}/{c.query} {bytes(c.request).decode(errors='replace')[:TEXT_CHARS]} -> "
            + (
                f"error: {c.error}"
                if c.error
                else bytes(c.reply).decode(errors="replace")[:TEXT_CHARS]
            )
            + f" ({c.duration_s * 1e3:.2f} ms)"
            for c in calls
        ]
        levels = [rr.TextLogLevel.ERROR if c.error else rr.TextLogLevel.INFO for c in calls]
        self.recording.send_columns(
            "services", indexes=_times(calls), columns=rr.TextLog.columns(text=text, level=levels)
        )
        self.calls_logged += len(calls)

    def _scalars(self, entity: str, times: list[rr.TimeColumn], values: np.ndarray) -> None:
        """Rows of one or more series (one column each) on one entity."""
        self.recording.send_columns(
            entity, indexes=times, columns=rr.Scalars.columns(scalars=values)
        )
