"""`velkin up --scene` with real processes in lockstep: the Panda's hand commanded straight down at
0.1 m/s onto a table 5 cm below it comes to rest at the margin, and the simulator, whose physics
holds the table as a fixed body, reports no contact between the arm and it at any step; the
controller's status names the pair and its distance, its references the limiter."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
from scenes import table_document, written_scene
from stacks import start_configured_stack

from velkin.robot.collision import DEFAULT_MARGIN_M, CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.collect import Collector
from velkin.scenarios.sim_clock import SimClock
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.scene import Scene
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session


def test_the_hand_rests_on_its_margin_above_the_table(tmp_path: Path) -> None:
    choice = RobotChoice("panda")
    body = RigidBody(choice.model())
    document = table_document(body, 0.05)
    scene = written_scene(tmp_path / "table.json", document)
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=choice,
        clock="lockstep",
        profile="auto",
        scene=scene,
        log_dir=tmp_path / "logs",
    )
    stack, config = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        ns = config.namespace
        collector = Collector(session, ns)
        clock = SimClock(session, ns, collector)
        start = clock.stand()
        down = control.EndEffectorVelocityCommand(vx=0, vy=0, vz=-0.1, wx=0, wy=0, wz=0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, down)
        clock.advance_to(start + 1.5)  # the table was 0.4 s away
        status = call(session, ns, control.STATUS, control.StatusRequest())
        sim_status = call(session, ns, sim.STATUS, sim.SimStatusRequest())
        clock.release()
        collector.collect()
    assert sim_status.obstacles == 1
    assert sim_status.contact_steps == 0  # pybullet: the arm never touched the table
    assert status.nearest_pair is not None
    assert status.nearest_pair.endswith(":table")
    assert status.nearest_distance_m == pytest.approx(DEFAULT_MARGIN_M, abs=0.001)
    assert [n for n in status.limiters if n.startswith("collision:") and n.endswith(":table")]
    obstacles = msgspec.convert(document, type=Scene).obstacles
    judge = CollisionModel(body, obstacles, self_collision=False)
    distances = []
    for state in collector.states:
        near = judge.clearance(np.array(state.position)).nearest
        distances.append(np.inf if near is None else near[1])
    assert len(distances) > 1400
    assert min(distances) >= DEFAULT_MARGIN_M - 0.001
