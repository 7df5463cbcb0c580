"""The controller's compute for one period (its core's update: what `controller/status` reports as
compute), on the real simulator in one process, with the rigid-body model velkin uses (Pinocchio:
velkin.robot.rigid_body) beside the engines it used before, in the same run: velkin's numpy chain
kinematics for one configuration and pybullet's dynamics (a DIRECT client), behind the same
interface; and Pinocchio's with the period's SVD by np.linalg.svd, as before velkin.robot.svd
called LAPACK's gufunc without numpy's wrapper (the Panda's tool rows, every period).

    python benchmarks/controller_compute.py [--robot panda] [--periods 3000] [--json]

The tool is commanded at 0.05 m/s along y on every row the law follows (the Panda's computed
torque: the QP each period; rrbot's PID: the closed-form inverse), both in the controller's
process as in the stack. Targets (issue 25): the Panda's computed torque with the QP <= 100 us
median, rrbot's PID <= 50 us. Runs alternate between the two models, so that the machine's
drift falls on both alike.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from stats import latency_summary, latency_text, print_json, print_table

from velkin.controller.laws import build_core
from velkin.controller.profiles import choose_profile
from velkin.robot import diffik
from velkin.robot.catalog import home_position, load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.dynamics import PybulletDynamics
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.scenarios.local_loop import Loop
from velkin.sim.config import SimConfig
from velkin.sim.physics import Physics
from velkin.sim.simulator import Simulator

Array = NDArray[np.float64]
WARM_UP = 300  # periods before the timing: the reference under way, the caches warm


class EnginesBefore(PybulletDynamics):
    """RigidBody's interface from the engines velkin used before Pinocchio: the baseline."""

    def __init__(self, model: RobotModel) -> None:
        super().__init__(model)
        self.chain = ChainKinematics(model)

    def pose_and_jacobian(self, q: ArrayLike) -> tuple[Array, Array]:
        return self.chain.pose_and_jacobian(np.asarray(q, dtype=np.float64))

    def tool_pose(self, q: ArrayLike) -> Array:
        return self.pose_and_jacobian(q)[0]

    def jacobian(self, q: ArrayLike) -> Array:
        return self.pose_and_jacobian(q)[1]

    def joint_inertias(self, q: ArrayLike) -> Array:
        result: Array = 1.0 / np.diag(np.linalg.inv(self.mass_matrix(list(q))))  # type: ignore[arg-type]
        return result


def update_times(model: RobotModel, engine: Any, periods: int) -> list[float]:
    """core.update's time for each of `periods` periods, the law's `engine` as its model."""
    profile = choose_profile("auto", model)
    with Physics(model) as physics:
        config = SimConfig(clock="lockstep", initial_q=home_position(model))
        simulator = Simulator(physics, config, lambda _state: None)
        core = build_core(profile, model, engine)
        loop = Loop(simulator, core)
        loop.command_tool(0.0, 0.05, 0.0)
        times = []
        for index in range(WARM_UP + periods):
            state = simulator.state
            started = time.perf_counter()
            command, _ = core.update(state)
            elapsed = time.perf_counter() - started
            simulator.on_command(command)
            if index >= WARM_UP:
                times.append(elapsed)
        return times


@contextmanager
def numpy_svd(wanted: bool) -> Iterator[None]:
    """The period's SVD by np.linalg.svd (numpy's checks and conversions around LAPACK), as
    before velkin.robot.svd, where `wanted`."""
    if not wanted:
        yield
        return
    fast = vars(diffik)["full_svd"]  # the name diffik calls, put back after
    setattr(diffik, "full_svd", np.linalg.svd)  # noqa: B010 (not an attribute diffik exports)
    try:
        yield
    finally:
        setattr(diffik, "full_svd", fast)  # noqa: B010


def measure(robot: str, periods: int, rounds: int = 3) -> dict[str, Any]:
    model = load_model(robot)
    body = RigidBody(model)
    engines = {"pinocchio": body, "numpy and pybullet": EnginesBefore(model)}
    cases = {**{name: (engine, False) for name, engine in engines.items()},
             "pinocchio, np.linalg.svd": (body, True)}  # fmt: skip
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, (engine, numpy_wrapper) in cases.items():
            with numpy_svd(numpy_wrapper):
                times[name] += update_times(model, engine, periods // rounds)
    for engine in engines.values():
        engine.close()
    summaries = {name: latency_summary(values) for name, values in times.items()}
    return {
        "robot": robot,
        "law": choose_profile("auto", model).law,
        "periods": sum(len(values) for values in times.values()) // len(times),
        "compute": summaries,
        "speed_up": summaries["numpy and pybullet"]["median_us"]
        / summaries["pinocchio"]["median_us"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="panda", help="the arm (default: panda)")
    parser.add_argument("--periods", type=int, default=3000, help="periods timed per model")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    result = measure(args.robot, args.periods)
    if args.json:
        print_json(result)
        return 0
    rows = [(name, latency_text(figures)) for name, figures in result["compute"].items()]
    rows.append(("speed-up (medians)", f"{result['speed_up']:.2f}x"))
    print_table(
        f"Controller compute per period, {result['robot']} ({result['law']} law), "
        f"{result['periods']} periods per model",
        rows,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
