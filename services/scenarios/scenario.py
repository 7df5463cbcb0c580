"""`velkin scenario [NAME]`: a scenario against a running stack, and its figures.

part1 (any arm; the original's Part 1): three forward-kinematics poses and three
inverse-kinematics calls on the kinematics service, each solution put back through FK.

part2 (any arm; the original's Part 2): a joint-position reference per joint in turn, each held
--hold-s (10 s); the response every 0.01 s in part2.csv, a plot of reference against actual per
joint, and each step's rise, overshoot, settling and steady-state error.

arm (any arm; the default where the controller runs the computed_torque law): from
rest at --home (default: the robot's home, velkin.robot.home says how it is chosen), the tool
moves at 0.05 m/s along +y for 2 s holding its orientation, then along -z for 2 s, then turns at
wz = 0.3 rad/s for 2 s in place, then stops. Figures: linear (mm/s) and angular (mrad/s) RMS
error of the tool twist, orientation and position drift, the smallest joint-limit margin, how
the run ended.

task3 (the default where the controller runs a profile tuned for this robot: velkin
on rrbot): the original project's Task 3. From rest at --start-q, command the tool to move at
--velocity (default vy = 0.2 m/s) and keep it until the arm comes to rest at full stretch (or
--max-run-s passes). Every joint state and every controller reference is collected, and the
figures computed from them: end-effector velocity RMS error over the window from 0.5 s after
the command until the manipulability falls below the controller's slowdown threshold,
speed at rest before the command, how far joint 3 strayed, and how the arm ended.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from dataclasses import asdict
from datetime import datetime
from pathlib import Path

import zenoh

from velkin.process import numbers
from velkin.robot.model import RobotModel
from velkin.robot.selection import (
    RobotChoice,
    add_robot_arguments,
    choice_from_flags,
    robot_choice,
    robot_given,
)
from velkin.scenarios.arm_figures import ArmFigures
from velkin.scenarios.arm_scenario import ArmScenarioConfig, run_arm_scenario
from velkin.scenarios.part1_kinematics import run_part1
from velkin.scenarios.part2_joint_steps import Part2Config, run_part2
from velkin.scenarios.stack_watch import StackFailed, StackWatch
from velkin.scenarios.step_response import StepConfig, run_step
from velkin.scenarios.step_response import table as step_table
from velkin.scenarios.task3_figures import ScenarioConfig, Task3Figures
from velkin.scenarios.task3_scenario import add_max_run_argument, run_task3
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.rpc import RemoteError, call
from velkin.transport.same_robot import ask_robot, check_same_robot
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import NO_STACK_AFTER_S, wait_for_services

SCENARIOS = ("auto", "task3", "arm", "part1", "part2", "step")
#: The services a scenario runs on, watched while it runs (part1 needs the kinematics alone).
WATCHED = ("sim", "kinematics", "controller")


def commas(values: tuple[float, ...]) -> str:
    """A default as a user types it: 0,0.2,0."""
    return ",".join(f"{v:g}" for v in values)


def add_part2_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--hold-s",
        type=float,
        help=f"part2, step: how long each reference is held (default: {Part2Config.hold_s} s "
        f"for part2, {StepConfig.hold_s} s for step)",
    )
    parser.add_argument(
        "--output-dir",
        type=Path,
        help="part2, step: where the CSV and plots go (default: runs/<name>-<timestamp>/)",
    )
    parser.add_argument("--joint", help="step: the joint to step, by name (default: the first)")
    parser.add_argument(
        "--amplitude",
        type=float,
        default=0.1,
        help="step: rad or m, or per s (default: %(default)s)",
    )
    parser.add_argument(
        "--velocity-step",
        action="store_true",
        help="step: a step of the joint's velocity reference instead of its position",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "name",
        nargs="?",
        choices=SCENARIOS,
        default="auto",
        help="auto (default): task3 where the controller runs a profile tuned for this robot, "
        "arm where it runs computed_torque; part1: forward and inverse kinematics checked; "
        "part2: joint-position steps, their response and figures",
    )
    add_part2_arguments(parser)
    add_robot_arguments(parser)
    parser.add_argument(
        "--home",
        type=numbers(),
        metavar="Q1,..,QN",
        help="arm: the configuration to start from (default: the robot's home)",
    )
    parser.add_argument(
        "--velocity",
        type=numbers(3),
        default=ScenarioConfig.velocity,
        metavar="VX,VY,VZ",
        help=f"task3: tool velocity to command, m/s (default: {commas(ScenarioConfig.velocity)})",
    )
    parser.add_argument(
        "--start-q",
        type=numbers(3),
        default=ScenarioConfig.start_q,
        metavar="Q1,Q2,Q3",
        help=f"task3: configuration to start from (default: {commas(ScenarioConfig.start_q)})",
    )
    add_max_run_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_zenoh_arguments(parser)


def stack_robot(
    session: zenoh.Session, namespace: str, args: argparse.Namespace
) -> tuple[RobotChoice, RobotModel]:
    """The robot of the stack's simulator (sim/robot), unless --robot, --base or --tool chose one;
    a chosen one must be the simulator's (one line if not: a scenario for another arm had
    failed on the stack with `q has 3 entries, but tiago takes 7`)."""
    if robot_given(args):
        choice = robot_choice(args)
        model = choice.model()
        check_same_robot(
            session,
            namespace,
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="this scenario",
        )
        return choice, model
    robot = ask_robot(session, namespace, timeout_s=2.0, who="this scenario")
    if robot is None:  # no simulator (part1 needs only the kinematics service): the default
        choice = robot_choice(args)
        return choice, choice.model()
    choice = choice_from_flags(robot.robot_flags)
    model = choice.model()
    if model.urdf_sha256 != robot.urdf_sha256:
        raise ValueError(
            f"the simulator under {namespace!r} runs {robot.name!r}, which its flags "
            f"{robot.robot_flags} do not load here: give this scenario --robot"
        )
    return choice, model


def run_bound(session: zenoh.Session, namespace: str) -> tuple[bool, float | None]:
    """Whether the simulator runs lockstep, and where it stands before the scenario (until_s)."""
    try:
        status = call(session, namespace, sim.STATUS, sim.SimStatusRequest())
    except TimeoutError:
        return False, None
    return status.clock == "lockstep", status.until_s


def restore_bound(session: zenoh.Session, namespace: str, bound: tuple[bool, float | None]) -> None:
    """Give a lockstep simulator back the bound it had before a scenario that failed: else it
    stands where the scenario left it, accepting every command and moving nothing."""
    lockstep, until_s = bound
    if lockstep:
        with contextlib.suppress(TimeoutError):  # a stack that stopped answering: nothing to do
            call(session, namespace, sim.RUN, sim.RunRequest(until_s=until_s))


def arm_home(
    choice: RobotChoice, model: RobotModel, home: tuple[float, ...] | None
) -> tuple[float, ...]:
    """--home checked against the chain, or the robot's home."""
    if home is None:
        return choice.home()
    if (why := model.unfit_configuration(home, "--home")) is not None:
        raise ValueError(why)
    return home


def _run_part(
    session: zenoh.Session,
    namespace: str,
    scenario: str,
    *,
    model: RobotModel,
    choice: RobotChoice,
    args: argparse.Namespace,
) -> str:
    """Part 1, Part 2 or a step; its figures, as text to print."""
    home = arm_home(choice, model, args.home)
    out = args.output_dir or Path("runs") / datetime.now().strftime(f"{scenario}-%Y%m%d-%H%M%S")
    if scenario == "step":
        if args.joint is not None and args.joint not in model.joint_names:
            raise ValueError(f"--joint {args.joint}: {model.name}'s are {model.joint_names}")
        joint = model.joint_names.index(args.joint) if args.joint else 0
        config = StepConfig(
            home, joint, args.amplitude, args.velocity_step, args.hold_s or StepConfig.hold_s
        )
        figures, plot = run_step(session, namespace, model, config, out, progress=print)
        return json.dumps(asdict(figures), indent=2) if args.json else step_table(figures, plot)
    part = (
        run_part1(session, namespace, model, home)
        if scenario == "part1"
        else run_part2(
            session,
            namespace,
            model,
            Part2Config(home=home, hold_s=args.hold_s or Part2Config.hold_s),
            out,
            progress=print,
        )
    )
    return json.dumps(asdict(part), indent=2) if args.json else part.table()


def _run(
    session: zenoh.Session,
    namespace: str,
    scenario: str,
    *,
    model: RobotModel,
    choice: RobotChoice,
    args: argparse.Namespace,
) -> str:
    """The scenario on the stack; its figures, as text to print."""
    if scenario in ("part1", "part2", "step"):
        return _run_part(session, namespace, scenario, model=model, choice=choice, args=args)
    if scenario == "auto":
        gains = call(session, namespace, control.GAINS, control.GainsRequest())
        scenario = "arm" if gains.law == "computed_torque" else "task3"
    figures: Task3Figures | ArmFigures
    if scenario == "arm":
        config = ArmScenarioConfig(home=arm_home(choice, model, args.home))
        figures = run_arm_scenario(session, namespace, model, config, progress=print)
    else:
        task3 = ScenarioConfig(
            start_q=args.start_q, velocity=args.velocity, max_run_s=args.max_run_s
        )
        figures = run_task3(session, namespace, task3, progress=print)
    return json.dumps(asdict(figures), indent=2) if args.json else figures.table()


def main(args: argparse.Namespace) -> int:
    """The scenario, the stack watched under it: a service that changed or stopped answering
    fails the run in one line (its figures would be those of two runs, or none)."""
    options: ZenohOptions = zenoh_options(args)
    scenario = args.name
    services = ("kinematics",) if scenario == "part1" else WATCHED
    with open_session(options) as session:
        options = follow_the_stack(session, options)
        namespace = options.namespace
        try:
            wait_for_services(
                session, namespace, services, timeout_s=30.0, no_stack_after_s=NO_STACK_AFTER_S
            )
        except TimeoutError as error:  # a stack without a service it needs: one line
            print(f"velkin scenario: {error}", file=sys.stderr)
            return 3
        choice, model = stack_robot(session, namespace, args)
        bound = run_bound(session, namespace)
        try:
            with StackWatch(session, namespace, services) as watch:
                try:
                    text = _run(session, namespace, scenario, model=model, choice=choice, args=args)
                except TimeoutError as error:  # NoReply too: the stack stopped answering
                    watch.check()  # how it changed, where it did
                    raise StackFailed(f"the stack stopped answering: {error}") from None
                watch.check()
        except StackFailed as error:
            print(f"velkin scenario: {error}; no figures", file=sys.stderr)
            return 1
        except RemoteError as error:  # a request the stack refused (a start outside the limits)
            restore_bound(session, namespace, bound)
            print(f"velkin scenario: the stack refused: {error}; no figures", file=sys.stderr)
            return 1
        except BaseException:  # a refused command, ^C: the stack is left running as it was
            restore_bound(session, namespace, bound)
            raise
    print(text)
    return 0
