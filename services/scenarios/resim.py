"""`velkin resim RUN.mcap`: run a recording's inputs again in a fresh lockstep stack, and say
how the new run differs from the recorded one.

    velkin resim runs/X/run.mcap                       # the same controller: 0 difference
    velkin resim runs/X/run.mcap --profile original    # another one: both runs side by side

The inputs (velkin.recording.inputs) are every command and gains change the controller took and
every reset, each at the state it took effect at. The stack (the recording's robot, profile and
gains, or those given) starts standing at t = 0 and is run to just before each input
(velkin.scenarios.sim_clock), so that it takes effect at the same period however fast the machine
is; a recording of a realtime run re-runs at the simulation times its commands took effect. The
new run is recorded (`--output`) and compared stream by stream (velkin.recording.compare). The
same controller on the same code must give a largest difference of 0: resim exits 1 when it does
not (a recording of a realtime run differs where its timing did, and exits 0). With --profile,
the gain flags or --robot it prints both runs' figures side by side and leaves an overlay plot
(the reference of run A, the actual of A and of B). The figures are those of the scenario the
recording's controller ran: Task 3's for a PID profile on rrbot, the arm scenario's for computed
torque, Part 2's for joint-position steps; each measured from the last reset on, as the scenario
does.
"""

# Long because re-running a recording and reporting how the runs differ (the streams compared,
# each run's figures side by side, the overlay plot) is one command's one job, read top to bottom.

from __future__ import annotations

import argparse
import itertools
import logging
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display: draw to files

import matplotlib.pyplot as plt
import msgspec
import numpy as np
import zenoh

from velkin.controller.profiles import DEFAULT_PROFILE, add_profile_argument
from velkin.process import numbers, setup_logging
from velkin.recording.compare import StreamDifference, compare_recordings, table
from velkin.recording.inputs import COMMANDS, Input, recorded_inputs, recording, scene_file
from velkin.recording.mcap_io import Run, load_run, run_metadata
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel
from velkin.robot.selection import RobotChoice, add_robot_arguments, robot_choice, robot_given
from velkin.scenarios.arm_figures import ARM_SEGMENTS, arm_figures
from velkin.scenarios.collect import Collector
from velkin.scenarios.part2_joint_steps import step_figures
from velkin.scenarios.sim_clock import SimClock
from velkin.scenarios.tables import columns
from velkin.scenarios.task3_figures import ScenarioConfig, task3_figures
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.sim.config import SimConfig
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.viewing.colours import actual_rgb, reference_rgb, unit
from velkin.viewing.recorded import recorded_choice, recorded_json

log = logging.getLogger("velkin.resim")
GAIN_FIELDS = ("kp", "ki", "kd", "saturation", "deadband")


@dataclass(frozen=True)
class ResimConfig:
    """What to re-run, and under which controller (None: the recording's)."""

    recording: Path
    output_dir: Path
    output: Path | None = None  # the new recording (default: output_dir/run.mcap)
    profile: str | None = None
    gains: dict[str, list[float]] = field(default_factory=dict)
    robot: RobotChoice | None = None

    @property
    def new_recording(self) -> Path:
        return self.output or self.output_dir / "run.mcap"

    @property
    def same_controller(self) -> bool:
        return self.profile is None and not self.gains and self.robot is None


def _recorded_gains(metadata: dict[str, str], given: dict[str, list[float]]) -> dict[str, Any]:
    """The gains to start from: those given, else the recording's (at its start)."""
    if given:
        return dict(given)
    recorded = recorded_json(metadata, "gains", "{}")
    if not isinstance(recorded, dict):
        raise ValueError("the recording's gains metadata is not an object")
    return {name: recorded[name] for name in (*GAIN_FIELDS, "feedforward") if name in recorded}


def recorded_limit_flags(metadata: dict[str, str]) -> tuple[str, ...]:
    """The controller flags that give the recorded run's reference limits (its acceleration and
    jerk limits, the distances it kept: ReferenceLimits, in the recorded gains); none where the
    recording does not say them."""
    recorded = recorded_json(metadata, "gains", "{}")
    given = recorded.get("limits") if isinstance(recorded, dict) else None
    if not given:
        return ()
    limits = msgspec.convert(given, type=control.ReferenceLimits)
    flags = ["--acceleration-limits", ",".join(map(repr, limits.acceleration))]
    if limits.jerk is not None:
        flags += ["--jerk-limits", ",".join(map(repr, limits.jerk))]
    if limits.collision_margin_m is not None and limits.collision_influence_m is not None:
        flags += ["--collision-margin", repr(limits.collision_margin_m)]
        flags += ["--collision-influence", repr(limits.collision_influence_m)]
    flags += ["--self-collision"] if limits.self_collision else []
    for first, second in limits.disabled_pairs:  # an SRDF's, as the recorded run was told
        flags += ["--no-collision-pair", f"{first}:{second}"]
    return tuple(flags)


def _set_gains(session: zenoh.Session, namespace: str, wanted: dict[str, Any]) -> None:
    """Put the gains in force where they differ from the controller's (before the first input)."""
    now = msgspec.structs.asdict(call(session, namespace, control.GAINS, control.GainsRequest()))
    changed = {name: value for name, value in wanted.items() if now.get(name) != value}
    if changed:
        log.info("gains as in the recording: %s", changed)
        call(session, namespace, control.GAINS, control.GainsRequest(**changed))


def give(session: zenoh.Session, namespace: str, clock: SimClock, item: Input) -> None:
    """Stand just before an input, then give it."""
    clock.advance_to(item.stand_s)
    if isinstance(item.request, sim.ResetRequest) and item.request.at_sim_time_s is None:
        clock.reset(item.request)
    elif isinstance(item.request, sim.ResetRequest):
        call(session, namespace, sim.RESET, item.request)  # it replaces a period's state
    else:
        call(session, namespace, COMMANDS[item.key], item.request)


def _stack_config(config: ResimConfig, run: Run) -> UpConfig:
    metadata, namespace = run.metadata, run.namespace
    return UpConfig(
        namespace=namespace,
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=recorded_choice(metadata, config.robot),
        clock="lockstep",
        profile=config.profile or metadata.get("profile", DEFAULT_PROFILE),
        period_s=float(metadata.get("period_s", SimConfig.period_s)),
        until_s=0.0,
        log_dir=config.output_dir / "logs",
        record=config.new_recording,
        scene=scene_file(run, config.output_dir / "scene"),  # the world the run had
        # its limits, under the recorded controller (another profile brings its own)
        controller_arguments=recorded_limit_flags(metadata) if config.profile is None else (),
    )


def resim(config: ResimConfig, *, say: Any = print) -> list[StreamDifference]:
    """Re-run the recording's inputs; how the new run's streams differ from the recorded ones."""
    run = recording(config.recording)
    up = _stack_config(config, run)
    inputs, missed = recorded_inputs(run, up.period_s)
    for note in missed:
        say(f"left out: {note}")
    end_s = max(s.sim_time_s for s in run.states)
    say(f"{len(inputs)} inputs to t = {end_s:.3f} s, on {up.robot.robot}, profile {up.profile}")
    config.output_dir.mkdir(parents=True, exist_ok=True)
    with Stack(up.options, log_dir=up.log_dir) as stack:
        start_stack(up, stack)
        with open_session(up.options) as session:
            clock = SimClock(session, up.namespace, Collector(session, up.namespace))
            clock.advance_to(0.0)
            if config.profile is None or config.gains:
                _set_gains(session, up.namespace, _recorded_gains(run.metadata, config.gains))
            for item in inputs:
                say(item.describe())
                give(session, up.namespace, clock, item)
            clock.advance_to(end_s)
        stack.stop()
    return compare_recordings(config.recording, config.new_recording)


def since_last_reset(run: Run) -> tuple[list[sim.JointState], list[control.ControllerReference]]:
    """The states of the run's last epoch, and the references that answer them."""
    states = sorted(run.states, key=lambda s: s.seq)
    last = [s for s in states if s.epoch == states[-1].epoch]
    first = last[0].seq
    return last, [r for r in sorted(run.references, key=lambda r: r.seq) if r.seq >= first]


def position_steps(
    states: list[sim.JointState], references: list[control.ControllerReference], model: RobotModel
) -> list[tuple[str, str]]:
    """Part 2's figures (part2_joint_steps.py): each joint-position command's most-moved joint."""
    t = np.array([s.sim_time_s for s in states])
    q = np.array([s.position for s in states])
    taken = [
        (after.sim_time_s, after.command)
        for before, after in itertools.pairwise(references)
        if after.mode == "joint_position" and after.command_id != before.command_id
    ]
    rows = []
    for i, (at, target) in enumerate(taken):
        end = taken[i + 1][0] if i + 1 < len(taken) else float(t[-1])
        start = q[np.searchsorted(t, at)]
        k = int(np.argmax(np.abs(np.array(target) - start)))
        _, rise, overshoot, settling, steady = step_figures(t, q[:, k], at, end, target[k])
        unit = "mm" if model.joints[k].type == "prismatic" else "mrad"
        rows.append(
            (
                f"step {i + 1}: {model.joint_names[k]} rise / overshoot / settling / error",
                f"{rise:.3f} s / {overshoot:.2f} % / {settling:.3f} s / {steady * 1e3:.4f} {unit}",
            )
        )
    return rows


def _table(run: Run, model: RobotModel) -> list[tuple[str, str]]:
    """The scenario's figures of one run, as (name, value) rows: Part 2's where it commanded
    joint positions, else Task 3's or the arm scenario's."""
    states, references = since_last_reset(run)
    profile = run.metadata.get("profile", "?")
    law = recorded_law(run)
    if any(r.mode == "joint_position" for r in references) and not any(
        r.mode == "end_effector_velocity" for r in references
    ):
        return [("profile", profile), *position_steps(states, references, model)]
    if law == "computed_torque":
        figures: Any = arm_figures(
            states,
            references,
            model=model,
            profile=profile,
            settle_s=0.1,
            names=[s.name for s in ARM_SEGMENTS],
        )
    else:
        tool = next((r for r in references if r.mode == "end_effector_velocity"), None)
        if tool is None:
            return [("figures", "no tool-velocity command to measure")]
        vx, vy, vz = tool.command[:3]
        config = ScenarioConfig(velocity=(vx, vy, vz))
        figures = task3_figures(states, references, config=config, profile=profile)
    rows: list[tuple[str, str]] = figures.rows()
    return rows


def recorded_law(run: Run) -> str:
    """The recorded controller's law (pid, computed_torque), from its gains."""
    return str(msgspec.json.decode(run.metadata.get("gains", "{}")).get("law", "pid"))


def overlay(a: Run, b: Run, model: RobotModel, path: Path) -> Path:
    """Joint and tool velocities: run A's reference, A's actual and B's actual, a panel each."""
    runs = [since_last_reset(a), since_last_reset(b)]
    kinematics = ChainKinematics(model)
    rows = [*model.joint_names, "tool vx", "tool vy", "tool vz"]
    figure, axes = plt.subplots(
        len(rows), 1, figsize=(11, 2.2 * len(rows)), sharex=True, layout="constrained"
    )
    figure.suptitle(
        f"{a.metadata.get('profile', 'A')} (A) against {b.metadata.get('profile', 'B')} (B)"
    )
    for label, (states, references), colour in (("A", runs[0], 0), ("B", runs[1], 3)):
        t = np.array([s.sim_time_s for s in states])
        q, qdot = np.array([s.position for s in states]), np.array([s.velocity for s in states])
        values = np.hstack([qdot, np.einsum("mij,mj->mi", kinematics.jacobian(q), qdot)[:, :3]])
        for i, axis in enumerate(axes):
            axis.plot(t, values[:, i], color=unit(actual_rgb(colour)), linewidth=1.0, label=label)
        if label == "A":
            tr = np.array([r.sim_time_s for r in references])
            ref = np.array([r.joint_velocity for r in references])
            for i, axis in enumerate(axes[: len(model.joints)]):
                axis.plot(
                    tr, ref[:, i], color=unit(reference_rgb(0)), linestyle="--", linewidth=2.0,
                    label="reference (A)", zorder=3,
                )  # fmt: skip
    for axis, row in zip(axes, rows, strict=True):
        axis.set_ylabel(row)
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("simulation time (s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def side_by_side(recording_a: Path, recording_b: Path, output_dir: Path) -> str:
    """Both runs' figures in two columns, and where the overlay plot went."""
    a, b = load_run(recording_a), load_run(recording_b)
    rows_a = _table(a, recorded_choice(a.metadata, None).model())
    rows_b = _table(b, recorded_choice(b.metadata, None).model())
    text = columns(["A (recorded)", "B (re-run)"], [rows_a, rows_b])
    plot = overlay(a, b, recorded_choice(a.metadata, None).model(), output_dir / "overlay.png")
    return "\n".join([text, "", f"overlay plot: {plot}"])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file of a run to re-run")
    parser.add_argument(
        "--output-dir", type=Path, help="where the files go (default: runs/resim-<timestamp>/)"
    )
    parser.add_argument("--output", type=Path, metavar="FILE.mcap", help="the new run's recording")
    add_profile_argument(parser, default=None, default_is="the recording's")
    for name in GAIN_FIELDS:
        parser.add_argument(
            f"--{name}",
            type=numbers(),
            metavar="V1,..,VN",
            help=f"start from these {name} gains, one per joint (default: the recording's)",
        )
    add_robot_arguments(parser)


def print_missing(differences: list[StreamDifference], *, same_controller: bool) -> None:
    """What one recording holds and the other does not: a stream only one run publishes (under
    the original profile the controller sends raw efforts, not drive commands), then the other
    messages of one recording only. Re-run as recorded, those are samples a recorder lost; under
    another profile or gains they are also that controller's own rate (the original's 100 Hz
    references). All had been called lost samples."""
    alone = [d for d in differences if not (d.messages_a and d.messages_b)]
    for d in alone:
        run = "the recording" if d.messages_a else "the re-run"
        print(f"{d.stream}: published by {run} only ({d.messages_a or d.messages_b} messages)")
    if not (lost := sum(d.missing for d in differences if d not in alone)):
        return
    why = (
        "samples its recorder lost"
        if same_controller
        else "the re-run's controller is another one (its own rate and streams)"
    )
    print(f"{lost} messages are in one recording only: {why}")


def main(args: argparse.Namespace) -> int:
    setup_logging("resim")
    output_dir = args.output_dir or Path("runs") / datetime.now().strftime("resim-%Y%m%d-%H%M%S")
    gains = {name: list(getattr(args, name)) for name in GAIN_FIELDS if getattr(args, name)}
    config = ResimConfig(
        recording=args.recording,
        output_dir=output_dir,
        output=args.output,
        profile=args.profile,
        gains=gains,
        robot=robot_choice(args) if robot_given(args) else None,
    )
    differences = resim(config, say=lambda text: print(f"velkin resim: {text}", flush=True))
    print(table(differences))
    largest = max((d.largest for d in differences), default=0.0)
    identical = all(d.identical for d in differences)
    print(f"largest difference: {largest:.3g}; {'identical' if identical else 'they differ'}")
    print_missing(differences, same_controller=config.same_controller)
    print(f"new recording: {config.new_recording}")
    realtime = run_metadata(config.recording).get("clock") == "realtime"
    if realtime:
        print(
            "the recording ran on the realtime clock: its commands took effect at the same "
            "periods here, and its states differ where its timing did (late periods, holds)"
        )
    if not config.same_controller:
        print(side_by_side(config.recording, config.new_recording, config.output_dir))
        return 0
    return 0 if identical or realtime else 1
