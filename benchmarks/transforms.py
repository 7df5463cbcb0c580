"""What the URDF tree's transforms cost an observer per joint state: Foxglove's /tf (the recorder,
`velkin foxglove`) and ROS 2's (`velkin ros2`), beside decoding the joint state itself.

    python benchmarks/transforms.py [--robot NAME ...] [--rounds R] [--json]

For each arm, at random configurations: the baseline, msgspec decoding one joint state's JSON
(what the recorder does to every sample anyway); Foxglove's FrameTransforms for one state alone
and per state in a batch of 50 (the recorder's batch: one state at a time cost too much); and
ROS 2's TFMessage in CDR for one state (the bridge sends one per 20 ms of simulation time,
--tf-rate-hz). Median and p99 per state, in microseconds, measured in turns in the same run.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import msgspec
import numpy as np
from stats import latency_summary, print_json, print_table

from velkin.recording.foxglove import FoxgloveScene
from velkin.robot.catalog import load_model, robot_names
from velkin.robot.model import RobotModel
from velkin.robot.tree_poses import TreePoses
from velkin.ros2 import messages
from velkin.schemas import sim
from velkin.schemas.base import decode

BATCH = 50


def cases(
    model: RobotModel, rng: np.random.Generator
) -> dict[str, tuple[Callable[[], object], int]]:
    """Each case by its name."""
    low = np.maximum(model.position_lower, -np.pi)
    high = np.minimum(model.position_upper, np.pi)
    q = rng.uniform(low, high, size=(BATCH, len(low)))
    n = len(model.joint_names)
    state = msgspec.json.encode(
        sim.JointState(
            seq=1, stamp_ns=1, sim_time_s=0.0, name=model.joint_names,
            position=q[0].tolist(), velocity=[0.0] * n, effort=[0.0] * n,
        )
    )  # fmt: skip
    scene, tree = FoxgloveScene(model, model.urdf_text), TreePoses(model)
    stamps = list(range(BATCH))
    return {
        "baseline: decode a joint state (JSON)": (lambda: decode(state, sim.JointState), 1),
        "Foxglove /tf, one state": (lambda: scene.frame_transforms(q[:1], stamps[:1]), 1),
        f"Foxglove /tf, a batch of {BATCH}": (lambda: scene.frame_transforms(q, stamps), BATCH),
        "ROS 2 /tf (CDR), one state": (
            lambda: messages.tf_message(tree.joints, tree.poses(q[:1]), 0, 1),
            1,
        ),
    }


def measure(model: RobotModel, rounds: int) -> dict[str, dict[str, float]]:
    samples: dict[str, list[float]] = {}
    calls = cases(model, np.random.default_rng(11))
    for _ in range(rounds):  # in turns, so that every case sees the same machine
        for name, (call, states) in calls.items():
            started = time.perf_counter()
            call()
            samples.setdefault(name, []).append((time.perf_counter() - started) / states)
    return {name: latency_summary(values) for name, values in samples.items()}


def row(summary: dict[str, float], baseline_us: float) -> str:
    median, p99 = summary["median_us"], summary["p99_us"]
    return f"{median:7.1f} / {p99:7.1f}   x{median / baseline_us:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", nargs="+", default=list(robot_names()))
    parser.add_argument("--rounds", type=int, default=2000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = {robot: measure(load_model(robot), args.rounds) for robot in args.robot}
    if args.json:
        print_json(results)
        return
    for robot, result in results.items():
        baseline = result["baseline: decode a joint state (JSON)"]["median_us"]
        print_table(
            f"{robot}: per joint state, median / p99 (us), and the median as times the baseline",
            [(name, row(s, baseline)) for name, s in result.items()],
        )


if __name__ == "__main__":
    main()
