"""`velkin up --scene` with real processes in lockstep: the Panda's hand commanded straight down at
0.1 m/s onto a table 5 cm below it comes to rest at the margin, and the simulator, whose physics
holds the table as a fixed body, reports no contact between the arm and it at any step; the
controller's status names the pair and its distance, its references the limiter. The scene is on
the wire (NS/sim/scene): the recording keeps it, with its `/scene` for Foxglove; the Rerun view,
live and from the recording, draws the table where it is; and `velkin resim` of the recording
runs it again, the scene with it, to the bit."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
from foxglove_checks import foxglove_messages, validator
from rrd import column, entity_batches
from scenes import table_document, written_scene
from stacks import recorder_settled, run_velkin, start_configured_stack, stop_first

from velkin.recording.compare import compare_recordings
from velkin.recording.foxglove_scene import SCENE_TOPIC
from velkin.recording.mcap_io import load_run, topic_for_key
from velkin.robot.collision import DEFAULT_MARGIN_M, CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.collect import Collector
from velkin.scenarios.sim_clock import SimClock
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.scene import SCENE_CHANGE, SCENE_NOW, Obstacle, Scene, SceneChange, SceneRequest
from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.viewing.rerun_sinks import ViewerConfig
from velkin.viewing.viewer import convert


def document_position(document: dict[str, object]) -> list[float]:
    obstacles = document["obstacles"]
    assert isinstance(obstacles, list)
    position: list[float] = obstacles[0]["position"]
    return position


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
        record=tmp_path / "run.mcap",
        rrd=tmp_path / "live.rrd",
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
        asked = call(session, ns, SCENE_NOW, SceneRequest())
        clock.release()
        collector.collect()
        last = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        stop_first(stack, ["controller", "kinematics", "sim"])
        recorder_settled(session, ns, topic_for_key(sim.JOINT_STATES.key_in(ns)), last.seq)
    run = load_run(tmp_path / "run.mcap")
    assert [o.name for o in asked.obstacles] == ["table"]
    assert run.scenes == [asked]  # the recording keeps the scene the simulator answers
    (update,) = [m for _, _, m in foxglove_messages(tmp_path / "run.mcap", ns)[SCENE_TOPIC]]
    validator("foxglove.SceneUpdate").validate(update)  # Foxglove's own schema
    (entity,) = update["entities"]
    assert entity["id"] == "obstacle/table"
    assert entity["frame_id"] == choice.model().base_link
    assert entity["cubes"][0]["size"] == {"x": 0.5, "y": 0.6, "z": 0.04}
    offline = tmp_path / "offline.rrd"
    convert(tmp_path / "run.mcap", ViewerConfig(robot=choice, save=offline))
    for rrd in (tmp_path / "live.rrd", offline):
        table = entity_batches(rrd)["/world/scene/table"]
        half = column(table, "Boxes3D:half_sizes")
        assert half == [[pytest.approx([0.25, 0.3, 0.02])]], rrd.name
        assert column(table, "Boxes3D:centers") == [[pytest.approx(document_position(document))]]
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

    # velkin resim runs the recording again with the scene it had: the same run, to the bit
    result = run_velkin("resim", str(tmp_path / "run.mcap"), "--output-dir", str(tmp_path / "re"),
                        timeout_s=240)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert "largest difference: 0; identical" in result.stdout
    assert load_run(tmp_path / "re" / "run.mcap").scenes == [asked]
    for difference in compare_recordings(tmp_path / "run.mcap", tmp_path / "re" / "run.mcap"):
        assert difference.largest == 0.0, difference


def wall_ahead(body: RigidBody, q: list[float], gap_m: float) -> dict[str, object]:
    """A wall across y, `gap_m` ahead of the arm's nearest point along +y at q (coal's)."""
    x, y, z = body.tool_pose(np.array(q))[:3, 3].tolist()
    face = y + gap_m
    for _ in range(6):
        wall: dict[str, object] = {
            "name": "wall",
            "box": [0.6, 0.02, 0.6],
            "position": [x, face + 0.01, z],
        }
        obstacles = msgspec.convert({"obstacles": [wall]}, type=Scene).obstacles
        near = CollisionModel(body, obstacles, self_collision=False).clearance(np.array(q))
        face += gap_m - (near.nearest[1] if near.nearest else 1.0)
    return wall


def test_a_wall_put_before_the_moving_hand_is_kept_clear_of_from_its_first_state(
    tmp_path: Path,
) -> None:
    """sim/scene_change at run time: the reference answering the first state in the new scene
    already slows the hand for the wall 1.5 cm ahead of it; the hand stops at the margin, the
    physics never touches the wall; `velkin resim` gives the change again, to the bit."""
    choice = RobotChoice("panda")
    body = RigidBody(choice.model())
    scene = written_scene(tmp_path / "table.json", table_document(body, 0.05))
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}", robot=choice, clock="lockstep",
        profile="auto", scene=scene, log_dir=tmp_path / "logs", record=tmp_path / "run.mcap",
    )  # fmt: skip
    stack, config = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        ns = config.namespace
        collector = Collector(session, ns)
        clock = SimClock(session, ns, collector)
        start = clock.stand()
        along = control.EndEffectorVelocityCommand(vx=0, vy=0.1, vz=0, wx=0, wy=0, wz=0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, along)
        clock.advance_to(start + 0.5)  # under way at 0.1 m/s
        here = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        wall = msgspec.convert(wall_ahead(body, here.position, 0.015), type=Obstacle)
        changed = call(session, ns, SCENE_CHANGE, SceneChange(add=[wall]))
        clock.advance_to(start + 1.5)
        sim_status = call(session, ns, sim.STATUS, sim.SimStatusRequest())
        clock.release()
        collector.collect()
        last = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        stop_first(stack, ["controller", "kinematics", "sim"])
        recorder_settled(session, ns, topic_for_key(sim.JOINT_STATES.key_in(ns)), last.seq)
    assert changed.version == 1
    assert [o.name for o in changed.obstacles] == ["table", "wall"]
    first = min(s.seq for s in collector.states if s.scene == 1)
    answer = next(r for r in collector.references if r.seq == first)
    assert [n for n in answer.limiters if n.endswith(":wall")], answer.limiters
    assert sim_status.contact_steps == 0
    judge = CollisionModel(body, changed.obstacles, self_collision=False)
    after = [s for s in collector.states if s.scene == 1]
    nearest = [judge.clearance(np.array(s.position)).nearest for s in after]
    assert min(n[1] for n in nearest if n is not None) >= DEFAULT_MARGIN_M - 0.001
    result = run_velkin("resim", str(tmp_path / "run.mcap"), "--output-dir", str(tmp_path / "re"),
                        timeout_s=240)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert "largest difference: 0; identical" in result.stdout
    assert "sim/scene_change" in result.stdout  # the change, given again
    assert [s.version for s in load_run(tmp_path / "re" / "run.mcap").scenes] == [0, 1]
