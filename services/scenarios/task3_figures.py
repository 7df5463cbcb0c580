"""The figures of a Task 3 run, computed from the messages it published: a pure function that
the scenario, the demo and the tests share."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from velkin.controller.reference_limits import SLOWDOWN_MANIPULABILITY
from velkin.robot.catalog import RRBOT_HOME
from velkin.robot.kinematics import Kinematics, default_kinematics
from velkin.scenarios.tables import columns
from velkin.schemas import controller as control
from velkin.schemas import sim


@dataclass(frozen=True)
class ScenarioConfig:
    """The Task 3 run."""

    start_q: tuple[float, float, float] = RRBOT_HOME
    velocity: tuple[float, float, float] = (0.0, 0.2, 0.0)
    rest_before_s: float = 1.0  # at rest before the command (simulation time)
    settle_s: float = 0.5  # the RMS window starts this long after the command
    max_run_s: float = 8.0  # give up waiting for rest this long after the command
    rest_speed: float = 1e-3  # rad/s or m/s: below this on every joint the arm is at rest...
    rest_hold_s: float = 0.2  # ...for this long
    wall_timeout_s: float = 300.0  # a stack that stops answering fails the run


@dataclass(frozen=True)
class Task3Figures:
    """What the run measured (mm/s and mm for readability; the window in simulation seconds)."""

    profile: str
    command_time_s: float
    window_start_s: float
    window_end_s: float
    rms_error_x_mm_s: float
    rms_error_y_mm_s: float
    rms_error_mm_s: float  # of the whole tracking error vector (x, y, z)
    rest_max_speed_mm_s: float  # tool speed at rest before the command
    joint3_max_deviation_mm: float  # from its height at the command, over the whole run
    max_joint_speed_ratio: float  # max |qdot_i| / velocity limit_i over the run
    came_to_rest: bool
    final_manipulability: float
    final_joint_speeds: list[float]
    reported_singular: bool
    final_limiters: list[str]
    states: int
    seq_gaps: int
    run_s: float = field(default=0.0)
    #: how far the tool strays from the straight line it was told to follow (through where it
    #: was at the command, along the commanded velocity), from the command to the window's end
    path_deviation_max_mm: float = math.nan
    path_deviation_rms_mm: float = math.nan
    #: the tool's travel over each period (its position's change over the period's time)
    #: against the command, over the window: what the path adds up, where the velocity figures
    #: above (J(q) qdot at each state) catch each period's last instant
    travel_rms_error_x_mm_s: float = math.nan
    travel_rms_error_y_mm_s: float = math.nan

    def rms_windows_s(self) -> list[tuple[float, float]]:
        """The window the RMS figures were taken over, in simulation seconds (for the plots)."""
        return [(self.window_start_s, self.window_end_s)]

    def table(self) -> str:
        """The figures as aligned lines."""
        return columns([], [self.rows()])

    def rows(self) -> list[tuple[str, str]]:
        """The figures as (name, value) rows, in the table's order."""
        return [
            ("profile", self.profile),
            ("window (simulation s)", f"{self.window_start_s:.3f} .. {self.window_end_s:.3f}"),
            ("vx RMS error (mm/s)", f"{self.rms_error_x_mm_s:.3f}"),
            ("vy RMS error (mm/s)", f"{self.rms_error_y_mm_s:.3f}"),
            (
                "travel vx / vy RMS error (mm/s)",
                f"{self.travel_rms_error_x_mm_s:.4f} / {self.travel_rms_error_y_mm_s:.4f}",
            ),
            (
                "path deviation max / RMS (mm)",
                f"{self.path_deviation_max_mm:.4f} / {self.path_deviation_rms_mm:.4f}",
            ),
            ("speed at rest before command (mm/s)", f"{self.rest_max_speed_mm_s:.4f}"),
            ("joint 3 max deviation (mm)", f"{self.joint3_max_deviation_mm:.4f}"),
            ("max |qdot| / limit", f"{self.max_joint_speed_ratio:.3f}"),
            ("came to rest", str(self.came_to_rest)),
            ("final manipulability", f"{self.final_manipulability:.4f}"),
            ("status singular / limiters", f"{self.reported_singular} {self.final_limiters}"),
            ("joint states (seq gaps)", f"{self.states} ({self.seq_gaps})"),
        ]


def task3_figures(
    states: list[sim.JointState],
    references: list[control.ControllerReference],
    *,
    config: ScenarioConfig,
    profile: str,
    status: control.StatusReply | None = None,
    kinematics: Kinematics | None = None,
) -> Task3Figures:
    """The figures of a run, from the messages it published (a pure function: tests call it)."""
    kinematics = kinematics or default_kinematics()
    command_time = next(r.sim_time_s for r in references if r.mode == "end_effector_velocity")
    t, seqs = np.array([s.sim_time_s for s in states]), np.array([s.seq for s in states])
    q, qdot = np.array([s.position for s in states]), np.array([s.velocity for s in states])
    tool, w = kinematics.forward_velocity(q, qdot)[:, :3], kinematics.manipulability(q)
    slow = np.flatnonzero((t >= command_time) & (w < SLOWDOWN_MANIPULABILITY))
    window_end = float(t[slow[0]]) if slow.size else float(t[-1])
    window = (t >= command_time + config.settle_s) & (t < window_end)
    error = tool[window] - np.array(config.velocity)
    rest = (t >= command_time - config.rest_before_s + 0.2) & (t < command_time)
    at_command_q = q[np.searchsorted(t, command_time)]
    path_max, path_rms, travel_x, travel_y = _line_figures(
        kinematics.forward_position(q)[0], t, (command_time, window_end), window, config.velocity
    )
    final_speeds = np.abs(qdot[-1])
    return Task3Figures(
        profile=profile,
        command_time_s=float(command_time),
        window_start_s=float(command_time + config.settle_s),
        window_end_s=float(window_end),
        rms_error_x_mm_s=_rms_mm_s(error[:, 0]),
        rms_error_y_mm_s=_rms_mm_s(error[:, 1]),
        rms_error_mm_s=_rms_mm_s(np.linalg.norm(error, axis=1)),
        rest_max_speed_mm_s=_max_mm(np.linalg.norm(tool[rest], axis=1)),
        joint3_max_deviation_mm=float(np.max(np.abs(q[:, 2] - at_command_q[2])) * 1e3),
        max_joint_speed_ratio=float(np.max(np.abs(qdot) / kinematics.model.velocity_limits)),
        came_to_rest=bool(np.all(final_speeds < config.rest_speed)),
        final_manipulability=float(w[-1]),
        final_joint_speeds=final_speeds.tolist(),
        # the live status at the end; from a recording, the last reference (the same fields)
        reported_singular=status.singular if status else references[-1].singular,
        final_limiters=list(status.limiters if status else references[-1].limiters),
        states=len(states),
        seq_gaps=int(np.sum(np.diff(seqs) != 1)),
        run_s=float(t[-1] - command_time),
        path_deviation_max_mm=path_max,
        path_deviation_rms_mm=path_rms,
        travel_rms_error_x_mm_s=travel_x,
        travel_rms_error_y_mm_s=travel_y,
    )


def _line_figures(
    positions: NDArray[np.float64],
    t: NDArray[np.float64],
    span_s: tuple[float, float],
    window: NDArray[np.bool_],
    velocity: tuple[float, ...],
) -> tuple[float, float, float, float]:
    """The path deviation over span_s (max, RMS mm) and the travel's error over the window (x,
    y RMS mm/s)."""
    deviation_mm = _path_deviation_mm(positions, t, span_s, velocity)
    travel_error = _travel(positions, t, window) - np.array(velocity)
    return (
        *deviation_mm,
        _rms_mm_s(travel_error[:, 0]),
        _rms_mm_s(travel_error[:, 1]),
    )


def _travel(
    positions: NDArray[np.float64], t: NDArray[np.float64], window: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """The tool's velocity over each period that ends in the window: its change of position
    over the change of time (m/s)."""
    ends = np.flatnonzero(window[1:]) + 1
    ends = ends[t[ends] > t[ends - 1]]
    travel: NDArray[np.float64] = (positions[ends] - positions[ends - 1]) / (t[ends] - t[ends - 1])[
        :, None
    ]
    return travel


def distance_from_line(
    positions: NDArray[np.float64], origin: NDArray[np.float64], velocity: Sequence[float]
) -> NDArray[np.float64]:
    """Each position's distance (m) from the line through `origin` along `velocity` (not 0)."""
    direction = np.array(velocity, dtype=np.float64)
    direction /= np.linalg.norm(direction)
    offsets = positions - origin
    distance: NDArray[np.float64] = np.linalg.norm(
        offsets - (offsets @ direction)[:, None] * direction, axis=1
    )
    return distance


def _path_deviation_mm(
    positions: NDArray[np.float64],
    t: NDArray[np.float64],
    span_s: tuple[float, float],
    velocity: tuple[float, ...],
) -> tuple[float, float]:
    """Max and RMS distance (mm) of the tool from the line through where it was at span_s[0]
    along `velocity`, over span_s (the command to the window's end)."""
    window = (t >= span_s[0]) & (t < span_s[1])
    if not np.linalg.norm(velocity) > 0 or not window.any():
        return math.nan, math.nan
    origin = positions[min(int(np.searchsorted(t, span_s[0])), len(t) - 1)]
    distance = distance_from_line(positions[window], origin, velocity)
    return float(np.max(distance)) * 1e3, float(np.sqrt(np.mean(distance**2))) * 1e3


def _max_mm(values: NDArray[np.float64]) -> float:
    """The largest of values in m (or m/s), in mm; NaN for none."""
    return float(np.max(values)) * 1e3 if values.size else math.nan


def _rms_mm_s(values: NDArray[np.float64]) -> float:
    """RMS of speeds in m/s, in mm/s; NaN for none."""
    return float(np.sqrt(np.mean(values**2)) * 1e3) if values.size else math.nan
