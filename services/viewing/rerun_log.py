"""velkin's Rerun view: what a run looks like on a Rerun timeline, logged in columns.

The same code serves the live viewer and the offline conversion of a recording: both hand it
batches of decoded messages. Timelines: `sim_time` (simulation time) and `wall_time`. The arm is
velkin.viewing.arm's, the layout and the plots' entities velkin.viewing.blueprint's.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import rerun as rr

from velkin.process import RateLimitedLog
from velkin.robot.model import RobotModel, load_robot
from velkin.schemas.controller import LIMITERS, ControllerReference, limiter_kind
from velkin.schemas.sim import JointState
from velkin.schemas.tool import ToolState
from velkin.schemas.trace import ServiceCall
from velkin.viewing import blueprint as plots
from velkin.viewing.arm import ArmView
from velkin.viewing.colours import actual_rgb, commanded_rgb, reference_rgb
from velkin.viewing.recorded import Timed, on_the_timelines, reference_of_chain, state_of_chain
from velkin.viewing.scene_view import NearestPairView

log = logging.getLogger("velkin.viewer")

APPLICATION_ID = "velkin"
AXES = ("x", "y", "z")
PATH_STEP_S = 0.01
PATH_POINTS = 3000
TEXT_CHARS = 120  # of each request and reply in the text log
ACTUAL_WIDTH, REFERENCE_WIDTH = 1.0, 2.5  # of a series' lines: the reference shows beneath


def _times(
    messages: Sequence[JointState | ControllerReference | ToolState | ServiceCall],
) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(
            "wall_time", timestamp=np.array([m.stamp_ns for m in messages], dtype="datetime64[ns]")
        ),
    ]


def _sim_times(
    messages: Sequence[JointState | ControllerReference | ToolState],
) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("sim_time", duration=[m.sim_time_s for m in messages]),
        *_times(messages),
    ]


def _rows(vectors: Sequence[Sequence[float] | None], columns: int = 3) -> np.ndarray:
    """(M, columns) rows; NaN for a missing vector (outside tool modes): a gap in the line."""
    return np.array([vector if vector is not None else [np.nan] * columns for vector in vectors])


def _limiter_rows(references: Sequence[ControllerReference]) -> np.ndarray:
    """(M, len(LIMITERS)): 1 where a limiter of that kind was active (for any joint), else 0."""
    rows = []
    for reference in references:
        active = {limiter_kind(name) for name in reference.limiters}
        rows.append([1.0 if kind in active else 0.0 for kind in LIMITERS])
    return np.array(rows)


def _series_names(joints: Sequence[str]) -> dict[str, list[str]]:
    """Each plot entity's series names, a column each."""
    names = {
        plots.JOINT_POSITION: list(joints),
        plots.EFFORT: list(joints),
        plots.MANIPULABILITY: ["w"],
        plots.SCALE: ["scale"],
        plots.LIMITERS: list(LIMITERS),
    }
    for entity, series in (
        (plots.JOINT_VELOCITY, list(joints)),
        (plots.TOOL_VELOCITY, [f"v{a}" for a in AXES]),
        (plots.TOOL_ANGULAR_VELOCITY, [f"w{a}" for a in AXES]),
    ):
        kinds: tuple[str, ...] = ("actual", "reference")
        if entity != plots.JOINT_VELOCITY:  # a tool command has tool rows only
            kinds += ("commanded",)
        for kind in kinds:
            names[f"{entity}/{kind}"] = [f"{s} {kind}" for s in series]
    return names


def _paired_lines(entity: str, names: list[str]) -> rr.SeriesLines:
    """Series i in hue i; a reference lighter and wider than its actual, so that both show, and
    a command darker."""
    reference = entity.endswith("/reference")
    shade = (
        reference_rgb
        if reference
        else commanded_rgb
        if entity.endswith("/commanded")
        else actual_rgb
    )
    colours = [shade(i) for i in range(len(names))]
    width = REFERENCE_WIDTH if reference else ACTUAL_WIDTH
    return rr.SeriesLines(names=names, colors=colours, widths=[width] * len(names))


class RerunLogger:
    """Logs velkin's messages about one chain to one RecordingStream, in batches, from one thread.

    Joint states of another chain (other joint names) and references of another length are
    counted and left out: a view of another arm's numbers on this arm would mislead.
    """

    def __init__(
        self,
        recording: rr.RecordingStream,
        model: RobotModel | None = None,
        *,
        package_path: str | None = None,
    ) -> None:
        self.recording = recording
        self.arm = ArmView(model or load_robot(), package_path=package_path)
        self.nearest = NearestPairView(recording, self.arm.model.base_link)
        self.joints = self.arm.model.joint_names
        self.tool_at: list[float] | None = None  # where the tool was at the last state
        self.sim_time_s: float | None = None  # the last state's, the sim_time of later calls
        self._path: list[list[float]] = []
        self._path_epoch: int | None = None  # the simulation's epoch the path is of
        self._next_path_s = -float("inf")
        self.states_logged = self.references_logged = self.calls_logged = self.tools_logged = 0
        self.ignored_states = RateLimitedLog(log, "ignoring joint states of another chain")
        self.ignored_references = RateLimitedLog(log, "ignoring references of another chain")
        self.untimed = RateLimitedLog(log, "ignoring messages whose times no timeline holds")

    @property
    def logged(self) -> int:
        """Messages logged so far, of every kind."""
        return self.states_logged + self.references_logged + self.calls_logged + self.tools_logged

    def log_static(self) -> None:
        """The arm from its URDF, the tool's frames, the series' names and the blueprint."""
        eye = plots.camera(*self.arm.workspace())
        self.recording.send_blueprint(plots.blueprint(self.arm.robot_entity, self.joints, eye))
        self.arm.log_static(self.recording)
        for entity in ("world/tool_path", "world/commanded_velocity"):
            self.recording.log(entity, rr.CoordinateFrame(self.arm.model.base_link), static=True)
        for entity, names in _series_names(self.joints).items():
            self.recording.log(entity, _paired_lines(entity, names), static=True)

    def _timed(self, messages: Sequence[Timed]) -> list[Timed]:
        """The messages whose times the timelines hold; the others counted and left out."""
        kept = []
        for message in messages:
            if on_the_timelines(message):
                kept.append(message)
            else:
                self.untimed(f"{type(message).__name__} at stamp_ns {message.stamp_ns}")
        return kept

    def _accepted_states(self, states: Sequence[JointState]) -> list[JointState]:
        accepted = []
        for state in self._timed(states):
            if state_of_chain(state, self.arm.model):
                accepted.append(state)
            else:
                self.ignored_states(
                    f"joints {state.name or '(unnamed)'} with {len(state.position)} positions; "
                    f"this view is of {self.joints}"
                )
        return accepted

    def log_states(self, states: Sequence[JointState]) -> None:
        """Joint transforms, the tool's path, positions, velocities (joint and tool), efforts."""
        states = self._accepted_states(states)
        if not states:
            return
        times = _sim_times(states)
        q = np.array([s.position for s in states])
        qdot = np.array([s.velocity for s in states])
        self.arm.log_joints(self.recording, times, q)
        twists = self.arm.tool_twists(q, qdot)
        self._scalars(plots.JOINT_POSITION, times, q)
        self._scalars(f"{plots.JOINT_VELOCITY}/actual", times, qdot)
        self._scalars(f"{plots.TOOL_VELOCITY}/actual", times, twists[:, :3])
        self._scalars(f"{plots.TOOL_ANGULAR_VELOCITY}/actual", times, twists[:, 3:])
        self._scalars(plots.EFFORT, times, np.array([s.effort for s in states]))
        self._extend_path(states, self.arm.tool_positions(q))
        self.sim_time_s = states[-1].sim_time_s
        self.states_logged += len(states)

    def _extend_path(self, states: Sequence[JointState], positions: np.ndarray) -> None:
        """The path, a point every PATH_STEP_S of simulation time and the last PATH_POINTS; a
        reset (a new epoch) starts it anew, where the reset put the tool (a line from where the
        tool was to where it was put would be no path the tool took)."""
        for state, point in zip(states, positions.tolist(), strict=True):
            if state.epoch != self._path_epoch:
                self._path, self._path_epoch = [], state.epoch
                self._next_path_s = -float("inf")
            if state.sim_time_s >= self._next_path_s:
                self._path.append(point)
                self._next_path_s = state.sim_time_s + PATH_STEP_S
        del self._path[:-PATH_POINTS]
        self.tool_at = positions[-1].tolist()
        self.recording.set_time("sim_time", duration=states[-1].sim_time_s)
        self.recording.set_time("wall_time", timestamp=np.datetime64(states[-1].stamp_ns, "ns"))
        self.recording.log("world/tool_path", rr.LineStrips3D([self._path], radii=0.01))

    def _accepted_references(
        self, references: Sequence[ControllerReference]
    ) -> list[ControllerReference]:
        accepted = []
        for reference in self._timed(references):
            if reference_of_chain(reference, self.arm.model):
                accepted.append(reference)
            else:
                self.ignored_references(
                    f"{len(reference.joint_velocity)} joint velocities; this view is of "
                    f"{len(self.joints)} joints"
                )
        return accepted

    def log_references(self, references: Sequence[ControllerReference]) -> None:
        """Reference joint and tool velocities, the controller's manipulability, twist scale and
        limiters, and the reference tool velocity (world axes) as an arrow at the tool."""
        references = self._accepted_references(references)
        if not references:
            return
        times = _sim_times(references)
        for entity, rows in (
            (f"{plots.JOINT_VELOCITY}/reference", np.array([r.joint_velocity for r in references])),
            (
                f"{plots.TOOL_VELOCITY}/reference",
                _rows([r.end_effector_velocity for r in references]),
            ),
            (
                f"{plots.TOOL_ANGULAR_VELOCITY}/reference",
                _rows([r.end_effector_angular_velocity for r in references]),
            ),
            (plots.MANIPULABILITY, np.array([[r.manipulability] for r in references])),
            (plots.SCALE, np.array([[np.nan if r.scale is None else r.scale] for r in references])),
            (plots.LIMITERS, _limiter_rows(references)),
        ):
            self._scalars(entity, times, rows)
        self.nearest.log(references)
        last = references[-1]
        if self.tool_at is not None:
            self.recording.set_time("sim_time", duration=last.sim_time_s)
            vector = last.end_effector_velocity or [0.0, 0.0, 0.0]
            self.recording.log(
                "world/commanded_velocity", rr.Arrows3D(origins=[self.tool_at], vectors=[vector])
            )
        self.references_logged += len(references)

    def log_tools(self, tools: Sequence[ToolState]) -> None:
        """The tool command in force at each control update (NaN outside the tool modes), beside
        the tool's reference and actual velocity."""
        tools = self._timed(tools)
        if not tools:
            return
        times = _sim_times(tools)
        commanded = _rows([t.commanded_twist for t in tools], columns=6)
        self._scalars(f"{plots.TOOL_VELOCITY}/commanded", times, commanded[:, :3])
        self._scalars(f"{plots.TOOL_ANGULAR_VELOCITY}/commanded", times, commanded[:, 3:])
        self.tools_logged += len(tools)

    def log_calls(self, calls: Sequence[ServiceCall]) -> None:
        """Each answered service call as a line of the text log, on wall_time and, at the
        simulation time of the last state logged before it, on sim_time (on wall_time alone,
        the service-calls view was empty on the timeline the view opens on)."""
        calls = self._timed(calls)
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
        indexes = _times(calls)
        if self.sim_time_s is not None:  # on the view's own timeline too (it opens on sim_time)
            indexes.append(rr.TimeColumn("sim_time", duration=[self.sim_time_s] * len(calls)))
        self.recording.send_columns(
            "services", indexes=indexes, columns=rr.TextLog.columns(text=text, level=levels)
        )
        self.calls_logged += len(calls)

    def _scalars(self, entity: str, times: list[rr.TimeColumn], values: np.ndarray) -> None:
        """Rows of one or more series (one column each) on one entity."""
        self.recording.send_columns(
            entity, indexes=times, columns=rr.Scalars.columns(scalars=values)
        )
