"""`velkin up --scene` with real processes in lockstep, one run of the Panda:
1. its hand commanded straight down at 0.1 m/s onto a table 5 cm below comes to rest at the
   margin; the controller's status names the pair and its distance, its references the limiter;
2. commanded along y, it goes on along the table at the command's speed;
3. a wall put 1.5 cm before the moving hand (sim/scene_change) is kept clear of from the first
   state in the new scene: the reference answering that state already names it;
and the simulator, whose physics holds both as fixed bodies, reports no contact at any step. The
references carry the nearest pair with its witness points (on the table's top, at rest), which
the live Foxglove face (`velkin foxglove`), the recording and both .rrd files draw. The
scene is on the wire (NS/sim/scene): the recording keeps both versions, with `/scene` for
Foxglove; the Rerun view, live and from the recording, draws them; and `velkin resim` of the
recording runs it again, the change given at the same state, to the bit, leaving out the pair of
the arm's own links that the run's SRDF left out (`--srdf`)."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import numpy as np
import pytest
from foxglove_checks import foxglove_messages, validator
from foxglove_client import SUBPROTOCOLS, FoxgloveClient, foxglove_server
from rrd import column, entity_batches
from scenes import table_document, written_scene
from stacks import recorder_settled, run_velkin, start_configured_stack, stop_first
from websockets.sync.client import connect

from velkin.recording.compare import compare_recordings
from velkin.recording.foxglove_scene import NEAREST_PAIR_TOPIC, SCENE_TOPIC
from velkin.recording.mcap_io import load_run, topic_for_key
from velkin.robot.collision import DEFAULT_MARGIN_M, CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.collect import Collector
from velkin.scenarios.resim import recorded_limit_flags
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


def test_the_arm_is_kept_clear_of_a_scene_and_of_its_change(tmp_path: Path) -> None:
    choice = RobotChoice("panda")
    body = RigidBody(choice.model())
    document = table_document(body, 0.05)
    srdf = tmp_path / "panda.srdf"  # one pair of the chain's, one of a link beyond it
    srdf.write_text(
        '<robot name="panda"><disable_collisions link1="panda_link2" link2="panda_link4"/>'
        '<disable_collisions link1="panda_link1" link2="camera_mount"/></robot>'
    )
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}", robot=choice, clock="lockstep",
        profile="auto", scene=written_scene(tmp_path / "table.json", document),
        controller_arguments=("--srdf", str(srdf)),
        log_dir=tmp_path / "logs", record=tmp_path / "run.mcap", rrd=tmp_path / "live.rrd",
    )  # fmt: skip
    stack, config = start_configured_stack(config)
    with (
        stack,
        open_session(config.options) as session,
        foxglove_server(config) as (url, _),
        connect(url, subprotocols=SUBPROTOCOLS, max_queue=None, close_timeout=1) as socket,  # type: ignore[arg-type]
    ):
        face = FoxgloveClient(socket)  # the live Foxglove face, as Foxglove's 3D panel asks it
        face.wait_for([NEAREST_PAIR_TOPIC], [], timeout_s=10)
        segments_live = face.subscribe(NEAREST_PAIR_TOPIC)
        ns = config.namespace
        collector = Collector(session, ns)
        clock = SimClock(session, ns, collector)
        start = clock.stand()
        down = control.EndEffectorVelocityCommand(vx=0, vy=0, vz=-0.1, wx=0, wy=0, wz=0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, down)
        clock.advance_to(start + 1.0)  # the table was 0.4 s away
        at_rest = call(session, ns, control.STATUS, control.StatusRequest())
        face.pump(1.0)
        live = [json.loads(data) for _, data in face.received.data.get(segments_live, [])]
        along = control.EndEffectorVelocityCommand(vx=0, vy=0.1, vz=-0.1, wx=0, wy=0, wz=0)
        call(session, ns, control.END_EFFECTOR_VELOCITY, along)  # still pressed down
        clock.advance_to(start + 1.5)
        here = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        wall = msgspec.convert(wall_ahead(body, here.position, 0.015), type=Obstacle)
        changed = call(session, ns, SCENE_CHANGE, SceneChange(add=[wall]))
        clock.advance_to(start + 2.0)
        sim_status = call(session, ns, sim.STATUS, sim.SimStatusRequest())
        asked = call(session, ns, SCENE_NOW, SceneRequest())
        clock.release()
        collector.collect()
        last = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        stop_first(stack, ["controller", "kinematics", "sim"])
        recorder_settled(session, ns, topic_for_key(sim.JOINT_STATES.key_in(ns)), last.seq)
    # 1. at rest on the table's margin
    assert at_rest.nearest_pair is not None
    assert at_rest.nearest_pair.endswith(":table")
    assert at_rest.nearest_distance_m == pytest.approx(DEFAULT_MARGIN_M, abs=0.001)
    assert [n for n in at_rest.limiters if n.startswith("collision:") and n.endswith(":table")]
    # the references' nearest pair at rest: its witness points on the table's top (the base
    # link's frame) and on the arm, as far apart as its distance (what the views draw)
    resting = [r for r in collector.references if start + 0.8 <= r.sim_time_s < start + 1.0]
    top = document_position(document)[2] + 0.02
    for reference in resting:
        nearest = reference.nearest
        assert nearest is not None
        assert nearest.pair.endswith(":table"), nearest
        assert nearest.distance_m == pytest.approx(DEFAULT_MARGIN_M, abs=0.001)
        assert nearest.second[2] == pytest.approx(top, abs=1e-6)
        apart = float(np.linalg.norm(np.subtract(nearest.second, nearest.first)))
        assert apart == pytest.approx(nearest.distance_m, abs=1e-6)
    assert live, "the live face's /nearest_pair"
    for update in live:
        validator("foxglove.SceneUpdate").validate(update)
    drawn = live[-1]["entities"][0]  # at rest: the pair on the table, drawn in the base frame
    assert drawn["frame_id"] == choice.model().base_link
    assert {m["key"]: m["value"] for m in drawn["metadata"]}["pair"].endswith(":table")
    # 2. along it at the command's speed, down still held off
    sliding = [s for s in collector.states if start + 1.3 <= s.sim_time_s < start + 1.5]
    speeds = [body.jacobian(np.array(s.position)) @ np.array(s.velocity) for s in sliding]
    assert min(float(v[1]) for v in speeds) >= 0.95 * 0.1
    assert max(abs(float(v[2])) for v in speeds) < 0.001
    # 3. the wall, from the first state in its scene
    assert changed.version == 1
    assert asked == changed
    assert [o.name for o in changed.obstacles] == ["table", "wall"]
    first = min(s.seq for s in collector.states if s.scene == 1)
    answer = next(r for r in collector.references if r.seq == first)
    assert [n for n in answer.limiters if n.endswith(":wall")], answer.limiters
    # never touched, never nearer than the margin less a millimetre (coal's judge, the test's)
    assert sim_status.obstacles == 2
    assert sim_status.contact_steps == 0
    judge = CollisionModel(body, changed.obstacles, self_collision=False)
    distances = [judge.clearance(np.array(s.position)).distances for s in collector.states]
    assert len(distances) > 1900
    assert min(float(d.min(initial=np.inf)) for d in distances) >= DEFAULT_MARGIN_M - 0.001
    check_recorded_scene(tmp_path, choice, ns, document, [asked])


def check_recorded_scene(
    tmp_path: Path, choice: RobotChoice, ns: str, document: dict[str, object], last: list[Scene]
) -> None:
    """The recording, its /scene, both .rrd files and a resim hold the run's two scenes."""
    run = load_run(tmp_path / "run.mcap")
    assert [s.version for s in run.scenes] == [0, 1]
    assert run.scenes[1:] == last
    updates = [m for _, _, m in foxglove_messages(tmp_path / "run.mcap", ns)[SCENE_TOPIC]]
    assert len(updates) == 2
    for update in updates:
        validator("foxglove.SceneUpdate").validate(update)  # Foxglove's own schema
    assert [e["id"] for e in updates[1]["entities"]] == ["obstacle/table", "obstacle/wall"]
    segments = [m for _, _, m in foxglove_messages(tmp_path / "run.mcap", ns)[NEAREST_PAIR_TOPIC]]
    assert segments  # each change of the nearest pair, its segment in the base link's frame
    for update in segments:
        validator("foxglove.SceneUpdate").validate(update)
    assert segments[-1]["entities"][0]["frame_id"] == choice.model().base_link
    assert len(segments[-1]["entities"][0]["lines"][0]["points"]) == 2
    table = updates[0]["entities"][0]
    assert table["frame_id"] == choice.model().base_link
    assert table["cubes"][0]["size"] == {"x": 0.5, "y": 0.6, "z": 0.04}
    offline = tmp_path / "offline.rrd"
    convert(tmp_path / "run.mcap", ViewerConfig(robot=choice, save=offline))
    for rrd in (tmp_path / "live.rrd", offline):
        batches = entity_batches(rrd)
        half = column(batches["/world/scene/table"], "Boxes3D:half_sizes")
        assert half == [[pytest.approx([0.25, 0.3, 0.02])]] * 2, rrd.name  # in both scenes
        centre = column(batches["/world/scene/table"], "Boxes3D:centers")[0]
        assert centre == [pytest.approx(document_position(document))]
        assert column(batches["/world/scene/wall"], "Boxes3D:half_sizes")  # from its scene on
        strips = column(batches["/world/nearest_pair"], "LineStrips3D:strips")
        assert strips, rrd.name
        assert all(len(strip[0]) == 2 for strip in strips if strip), rrd.name
    result = run_velkin("resim", str(tmp_path / "run.mcap"), "--output-dir", str(tmp_path / "re"),
                        timeout_s=240)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert "largest difference: 0; identical" in result.stdout
    assert "sim/scene_change" in result.stdout  # the change, given again
    again = load_run(tmp_path / "re" / "run.mcap")
    assert [s.obstacles for s in again.scenes] == [s.obstacles for s in run.scenes]
    for recording in (run, again):  # the SRDF's pair of the chain, left out in the resim too
        flags = recorded_limit_flags(recording.metadata)
        assert flags[-2:] == ("--no-collision-pair", "panda_link2:panda_link4")
    for difference in compare_recordings(tmp_path / "run.mcap", tmp_path / "re" / "run.mcap"):
        assert difference.largest == 0.0, difference
