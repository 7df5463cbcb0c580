"""`velkin demo`: a scenario end to end, recorded, viewed and plotted: the original's Task 3 on
rrbot (the default), the arm scenario on any other arm (--robot panda, iiwa, a URDF file).

It starts a router on a free loopback port of its own, the recorder and the viewer, then the
simulator, the kinematics service and the controller. Task 3 commands vy = 0.2 m/s from rest and
keeps it until the arm comes to rest at full stretch; the arm scenario (velkin scenario --help)
moves the tool along +y, then -z, holding its orientation, then turns it in place. It stops
everything cleanly and leaves in --output-dir
(default runs/<timestamp>/): run.mcap, run.rrd, the PNG plots and summary.json, with a table of
what was measured. Headless by default; --spawn also opens a Rerun viewer where there is a display.
Its keys live under the robot's name (rrbot/, panda/, a URDF's robot name), so that a recording
says whose arm it holds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from velkin.controller.profiles import DEFAULT_PROFILE, add_profile_argument, choose_profile
from velkin.process import setup_logging
from velkin.recording.mcap_io import load_run
from velkin.robot.selection import (
    RobotChoice,
    add_robot_arguments,
    add_scene_argument,
    robot_choice,
)
from velkin.scenarios.arm_figures import ArmFigures
from velkin.scenarios.arm_scenario import ArmScenarioConfig, run_arm_scenario
from velkin.scenarios.part1_kinematics import run_part1
from velkin.scenarios.part2_joint_steps import Part2Config, run_part2
from velkin.scenarios.task3_figures import ScenarioConfig
from velkin.scenarios.task3_scenario import add_max_run_argument, run_task3
from velkin.schemas import sim
from velkin.schemas.scene import load_scene
from velkin.schemas.sim import Clock
from velkin.sim.config import add_clock_argument
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, add_loop_cpu_argument, start_stack
from velkin.transport.namespaces import robot_namespace
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.viewing.plot import plot_run

log = logging.getLogger("velkin.demo")


@dataclass(frozen=True)
class DemoConfig:
    """How the demo runs and where it leaves its files."""

    output_dir: Path
    robot: RobotChoice = field(default_factory=RobotChoice)
    profile: str = DEFAULT_PROFILE
    clock: Clock = "lockstep"
    spawn: bool = False
    listen: str | None = None  # None: a free loopback port
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    part: int = 3  # of the original project: 1 kinematics, 2 joint positions, 3 velocities
    scene: Path | None = None  # obstacles the arm is kept clear of (docs/safety.md)
    loop_cpu: int | None = None  # the one CPU simulator, kinematics and controller run on


def channel_counts(recording: Path) -> dict[str, int]:
    """Messages per channel, from the finished file's own statistics; 0 for a channel declared
    with no message written (a short run's /tf: `velkin demo --part 1` crashed on it)."""
    with recording.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:
        return {}
    counts = summary.statistics.channel_message_counts
    return {summary.channels[i].topic: counts.get(i, 0) for i in sorted(summary.channels)}


def _run_scenario(
    session: zenoh.Session, namespace: str, config: DemoConfig, law: str, say: Any
) -> Any:
    """Part 1 or 2 when asked; else the arm scenario under the computed-torque law, or the
    original's Task 3."""
    model, home = config.robot.model(), config.robot.home()
    if config.part == 1:
        say(f"running Part 1 (kinematics) on {config.robot.robot}")
        return run_part1(session, namespace, model, home)
    if config.part == 2:
        say(f"running Part 2 (joint positions) on {config.robot.robot} ({config.clock} clock)")
        return run_part2(
            session, namespace, model, Part2Config(home=home), config.output_dir, progress=say
        )
    name = "the arm scenario" if law == "computed_torque" else "Task 3"
    say(f"running {name} on {config.robot.robot} ({config.clock} clock)")
    if law == "computed_torque":
        arm = ArmScenarioConfig(home=config.robot.home())
        return run_arm_scenario(session, namespace, config.robot.model(), arm, progress=say)
    return run_task3(session, namespace, config.scenario, progress=say)


def _stack_config(config: DemoConfig) -> UpConfig:
    """The demo's stack: recorded and viewed; in lockstep, standing at t = 0 for the scenario
    to drive every step (velkin.scenarios.sim_clock)."""
    out = config.output_dir
    return UpConfig(
        namespace=robot_namespace(config.robot.name()),
        listen=config.listen or f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=config.robot,
        clock=config.clock,
        profile=config.profile,
        until_s=0.0 if config.clock == "lockstep" else None,
        log_dir=out / "logs",
        record=out / "run.mcap",
        rrd=out / "run.rrd",
        spawn_viewer=config.spawn,
        scene=config.scene,
        loop_cpu=config.loop_cpu,
    )


def run_demo(config: DemoConfig, *, say: Any = print) -> dict[str, Any]:
    """Run the demo; the summary it also writes to summary.json."""
    out = config.output_dir
    out.mkdir(parents=True, exist_ok=True)
    law = choose_profile(config.profile, config.robot.model()).law  # one that does not fit: here
    up = _stack_config(config)
    recording, view, namespace = out / "run.mcap", out / "run.rrd", up.namespace
    with Stack(up.options, log_dir=up.log_dir) as stack:
        say(
            "starting router, recorder, viewer, simulator, kinematics, controller on "
            f"{up.listen}, under {namespace}/"
        )
        start_stack(up, stack)
        with open_session(up.options) as session:
            before = call(session, namespace, sim.STATUS, sim.SimStatusRequest())
            started = time.monotonic()
            figures = _run_scenario(session, namespace, config, law, say)
            elapsed = time.monotonic() - started
            after = call(session, namespace, sim.STATUS, sim.SimStatusRequest())
        say("stopping the stack")
        codes = stack.stop()
    say("plotting")
    windows = figures.rms_windows_s() if hasattr(figures, "rms_windows_s") else []
    plots = (
        []
        if config.part == 1
        else plot_run(load_run(recording), out, model=config.robot.model(), windows=windows)
    )
    summary = {
        "scenario": {1: "part1", 2: "part2"}.get(
            config.part, "arm" if isinstance(figures, ArmFigures) else "task3"
        ),
        "table": figures.table(),
        "figures": asdict(figures),
        "control_rate_hz": (after.periods - before.periods) / elapsed,
        "run_wall_s": elapsed,
        "exit_codes": codes,
        "messages_per_channel": channel_counts(recording),
        "files": {
            "recording": str(recording),
            "rerun": str(view),
            "plots": [str(p) for p in plots],
            "summary": str(out / "summary.json"),
            "logs": str(out / "logs"),
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def report(summary: dict[str, Any]) -> str:
    """The table the demo ends with."""
    counts = summary["messages_per_channel"]
    files = summary["files"]
    lines = [
        "",
        summary["table"],
        f"{'control rate achieved':<36}  {summary['control_rate_hz']:.0f} Hz "
        f"({summary['run_wall_s']:.1f} s of wall time)",
        "",
        f"messages recorded: {sum(counts.values())} on {len(counts)} channels",
        *(f"  {count:>8}  {topic}" for topic, count in counts.items()),
        "",
        "files:",
        f"  {files['recording']}",
        f"  {files['rerun']}",
        *(f"  {path}" for path in files["plots"]),
        f"  {files['summary']}",
        "",
        f"open the view:      {command('rerun')} {files['rerun']}",
        f"inspect the record: {command('rerun')} mcap info {files['recording']}",
        f"replay it:          {command('velkin')} replay {files['recording']} "
        "--as-namespace replay",
        f"in Foxglove:        open {files['recording']}, import the layout from "
        f"`{command('velkin')} foxglove-layout` (docs/recordings.md)",
    ]
    return "\n".join(lines)


def command(name: str) -> str:
    """A command of this installation as the user can type it where they are: its bare name when
    it is on PATH, else its path (after `make demo`, .venv/bin is not on PATH: the hints had said
    `rerun` and `velkin`, which the shell did not find)."""
    here = Path(sys.executable).parent / name
    if shutil.which(name) == str(here) or not here.exists():
        return name
    with contextlib.suppress(ValueError):
        return str(here.relative_to(Path.cwd()))
    return str(here)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--output-dir", type=Path, help="where the files go (default: runs/<timestamp>/)"
    )
    add_robot_arguments(parser)
    add_profile_argument(parser, default=DemoConfig.profile)
    add_clock_argument(parser, default=DemoConfig.clock)
    parser.add_argument(
        "--part",
        type=int,
        choices=(1, 2, 3),
        default=DemoConfig.part,
        help="which part of the original project: 1 forward and inverse kinematics, 2 "
        "joint-position steps, 3 (default) Task 3's tool velocity, or the arm scenario",
    )
    parser.add_argument(
        "--spawn", action="store_true", help="also open a Rerun viewer (needs a display)"
    )
    parser.add_argument(
        "--listen",
        metavar="ENDPOINT",
        help="the router's endpoint (default: a free port on 127.0.0.1)",
    )
    add_max_run_argument(parser)
    add_scene_argument(parser, "the run's world: in the physics, kept clear of, drawn, recorded")
    add_loop_cpu_argument(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("demo")
    output_dir = args.output_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    if args.scene is not None:
        load_scene(args.scene)  # a scene that cannot be used: one line, before anything starts
    config = DemoConfig(
        output_dir=output_dir,
        robot=robot_choice(args),
        profile=args.profile,
        clock=args.clock,
        spawn=args.spawn,
        listen=args.listen,
        scenario=ScenarioConfig(max_run_s=args.max_run_s),
        part=args.part,
        scene=args.scene,
        loop_cpu=args.loop_cpu,
    )
    summary = run_demo(config, say=lambda text: print(f"velkin demo: {text}", flush=True))
    print(report(summary))
    return 0
