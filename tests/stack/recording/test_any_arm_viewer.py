"""The viewer for any arm: a panda run, recorded with velkin's own MCAP sink, converted to an .rrd
and read back (the meshes, a series per joint, the tool's linear and angular velocity and its
command, the tool frame's axes, the limiters by kind); the live viewer on panda states, and its
refusals."""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import rerun as rr
import zenoh
from rrd import column, entity_batches
from stacks import loopback_config

from velkin.recording.mcap_io import RUN_METADATA
from velkin.recording.sink import McapSink
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel
from velkin.robot.selection import RobotChoice
from velkin.schemas import controller, sim
from velkin.schemas.base import encode
from velkin.schemas.tool import ToolState
from velkin.schemas.trace import VIEWER_STATUS as STATUS
from velkin.schemas.trace import ServiceCall, ViewerStatusRequest
from velkin.sim.config import SimConfig
from velkin.sim.robot_info import robot_reply
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.transport.rpc import Service
from velkin.transport.rpc import call as ask
from velkin.transport.same_robot import OtherRobot
from velkin.transport.session import ZenohOptions
from velkin.transport.streams import (
    declare_stream_publisher,
    wait_for_services,
    wait_for_subscribers,
)
from velkin.viewing.plot import plot_run
from velkin.viewing.rerun_log import RerunLogger
from velkin.viewing.rerun_sinks import ViewerConfig
from velkin.viewing.viewer import convert, run

PANDA = RobotChoice("panda")
PERIOD_S = 0.01
STEPS = 150
STRANGERS = 4  # joint states of another chain (rrbot's) among the panda's
LINKS = [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_leftfinger"]


def panda_messages(model: RobotModel) -> tuple[list[sim.JointState], list[Any]]:
    """A panda swinging every joint about its home, and the references that asked for it (the
    joint velocities 5 % over, tool modes' twists, limiters on every other period)."""
    home, kinematics = np.array(PANDA.home()), ChainKinematics(model)
    phase, stamp = np.arange(len(home)), time.time_ns()
    states, references = [], []
    for i in range(STEPS):
        t = i * PERIOD_S
        q = home + 0.3 * np.sin(np.pi * t + phase)
        qdot = 0.3 * np.pi * np.cos(np.pi * t + phase)
        twist = kinematics.jacobian(q) @ qdot
        seq, stamp_ns = i, stamp + i * 10_000_000
        states.append(
            sim.JointState(
                seq=seq,
                stamp_ns=stamp_ns,
                sim_time_s=t,
                name=model.joint_names,
                position=q.tolist(),
                velocity=qdot.tolist(),
                effort=(2.0 * q).tolist(),
            )
        )
        references.append(
            controller.ControllerReference(
                seq=seq,
                stamp_ns=stamp_ns,
                sim_time_s=t,
                mode="end_effector_velocity",
                command=twist.tolist(),
                joint_velocity=(1.05 * qdot).tolist(),
                end_effector_velocity=twist[:3].tolist(),
                end_effector_angular_velocity=twist[3:].tolist(),
                scale=0.8,
                effort=(2.0 * q).tolist(),
                manipulability=0.1,
                limiters=["position_limit:panda_joint4", "scaling"] if i % 2 else [],
            )
        )
    return states, references


def tool_stream(states: list[sim.JointState]) -> list[ToolState]:
    """The controller's tool stream of those states: a tool command in the first half (a twist
    that changes each period), none after."""
    tools = []
    for state in states:
        half = state.seq < STEPS // 2
        command = [0.01 * state.seq, -0.02, 0.03, 0.0, 0.1, -0.001 * state.seq] if half else None
        tools.append(
            ToolState(
                seq=state.seq,
                stamp_ns=state.stamp_ns,
                sim_time_s=state.sim_time_s,
                position=[0.3, 0.0, 0.5],
                orientation=[0.0, 0.0, 0.0, 1.0],
                twist=[0.0] * 6,
                commanded_twist=command,
                commanded_axes=["vx", "vy", "vz", "wx", "wy", "wz"] if half else None,
            )
        )
    return tools


def stranger(seq: int) -> sim.JointState:
    """A joint state of rrbot's chain."""
    return sim.JointState(
        seq=seq,
        stamp_ns=time.time_ns(),
        sim_time_s=seq * PERIOD_S,
        name=["joint1", "joint2", "joint3"],
        position=[0.0, 0.0, 1.0],
        velocity=[0.0] * 3,
        effort=[0.0] * 3,
    )


def write_recording(path: Path, model: RobotModel, messages: list[tuple[str, Any]]) -> None:
    """An MCAP file as the recorder writes it, with the run's metadata naming the chain."""
    with path.open("wb") as stream:
        sink = McapSink(stream, "arm", flush_interval_s=0.05)
        sink.start()
        sink.submit_metadata(
            RUN_METADATA,
            {"namespace": "arm", "robot": model.name, "joints": json.dumps(model.joint_names)},
        )
        for key, message in messages:
            sink.queue.put(f"arm/{key}", encode(message), message.stamp_ns)
        sink.close()


def scalars(batches: list[Any]) -> np.ndarray:
    return np.array(column(batches, "Scalars:scalars"), dtype=float)


@pytest.fixture(scope="module")
def panda_view(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A recorded panda run (with a few of another chain's states) converted to an .rrd."""
    folder = tmp_path_factory.mktemp("panda_view")
    model = PANDA.model()
    states, references = panda_messages(model)
    messages: list[tuple[str, Any]] = [("sim/joint_states", s) for s in states]
    messages += [("sim/joint_states", stranger(STEPS + k)) for k in range(STRANGERS)]
    messages += [("controller/reference", r) for r in references]
    tools = tool_stream(states)
    messages += [("controller/tool", t) for t in tools]
    recording = folder / "panda.mcap"
    write_recording(recording, model, messages)
    rrd = folder / "panda.rrd"
    run_data = convert(recording, ViewerConfig(robot=PANDA, save=rrd))
    return {
        "model": model,
        "states": states,
        "references": references,
        "tools": tools,
        "run": run_data,
        "recording": recording,
        "rrd": rrd,
        "entities": entity_batches(rrd),
    }


def test_the_panda_view_holds_the_mesh_of_every_link(panda_view: dict[str, Any]) -> None:
    root = ET.fromstring(panda_view["model"].urdf_text)
    with_meshes = {
        link.get("name")
        for link in root.findall("link")
        if link.find("visual/geometry/mesh") is not None
    }
    assert set(LINKS) <= with_meshes
    entities = panda_view["entities"]
    for link in with_meshes:
        batches = entities[f"/panda/visual_geometries/{link}/visual_0"]
        blob = column(batches, "Asset3D:blob")
        assert len(blob) == 1, link
        assert len(blob[0][0]) > 10_000, link  # the mesh file's bytes
        assert column(batches, "CoordinateFrame:frame") == [[link]]


def test_there_is_a_plot_series_per_joint_name(panda_view: dict[str, Any]) -> None:
    joints, entities = panda_view["model"].joint_names, panda_view["entities"]
    assert len(joints) == 7
    for entity, names in (
        ("/plots/joint_position", joints),
        ("/plots/effort", joints),
        ("/plots/joint_velocity/actual", [f"{j} actual" for j in joints]),
        ("/plots/joint_velocity/reference", [f"{j} reference" for j in joints]),
    ):
        assert column(entities[entity], "SeriesLines:names") == [names], entity
    states = panda_view["states"]
    assert len(panda_view["run"].states) == STEPS + STRANGERS
    np.testing.assert_allclose(
        scalars(entities["/plots/joint_position"]), [s.position for s in states]
    )
    np.testing.assert_allclose(
        scalars(entities["/plots/joint_velocity/reference"]),
        [r.joint_velocity for r in panda_view["references"]],
    )


def test_the_tool_velocity_series_are_the_arms_twist(panda_view: dict[str, Any]) -> None:
    """Actual: the tool pose's change along qdot (finite differences, not the Jacobian)."""
    kinematics, entities = ChainKinematics(panda_view["model"]), panda_view["entities"]
    q = np.array([s.position for s in panda_view["states"]])
    qdot = np.array([s.velocity for s in panda_view["states"]])
    step = 1e-7
    before, after = kinematics.tool_pose(q), kinematics.tool_pose(q + step * qdot)
    linear = (after[:, :3, 3] - before[:, :3, 3]) / step
    turn = after[:, :3, :3] @ before[:, :3, :3].transpose(0, 2, 1)
    angular = np.stack([turn[:, 2, 1] - turn[:, 1, 2], turn[:, 0, 2] - turn[:, 2, 0]], axis=1)
    angular = np.column_stack([angular, turn[:, 1, 0] - turn[:, 0, 1]]) / (2 * step)
    np.testing.assert_allclose(scalars(entities["/plots/tool_velocity/actual"]), linear, atol=1e-5)
    np.testing.assert_allclose(
        scalars(entities["/plots/tool_angular_velocity/actual"]), angular, atol=1e-5
    )
    assert np.abs(angular).max() > 0.5  # the tool does turn
    reference = [r.end_effector_angular_velocity for r in panda_view["references"]]
    np.testing.assert_allclose(
        scalars(entities["/plots/tool_angular_velocity/reference"]), reference
    )
    names = column(entities["/plots/tool_angular_velocity/actual"], "SeriesLines:names")
    assert names == [["wx actual", "wy actual", "wz actual"]]


def _matrix(translation: list[float], xyzw: list[float]) -> np.ndarray:
    x, y, z, w = xyzw
    transform = np.eye(4)
    transform[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    transform[:3, 3] = translation
    return transform


def _frames(batches: list[Any], row: int | None) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, parent_from_child) of an entity's transforms: row `row`
    of a temporal one, every row of a static one."""
    names = ("child_frame", "parent_frame", "translation", "quaternion")
    rows = list(zip(*(column(batches, f"Transform3D:{n}") for n in names), strict=True))
    chosen = rows if row is None else [rows[row]]
    return {c[0]: (p[0], _matrix(t[0], r[0])) for c, p, t, r in chosen}


def test_the_drawn_arm_puts_the_tool_where_velkins_kinematics_does(
    panda_view: dict[str, Any],
) -> None:
    """Compose what Rerun draws with (the loader's rest transforms, overridden by the joints'
    logged ones at one state) from the tool link down to the base: velkin's FK of that state."""
    model, entities = panda_view["model"], panda_view["entities"]
    row = 57
    frames = _frames(entities["/tf_static"], None)
    for name in model.joint_names:
        frames.update(_frames(entities[f"/transforms/{name}"], row))
    for name in ("panda_finger_joint1", "panda_finger_joint2"):  # held, logged once
        assert f"/transforms/{name}" in entities
    frame, base_from_tool = model.tool_link, np.eye(4)
    while frame != model.base_link:
        parent, parent_from_child = frames[frame]
        base_from_tool, frame = parent_from_child @ base_from_tool, parent
    q = panda_view["states"][row].position
    np.testing.assert_allclose(
        base_from_tool, ChainKinematics(model).tool_pose(q), atol=1e-6
    )  # float32 in the .rrd


def test_the_tool_frames_axes_are_drawn_in_the_tool_link(panda_view: dict[str, Any]) -> None:
    batches = panda_view["entities"]["/world/tool"]
    assert column(batches, "CoordinateFrame:frame") == [["panda_hand"]]
    assert column(batches, "TransformAxes3D:axis_length")[0][0] > 0.0
    for entity in ("/world/tool_path", "/world/commanded_velocity"):
        frames = column(panda_view["entities"][entity], "CoordinateFrame:frame")
        assert frames == [["panda_link0"]], entity


def test_limiters_are_flagged_by_kind(panda_view: dict[str, Any]) -> None:
    batches = panda_view["entities"]["/plots/limiters"]
    assert column(batches, "SeriesLines:names") == [list(controller.LIMITERS)]
    flags = scalars(batches)
    odd = np.arange(STEPS) % 2 == 1
    for kind, values in zip(controller.LIMITERS, flags.T, strict=True):
        expected = odd if kind in ("position_limit", "scaling") else np.zeros(STEPS, dtype=bool)
        np.testing.assert_array_equal(values == 1.0, expected, err_msg=kind)


def test_states_of_another_chain_are_counted_and_left_out(panda_view: dict[str, Any]) -> None:
    assert len(scalars(panda_view["entities"]["/plots/joint_velocity/actual"])) == STEPS
    logger = RerunLogger(rr.RecordingStream("velkin_test"), panda_view["model"])
    logger.log_states([panda_view["states"][0], stranger(1), panda_view["states"][2]])
    assert (logger.states_logged, logger.ignored_states.count) == (2, 1)
    logger.log_references([panda_view["references"][0], *_rrbot_references()])
    assert (logger.references_logged, logger.ignored_references.count) == (1, 1)


def _rrbot_references() -> list[controller.ControllerReference]:
    return [
        controller.ControllerReference(
            seq=0,
            stamp_ns=0,
            sim_time_s=0.0,
            mode="joint_velocity",
            command=[0.0] * 3,
            joint_velocity=[0.0] * 3,
            end_effector_velocity=None,
            effort=[0.0] * 3,
            manipulability=1.0,
            limiters=[],
        )
    ]


def test_a_recording_of_another_arm_is_refused(panda_view: dict[str, Any], tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="give the recording's --robot"):
        convert(panda_view["recording"], ViewerConfig(save=tmp_path / "rrbot.rrd"))
    assert not (tmp_path / "rrbot.rrd").exists()


def test_velkin_view_takes_the_robot_flags(panda_view: dict[str, Any], tmp_path: Path) -> None:
    env = {**os.environ, "CI": "true"}
    source = ["view", "--from", str(panda_view["recording"])]
    rrd = tmp_path / "cli.rrd"
    done = subprocess.run(
        velkin_command(*source, "--save", str(rrd), "--robot", "panda"),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "/panda/visual_geometries/panda_hand/visual_0" in entity_batches(rrd)
    refused = subprocess.run(
        velkin_command(*source, "--save", str(tmp_path / "no.rrd")),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert refused.returncode == 2
    assert "'panda'" in refused.stderr
    assert "--robot" in refused.stderr


def _fake_simulator(session: zenoh.Session, namespace: str, model: RobotModel) -> Service:
    """NS/sim/robot answering for `model`, and the simulator's liveliness token."""
    service = Service(session, namespace, "sim")
    reply = robot_reply(model, SimConfig(clock="lockstep", period_s=PERIOD_S))  # the real one
    service.serve(sim.ROBOT, lambda _: reply)
    service.ready()
    return service


@pytest.fixture
def live_network() -> Iterator[tuple[zenoh.Session, ZenohOptions]]:
    """A session listening on a free loopback port, and options for a viewer to join it."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with zenoh.open(loopback_config(listen=[endpoint])) as session:
        yield session, ZenohOptions(namespace="live_arm", mode="peer", connect=(endpoint,))


def test_the_live_viewer_shows_the_panda_and_leaves_out_another_chain(
    live_network: tuple[zenoh.Session, ZenohOptions], tmp_path: Path
) -> None:
    session, options = live_network
    model = PANDA.model()
    _fake_simulator(session, options.namespace, model)
    rrd, stop = tmp_path / "live.rrd", threading.Event()
    config = ViewerConfig(robot=PANDA, save=rrd)
    statuses: list[Any] = []
    viewer = threading.Thread(target=lambda: statuses.append(run(config, options, stop)))
    viewer.start()
    states, _ = panda_messages(model)
    # a burst: blocking, where a dropping publisher loses what Zenoh's queue cannot hold
    publisher = declare_stream_publisher(
        session, sim.JOINT_STATES.key_in(options.namespace), block=True
    )
    wait_for_services(session, options.namespace, ["viewer"], timeout_s=30)
    assert wait_for_subscribers([publisher], timeout_s=30) == 1  # its subscription reached here
    for k, state in enumerate(states[:40]):
        publisher.put(encode(state if k % 10 else stranger(state.seq)))
    # the last state is the panda's: once 36 are logged, every one of the 40 has been seen
    deadline = time.monotonic() + 30
    while (
        seen := ask(session, options.namespace, STATUS, ViewerStatusRequest())
    ).states_logged < 36:
        assert time.monotonic() < deadline, f"the viewer logs what it was sent: {seen}"
        time.sleep(0.05)
    stop.set()
    viewer.join(timeout=30)
    assert len(statuses) == 1
    assert statuses[0].states_logged == 36
    entities = entity_batches(rrd)
    assert len(scalars(entities["/plots/joint_position"])) == 36
    assert "/panda/visual_geometries/panda_link4/visual_0" in entities


def test_the_live_viewer_refuses_a_simulator_of_another_urdf(
    live_network: tuple[zenoh.Session, ZenohOptions], tmp_path: Path
) -> None:
    session, options = live_network
    _fake_simulator(session, options.namespace, RobotChoice().model())  # rrbot
    rrd = tmp_path / "refused.rrd"
    with pytest.raises(OtherRobot, match="same --robot"):
        run(ViewerConfig(robot=PANDA, save=rrd), options, threading.Event())
    assert not rrd.exists()


def test_the_plots_of_a_panda_run_have_a_panel_per_joint_and_the_angular_rows(
    panda_view: dict[str, Any], tmp_path: Path
) -> None:
    import matplotlib.image

    paths = plot_run(panda_view["run"], tmp_path, model=panda_view["model"])  # strangers left out
    heights = {path.name: matplotlib.image.imread(path).shape[0] for path in paths}
    panel_px = 2.6 * 110  # _figure's height per panel, at the saved dpi
    assert heights == {
        "joint_velocities.png": round(7 * panel_px),
        "tool_velocity.png": round(6 * panel_px),  # vx..wz: the references had angular rows
        "tracking_error.png": round(3 * panel_px),  # tool mm/s, tool mrad/s, joints mrad/s
        "efforts.png": round(7 * panel_px),
        "manipulability.png": round(1 * panel_px),
        "limiters.png": round(2 * panel_px),
    }


def test_service_calls_are_on_the_sim_time_timeline_too(tmp_path: Path) -> None:
    """The view opens on sim_time: a call is logged there at the simulation time of the last
    state before it (on wall_time alone, the service-calls view was empty there)."""
    model = PANDA.model()
    states, _ = panda_messages(model)
    states = states[:100]
    calls = [
        ServiceCall(
            seq=k,
            stamp_ns=states[10 * k + 5].stamp_ns + 1,
            service="controller",
            query="status",
            request=msgspec.Raw(b"{}"),
            reply=msgspec.Raw(b'{"mode": "stop"}'),
            error=None,
            duration_s=1e-4,
        )
        for k in range(5)
    ]
    messages: list[tuple[str, Any]] = [("sim/joint_states", s) for s in states]
    messages += [("trace/controller/status", c) for c in calls]
    recording = tmp_path / "calls.mcap"
    write_recording(recording, model, messages)
    rrd = tmp_path / "calls.rrd"
    convert(recording, ViewerConfig(robot=PANDA, save=rrd))
    batches = entity_batches(rrd)["/services"]
    assert all("sim_time" in batch.schema.names for batch in batches)
    logged = sorted(
        t for batch in batches for t in batch.column("sim_time").cast("int64").to_pylist()
    )
    assert len(logged) == len(calls)
    window_s = 0.05  # convert's: a call is placed at the last state of its window
    for call_at, call in zip(logged, calls, strict=True):
        before = max(s.sim_time_s for s in states if s.stamp_ns < call.stamp_ns)
        assert before - 1e-9 <= call_at * 1e-9 <= before + window_s


def _hue_and_lightness(rgba: int) -> tuple[float, float]:
    import colorsys

    r, g, b = ((rgba >> shift) & 0xFF for shift in (24, 16, 8))
    hue, lightness, _ = colorsys.rgb_to_hls(r / 255, g / 255, b / 255)
    return hue, lightness


def test_the_tool_command_is_drawn_beside_its_reference_and_actual(
    panda_view: dict[str, Any],
) -> None:
    """From the tool stream: the command in force each period, a gap outside the tool modes,
    in a darker shade of each axis' hue."""
    entities, tools = panda_view["entities"], panda_view["tools"]
    assert len(panda_view["run"].tools) == len(tools) == STEPS
    wanted = np.array([t.commanded_twist or [np.nan] * 6 for t in tools])
    for entity, rows, names in (
        ("/plots/tool_velocity/commanded", wanted[:, :3], ["vx", "vy", "vz"]),
        ("/plots/tool_angular_velocity/commanded", wanted[:, 3:], ["wx", "wy", "wz"]),
    ):
        drawn = scalars(entities[entity])
        assert drawn.shape == rows.shape, entity
        np.testing.assert_array_equal(np.isnan(drawn), np.isnan(rows))
        np.testing.assert_allclose(drawn[: STEPS // 2], rows[: STEPS // 2], atol=1e-12)
        assert column(entities[entity], "SeriesLines:names") == [[f"{n} commanded" for n in names]]
        colours = column(entities[entity], "SeriesLines:colors")[0]
        actual = column(entities[entity.replace("commanded", "actual")], "SeriesLines:colors")[0]
        for mine, its in zip(colours, actual, strict=True):
            (hue, light), (actual_hue, actual_light) = map(_hue_and_lightness, (mine, its))
            assert hue == pytest.approx(actual_hue, abs=0.02)
            assert light < actual_light - 0.1


@pytest.mark.parametrize("entity", ["joint_velocity", "tool_velocity", "tool_angular_velocity"])
def test_a_reference_and_its_actual_share_a_hue_the_reference_lighter_and_wider(
    panda_view: dict[str, Any], entity: str
) -> None:
    """Told apart where they coincide, and never taken for another series (the reference was
    orange and every actual blue; the tool's series had Rerun's unrelated colours)."""
    entities = panda_view["entities"]
    actual = column(entities[f"/plots/{entity}/actual"], "SeriesLines:colors")[0]
    reference = column(entities[f"/plots/{entity}/reference"], "SeriesLines:colors")[0]
    assert len(actual) == len(reference) >= 3
    hues = []
    for mine, its in zip(actual, reference, strict=True):
        (hue, light), (reference_hue, reference_light) = map(_hue_and_lightness, (mine, its))
        assert reference_hue == pytest.approx(hue, abs=0.02)
        assert reference_light > light + 0.1
        hues.append(hue)
    assert len({round(h, 2) for h in hues}) == len(hues), "each series its own hue"
    widths = [
        column(entities[f"/plots/{entity}/{kind}"], "SeriesLines:widths")[0][0]
        for kind in ("actual", "reference")
    ]
    assert widths[1] > widths[0]


@pytest.mark.parametrize("robot", ["rrbot", "panda", "iiwa", "xarm6"])
def test_the_arm_view_opens_on_the_whole_workspace_over_a_dark_background(robot: str) -> None:
    """The camera crops no reachable point (sampled anew here, not the view's own samples):
    each lies within 30 degrees of the view's axis, inside a 60 degree field of view."""
    import rerun.blueprint as rrb

    from velkin.viewing import blueprint
    from velkin.viewing.arm import ArmView

    model = RobotChoice(robot).model()
    view = ArmView(model)
    eye: Any = blueprint.camera(*view.workspace())
    position = np.array(eye.position.as_arrow_array().to_pylist()[0])
    target = np.array(eye.look_target.as_arrow_array().to_pylist()[0])
    lower = np.maximum(np.array(model.position_lower), -np.pi)
    upper = np.minimum(np.array(model.position_upper), np.pi)
    q = np.random.default_rng(7).uniform(lower, upper, (400, len(lower)))
    points = view.tool_positions(q)
    axis = (target - position) / np.linalg.norm(target - position)
    rays = (points - position) / np.linalg.norm(points - position, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(rays @ axis, -1, 1))).max() < 30.0
    layout = blueprint.blueprint(view.robot_entity, model.joint_names, eye)
    root: Any = layout.root_container
    arm: Any = next(iter(next(iter(root.contents)).contents))
    assert isinstance(arm, rrb.Spatial3DView)
    background: Any = arm.properties["Background"]
    rgba = background.color.as_arrow_array().to_pylist()[0]
    assert max((rgba >> 24) & 0xFF, (rgba >> 16) & 0xFF, (rgba >> 8) & 0xFF) < 100
    assert arm.properties["EyeControls3D"] is eye


def test_messages_with_times_no_timeline_holds_are_counted_and_left_out(tmp_path: Path) -> None:
    """Forged times on every kind the view logs (a sim_time_s of 1e300, a stamp_ns past int64)
    raised OverflowError in the logging thread; now they are counted, and the rest is drawn."""
    model = PANDA.model()
    states, references = panda_messages(model)
    tools = tool_stream(states)
    forged_state = msgspec.structs.replace(states[0], sim_time_s=1e300)
    forged_reference = msgspec.structs.replace(references[0], stamp_ns=1 << 64)
    forged_tool = msgspec.structs.replace(tools[0], sim_time_s=-1e300)
    recording = rr.RecordingStream("velkin-forged-times")
    recording.save(tmp_path / "forged.rrd")
    logger = RerunLogger(recording, model)
    logger.log_static()
    logger.log_states([forged_state, *states[1:]])
    logger.log_references([forged_reference, *references[1:]])
    logger.log_tools([forged_tool, *tools[1:]])
    recording.flush()
    assert logger.untimed.count == 3
    assert (logger.states_logged, logger.references_logged, logger.tools_logged) == (
        STEPS - 1,
        STEPS - 1,
        STEPS - 1,
    )
