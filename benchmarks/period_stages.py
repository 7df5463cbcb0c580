"""Where one control period's time goes, stage by stage: the real simulator and controller core
in one process (as the in-process floor of benchmarks/control_loop.py), with the messages a
period makes encoded, decoded and put on a real Zenoh session as the processes do, and each
stage's functions timed on the way.

    python benchmarks/period_stages.py [--robot rrbot] [--periods 3000] [--json]

Per period, median and p99 in microseconds, of each stage's own time (a stage called inside
another counts for itself, not for its caller):
- physics: pybullet's steps and the drive law's efforts (sim/physics.py, sim/drive.py)
- state: the joint state the simulator measures and builds (Simulator._measure)
- kinematics: forward kinematics, Jacobians and the inverse velocity (robot/kinematics.py,
  robot/chain_kinematics.py, robot/rigid_body.py; the kinematics service's answer, computed here)
- dynamics: the mass matrix, gravity and inverse dynamics (robot/rigid_body.py)
- limits and QP: the reference limits, the effort budget and the QP (controller/
  reference_limits.py, robot/diffik.py)
- message build: the drive command (CoreBase._drive) and the tool state for observers
- encode, decode: msgspec, for the state, the drive command, the reference and the tool state
- put: Zenoh puts of the four streams, on a publisher a second session subscribes to
- the rest: the law's and the simulator's own Python between those
The whole period is printed beside the same loop untimed in the same run (the timers' own cost is
the difference). The tool is commanded at 0.05 m/s along y (the law's tool rows), so that every
period also asks for the inverse velocity.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import Any

import zenoh
from stats import latency_summary, latency_text, print_json, print_table

from velkin.controller.profiles import choose_profile
from velkin.controller.tool_stream import ToolStream
from velkin.robot.catalog import load_model
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas import base
from velkin.schemas.sim import DriveCommand, JointState
from velkin.stack.launch import free_loopback_port
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import StreamPublisher, declare_stream_publisher

#: The functions each stage is made of: (module, "Class.method" or "function").
STAGES: dict[str, tuple[tuple[str, str], ...]] = {
    "physics": (
        ("velkin.sim.physics", "Physics.step"),
        ("velkin.sim.physics", "Physics.apply"),
        ("velkin.sim.physics", "Physics.state"),
        ("velkin.sim.drive", "DriveLaw.effort"),
    ),
    "state": (("velkin.sim.simulator", "Simulator._measure"),),
    "kinematics": (
        ("velkin.robot.kinematics", "Kinematics.forward_position"),
        ("velkin.robot.kinematics", "Kinematics.jacobian"),
        ("velkin.robot.kinematics", "Kinematics.manipulability"),
        ("velkin.robot.kinematics", "Kinematics.inverse_velocity"),
        ("velkin.robot.chain_kinematics", "ChainKinematics.frames"),
        ("velkin.robot.chain_kinematics", "ChainKinematics.tool_pose"),
        ("velkin.robot.chain_kinematics", "ChainKinematics.forward_position"),
        ("velkin.robot.chain_kinematics", "ChainKinematics.jacobian"),
        ("velkin.robot.chain_kinematics", "ChainKinematics.pose_and_jacobian"),
        ("velkin.robot.rigid_body", "RigidBody.pose_and_jacobian"),
        ("velkin.robot.rigid_body", "RigidBody.tool_pose"),
    ),
    "dynamics": (
        ("velkin.robot.rigid_body", "RigidBody.inverse_dynamics"),
        ("velkin.robot.rigid_body", "RigidBody.gravity"),
        ("velkin.robot.rigid_body", "RigidBody.mass_matrix"),
    ),
    "limits and QP": (
        ("velkin.controller.reference_limits", "limit_reference"),
        ("velkin.controller.reference_limits", "effort_budget"),
        ("velkin.controller.reference_limits", "effort_limited"),
        ("velkin.controller.reference_limits", "held_at_end_stops"),
        ("velkin.robot.diffik", "solve_qp"),
        ("velkin.robot.diffik", "solve_damped"),
        ("velkin.robot.diffik", "solve_exact"),
    ),
    "message build": (
        ("velkin.controller.period", "CoreBase._drive"),
        ("velkin.controller.period", "CoreBase._effort_command"),
        ("velkin.controller.tool_stream", "ToolStream.at"),
    ),
    "encode": (("velkin.schemas.base", "encode"),),
    "decode": (("velkin.schemas.base", "decode"),),
    "put": (("velkin.transport.streams", "StreamPublisher.put"),),
}
REST = "the rest"


class StageClock:
    """Each stage's own time in the current period: a timed call's time, less that of the timed
    calls inside it (which their own stages count)."""

    def __init__(self) -> None:
        self.period: dict[str, float] = defaultdict(float)
        self._inner: list[float] = []  # the timed calls' time inside each open timed call

    def timed(self, stage: str, function: Callable[..., Any]) -> Callable[..., Any]:
        inner, period = self._inner, self.period

        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            inner.append(0.0)
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - started
                period[stage] += elapsed - inner.pop()
                if inner:
                    inner[-1] += elapsed

        return wrapper


@contextmanager
def stages_timed(clock: StageClock) -> Iterator[None]:
    """Every STAGES function timed by `clock` while in the block: on its class, or, for a
    module's function, wherever a velkin module holds it (`from x import f` copies the name)."""
    undo: list[tuple[Any, str, Any]] = []
    try:
        for stage, functions in STAGES.items():
            for module_name, name in functions:
                module = sys.modules[module_name]
                owner_name, _, attribute = name.rpartition(".")
                if owner_name:
                    owner = getattr(module, owner_name)
                    original = owner.__dict__[attribute]
                    undo.append((owner, attribute, original))
                    setattr(owner, attribute, clock.timed(stage, original))
                    continue
                original = getattr(module, attribute)
                wrapped = clock.timed(stage, original)
                for holder in _holders(original):
                    for key, value in list(vars(holder).items()):
                        if value is original:
                            undo.append((holder, key, original))
                            setattr(holder, key, wrapped)
        yield
    finally:
        for owner, attribute, original in reversed(undo):
            setattr(owner, attribute, original)


def _holders(function: object) -> list[ModuleType]:
    return [
        module
        for name, module in list(sys.modules.items())
        if name.startswith("velkin") and any(v is function for v in vars(module).values())
    ]


class Wire:
    """The messages of a period as the processes send them: each encoded, put on a stream a
    second session subscribes to, and decoded where it is received."""

    def __init__(self, session: zenoh.Session, loop: Loop) -> None:
        self.publishers: dict[str, StreamPublisher] = {
            name: declare_stream_publisher(session, f"bench/{name}")
            for name in ("joint_states", "drive", "reference", "tool")
        }
        self.tool = ToolStream(loop.core)

    def period(self, loop: Loop) -> None:
        state = base.decode(self._sent("joint_states", loop.simulator.state), JointState)
        command, reference = loop.core.update(state)
        if isinstance(command, DriveCommand):
            loop.simulator.on_command(base.decode(self._sent("drive", command), DriveCommand))
        else:
            loop.simulator.on_command(command)
        if reference is not None:
            self._sent("reference", reference)
            self._sent("tool", self.tool.at(state, reference))

    def _sent(self, stream: str, message: Any) -> bytes:
        payload = base.encode(message)
        self.publishers[stream].put(payload)
        return payload


def measure(robot: str, periods: int) -> dict[str, Any]:
    model = load_model(robot)
    profile = choose_profile("auto", model)
    port = free_loopback_port()
    listen = ZenohOptions(mode="peer", listen=(f"tcp/127.0.0.1:{port}",))
    connect = ZenohOptions(mode="peer", connect=(f"tcp/127.0.0.1:{port}",))
    with (
        open_session(listen) as sender,
        open_session(connect) as receiver,
        control_loop(profile, model=model) as loop,
    ):
        received = receiver.declare_subscriber("bench/**", zenoh.handlers.RingChannel(16))
        wire = Wire(sender, loop)
        loop.command_tool(0.0, 0.05, 0.0)
        for _ in range(200):  # the reference gets under way; the subscriber is known
            wire.period(loop)
        untimed = []
        for _ in range(periods):
            started = time.perf_counter()
            wire.period(loop)
            untimed.append(time.perf_counter() - started)
        clock = StageClock()
        per_stage: dict[str, list[float]] = {stage: [] for stage in (*STAGES, REST)}
        timed = []
        with stages_timed(clock):
            for _ in range(periods):
                clock.period.clear()
                started = time.perf_counter()
                wire.period(loop)
                whole = time.perf_counter() - started
                timed.append(whole)
                for stage in STAGES:
                    per_stage[stage].append(clock.period.get(stage, 0.0))
                per_stage[REST].append(whole - sum(clock.period.values()))
        del received
    return {
        "robot": robot,
        "law": profile.law,
        "periods": periods,
        "stages": {stage: latency_summary(values) for stage, values in per_stage.items()},
        "stage_mean_us": {
            stage: 1e6 * sum(values) / len(values) for stage, values in per_stage.items()
        },
        "period_timed": latency_summary(timed),
        "period_untimed": latency_summary(untimed),
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="rrbot", help="the arm (default: rrbot)")
    parser.add_argument("--periods", type=int, default=3000, help="periods measured, each way")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    result = measure(args.robot, args.periods)
    if args.json:
        print_json(result)
        return 0
    total = sum(result["stage_mean_us"].values())
    rows = [
        (
            stage,
            f"{latency_text(figures, digits=1, width=7)}  "
            f"{100 * result['stage_mean_us'][stage] / total:4.1f} % of the mean period",
        )
        for stage, figures in result["stages"].items()
    ]
    for name, key in (("period, timed", "period_timed"), ("period, untimed", "period_untimed")):
        rows.append((name, latency_text(result[key], digits=1, width=7)))
    print_table(
        f"One period of {result['robot']} ({result['law']} law) in one process, "
        f"{result['periods']} periods, per stage",
        rows,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
