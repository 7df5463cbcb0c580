"""What keeping clear costs: the controller's compute for one period (its core's update) on the
Panda under computed torque, and the lockstep loop's steps per second in one process (the real
simulator and controller core), with a five-obstacle scene (and the arm's own pairs, as --scene
checks them) beside the same with no scene, in one run, alternating.

    python benchmarks/collision_cost.py [--robot panda] [--periods 3000] [--json]

The tool is commanded at 0.05 m/s along y from home, past a table 8 cm below the hand, a post,
a ball and two walls, every obstacle within reach, some within the influence distance. Targets
(issue 26): the compute at most 1.5x its cost with no scene; the steps per second within 20 %.
"""

from __future__ import annotations

import argparse
import time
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


def timed_run(model: RobotModel, obstacles: list[Obstacle] | None, periods: int) -> dict[str, Any]:
    """core.update's time for each of `periods` periods, and the loop's steps per second."""
    profile = choose_profile("auto", model)
    with Physics(model) as physics, RigidBody(model) as body:
        config = SimConfig(clock="lockstep", initial_q=home_position(model))
        simulator = Simulator(physics, config, lambda _state: None)
        core = build_core(profile, model, body)
        if obstacles is not None:
            physics.add_scene(obstacles)
            core.collisions = CollisionModel(body, obstacles)
        loop = Loop(simulator, core)
        loop.command_tool(0.0, 0.05, 0.0)
        times, binding = [], 0
        started_loop = 0.0
        for index in range(WARM_UP + periods):
            if index == WARM_UP:
                started_loop = time.perf_counter()
            state = simulator.state
            started = time.perf_counter()
            command, reference = core.update(state)
            elapsed = time.perf_counter() - started
            simulator.on_command(command)
            if index >= WARM_UP:
                times.append(elapsed)
                names = [] if reference is None else reference.limiters
                binding += bool([n for n in names if n.startswith("collision:")])
        steps_per_s = periods / (time.perf_counter() - started_loop)
        contacts = 0 if physics.scene is None else physics.scene.contact_steps
        pairs = 0 if core.collisions is None else core.collisions.pairs
    return {"times": times, "steps_per_s": steps_per_s, "binding": binding,
            "contacts": contacts, "pairs": pairs}  # fmt: skip


def measure(robot: str, periods: int, rounds: int = 3) -> dict[str, Any]:
    model = load_model(robot)
    cases = {"no scene": None, "five obstacles and the arm's own pairs": five_obstacles(model)}
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, obstacles in cases.items():
            runs[name].append(timed_run(model, obstacles, periods // rounds))
    result: dict[str, Any] = {"robot": robot, "periods": periods, "cases": {}}
    for name, parts in runs.items():
        result["cases"][name] = {
            "compute": latency_summary([t for part in parts for t in part["times"]]),
            "steps_per_s": float(np.median([part["steps_per_s"] for part in parts])),
            "periods_slowed_by_a_damper": sum(part["binding"] for part in parts),
            "contact_steps": sum(part["contacts"] for part in parts),
            "pairs": parts[0]["pairs"],
        }
    bare, scene = (result["cases"][name] for name in cases)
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
