"""What keeping clear costs: the controller's compute for one period (its core's update) on the
Panda under computed torque, and the lockstep loop's steps per second in one process (the real
simulator and controller core), with a five-obstacle scene (and the arm's own pairs, as --scene
checks them) beside the same with no scene: both loops live in one process, run 100 periods at a
time in turn.

    python benchmarks/collision_cost.py [--robot panda] [--periods 3000] [--json]

The tool is commanded at 0.05 m/s along y from home, past a table 8 cm below the hand, a post,
a ball and two walls, every obstacle within reach, some within the influence distance. Targets
(issue 26): the compute at most 1.5x its cost with no scene; the steps per second within 20 %.
"""

from __future__ import annotations

import argparse
import time
from contextlib import ExitStack
from typing import Any

import msgspec
import numpy as np
from stats import latency_summary, latency_text, print_json, print_table

from velkin.controller.laws import build_core
from velkin.controller.profiles import choose_profile
from velkin.robot.catalog import home_position, load_model
from velkin.robot.collision import CollisionModel
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.scenarios.local_loop import Loop
from velkin.schemas.scene import Obstacle, Scene
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator

WARM_UP = 300  # periods before the timing: the reference under way, the caches warm
CHUNK = 100  # periods of one case before the other's


def five_obstacles(model: RobotModel) -> list[Obstacle]:
    """A table under the hand, a post and a ball beside the tool's path, two walls behind and
    beside the arm, placed from the tool's pose at home."""
    body = RigidBody(model)
    x, y, z = body.tool_pose(np.array(home_position(model)))[:3, 3].tolist()
    document = {"obstacles": [
        {"name": "table", "box": [0.6, 0.8, 0.04], "position": [x + 0.1, y, z - 0.1]},
        {"name": "post", "cylinder": [0.03, 0.6], "position": [x + 0.15, y + 0.25, z - 0.2]},
        {"name": "ball", "sphere": 0.05, "position": [x - 0.05, y - 0.25, z + 0.1]},
        {"name": "back_wall", "box": [0.02, 1.5, 1.5], "position": [-0.5, 0.0, 0.5]},
        {"name": "side_wall", "box": [1.5, 0.02, 1.5], "position": [0.3, y + 0.6, 0.5]},
    ]}  # fmt: skip
    return msgspec.convert(document, type=Scene).obstacles


class Case:
    """One case's loop, live for the whole run: the real simulator (the obstacles in its physics)
    and the controller's core (keeping clear of them), the tool commanded along y."""

    def __init__(self, model: RobotModel, obstacles: list[Obstacle] | None, stack: ExitStack):
        self.physics = stack.enter_context(Physics(model))
        body = stack.enter_context(RigidBody(model))
        config = SimConfig(clock="lockstep", initial_q=home_position(model))
        self.simulator = Simulator(self.physics, config, lambda _state: None)
        self.core = build_core(choose_profile("auto", model), model, body)
        if obstacles is not None:
            self.physics.add_scene(obstacles)
            self.core.collisions = CollisionModel(body, obstacles)
        Loop(self.simulator, self.core).command_tool(0.0, 0.05, 0.0)
        self.times: list[float] = []
        self.loop_s, self.binding = 0.0, 0

    def run(self, periods: int, *, timed: bool = True) -> None:
        """`periods` lockstep periods; core.update's time for each, and the loop's wall time."""
        core, simulator = self.core, self.simulator
        started_loop = time.perf_counter()
        for _ in range(periods):
            state = simulator.state
            started = time.perf_counter()
            command, reference = core.update(state)
            elapsed = time.perf_counter() - started
            simulator.on_command(command)
            if timed:
                self.times.append(elapsed)
                names = [] if reference is None else reference.limiters
                self.binding += bool([n for n in names if n.startswith("collision:")])
        if timed:
            self.loop_s += time.perf_counter() - started_loop

    def figures(self) -> dict[str, Any]:
        scene, collisions = self.physics.scene, self.core.collisions
        return {
            "compute": latency_summary(self.times),
            "steps_per_s": len(self.times) / self.loop_s,
            "periods_slowed_by_a_damper": self.binding,
            "contact_steps": 0 if scene is None else scene.contact_steps,
            "pairs": 0 if collisions is None else collisions.pairs,
        }


def measure(robot: str, periods: int) -> dict[str, Any]:
    """Both cases side by side in this process, CHUNK periods of one and then of the other,
    so that each sees the machine as the other does (its speed varies from minute to minute)."""
    model = load_model(robot)
    obstacles = {"no scene": None, "five obstacles and the arm's own pairs": five_obstacles(model)}
    with ExitStack() as stack:
        cases = {name: Case(model, scene, stack) for name, scene in obstacles.items()}
        for case in cases.values():
            case.run(WARM_UP, timed=False)
        for _ in range(max(1, periods // CHUNK)):
            for case in cases.values():
                case.run(CHUNK)
        result: dict[str, Any] = {"robot": robot, "periods": periods, "cases": {}}
        for name, case in cases.items():
            result["cases"][name] = case.figures()
    bare, scene = (result["cases"][name] for name in obstacles)
    result["compute_ratio"] = scene["compute"]["median_us"] / bare["compute"]["median_us"]
    result["compute_ratio_p99"] = scene["compute"]["p99_us"] / bare["compute"]["p99_us"]
    result["steps_ratio"] = scene["steps_per_s"] / bare["steps_per_s"]
    return result


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="panda", help="the arm (default: panda)")
    parser.add_argument("--periods", type=int, default=3000, help="periods timed per case")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    result = measure(args.robot, args.periods)
    if args.json:
        print_json(result)
        return 0
    rows = []
    for name, case in result["cases"].items():
        rows.append((f"{name}: compute", latency_text(case["compute"])))
        rows.append((f"{name}: steps/s in one process", f"{case['steps_per_s']:,.0f}"))
        rows.append((f"{name}: pairs checked, periods slowed, contact steps",
                     f"{case['pairs']}, {case['periods_slowed_by_a_damper']}, "
                     f"{case['contact_steps']}"))  # fmt: skip
    rows.append(
        (
            "compute with / without, median (p99)",
            f"{result['compute_ratio']:.2f}x ({result['compute_ratio_p99']:.2f}x)",
        )
    )
    rows.append(("steps/s with / without", f"{result['steps_ratio']:.2f}"))
    print_table(f"Keeping clear, {result['robot']}, {result['periods']} periods per case", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
