"""Part 2 of the original project, on a running stack (any arm): joint-position references in
turn, each held for `hold_s` (the assignment's 10 s), the response sampled every 0.01 s into a
CSV (the assignment's text file), a plot of reference against actual per joint, and per step the
moved joint's rise time (10 to 90 %), overshoot, settling time (within 2 % of the step) and
steady-state error (the mean over the last second against the reference).

There is one reference per joint: from the robot's home, each moves its joint by a quarter of
that joint's range (half a radian for a joint without limits) and keeps the joints moved before,
so that each step moves one joint the most. The stack is driven through velkin.scenarios.sim_clock:
on a lockstep stack the run is the same on any machine.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import matplotlib.pyplot as plt
import numpy as np
import zenoh
from numpy.typing import NDArray

from velkin.robot.model import RobotModel
from velkin.scenarios.collect import Progress, since_reset
from velkin.scenarios.sim_clock import start_at_rest
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.transport.rpc import call
from velkin.viewing.plot_style import Marks, draw_marks, legend_beside, reference_over_actual

Array = NDArray[np.float64]
STEP_FRACTION = 0.25  # of each joint's range
UNLIMITED_STEP = 0.5  # rad, for a joint without limits
SETTLE_BAND = 0.02  # of the step
STEADY_S = 1.0  # the steady state: the mean over the last second of a step
SAMPLE_S = 0.01  # the assignment's sampling of the response


@dataclass(frozen=True)
class Part2Config:
    home: tuple[float, ...]
    hold_s: float = 10.0
    rest_before_s: float = 0.5
    wall_timeout_s: float = 600.0


@dataclass(frozen=True)
class StepFigures:
    """The moved joint's response to one reference."""

    joint: str
    unit: str  # rad or m
    start: float
    target: float
    command_time_s: float  # simulation time the reference took effect
    rise_s: float  # 10 to 90 % of the step; nan if it never got there
    overshoot_percent: float
    settling_s: float  # from the command until it stays within 2 % of the step; nan if never
    steady_state_error: float  # |mean over the last second - target|, rad or m


@dataclass(frozen=True)
class Part2Figures:
    robot: str
    profile: str
    steps: list[StepFigures]
    files: dict[str, str] = field(default_factory=dict)

    def table(self) -> str:
        head = ("joint", "step", "rise (s)", "overshoot (%)", "settling (s)", "steady-state error")
        rows = [head]
        for s in self.steps:
            scale, unit = (1e3, "mm") if s.unit == "m" else (1e3, "mrad")
            rows.append(
                (
                    s.joint,
                    f"{s.start:.3f} -> {s.target:.3f} {s.unit}",
                    f"{s.rise_s:.3f}",
                    f"{s.overshoot_percent:.2f}",
                    f"{s.settling_s:.3f}",
                    f"{s.steady_state_error * scale:.4f} {unit}",
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = [f"Part 2 on {self.robot}, profile {self.profile}"]
        lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        return "\n".join(lines + [f"{name}: {path}" for name, path in self.files.items()])


def references(model: RobotModel, home: tuple[float, ...]) -> list[list[float]]:
    """One reference per joint, each moving its joint from the one before."""
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    span = np.where(np.isfinite(upper - lower), STEP_FRACTION * (upper - lower), UNLIMITED_STEP)
    current, found = np.array(home, dtype=float), []
    for k in range(len(home)):
        up = current[k] + span[k]
        current[k] = up if up <= upper[k] else current[k] - span[k]
        found.append(np.clip(current, lower, upper).tolist())
    return found


def step_figures(
    t: Array, y: Array, command_s: float, end_s: float, target: float
) -> tuple[float, float, float, float, float]:
    """start, rise, overshoot (%), settling, steady-state error of one joint's step."""
    window = (t >= command_s) & (t <= end_s + 1e-9)
    t, y = t[window] - command_s, y[window]
    start, step = float(y[0]), target - float(y[0])
    if abs(step) < 1e-12:
        return start, 0.0, 0.0, 0.0, abs(float(np.mean(y)) - target)
    progress = (y - start) / step
    ten, ninety = np.flatnonzero(progress >= 0.1), np.flatnonzero(progress >= 0.9)
    rise = float(t[ninety[0]] - t[ten[0]]) if ten.size and ninety.size else float("nan")
    overshoot = max(0.0, float(np.max(progress)) - 1.0) * 100.0
    outside = np.flatnonzero(np.abs(y - target) > SETTLE_BAND * abs(step))
    settling = (
        float("nan")
        if outside.size and outside[-1] == len(y) - 1
        else (float(t[outside[-1] + 1]) if outside.size else 0.0)
    )
    steady = abs(float(np.mean(y[t >= t[-1] - STEADY_S])) - target)
    return start, rise, overshoot, settling, steady


def run_part2(
    session: zenoh.Session,
    namespace: str,
    model: RobotModel,
    config: Part2Config,
    output_dir: Path,
    *,
    progress: Progress | None = None,
) -> Part2Figures:
    """Run the references on the stack under `namespace`; the figures and the files written."""
    say = progress or (lambda _text: None)
    collector, clock, reset = start_at_rest(
        session, namespace, config.home, timeout_s=config.wall_timeout_s
    )
    now = clock.advance_to(reset.sim_time_s + config.rest_before_s)
    commanded = []
    for k, reference in enumerate(references(model, config.home)):
        call(
            session,
            namespace,
            control.JOINT_POSITION,
            control.JointPositionCommand(position=reference),
        )
        say(f"reference {k + 1}: q = {[round(v, 4) for v in reference]} at t = {now:.3f} s")
        commanded.append((now, reference))
        for _ in range(round(config.hold_s)):
            now = clock.advance_to(now + config.hold_s / round(config.hold_s))
    gains = call(session, namespace, control.GAINS, control.GainsRequest())
    call(session, namespace, control.STOP, control.StopRequest())
    clock.release()
    collector.collect()
    states, _ = since_reset(collector, reset)
    return _figures(
        model, gains.profile, states, commanded, hold_s=config.hold_s, output_dir=output_dir
    )


def _figures(
    model: RobotModel,
    profile: str,
    states: list[sim.JointState],
    commanded: list[tuple[float, list[float]]],
    *,
    hold_s: float,
    output_dir: Path,
) -> Part2Figures:
    t = np.array([s.sim_time_s for s in states])
    q = np.array([s.position for s in states])
    steps = []
    for k, (at, reference) in enumerate(commanded):
        joint = model.joints[k]
        start, rise, overshoot, settling, steady = step_figures(
            t, q[:, k], at, at + hold_s, reference[k]
        )
        unit = "m" if joint.type == "prismatic" else "rad"
        steps.append(
            StepFigures(
                joint.name, unit, start, reference[k], at, rise, overshoot, settling, steady
            )
        )
    output_dir.mkdir(parents=True, exist_ok=True)
    files = {
        "response (every 0.01 s)": str(write_csv(output_dir / "part2.csv", model, t, q, commanded)),
        "plot": str(plot_positions(output_dir / "part2_positions.png", model, t, q, commanded)),
    }
    return Part2Figures(model.name, profile, steps, files)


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
