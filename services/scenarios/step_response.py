"""`velkin scenario step --joint J --amplitude A [--velocity-step]`: the tuning bench. A step of
one joint's position reference (or, with --velocity-step, of its velocity reference) while the
others hold, on a running stack; the step's rise, overshoot, settling and steady-state error
(part2_joint_steps.step_figures), and a plot of the response over what the PID's effort was made
of (its P, I, D and feed-forward terms, from the controller's references).

Between runs, `velkin call controller/gains kp=..,..,..` changes the gains: that is the loop a
student tunes in (the original's students set Kd to 0, as they could not see what it did).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import matplotlib.pyplot as plt
import numpy as np
import zenoh

from velkin.robot.model import RobotModel
from velkin.scenarios.collect import Progress, since_reset
from velkin.scenarios.part2_joint_steps import StepFigures, step_figures
from velkin.scenarios.sim_clock import start_at_rest
from velkin.schemas import controller as control
from velkin.transport.rpc import call
from velkin.viewing.colours import actual_rgb, unit
from velkin.viewing.plot_style import legend_beside, reference_over_actual

TERMS = ("p", "i", "d", "feedforward")


@dataclass(frozen=True)
class StepConfig:
    home: tuple[float, ...]
    joint: int  # its index in the chain
    amplitude: float  # rad or m (position), rad/s or m/s (velocity)
    velocity: bool = False
    hold_s: float = 3.0
    rest_before_s: float = 0.5


def _command(
    config: StepConfig,
) -> tuple[control.JointVelocityCommand | control.JointPositionCommand, list[float]]:
    """The step's command and its reference vector."""
    if config.velocity:
        values = [0.0] * len(config.home)
        values[config.joint] = config.amplitude
        return control.JointVelocityCommand(velocity=values), values
    values = list(config.home)
    values[config.joint] += config.amplitude
    return control.JointPositionCommand(position=values), values


def run_step(
    session: zenoh.Session,
    namespace: str,
    model: RobotModel,
    config: StepConfig,
    output_dir: Path,
    *,
    progress: Progress | None = None,
) -> tuple[StepFigures, Path]:
    """The step on the stack under `namespace`: its figures and the plot written."""
    say = progress or (lambda _text: None)
    if (why := model.outside_limits(_command(config)[1])) is not None and not config.velocity:
        raise ValueError(why)
    collector, clock, reset = start_at_rest(session, namespace, config.home, timeout_s=300.0)
    at = clock.advance_to(reset.sim_time_s + config.rest_before_s)
    command, values = _command(config)
    if isinstance(command, control.JointVelocityCommand):
        call(session, namespace, control.JOINT_VELOCITY, command)
    else:
        call(session, namespace, control.JOINT_POSITION, command)
    say(f"{model.joint_names[config.joint]} step of {config.amplitude} at t = {at:.3f} s")
    clock.advance_to(at + config.hold_s)
    call(session, namespace, control.STOP, control.StopRequest())
    clock.release()
    collector.collect()
    states, references = since_reset(collector, reset)
    t = np.array([s.sim_time_s for s in states])
    k = config.joint
    y = np.array([s.velocity[k] if config.velocity else s.position[k] for s in states])
    start, rise, overshoot, settling, steady = step_figures(t, y, at, at + config.hold_s, values[k])
    joint = model.joints[k]
    units = "m" if joint.type == "prismatic" else "rad"
    units += "/s" if config.velocity else ""
    figures = StepFigures(
        joint.name, units, start, values[k], at, rise, overshoot, settling, steady
    )
    output_dir.mkdir(parents=True, exist_ok=True)
    return figures, _plot(output_dir / "step.png", figures, (t, y), references, k)


def _plot(
    path: Path,
    figures: StepFigures,
    response: tuple[np.ndarray, np.ndarray],
    references: list[control.ControllerReference],
    k: int,
) -> Path:
    """The response over the PID's terms for that joint."""
    figure, axes = plt.subplots(2, 1, figsize=(11, 5.6), sharex=True, layout="constrained")
    figure.suptitle(f"{figures.joint}: a step of its reference, and what the effort was made of")
    t, y = response
    reference = np.where(t >= figures.command_time_s - 1e-9, figures.target, figures.start)
    reference_over_actual(axes[0], (t, reference), (t, y), k)
    axes[0].set_ylabel(f"{figures.joint} ({figures.unit})")
    with_terms = [r for r in references if r.terms is not None]
    times = np.array([r.sim_time_s for r in with_terms])
    for i, term in enumerate(TERMS):
        values = [getattr(r.terms, term)[k] for r in with_terms]
        axes[1].plot(times, values, color=unit(actual_rgb(i)), linewidth=1.0, label=term)
    axes[1].set_ylabel("effort terms (N m or N)")
    axes[1].set_xlabel("simulation time (s)")
    for axis in axes:
        axis.grid(True, alpha=0.3)
        legend_beside(axis)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def table(figures: StepFigures, plot: Path) -> str:
    """The step's figures, a line each."""
    return "\n".join(
        [
            f"step of {figures.joint}: {figures.start:.4f} -> {figures.target:.4f} {figures.unit}",
            f"rise (10-90 %)       {figures.rise_s:.3f} s",
            f"overshoot            {figures.overshoot_percent:.2f} %",
            f"settling (2 %)       {figures.settling_s:.3f} s",
            f"steady-state error   {figures.steady_state_error:.3g} {figures.unit}",
            f"plot                 {plot}",
        ]
    )
