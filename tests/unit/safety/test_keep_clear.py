"""The arm never hits the world or itself, and is slowed only toward what it would hit: the real
controller core and the real simulator's physics, in lockstep in one process, with the scene's
obstacles as fixed bodies in pybullet.

Judged by pybullet, which shares no code with the controller's distances (coal): its contact
points between the arm and each obstacle at every physics step (SceneBodies' count), its closest
points between the arm's links, and the tool's speed from the measured joint velocities.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np
import pytest
from scenes import guarded, pybullet_self_distance, table_at

from velkin.controller.keep_clear import CollisionSettings
from velkin.robot.collision import DEFAULT_MARGIN_M, CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import Loop
from velkin.schemas.scene import Obstacle, Scene

MARGIN = DEFAULT_MARGIN_M
SPEED = 0.1  # m/s, as the issue commands it


@dataclass
class Run:
    """Each period's tool velocity (measured) and the controller's limiters."""

    tool: list[np.ndarray]
    limiters: list[list[str]]
    contact_steps: int
    self_contacts: int = 0


def run_for(loop: Loop, body: RigidBody, seconds: float) -> Run:
    physics, tool, limiters = loop.simulator.physics, [], []
    for _ in range(round(seconds / loop.simulator.config.period_s)):
        loop.run(loop.simulator.config.period_s)
        q, qdot = physics.state()[:2]
        tool.append((body.jacobian(np.array(q)) @ np.array(qdot))[:3])
        limiters.append(loop.references[-1].limiters)
    assert physics.scene is not None
    return Run(tool, limiters, physics.scene.contact_steps)


def table_distance(loop: Loop, obstacles: list[Obstacle]) -> float:
    """The arm's distance to the table at the measured q, as a model of the test's own measures
    it (coal's, as the controller's; pybullet's contacts are the independent judge)."""
    q = np.array(loop.simulator.physics.state()[0])
    judge = CollisionModel(loop.core.dynamics, obstacles, self_collision=False)
    clearance = judge.clearance(q)
    near = [
        distance
        for name, distance in zip(clearance.names, clearance.distances.tolist(), strict=True)
        if name.endswith(":table")
    ]
    return min(near, default=np.inf)


@pytest.mark.parametrize("robot", ["panda", "rrbot"])
def test_commanded_down_onto_a_table_it_rests_at_the_margin(robot: str) -> None:
    body = RigidBody(RobotChoice(robot).model())
    table = table_at(body, 0.05)
    with guarded(robot, table) as (loop, body):
        loop.command_tool(0.0, 0.0, -SPEED)
        closest, run = np.inf, Run([], [], 0)
        for _ in range(25):  # 2.5 s: at 0.1 m/s the table was 0.5 s away
            part = run_for(loop, body, 0.1)
            run.tool += part.tool
            run.limiters += part.limiters
            run.contact_steps = part.contact_steps
            closest = min(closest, table_distance(loop, table))
        assert run.contact_steps == 0  # pybullet: the arm never touched the table
        assert closest >= MARGIN - 0.001
        assert table_distance(loop, table) == pytest.approx(MARGIN, abs=0.001)  # at rest there
        assert float(np.linalg.norm(run.tool[-1])) < 0.001
        assert next(n for n in run.limiters[-1] if n.startswith("collision:")).endswith(":table")


@pytest.mark.parametrize("robot", ["panda", "rrbot"])
def test_along_the_table_it_goes_on_while_down_stops(robot: str) -> None:
    body = RigidBody(RobotChoice(robot).model())
    with guarded(robot, table_at(body, 0.05)) as (loop, body):
        loop.command_tool(0.5 * SPEED, 0.0, -SPEED)
        run = run_for(loop, body, 1.5)
    at_rest = np.array(run.tool[-300:])  # the last 0.3 s, down long stopped at the margin
    assert run.contact_steps == 0
    assert at_rest[:, 0].min() >= 0.95 * 0.5 * SPEED
    assert np.abs(at_rest[:, 2]).max() < 0.001


@pytest.mark.parametrize("robot", ["panda", "rrbot"])
def test_away_from_a_near_obstacle_it_is_not_slowed(robot: str) -> None:
    body = RigidBody(RobotChoice(robot).model())
    with guarded(robot, table_at(body, 0.03)) as (loop, body):  # inside the influence distance
        loop.command_tool(0.0, 0.0, SPEED)
        run = run_for(loop, body, 0.6)
    ramped = np.array(run.tool[300:])  # once the acceleration's ramp is over
    assert ramped[:, 2].min() >= 0.99 * SPEED
    assert not [n for names in run.limiters for n in names if n.startswith("collision:")]


FOLDS = {  # a joint jog from home that folds the arm into itself, and the pair it closes
    "panda": ([0, 0, 0, 0, 0, -1.0, 0], "collision:panda_link5:panda_hand"),  # after 1.02 rad
    "xarm6": ([0, 0, 1.0, 0, 0, 0], "collision:link1:link4"),  # after 0.82 rad
}


@pytest.mark.parametrize("robot", sorted(FOLDS))
def test_a_joint_command_that_folds_the_wrist_into_the_arm_stops_at_the_margin(robot: str) -> None:
    """The Panda's joint 6 at -1 rad/s from home puts its hand into link 5; the xArm 6's joint 3
    at +1 rad/s its forearm into its shoulder (as a UR's would)."""
    command, pair = FOLDS[robot]
    with guarded(robot, []) as (loop, _):
        collisions = loop.core.collisions
        assert collisions is not None
        self_pairs = [p for p in collisions.pair_names if p.count(":") == 1]
        loop.core.set_command("joint_velocity", command, None)
        closest = np.inf
        for _ in range(20):  # 2 s: twice what it needs to hit
            loop.run(0.1)
            closest = min(closest, pybullet_self_distance(loop, self_pairs))
        limiters = loop.references[-1].limiters
        speed = float(np.abs(loop.simulator.physics.state()[1]).max())
    assert pair in limiters
    assert closest > 0.0  # pybullet: the links never met
    # pybullet's distance is coal's less its 1 mm margin, and its hulls of the xArm's meshes
    # differ from coal's by up to 2 mm more (test_collision_model.py)
    assert closest >= MARGIN - 0.003
    assert speed < 1e-3


def test_the_settings_make_no_model_unless_asked() -> None:
    body = RigidBody(RobotChoice("rrbot").model())
    assert CollisionSettings().model(body) is None
    assert CollisionSettings(self_collision=True).model(body) is not None


def test_rrbots_task3_stops_short_of_a_post_on_its_line() -> None:
    """Task 3's command (vy = 0.2 m/s from home, the tool at (0.9, 1.0, 1.0)) with a post on its
    line 0.25 m ahead: the tool's rod stops at the margin toward it, the status names the post."""
    post = msgspec.convert({"obstacles": [
        {"name": "post", "cylinder": [0.04, 0.6], "position": [0.9, 1.3, 0.9]},
    ]}, type=Scene).obstacles  # fmt: skip
    with guarded("rrbot", post) as (loop, body):
        loop.command_tool(0.0, 0.2, 0.0)
        run = run_for(loop, body, 3.0)
        tool_y = float(body.tool_pose(np.array(loop.simulator.physics.state()[0]))[1, 3])
        nearest = loop.core.nearest_pair
    assert run.contact_steps == 0
    assert nearest is not None
    assert nearest[0].endswith(":post")
    assert nearest[1] == pytest.approx(MARGIN, abs=0.001)
    assert tool_y < 1.3 - 0.04 - MARGIN + 1e-3  # short of the post's face
    assert abs(float(run.tool[-1][1])) < 0.001  # no speed toward it left
    # what is left of the command is along the post's face: the tool's rod, a box turned a
    # little off square by the time it arrives, creeps round the post at 2 mm/s (measured)
    assert float(np.linalg.norm(run.tool[-1])) < 0.005
    assert [n for n in run.limiters[-1] if n.endswith(":post")]
