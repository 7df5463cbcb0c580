"""`velkin`: one command, a subcommand per process and per client action."""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

import velkin
from velkin.process import StartupError, die_with_parent, missing_extra
from velkin.scheduling import add_cpus_argument, take_cpus

#: subcommand -> (module, one-line help). Modules load only when their subcommand runs, so that
#: a command whose optional dependency is missing says which extra to install (velkin.process).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "velkin.scenarios.demo",
        "run a scenario end to end (Task 3 on rrbot, the arm scenario on others): record, "
        "view, plot, summarise",
    ),
    "up": ("velkin.stack.up", "start router, simulator, kinematics and controller together"),
    "router": ("velkin.stack.router", "run a Zenoh router (a Python session in router mode)"),
    "kinematics": (
        "velkin.kinematics.service",
        "serve forward/inverse position and velocity kinematics",
    ),
    "sim": ("velkin.sim.service", "simulate the arm in pybullet and publish its joint states"),
    "controller": (
        "velkin.controller.service",
        "control the arm (computed torque and a QP for any arm; velkin's PID on rrbot)",
    ),
    "scenario": (
        "velkin.scenarios.scenario",
        "run a scenario on a running stack and measure it",
    ),
    "record": ("velkin.recording.recorder", "record every message under the namespace to MCAP"),
    "view": ("velkin.viewing.viewer", "stream a run to Rerun, live or from a recording"),
    "foxglove": (
        "velkin.viewing.foxglove_live",
        "serve a running stack to Foxglove (WebSocket): topics, /tf, services, gains",
    ),
    "ros2": (
        "velkin.ros2.bridge",
        "be a ROS 2 node on rmw_zenoh: /joint_states, /tf, and MoveIt Servo's commands",
    ),
    "replay": (
        "velkin.recording.replay",
        "publish a recording back onto Zenoh in its original timing",
    ),
    "plot": ("velkin.viewing.plot", "draw PNG figures of a recorded run"),
    "resim": ("velkin.scenarios.resim", "run a recording's inputs again, and compare the runs"),
    "export": ("velkin.recording.export", "write a recording's channels as CSV files"),
    "foxglove-layout": (
        "velkin.viewing.foxglove_layout",
        "write a Foxglove layout for a run: the arm in 3D, tool and joint velocities",
    ),
    "teleop": (
        "velkin.clients.teleop",
        "drive the tool from the keyboard (a dead-man on each key)",
    ),
    "call": ("velkin.clients.call", "send one request to a velkin queryable and print the reply"),
    "ps": ("velkin.stack.ps", "list what runs under a namespace: service, pid, host, uptime"),
    "down": ("velkin.stack.down", "stop a stack that `velkin up` runs under a namespace"),
}
#: The subcommands that run as processes of a stack, each of which takes --cpus.
PROCESSES = ("router", "kinematics", "sim", "controller", "record", "view", "foxglove", "ros2")


def load_command(parser: argparse.ArgumentParser, name: str, module_name: str) -> ModuleType:
    """The subcommand's module; one line naming the extra (exit 2) when it needs one missing."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        extra = missing_extra(error)
        if extra is None:
            raise
        parser.exit(2, f"velkin {name}: {extra}\n")


class VersionAction(argparse.Action):
    """`velkin --version`: the version read only when asked (velkin.__version__)."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: object, **__: object) -> None:
        print(f"velkin {velkin.__version__}")
        parser.exit()


#: What OpenBLAS reads for its thread count, in its order.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def single_threaded_blas() -> None:
    """OpenBLAS on one thread in every velkin process, unless one of BLAS_THREAD_VARIABLES says
    otherwise; set before numpy loads it. velkin's matrices are a few joints wide, which
    OpenBLAS runs on one thread anyway, and starting its pool cost each process about 0.1 s of
    CPU (docs/architecture.md, benchmarks/process_start.py)."""
    if not any(name in os.environ for name in BLAS_THREAD_VARIABLES):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


#: The control loop's processes, which every period passes through: simulator and controller.
LOOP_COMMANDS = ("sim", "controller")
#: Zenoh's thread pools (ZENOH_RUNTIME, in RON) in the loop's processes unless ZENOH_RUNTIME is
#: set: all five handed over to one pool of one thread. By Zenoh's default (acc, net, tx and app
#: a thread each, rx two) a sample in woke the thread of the pool holding its link (acc or net)
#: and both of rx's, and one out woke tx: five wake-ups a lockstep period in each loop process,
#: against three and a half on one thread (docs/architecture.md, benchmarks/zenoh_runtime.py).
#: The other processes keep Zenoh's default: with every process on one thread (the observers'
#: and the router's too), the loop beside a recorder and a viewer ran slower. velkin's callbacks
#: and queryables run on threads of their own, fed through bounded channels: one that falls 256
#: samples behind stalls the process's one Zenoh thread until it catches up.
LOOP_ZENOH_RUNTIME = (
    "(acc: (handover: app), net: (handover: app), rx: (handover: app), tx: (handover: app), "
    "app: (worker_threads: 1))"
)


def zenoh_pools(command: str) -> None:
    """LOOP_ZENOH_RUNTIME in a loop process, unless ZENOH_RUNTIME is set; before the command
    opens its first session (Zenoh reads the variable then)."""
    if command in LOOP_COMMANDS:
        os.environ.setdefault("ZENOH_RUNTIME", LOOP_ZENOH_RUNTIME)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """The parser; only the module of the subcommand being run is imported."""
    parser = argparse.ArgumentParser(
        prog="velkin",
        description="Velocity-level kinematics and control of robot arms over Eclipse Zenoh "
        "(any serial arm from its URDF: --robot).",
        epilog="Run `velkin COMMAND --help` for the flags of each command.",
    )
    parser.add_argument("--version", action=VersionAction, help="show velkin's version and exit")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    chosen = next((word for word in argv if not word.startswith("-")), None)
    for name, (module_name, summary) in COMMANDS.items():
        if name != chosen:
            commands.add_parser(name, help=summary)
            continue
        module = load_command(parser, name, module_name)
        sub = commands.add_parser(
            name,
            help=summary,
            description=(module.__doc__ or summary).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(sub)
        if name in PROCESSES:
            add_cpus_argument(sub)
        sub.set_defaults(run=module.main, parser=sub)
    return parser


def refuse_unknown(parser: argparse.ArgumentParser, unknown: list[str]) -> None:
    """argparse's "unrecognized arguments" (exit status 2), each mistyped flag with the
    command's flag it is closest to: `velkin up --clok lockstep` names --clock."""
    flags = [flag for action in parser._actions for flag in action.option_strings]
    said = []
    for word in unknown:
        close = difflib.get_close_matches(word.partition("=")[0], flags, n=1)
        said.append(
            f"{word} (did you mean {close[0]}?)" if word.startswith("-") and close else word
        )
    parser.error(f"unrecognized arguments: {' '.join(said)}")


def main(argv: Sequence[str] | None = None) -> int:
    die_with_parent()
    single_threaded_blas()  # before the command's module imports numpy
    words = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(words)
    args, unknown = parser.parse_known_args(words)
    if unknown:
        refuse_unknown(getattr(args, "parser", parser), unknown)
    try:
        zenoh_pools(args.command)  # before the command opens a session
        take_cpus(getattr(args, "cpus", None))  # before the command starts a thread
        return int(args.run(args))
    except KeyboardInterrupt:
        return 130
    except (FileNotFoundError, ValueError, StartupError) as error:
        print(f"velkin {args.command}: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
