"""Seeded random commands, tool twists and joint velocities, on every arm of the catalog and on one
it was never tuned on (pybullet_data's xArm 6 with its gripper), with a scene close around the
tool: over 2,400 periods per arm the simulator's physics reports no contact between the arm and an
obstacle, and pybullet's closest points none between the links the controller checks. The real
controller core and the real physics, in lockstep in one process."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pybullet_data
import pytest
from scenes import guarded, pybullet_self_distance

from velkin.robot.catalog import home_position
from velkin.robot.collision import CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import Loop
from velkin.schemas.scene import Obstacle, Scene

NEVER_TUNED = str(Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_with_gripper.urdf")
ARMS = ["rrbot", "panda", "iiwa", "xarm6", NEVER_TUNED]
COMMANDS = 12  # each held for HOLD periods
HOLD = 200


def scene_around(body: RigidBody) -> list[Obstacle]:
    """A table under the tool, a post beside it and a ball in front of it, each placed at least
    3 cm from the arm at home (the arm's nearest point, as coal measures it)."""
    q = np.array(home_position(body.model))
    x, y, z = body.tool_pose(q)[:3, 3].tolist()
    reach = max(float(np.hypot(x, y)), 1e-9)
    out_x, out_y = x / reach, y / reach  # away from the base, in the horizontal plane
    # the table from under the tool outward: never over the base's column
    wanted: list[dict[str, Any]] = [
        {"name": "table", "box": [0.5, 0.5, 0.04],
         "position": [x + 0.2 * out_x, y + 0.2 * out_y, z - 0.08]},
        {"name": "post", "cylinder": [0.03, 0.5],
         "position": [x + 0.15 * out_x - 0.15 * out_y, y + 0.15 * out_y + 0.15 * out_x, z]},
        {"name": "ball", "sphere": 0.05,
         "position": [x + 0.1 * out_y, y - 0.1 * out_x, z + 0.12]},
    ]  # fmt: skip
    kept = []
    for obstacle in wanted:
        for _ in range(40):  # lowered (the table) or moved out until it is clear of the arm
            trial = msgspec.convert({"obstacles": [obstacle]}, type=Scene).obstacles
            near = CollisionModel(body, trial, self_collision=False).clearance(q).nearest
            if near is None or near[1] >= 0.03:
                kept.append(obstacle)
                break
            position = obstacle["position"]
            if obstacle["name"] == "table":
                position[2] -= 0.02
            else:
                position[0], position[1] = position[0] + 0.02 * out_x, position[1] + 0.02 * out_y
    assert len(kept) >= 2, "a scene close around the tool"
    return msgspec.convert({"obstacles": kept}, type=Scene).obstacles


def random_command(
    loop: Loop, random: np.random.Generator, limits: np.ndarray, obstacles: list[Obstacle]
) -> None:
    """A tool twist (most often toward an obstacle, 0.1 to 0.2 m/s), or joint velocities."""
    core = loop.core
    if random.random() < 0.7:
        axes = core.tool_axes
        tool = core.tool_pose(loop.simulator.state.position)[:3, 3]
        target = np.array(obstacles[int(random.integers(len(obstacles)))].position)
        if random.random() < 0.8:  # toward it
            linear = (target - tool) / max(float(np.linalg.norm(target - tool)), 1e-9)
        else:
            linear = random.normal(size=3) / np.sqrt(3.0)
        linear *= random.uniform(0.1, 0.2)
        twist = dict(zip(("vx", "vy", "vz"), linear.tolist(), strict=True))
        values = [twist.get(axis, float(random.uniform(-0.3, 0.3))) for axis in axes]
        core.set_command("end_effector_velocity", values, None, axes=axes)
    else:
        values = (random.uniform(-0.5, 0.5, size=limits.size) * np.minimum(limits, 1.0)).tolist()
        core.set_command("joint_velocity", values, None)


@pytest.mark.parametrize("robot", ARMS, ids=lambda r: Path(r).stem)
def test_random_commands_never_touch_the_scene_or_the_arm(robot: str) -> None:
    model = RobotChoice(robot).model()
    obstacles = scene_around(RigidBody(model))
    random = np.random.default_rng(len(model.joint_names) * 7919 + len(robot))
    limits = np.array(model.velocity_limits)
    with guarded(robot, obstacles) as (loop, _):
        collisions = loop.core.collisions
        assert collisions is not None
        self_pairs = [p for p in collisions.pair_names if p.split(":")[1] not in
                      {o.name for o in obstacles}]  # fmt: skip
        closest, slowed = np.inf, 0
        for _ in range(COMMANDS):
            random_command(loop, random, limits, obstacles)
            for _ in range(HOLD // 20):
                loop.run(20 * loop.simulator.config.period_s)
                closest = min(closest, pybullet_self_distance(loop, self_pairs))
                slowed += bool([n for n in loop.references[-1].limiters if "collision:" in n])
        scene = loop.simulator.physics.scene
        assert scene is not None
    assert scene.contact_steps == 0, (scene.contacts, scene.last_contact)
    assert closest > 0.0
    assert slowed > 0  # the dampers were put to work
