"""velkin's ROS 2 face (`velkin ros2`), seen by an independent ROS-over-Zenoh client
(zenoh-ros2-sdk, with the Jazzy message definitions in tests/ros2_msgs): it lists velkin's
topics with their types, decodes /joint_states and /tf, and moves the arm with MoveIt Servo's
TwistStamped and JointJog commands, which stop it when they stop. Hostile publishers (raw Zenoh
puts on the bridge's keys) send commands too large for the arm, forged CDR and forged joint
states: each is refused and counted, and the next valid command is not delayed."""

from __future__ import annotations

import math
import re
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import zenoh
from foxglove_checks import largest_tool_error
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import SUPPORT
from stacks import start_configured_stack
from zenoh_ros2_sdk import (
    ROS2Publisher,
    ROS2Subscriber,
    ZenohSession,
    get_message_class,
    get_registry,
    get_topic_names_and_types,
)
from zenoh_ros2_sdk.entity import EndpointEntity, EntityKind, NodeEntity
from zenoh_ros2_sdk.keyexpr import (
    endpoint_liveliness_keyexpr,
    node_liveliness_keyexpr,
    topic_keyexpr,
)
from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive, ros2_to_dds_type

from velkin.robot.catalog import load_model, robot_names
from velkin.robot.model import tree_joints
from velkin.ros2 import messages
from velkin.ros2.bridge import JOG_TOPIC, TWIST_TOPIC
from velkin.ros2.commands import CommandForwarder
from velkin.ros2.graph import NO_TYPE_HASH, Node, topic_key
from velkin.ros2.relay import TfPacer
from velkin.schemas import controller, sim
from velkin.schemas.base import decode, encode
from velkin.schemas.tool import TOOL, ToolState
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.transport.streams import LiveSources, wait_for_services

MESSAGES = SUPPORT / "ros2_msgs"
TYPES = (messages.JOINT_STATE, messages.TF_MESSAGE, messages.TWIST_STAMPED, messages.JOINT_JOG)


def definition(ros_type: str) -> str:
    package, _, name = ros_type.split("/")
    return (MESSAGES / package / "msg" / f"{name}.msg").read_text()


@pytest.mark.parametrize("ros_type", TYPES)
def test_type_hashes_agree_with_the_clients_own(ros_type: str) -> None:
    registry = get_registry(str(MESSAGES))
    dependencies = load_dependencies_recursive(ros_type, definition(ros_type), registry)
    theirs = get_type_hash(ros_type, msg_definition=definition(ros_type), dependencies=dependencies)
    assert messages.type_hash(ros_type) == theirs


def test_keys_and_tokens_are_the_clients_own() -> None:
    ours = Node(domain_id=3, session_id="abc123", name="velkin")
    node = NodeEntity(domain_id=3, session_id="abc123", node_id=0, node_name="velkin")
    assert ours.token() == node_liveliness_keyexpr(node)
    entity = EndpointEntity(
        node=node,
        entity_id=1,
        kind=EntityKind.PUBLISHER,
        name="/joint_states",
        dds_type_name=ros2_to_dds_type(messages.JOINT_STATE),
        type_hash="RIHS01_x",
        qos="::,10:,:,:,,",
        gid=b"0" * 16,
    )
    mine = ours.endpoint_token(
        1, "MP", topic="/joint_states", ros_type=messages.JOINT_STATE, type_hash="RIHS01_x"
    )
    assert mine == endpoint_liveliness_keyexpr(entity)
    expected = topic_keyexpr(3, "/joint_states", ros2_to_dds_type(messages.JOINT_STATE), "h")
    assert topic_key(3, "/joint_states", messages.JOINT_STATE, "h") == expected


def test_bad_commands_say_why() -> None:
    store = messages.typestore()
    jog = store.types[messages.JOINT_JOG]
    header = messages._header(0)

    def encoded(**fields: Any) -> bytes:
        fields = {"displacements": np.array([]), "duration": 0.0, **fields}
        return bytes(store.serialize_cdr(jog(header=header, **fields), messages.JOINT_JOG))

    names = ["joint1", "joint2", "joint3"]
    good = encoded(joint_names=["joint2"], velocities=np.array([0.2]))
    assert messages.jog(good, names) == [0.0, 0.2, 0.0]
    for fields, why in (
        ({"joint_names": ["elbow"], "velocities": np.array([0.2])}, "no joints ['elbow']"),
        ({"joint_names": ["joint1"], "velocities": np.array([np.nan])}, "not finite"),
        ({"joint_names": ["joint1"], "velocities": np.array([])}, "1 joint names but 0"),
        (
            {"joint_names": ["joint1"], "velocities": np.array([]),
             "displacements": np.array([0.1])},
            "velocities only",
        ),
    ):  # fmt: skip
        with pytest.raises(messages.CommandError, match=re.escape(why)):
            messages.jog(encoded(**fields), names)
    with pytest.raises(messages.CommandError, match="not a geometry_msgs/msg/TwistStamped"):
        messages.twist(b"\x00\x01")


@pytest.fixture(scope="module")
def bridged(tmp_path_factory: pytest.TempPathFactory) -> Iterator[UpConfig]:
    """A lockstep stack paced at real time (Servo's 0.1 s timeout is simulation time) and
    `velkin ros2` on it, in ROS domain 0."""
    tmp_path = tmp_path_factory.mktemp("ros2")
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        max_rtf=1.0,
        log_dir=tmp_path / "logs",
    )
    stack, _ = start_configured_stack(config)
    with stack:
        log = (tmp_path / "ros2.log").open("wb")
        words = ["--namespace", config.namespace, "--connect", config.listen]
        bridge = subprocess.Popen(
            velkin_command("ros2", *words, "--progress-interval-s", "1"),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            with open_session(config.options) as session:
                wait_for_services(session, config.namespace, ["ros2"], timeout_s=30.0)
            yield config
        finally:
            bridge.terminate()
            code = bridge.wait(timeout=10)
            log.close()
            assert code == 0, (tmp_path / "ros2.log").read_text()[-3000:]


def router_port(config: UpConfig) -> int:
    return int(config.listen.rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def client(bridged: UpConfig) -> int:
    """The client's one Zenoh session (a process-wide singleton, which its first use opens:
    opened here, on the stack's router, before anything else can open it on the default one),
    and its message definitions; the router's port."""
    get_registry(str(MESSAGES))
    port = router_port(bridged)
    assert ZenohSession.get_instance("127.0.0.1", port).router_port == port
    return port


def wait_for(check: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        assert time.monotonic() < deadline, what
        time.sleep(0.1)


@pytest.mark.slow
def test_ros2_tools_see_velkins_topics_with_their_types(client: int) -> None:
    expected = {
        "/joint_states": [messages.JOINT_STATE],
        "/tf": [messages.TF_MESSAGE],
        "/servo_node/delta_twist_cmds": [messages.TWIST_STAMPED],
        "/servo_node/delta_joint_cmds": [messages.JOINT_JOG],
    }
    found: dict[str, list[str]] = {}

    def listed() -> bool:
        found.update(get_topic_names_and_types(domain_id=0, router_port=client))
        return all(found.get(topic) == types for topic, types in expected.items())

    wait_for(listed, 30.0, f"ros2 topic list shows {expected}; it shows {found}")


class Received:
    """What a ROS 2 subscription got."""

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self.lock = threading.Lock()

    def __call__(self, message: Any) -> None:
        with self.lock:
            self.messages.append(message)


@pytest.mark.slow
def test_joint_states_and_tf_decode_with_the_right_names_and_values(
    bridged: UpConfig, client: int
) -> None:
    model = load_model("rrbot")
    states, frames = Received(), Received()
    port = client
    subscriptions = [
        ROS2Subscriber("/joint_states", messages.JOINT_STATE, states, router_port=port),
        ROS2Subscriber("/tf", messages.TF_MESSAGE, frames, router_port=port),
    ]
    sim_times: dict[int, float] = {}  # each joint state's stamp -> its simulation time

    def remember(sample: zenoh.Sample) -> None:
        state = decode(sample.payload.to_bytes(), sim.JointState)
        sim_times[state.stamp_ns] = state.sim_time_s

    with open_session(bridged.options) as session:
        seen = session.declare_subscriber(sim.JOINT_STATES.key_in(bridged.namespace), remember)

        def enough() -> bool:
            with frames.lock:
                tf_stamps = [stamp_of(m.transforms[0]) for m in frames.messages]
            return len(states.messages) > 200 and sum(t in sim_times for t in tf_stamps) > 10

        wait_for(enough, 30.0, "200 joint states and 10 /tf of states seen here too")
        latest = call(session, bridged.namespace, sim.LATEST_STATE, sim.LatestStateRequest())
        seen.undeclare()  # type: ignore[no-untyped-call]
    for subscription in subscriptions:
        subscription.close()
    with states.lock:
        by_stamp = {stamp_of(m): m for m in states.messages}
    assert list(states.messages[-1].name) == model.joint_names
    wait_for(lambda: latest.stamp_ns in by_stamp, 5.0, "the latest state reached ROS 2")
    ros = by_stamp[latest.stamp_ns]
    assert list(ros.position) == latest.position, "the very values, not rounded"
    assert list(ros.velocity) == latest.velocity
    transforms = frames.messages[-1].transforms
    assert {t.child_frame_id for t in transforms} == {j.child for j in tree_joints(model.urdf_text)}
    state = by_stamp[stamp_of(transforms[0])]
    as_foxglove = [
        {
            "parent_frame_id": t.header.frame_id,
            "child_frame_id": t.child_frame_id,
            "translation": {k: getattr(t.transform.translation, k) for k in "xyz"},
            "rotation": {k: getattr(t.transform.rotation, k) for k in "xyzw"},
        }
        for t in transforms
    ]
    error = largest_tool_error(model, np.array([state.position]), [{"transforms": as_foxglove}])
    assert error <= 1e-9, "the TFMessage puts the tool where velkin's kinematics does"
    with frames.lock:
        stamps = [stamp_of(m.transforms[0]) for m in frames.messages]
    # 50 Hz of simulation time (in wall time too where the machine keeps up: on a loaded one a
    # realtime simulator falls behind the wall clock, 26 ms a /tf seen once)
    at_s = sorted(sim_times[stamp] for stamp in stamps if stamp in sim_times)
    interval_s = float(np.median(np.diff(at_s)))
    assert interval_s == pytest.approx(0.02, abs=0.0011), "/tf at 50 Hz of simulation time"


def stamp_of(stamped: Any) -> int:
    """A ROS message's header stamp in nanoseconds (velkin's stamp_ns of its joint state)."""
    return int(stamped.header.stamp.sec) * 10**9 + int(stamped.header.stamp.nanosec)


def sim_sleep(session: zenoh.Session, namespace: str, seconds: float) -> None:
    """Until the simulation has run `seconds` on (the stack is paced at real time, but a loaded
    machine runs it slower: Servo's timeout is simulation time)."""
    status = sim.SimStatusRequest()
    until_s = call(session, namespace, sim.STATUS, status).sim_time_s + seconds
    deadline = time.monotonic() + 60.0
    while call(session, namespace, sim.STATUS, status).sim_time_s < until_s:
        assert time.monotonic() < deadline, "the simulation stopped"
        time.sleep(0.02)


def tool_twists(session: zenoh.Session, namespace: str, seconds: float) -> list[list[float]]:
    """The measured tool twists the controller publishes over `seconds` of simulation time."""
    seen: list[list[float]] = []
    subscriber = session.declare_subscriber(
        TOOL.key_in(namespace),
        lambda sample: seen.append(decode(sample.payload.to_bytes(), ToolState).twist),
    )
    sim_sleep(session, namespace, seconds)
    subscriber.undeclare()  # type: ignore[no-untyped-call]
    return seen


class Streaming:
    """A ROS 2 publisher sending one message at `rate_hz` on a thread, as Servo's clients do."""

    def __init__(self, publisher: ROS2Publisher, rate_hz: float, **fields: Any) -> None:
        self.publisher, self.fields, self.period_s = publisher, fields, 1.0 / rate_hz
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run)
        self.error: BaseException | None = None
        self.sent = 0

    def _run(self) -> None:
        try:
            while not self.stop.wait(self.period_s):
                self.publisher.publish(**self.fields)
                self.sent += 1
        except BaseException as error:  # raised again in the test's thread, at __exit__
            self.error = error

    def __enter__(self) -> Streaming:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join()
        if self.error is not None:
            raise self.error
        assert self.sent > 0


@pytest.mark.slow
def test_servo_commands_move_the_arm_and_stop_it_when_they_stop(
    bridged: UpConfig, client: int
) -> None:
    port, ns = client, bridged.namespace
    header = get_message_class("std_msgs/msg/Header")
    stamp = get_message_class("builtin_interfaces/msg/Time")(sec=0, nanosec=0)
    vector = get_message_class("geometry_msgs/msg/Vector3")
    twist = get_message_class("geometry_msgs/msg/Twist")(
        linear=vector(x=0.0, y=0.05, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
    )
    twists = ROS2Publisher("/servo_node/delta_twist_cmds", messages.TWIST_STAMPED, router_port=port)
    jogs = ROS2Publisher("/servo_node/delta_joint_cmds", messages.JOINT_JOG, router_port=port)
    with open_session(bridged.options) as session:
        with Streaming(twists, 50.0, header=header(stamp=stamp, frame_id="nowhere"), twist=twist):
            sim_sleep(session, ns, 0.3)
            refused = tool_twists(session, ns, 0.3)  # a frame velkin does not know: refused
        with Streaming(twists, 50.0, header=header(stamp=stamp, frame_id=""), twist=twist):
            sim_sleep(session, ns, 1.5)
            moving = tool_twists(session, ns, 0.5)
        sim_sleep(session, ns, 0.5)  # Servo's timeout: 0.1 s after the last command
        stopped = tool_twists(session, ns, 0.3)
        jog = {"joint_names": ["joint1"], "velocities": np.array([0.2]), "duration": 0.0}
        empty = np.array([], dtype=np.float64)
        with Streaming(jogs, 50.0, header=header(stamp=stamp, frame_id=""), displacements=empty,
                       **jog):  # fmt: skip
            sim_sleep(session, ns, 1.0)
            jogged = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
        sim_sleep(session, ns, 0.5)
        after = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
    twists.close()
    jogs.close()
    vy = np.array([t[1] for t in moving])
    print(f"\nTwistStamped vy = 0.05: tool vy {vy.mean():.5f} m/s (min {vy.min():.5f}) over "
          f"{len(vy)} periods; after: {np.abs(stopped).max():.2e}; jog 0.2 rad/s: joint1 "
          f"{jogged.velocity[0]:.4f}, after {after.velocity[0]:.1e}")  # fmt: skip
    assert np.abs(refused).max() < 1e-3, "a twist in an unknown frame moves nothing"
    assert len(moving) > 100
    assert np.abs(vy - 0.05).max() < 0.0025, "within 5 % of the TwistStamped, every period"
    assert np.abs(np.array(moving)[:, [0, 2]]).max() < 0.0025
    assert np.abs(stopped).max() < 1e-3, "stopped once the commands stopped"
    assert jogged.velocity[0] == pytest.approx(0.2, abs=0.01)
    assert max(abs(v) for v in jogged.velocity[1:]) < 0.01, "the joints left out held"
    assert max(abs(v) for v in after.velocity) < 1e-3


def twist_cdr(frame_id: str, *values: float) -> bytes:
    store = messages.typestore()
    types = store.types
    vector = types["geometry_msgs/msg/Vector3"]
    twist = types["geometry_msgs/msg/Twist"](
        linear=vector(*values[:3]), angular=vector(*values[3:])
    )
    message = types[messages.TWIST_STAMPED](header=messages._header(0, frame_id), twist=twist)
    return bytes(store.serialize_cdr(message, messages.TWIST_STAMPED))


def test_servo_commands_become_velkin_commands_or_are_refused_and_counted() -> None:
    model = load_model("rrbot")
    forwarder = CommandForwarder(None, "ns", model, timeout_s=0.1)  # type: ignore[arg-type]
    forwarder.take_twist(twist_cdr("", 0.0, 0.05, 0.0, 0.0, 0.0, 0.3))
    pending = forwarder.take()
    assert pending is not None
    endpoint, command, _ = pending
    assert endpoint is controller.END_EFFECTOR_VELOCITY
    assert isinstance(command, controller.EndEffectorVelocityCommand)
    assert (command.vx, command.vy, command.vz, command.wz) == (0.0, 0.05, 0.0, None), (
        "a 3-joint arm: the linear rows, its orientation left free"
    )
    assert (command.frame, command.timeout_s) == ("world", 0.1)
    forwarder.take_twist(twist_cdr(model.tool_link, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert forwarder.take()[1].frame == "tool"  # type: ignore[index, union-attr]
    for bad in (
        twist_cdr("elsewhere", 0.0, 0.05, 0.0, 0.0, 0.0, 0.0),
        twist_cdr("", float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0),
        b"\x00\x01\x00\x00garbage",
    ):
        forwarder.take_twist(bad)
        assert forwarder.take() is None
    assert forwarder.refused.count == 3
    six = CommandForwarder(None, "ns", load_model("panda"), timeout_s=0.1)  # type: ignore[arg-type]
    six.take_twist(twist_cdr("", 0.0, 0.05, 0.0, 0.0, 0.0, 0.3))
    assert six.take()[1].wz == 0.3, "a 7-joint arm: all six rows"  # type: ignore[index, union-attr]


@settings(max_examples=200, deadline=None)
@given(
    names=st.lists(st.text(min_size=1, max_size=40), min_size=1, max_size=12, unique=True),
    frame_id=st.text(max_size=messages.MAX_FRAME_ID_BYTES // 4),
    data=st.data(),
)
def test_the_largest_commands_for_an_arm_are_within_their_bound(
    names: list[str], frame_id: str, data: st.DataObject
) -> None:
    """Any JointJog naming each joint at most once, with a displacement and a velocity each, and
    any TwistStamped, with a frame_id of at most MAX_FRAME_ID_BYTES: never over the bound."""
    given_names = data.draw(st.permutations(names))[: data.draw(st.integers(1, len(names)))]
    header = messages._header(0, frame_id)
    values = [0.1] * len(given_names)
    jog = jog_cdr(given_names, values, header=header, displacements=np.array(values))
    bound = messages.max_jog_bytes(names, messages.MAX_FRAME_ID_BYTES)
    assert len(jog) <= bound
    twist = twist_cdr(frame_id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert len(twist) <= messages.max_twist_bytes(messages.MAX_FRAME_ID_BYTES)


@pytest.mark.parametrize("robot", robot_names())
def test_a_command_over_the_bound_is_refused_unread(robot: str) -> None:
    model = load_model(robot)
    forwarder = CommandForwarder(None, "ns", model, timeout_s=0.1)  # type: ignore[arg-type]
    names, frame = model.joint_names[::-1], "f" * messages.MAX_FRAME_ID_BYTES
    values = [0.1] * len(names)
    largest = jog_cdr(names, values, header=messages._header(0, frame),
                      displacements=np.array(values))  # fmt: skip
    slack = forwarder.max_bytes[messages.JOINT_JOG] - len(largest)
    assert 0 <= slack <= 4 * len(names) + 16, "the bound is what the message can take"
    forwarder.take_jog(largest)
    assert forwarder.take() is not None
    longer = messages._header(0, frame + "f" * (slack + 16))  # padding may take up to 11
    forwarder.take_jog(jog_cdr(names, values, header=longer, displacements=np.array(values)))
    assert forwarder.take() is None
    assert forwarder.refused.count == 1
    twist = twist_cdr(model.base_link, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0)
    forwarder.take_twist(twist + bytes(forwarder.max_bytes[messages.TWIST_STAMPED]))
    assert forwarder.take() is None
    assert forwarder.refused.count == 2


def test_tf_is_paced_in_simulation_time_and_at_once_after_a_reset() -> None:
    pacer = TfPacer(0.02)
    period_s = 0.001
    due = [pacer.due(0, step * period_s, step * period_s) for step in range(1000)]
    assert sum(due) == 50, "50 Hz of 1 kHz states, none lost to rounding"
    assert pacer.due(1, 0.999, 1.0), "a reset: a new epoch at the same time"
    assert pacer.due(1, 0.5, 1.001), "time back"
    fast = TfPacer(0.02)
    due = [fast.due(0, step * period_s, step * period_s / 20) for step in range(1000)]
    assert sum(due) <= 11, "at most twice the rate in wall time: a lockstep run at 20x"


# Hostile ROS 2 publishers: raw Zenoh puts on the bridge's keys, as any client on the router can.
JOG_KEY = topic_key(0, JOG_TOPIC, messages.JOINT_JOG, messages.type_hash(messages.JOINT_JOG))
TWIST_KEY = topic_key(
    0, TWIST_TOPIC, messages.TWIST_STAMPED, messages.type_hash(messages.TWIST_STAMPED)
)
PROGRESS = re.compile(
    r"relayed (\d+) joint states, (\d+) not; (\d+) Servo commands received, (\d+) sent, "
    r"(\d+) refused"
)


def jog_cdr(names: list[str], velocities: list[float], **fields: Any) -> bytes:
    store = messages.typestore()
    fields = {"header": messages._header(0), "displacements": np.array([]), "duration": 0.0,
              **fields}  # fmt: skip
    message = store.types[messages.JOINT_JOG](
        joint_names=names, velocities=np.array(velocities, dtype=np.float64), **fields
    )
    return bytes(store.serialize_cdr(message, messages.JOINT_JOG))


def bridge_log(config: UpConfig) -> Path:
    """The log of `bridged`'s bridge."""
    assert config.log_dir is not None
    return config.log_dir.parent / "ros2.log"


class Progress(NamedTuple):
    """The bridge's counters, as its progress line gives them."""

    relayed: int
    not_relayed: int
    received: int
    sent: int
    refused: int


def bridge_counts(config: UpConfig, timeout_s: float = 10.0) -> Progress:
    """The bridge's counters from the next progress line it logs (every second) from now on:
    everything put before this call is counted in it."""
    path = bridge_log(config)
    before = len(PROGRESS.findall(path.read_text()))
    deadline = time.monotonic() + timeout_s
    while len(found := PROGRESS.findall(path.read_text())) <= before:
        assert time.monotonic() < deadline, "the bridge logs its progress every second"
        time.sleep(0.05)
    return Progress(*(int(count) for count in found[-1]))


class References:
    """The controller's references as they come, with the wall time (monotonic) each came."""

    def __init__(self, session: zenoh.Session, namespace: str) -> None:
        self.seen: list[tuple[float, controller.ControllerReference]] = []
        self.lock = threading.Lock()
        self.subscriber = session.declare_subscriber(controller.REFERENCE.key_in(namespace),
                                                     self._on)  # fmt: skip

    def _on(self, sample: zenoh.Sample) -> None:
        reference = decode(sample.payload.to_bytes(), controller.ControllerReference)
        with self.lock:
            self.seen.append((time.monotonic(), reference))

    def first_jog(self, velocity: float, after_s: float, timeout_s: float = 30.0) -> float:
        """When the first reference came (after `after_s`) whose joint 1 command is `velocity`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                for came_s, reference in self.seen:
                    if (
                        came_s >= after_s
                        and reference.mode == "joint_velocity"
                        and (reference.command[:1] == [velocity])
                    ):
                        return came_s
            time.sleep(0.005)
        raise AssertionError(f"no reference with joint 1 at {velocity} within {timeout_s} s")


class Arrivals:
    """When each JointJog reached a subscriber of the router beside the bridge (monotonic s),
    by its bytes: the time its bytes took to come, which the bridge cannot make shorter."""

    def __init__(self, session: zenoh.Session) -> None:
        self.came_s: dict[bytes, float] = {}
        self.subscriber = session.declare_subscriber(JOG_KEY, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        if len(sample.payload) < 1000:  # not the 14 MB ones
            self.came_s.setdefault(sample.payload.to_bytes(), time.monotonic())


def jog_delay(
    sessions: tuple[zenoh.Session, Arrivals],
    refs: References,
    before: list[tuple[str, bytes]],
    velocity: float,
) -> tuple[float, float]:
    """Put each of `before` (key, payload), then a valid JointJog of joint 1 at `velocity`:
    how long after the first put, and after its bytes reached another subscriber, the
    controller took it (s)."""
    session, arrivals = sessions
    first_s = time.monotonic()
    for key, payload in before:
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    valid = jog_cdr(["joint1"], [velocity])
    session.put(JOG_KEY, valid, congestion_control=zenoh.CongestionControl.BLOCK)
    took_s = refs.first_jog(velocity, after_s=first_s)
    wait_for(lambda: valid in arrivals.came_s, 5.0, "the other subscriber hears the jog")
    return took_s - first_s, took_s - arrivals.came_s[valid]


#: How soon after its bytes reach another subscriber of the router a valid command takes effect
#: behind three 14.4 MB ones (it took 5.4 to 22 s): the bridge's own Zenoh receiving the 43 MB
#: (at nice 5), a call to the controller and its next period, on 2 shared cores. Measured 4.5 to
#: 131 ms at load averages of 3 to 15.
NEXT_COMMAND_S = 0.2


def huge_jogs() -> list[bytes]:
    """Three 14.4 MB JointJogs (under Zenoh's 16 MiB limit), of 1.8 million velocities, and of
    names: the arm's own, repeated (a 10 MB error message), and unknown ones."""
    return [
        jog_cdr([], [0.1] * 1_800_000),
        jog_cdr(["joint1"] * 900_000, [0.1] * 450_000),
        jog_cdr([f"x{i:06d}" for i in range(720_000)], [0.1] * 720_000),
    ]


@pytest.mark.slow
def test_huge_jogs_are_refused_unread_and_delay_the_next_command_by_nothing(
    bridged: UpConfig,
) -> None:
    jogs = huge_jogs()
    assert all(14_000_000 < len(jog) < 16_000_000 for jog in jogs)
    with open_session(bridged.options) as session, open_session(bridged.options) as other:
        sessions = session, Arrivals(other)
        refs = References(session, bridged.namespace)
        time.sleep(0.5)  # the subscribers are declared on the router
        _, quiet_s = jog_delay(sessions, refs, [], 0.0123)
        refused = bridge_counts(bridged).refused
        total_s, after_s = jog_delay(sessions, refs, [(JOG_KEY, jog) for jog in jogs], 0.0234)
        refused_after = bridge_counts(bridged).refused
    print(f"\nvalid JointJog taken {quiet_s * 1e3:.1f} ms after its bytes came, alone; after three "
          f"14.4 MB ones: {after_s * 1e3:.1f} ms after its bytes came, {total_s * 1e3:.1f} ms "
          "after the first big one was put")  # fmt: skip
    assert refused_after - refused == len(jogs), "each counted as refused"
    assert after_s < NEXT_COMMAND_S, "taken as soon as the bridge has its bytes"
    log = bridge_log(bridged).read_text()
    assert max(len(line) for line in log.splitlines()) < 2000, "no 10 MB log lines"


def forged_jogs() -> dict[str, bytes]:
    """JointJogs that are not what they claim, each made from a valid one by hand."""
    valid = jog_cdr(["joint1"], [0.2])  # names at 20, velocities' count at 40 and values at 44
    names = struct.pack("<II", 1, 7) + b"joint1\0"
    assert valid[20:35] == names
    assert valid[40:52] == struct.pack("<I", 1) + struct.pack("<d", 0.2)
    return {
        "names count 2^31": valid.replace(names, struct.pack("<II", 2**31, 7) + b"joint1\0"),
        "name length 2^31": valid.replace(names, struct.pack("<II", 1, 2**31) + b"joint1\0"),
        "velocities count 2^32-1": valid[:40] + struct.pack("<I", 2**32 - 1) + valid[44:],
        "name without NUL": valid.replace(b"joint1\0", b"joint1x"),
        "name not UTF-8": valid.replace(b"joint1", b"\xffoint1"),
        "truncated": valid[:-5],
        "trailing bytes": valid + bytes(8),
        "empty": b"",
        "not CDR": b"\x07\x07\x00\x00" + valid[4:],
        "NaN": jog_cdr(["joint1"], [math.nan]),
        "inf": jog_cdr(["joint1"], [-math.inf]),
        "unknown joint": jog_cdr(["elbow"], [0.2]),
        "named twice": jog_cdr(["joint1", "joint1"], [0.1, 0.1]),
        "displacements": jog_cdr(["joint1"], [], displacements=np.array([0.1])),
        "a twist": twist_cdr("", 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
    }


def forged_twists() -> dict[str, bytes]:
    """TwistStampeds that are not what they claim."""
    valid = twist_cdr("", 0.0, 0.05, 0.0, 0.0, 0.0, 0.0)
    return {
        "1 MB frame_id": twist_cdr("f" * 1_000_000, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0),
        "frame_id length 2^31": valid[:12] + struct.pack("<I", 2**31) + valid[16:],
        "NaN": twist_cdr("", 0.0, math.nan, 0.0, 0.0, 0.0, 0.0),
        "inf": twist_cdr("", 0.0, 0.0, 0.0, 0.0, 0.0, math.inf),
        "truncated": valid[:-1],
        "a jog": jog_cdr(["joint1"], [0.2]),
    }


def other_type_key(key: str) -> str:
    return key.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64


@pytest.mark.slow
def test_forged_commands_are_each_refused_and_counted_and_the_bridge_goes_on(
    bridged: UpConfig,
) -> None:
    forged = [(JOG_KEY, data) for data in forged_jogs().values()]
    forged += [(TWIST_KEY, data) for data in forged_twists().values()]
    forged += [  # valid messages, but on a key that names another type's hash
        (other_type_key(JOG_KEY), jog_cdr(["joint1"], [0.2])),
        (other_type_key(TWIST_KEY), twist_cdr("", 0.0, 0.05, 0.0, 0.0, 0.0, 0.0)),
    ]
    humble_key = JOG_KEY.rsplit("/", 1)[0] + "/" + NO_TYPE_HASH
    with open_session(bridged.options) as session, open_session(bridged.options) as other:
        sessions, refs = (session, Arrivals(other)), References(session, bridged.namespace)
        time.sleep(0.5)  # the subscribers are declared on the router
        before = bridge_counts(bridged)
        _, after_s = jog_delay(sessions, refs, forged, 0.0345)
        humble = jog_cdr(["joint1"], [0.0456])
        session.put(humble_key, humble, attachment=b"\xff" * 3)  # rmw_zenoh's is 25 bytes
        refs.first_jog(0.0456, after_s=0.0)
        counts = bridge_counts(bridged)
    print(f"\nvalid JointJog taken {after_s * 1e3:.1f} ms after its bytes came, behind "
          f"{len(forged)} forged commands")  # fmt: skip
    assert (counts.received, counts.sent) == (before.received + 2, before.sent + 2), (
        "each valid one (Jazzy's hash, and Humble's none) taken and sent"
    )
    assert counts.refused == before.refused + len(forged), "each forged command refused"
    log = bridge_log(bridged).read_text()
    assert max(len(line) for line in log.splitlines()) < 2000, "no 1 MB log lines"


def forged_states() -> list[bytes]:
    """Joint states that do not decode, or are not the robot's."""
    state = sim.JointState(seq=1, stamp_ns=1, sim_time_s=0.0, name=["a", "b"],
                           position=[0.0] * 2, velocity=[0.0] * 2, effort=[0.0] * 2)  # fmt: skip
    return [
        b"[" * 100_000,  # deeper than msgspec follows
        b"[" + b"0.5," * 3_600_000 + b"0]",  # 14.4 MB
        encode(state)[:-3],
        b"\xff\xfe not JSON",
        encode(state),  # of other joints
    ]


@pytest.mark.slow
def test_the_bridge_relays_the_live_simulators_states_alone_and_survives_any_bytes(
    bridged: UpConfig, client: int
) -> None:
    """A state on sim/joint_states from a stranger, or one claiming the simulator's session that
    does not decode or is not the robot's: each counted, none relayed, and relaying goes on."""
    model = load_model("rrbot")
    stranger = sim.JointState(seq=1, stamp_ns=1, sim_time_s=0.0, name=model.joint_names,
                              position=[9.0] * 3, velocity=[0.0] * 3, effort=[0.0] * 3)  # fmt: skip
    states = Received()
    subscription = ROS2Subscriber("/joint_states", messages.JOINT_STATE, states,
                                  router_port=client)  # fmt: skip
    key = sim.JOINT_STATES.key_in(bridged.namespace)
    try:
        with open_session(bridged.options) as session:
            simulators = LiveSources(session, bridged.namespace, "sim")
            assert simulators.wait_for_one(timeout_s=10.0)
            [simulator] = simulators.live
            before = bridge_counts(bridged)
            session.put(key, encode(stranger))
            for data in forged_states():
                session.put(key, data, attachment=simulator,
                            congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
            expected = 1 + len(forged_states())
            after, deadline = bridge_counts(bridged), time.monotonic() + 30.0
            while after.not_relayed - before.not_relayed < expected:  # a loaded bridge
                assert time.monotonic() < deadline, after  # counts the last a line later
                after = bridge_counts(bridged)
            later = bridge_counts(bridged)
    finally:
        subscription.close()
    assert after.not_relayed - before.not_relayed == expected
    assert later.not_relayed == after.not_relayed, "each counted once"
    assert later.relayed > after.relayed > before.relayed, "relaying goes on"
    with states.lock:
        assert states.messages, "ROS 2 still sees the states"
        assert all(list(m.position) != stranger.position for m in states.messages)
